//! `slung-hil replay` against the reference readers: pymavlink for tlogs, pyulog for ULog.

use std::collections::BTreeMap;

use slung_hil::logs::tlog;
use slung_hil::replay::{export_csv, summarize};
use slung_tests::{run_python, shared_data_dir, workspace_root};

fn script(name: &str) -> String {
    std::fs::read_to_string(workspace_root().join("tests/py").join(name)).expect("script exists")
}

#[test]
fn tlog_written_by_pymavlink_reads_as_pymavlink_reads_it() {
    let path = std::env::temp_dir().join(format!("slung-replay-{}.tlog", std::process::id()));
    let path_str = path.to_str().expect("UTF-8 temp path");
    run_python(&script("tlog_reference.py"), &["write", path_str]);
    let reference: serde_json::Value =
        serde_json::from_str(&run_python(&script("tlog_reference.py"), &["read", path_str])).expect("JSON");

    let summary = summarize(&path).expect("our reader reads pymavlink's tlog");
    let log = tlog::read(&path).expect("reads");

    let ours: BTreeMap<String, u64> = summary
        .topics
        .iter()
        .map(|t| (format!("{}/{}", t.name, t.multi_id), t.count as u64))
        .collect();
    let theirs: BTreeMap<String, u64> = reference["counts"]
        .as_object()
        .expect("counts")
        .iter()
        .map(|(k, v)| (k.clone(), v.as_u64().expect("count")))
        .collect();
    assert_eq!(ours, theirs);
    assert_eq!(summary.format, "tlog");
    let first = log.records.first().expect("records").timestamp_us;
    let last = log.records.last().expect("records").timestamp_us;
    assert_eq!(
        (first, last),
        (
            reference["first_us"].as_u64().unwrap(),
            reference["last_us"].as_u64().unwrap()
        )
    );

    // The same log exported: each vehicle's telemetry as the daemon's core would take it.
    let dir = std::env::temp_dir().join(format!("slung-replay-tlog-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let copy = dir.join("tlog_copy.tlog");
    std::fs::rename(&path, &copy).expect("move the tlog under a known name");
    let files = export_csv(&copy, &dir.join("csv")).expect("tlog exports");
    let names: Vec<String> = files
        .iter()
        .map(|f| f.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for sysid in 1..=3 {
        for topic in ["vehicle_attitude", "vehicle_local_position", "vehicle_status"] {
            let name = format!("tlog_copy_{topic}_{sysid}.csv");
            assert!(names.contains(&name), "{name} missing from {names:?}");
        }
    }
    // LOCAL_POSITION_NED x = step * 0.1 for 50 steps, on the autopilot's clock (time_boot_ms).
    let text = std::fs::read_to_string(dir.join("csv/tlog_copy_vehicle_local_position_2.csv")).expect("csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 50);
    assert_eq!(rows[7][col("x")], "0.7");
    assert_eq!(rows[7][col("timestamp")], "700000");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ulog_csv_export_equals_pyulog_ulog2csv_byte_for_byte_on_real_logs() {
    let code = "import sys\nfrom pyulog.ulog2csv import convert_ulog2csv\n\
                convert_ulog2csv(sys.argv[1], None, sys.argv[2], ',', None, None)";
    let root = std::env::temp_dir().join(format!("slung-replay-csv-{}", std::process::id()));
    for name in [
        "sample.ulg",
        "sample_log_small.ulg",
        "sample_logging_tagged_and_default_params.ulg",
    ] {
        let path = shared_data_dir().join("px4-ulog").join(name);
        let (ours, theirs) = (root.join("ours"), root.join("pyulog"));
        std::fs::create_dir_all(&theirs).expect("temp dir");
        let files = export_csv(&path, &ours).expect(name);
        run_python(code, &[path.to_str().expect("UTF-8"), theirs.to_str().expect("UTF-8")]);
        let mut reference: Vec<_> = std::fs::read_dir(&theirs)
            .expect("pyulog wrote")
            .map(|e| e.expect("entry").file_name())
            .collect();
        reference.sort();
        let mut names: Vec<_> = files.iter().map(|f| f.file_name().expect("name").to_owned()).collect();
        names.sort();
        assert_eq!(names, reference, "{name}: the same files");
        for file in &names {
            let a = std::fs::read(ours.join(file)).expect("ours");
            let b = std::fs::read(theirs.join(file)).expect("theirs");
            assert!(a == b, "{name}: {} differs from pyulog's", file.to_string_lossy());
        }
        std::fs::remove_dir_all(&root).ok();
    }
}

#[test]
fn ulog_topics_and_counts_equal_pyulog_on_real_logs() {
    let code = "import sys, json\nfrom pyulog import ULog\nu = ULog(sys.argv[1])\n\
                print(json.dumps(sorted([d.name, d.multi_id, len(d.data['timestamp'])] for d in u.data_list)))";
    for name in [
        "sample.ulg",
        "sample_log_small.ulg",
        "sample_logging_tagged_and_default_params.ulg",
    ] {
        let path = shared_data_dir().join("px4-ulog").join(name);
        let reference: Vec<(String, u32, usize)> =
            serde_json::from_str(&run_python(code, &[path.to_str().expect("UTF-8")])).expect("JSON");
        let mut ours: Vec<(String, u32, usize)> = summarize(&path)
            .expect(name)
            .topics
            .into_iter()
            .map(|t| (t.name, t.multi_id, t.count))
            .collect();
        ours.sort();
        assert_eq!(ours, reference, "{name}");
    }
}
