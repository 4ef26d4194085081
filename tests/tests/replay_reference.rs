//! `slung-hil replay` against the reference readers: pymavlink for tlogs, pyulog for ULog.

use std::collections::BTreeMap;

use slung_hil::logs::tlog;
use slung_hil::replay::summarize;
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
    std::fs::remove_file(&path).ok();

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
