//! Our XCDR1 bytes equal the rosbags CDR serializer's, for every message, given the same `.msg` files.

use slung_proto::wire::CDR_LE_HEADER;
use slung_proto::{AnyMessage, msg};
use slung_tests::{run_python, workspace_root};

fn hex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("the script prints hex"))
        .collect()
}

struct Sample {
    type_name: String,
    packed: Vec<u8>,
    rosbags_cdr: Vec<u8>,
}

fn rosbags_samples(per_type: usize) -> Vec<Sample> {
    let script = workspace_root().join("tests/py/cdr_reference.py");
    let msg_dir = workspace_root().join("proto/msg");
    let code = std::fs::read_to_string(&script).expect("tests/py/cdr_reference.py exists");
    let out = run_python(&code, &[msg_dir.to_str().expect("UTF-8 path"), &per_type.to_string()]);
    out.lines()
        .map(|line| {
            let mut parts = line.split_whitespace();
            let mut next = || parts.next().expect("three columns per line");
            Sample {
                type_name: next().to_string(),
                packed: hex(next()),
                rosbags_cdr: hex(next()),
            }
        })
        .collect()
}

#[test]
fn cdr_bytes_equal_rosbags_for_every_message() {
    let samples = rosbags_samples(20);
    let mut seen: Vec<&str> = samples.iter().map(|s| s.type_name.as_str()).collect();
    seen.dedup();
    assert_eq!(seen, AnyMessage::TYPE_NAMES, "rosbags saw the same message files");

    let mut buf = [0u8; msg::MAX_CDR_SIZE + 4];
    for sample in &samples {
        let message = AnyMessage::decode_ulog(&sample.type_name, &sample.packed)
            .unwrap_or_else(|e| panic!("{}: packed record: {e}", sample.type_name));
        let len = message.encode_cdr(&mut buf).expect("MAX_CDR_SIZE fits every message");
        assert_eq!(
            &sample.rosbags_cdr[..4],
            &CDR_LE_HEADER,
            "rosbags writes CDR little-endian"
        );
        assert_eq!(
            &buf[..len],
            &sample.rosbags_cdr[4..],
            "{}: our XCDR1 differs from rosbags",
            sample.type_name
        );

        let decoded = AnyMessage::decode_cdr(&sample.type_name, &sample.rosbags_cdr[4..])
            .unwrap_or_else(|e| panic!("{}: decoding rosbags' bytes: {e}", sample.type_name));
        let mut packed = [0u8; msg::MAX_PACKED_SIZE];
        let n = decoded
            .encode_ulog(&mut packed)
            .expect("MAX_PACKED_SIZE fits every message");
        assert_eq!(
            &packed[..n],
            &sample.packed[..],
            "{}: values read back from rosbags' bytes",
            sample.type_name
        );
    }
}

#[test]
fn encapsulated_cdr_decodes_rosbags_output() {
    use slung_proto::Message;
    let sample = rosbags_samples(1)
        .into_iter()
        .find(|s| s.type_name == "VehicleOdometry")
        .expect("VehicleOdometry is defined");
    let odometry = msg::VehicleOdometry::decode_cdr_encapsulated(&sample.rosbags_cdr).expect("rosbags' bytes decode");
    let mut buf = [0u8; 256];
    let len = odometry.encode_cdr_encapsulated(&mut buf).expect("fits");
    assert_eq!(&buf[..len], &sample.rosbags_cdr[..]);
}
