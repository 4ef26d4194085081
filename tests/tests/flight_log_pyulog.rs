//! slung's flight log (proto messages as ULog) read by pyulog, value for value.

use std::collections::BTreeMap;

use slung_proto::flight_log::FlightLog;
use slung_proto::msg::AnyMessage;
use slung_proto::ulog::InfoValue;
use slung_tests::{run_python, workspace_root};

/// A deterministic byte generator, so failures reproduce.
fn bytes(seed: &mut u64, n: usize) -> Vec<u8> {
    (0..n)
        .map(|_| {
            *seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (*seed >> 56) as u8
        })
        .collect()
}

#[test]
fn pyulog_reads_every_message_type_as_written() {
    let mut seed = 2026;
    let mut log = FlightLog::new(Vec::new(), 1_000_000).expect("Vec sink");
    log.info("sys_name", InfoValue::Chars(b"slung")).expect("info");
    let mut expected: BTreeMap<(String, u8), Vec<String>> = BTreeMap::new();
    for round in 0..4u64 {
        for type_name in AnyMessage::TYPE_NAMES {
            let mut record = bytes(
                &mut seed,
                AnyMessage::packed_size(type_name).expect("a generated type name"),
            );
            // Timestamps increase, as a logger's do.
            record[..8].copy_from_slice(&(1_000_000 + round * 10_000).to_le_bytes());
            let message = AnyMessage::decode_ulog(type_name, &record).expect("a record of the packed size");
            let multi_id = (round % 2) as u8;
            log.log_any(&message, multi_id).expect("logged");
            let mut canonical = vec![0u8; record.len()];
            message.encode_ulog(&mut canonical).expect("fits");
            let hex = canonical.iter().map(|b| format!("{b:02x}")).collect();
            expected
                .entry((message.topic().to_string(), multi_id))
                .or_default()
                .push(hex);
        }
        log.text(6, 1_000_000 + round * 10_000, "round done").expect("text");
    }
    log.dropout(120).expect("dropout");

    let path = std::env::temp_dir().join(format!("slung-flight-log-{}.ulg", std::process::id()));
    std::fs::write(&path, log.into_inner()).expect("temp file");
    let script = std::fs::read_to_string(workspace_root().join("tests/py/ulog_repack.py")).expect("script");
    let out = run_python(&script, &[path.to_str().expect("UTF-8 temp path")]);
    std::fs::remove_file(&path).ok();

    let mut got: BTreeMap<(String, u8), Vec<String>> = BTreeMap::new();
    let mut tail = Vec::new();
    for line in out.lines() {
        let parts: Vec<&str> = line.split_whitespace().collect();
        match parts.as_slice() {
            [topic, multi_id, hex] if !topic.chars().all(|c| c.is_ascii_uppercase()) => got
                .entry((topic.to_string(), multi_id.parse().expect("id")))
                .or_default()
                .push(hex.to_string()),
            _ => tail.push(line.to_string()),
        }
    }
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        expected.keys().collect::<Vec<_>>(),
        "topic instances"
    );
    for (key, records) in &expected {
        assert_eq!(
            &got[key], records,
            "{key:?}: pyulog's values differ from what was logged"
        );
    }
    assert_eq!(tail, ["DROPOUTS 1 120", "INFO slung", "LOGGED 4"]);
}
