//! Our ULog reader and writer against pyulog: the reader gives pyulog's topics, counts and values on
//! the real PX4 logs, and pyulog reads a log our writer wrote with the values written.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

use slung_proto::ulog::InfoValue;
use slung_proto::ulog::file::{Column, UlogFile, Value};
use slung_proto::ulog::writer::UlogWriter;
use slung_tests::{run_python, shared_data_dir};

/// Prints a log as pyulog reads it, one fact a line; `dump` below prints ours the same way.
/// Floats print as the bits of their f64 value, strings and bytes as hex.
const PYULOG_DUMP: &str = r#"
import struct, sys
import numpy as np
import pyulog

def enc(x):
    if isinstance(x, (bool, np.bool_)):
        return 'i%d' % int(x)
    if isinstance(x, (int, np.integer)):
        return 'i%d' % int(x)
    if isinstance(x, (float, np.floating)):
        return 'f%x' % struct.unpack('<Q', struct.pack('<d', float(x)))[0]
    if isinstance(x, str):
        return 's' + x.encode('utf-8').hex()
    return 'b' + bytes(x).hex()

u = pyulog.ULog(sys.argv[1])
out = []
out.append('header %d %d %d' % (u._file_version, u.start_timestamp, u.last_timestamp))
out.append('appended %d' % (1 if u.has_data_appended else 0))
for d in u.data_list:
    n = len(d.data['timestamp'])
    out.append('topic %s %d %d %d' % (d.name, d.multi_id, d.msg_id, n))
    out.append('fields %s %d %s' % (d.name, d.multi_id, ','.join(f.field_name for f in d.field_data)))
    for i in sorted({0, 1, n // 3, n // 2, n - 1}):
        if i >= n:
            continue
        for f in d.field_data:
            out.append('value %s %d %s %d %s' % (d.name, d.multi_id, f.field_name, i, enc(d.data[f.field_name][i])))
for k, v in u.msg_info_dict.items():
    out.append('info %s %s' % (k, enc(v)))
for k, lists in u.msg_info_multiple_dict.items():
    for i, l in enumerate(lists):
        for j, v in enumerate(l):
            out.append('infom %s %d %d %s' % (k, i, j, enc(v)))
for k, v in u.initial_parameters.items():
    out.append('param %s %s' % (k, enc(v)))
for t, k, v in u.changed_parameters:
    out.append('changed %d %s %s' % (t, k, enc(v)))
for bit in (0, 1):
    for k, v in u.get_default_parameters(bit).items():
        out.append('default %d %s %s' % (bit, k, enc(v)))
for m in u.logged_messages:
    out.append('log - %d %d %s' % (m.log_level, m.timestamp, enc(m.message)))
for tag, ms in u.logged_messages_tagged.items():
    for m in ms:
        out.append('log %d %d %d %s' % (tag, m.log_level, m.timestamp, enc(m.message)))
for d in u.dropouts:
    out.append('dropout %d %d' % (d.timestamp, d.duration))
print('\n'.join(out))
"#;

fn enc_value(v: &Value) -> String {
    match v {
        Value::Int(x) => format!("i{x}"),
        Value::U64(x) => format!("i{x}"),
        Value::F32(x) => format!("f{:x}", f64::from(*x).to_bits()),
        Value::F64(x) => format!("f{:x}", x.to_bits()),
        Value::Str(s) => format!("s{}", hex(s.as_bytes())),
        Value::Bytes(b) => format!("b{}", hex(b)),
    }
}

fn enc_cell(c: &Column, i: usize) -> String {
    match c {
        Column::I8(v) => format!("i{}", v[i]),
        Column::U8(v) | Column::Bool(v) => format!("i{}", v[i]),
        Column::I16(v) => format!("i{}", v[i]),
        Column::U16(v) => format!("i{}", v[i]),
        Column::I32(v) => format!("i{}", v[i]),
        Column::U32(v) => format!("i{}", v[i]),
        Column::I64(v) => format!("i{}", v[i]),
        Column::U64(v) => format!("i{}", v[i]),
        Column::F32(v) => format!("f{:x}", f64::from(v[i]).to_bits()),
        Column::F64(v) => format!("f{:x}", v[i].to_bits()),
        Column::Char(v) => format!("i{}", v[i]),
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().fold(String::new(), |mut s, x| {
        let _ = write!(s, "{x:02x}");
        s
    })
}

/// Our reading of a log, in the lines of `PYULOG_DUMP`.
fn dump(u: &UlogFile) -> Vec<String> {
    let mut out = vec![
        format!("header {} {} {}", u.version, u.start_timestamp_us, u.last_timestamp_us),
        format!("appended {}", u8::from(u.has_appended_data())),
    ];
    for d in &u.datasets {
        let n = d.len();
        out.push(format!("topic {} {} {} {n}", d.name, d.multi_id, d.msg_id));
        let names: Vec<&str> = d.fields().iter().map(|f| f.name.as_str()).collect();
        out.push(format!("fields {} {} {}", d.name, d.multi_id, names.join(",")));
        let idx: BTreeSet<usize> = [0, 1, n / 3, n / 2, n - 1].into_iter().collect();
        for i in idx.into_iter().filter(|&i| i < n) {
            for (f, c) in d.fields().iter().zip(d.columns()) {
                out.push(format!(
                    "value {} {} {} {i} {}",
                    d.name,
                    d.multi_id,
                    f.name,
                    enc_cell(c, i)
                ));
            }
        }
    }
    for (k, v) in &u.info {
        out.push(format!("info {k} {}", enc_value(v)));
    }
    for (k, lists) in &u.info_multiple {
        for (i, l) in lists.iter().enumerate() {
            for (j, v) in l.iter().enumerate() {
                out.push(format!("infom {k} {i} {j} {}", enc_value(v)));
            }
        }
    }
    for (k, v) in &u.initial_params {
        out.push(format!("param {k} {}", enc_value(v)));
    }
    for c in &u.changed_params {
        out.push(format!("changed {} {} {}", c.timestamp_us, c.name, enc_value(&c.value)));
    }
    for (bit, params) in &u.default_params {
        for (k, v) in params {
            out.push(format!("default {bit} {k} {}", enc_value(v)));
        }
    }
    for m in &u.logged {
        let tag = m.tag.map_or("-".to_string(), |t| t.to_string());
        out.push(format!(
            "log {tag} {} {} s{}",
            m.level,
            m.timestamp_us,
            hex(m.text.as_bytes())
        ));
    }
    for d in &u.dropouts {
        out.push(format!("dropout {} {}", d.timestamp_us, d.duration_ms));
    }
    out
}

fn pyulog_dump(path: &Path) -> Vec<String> {
    run_python(PYULOG_DUMP, &[path.to_str().expect("test paths are UTF-8")])
        .lines()
        .map(str::to_string)
        .collect()
}

/// Compares as sets of lines (dict orders differ), naming the first differences.
fn assert_same(ours: &[String], theirs: &[String], what: &str) {
    let a: BTreeSet<&String> = ours.iter().collect();
    let b: BTreeSet<&String> = theirs.iter().collect();
    let only_ours: Vec<&&String> = a.difference(&b).take(10).collect();
    let only_theirs: Vec<&&String> = b.difference(&a).take(10).collect();
    assert!(
        only_ours.is_empty() && only_theirs.is_empty(),
        "{what}: only ours {only_ours:#?}\nonly pyulog's {only_theirs:#?}"
    );
    assert_eq!(ours.len(), theirs.len(), "{what}: duplicate lines differ");
}

#[test]
fn real_px4_logs_read_as_pyulog_reads_them() {
    let dir = shared_data_dir().join("px4-ulog");
    let mut logs: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "ulg"))
        .collect();
    logs.sort();
    assert_eq!(logs.len(), 3, "the three sample logs in {}", dir.display());
    for path in logs {
        let ours = UlogFile::open(&path).unwrap_or_else(|e| panic!("{e}"));
        assert!(ours.problems.is_empty());
        let (a, b) = (dump(&ours), pyulog_dump(&path));
        assert!(b.iter().filter(|l| l.starts_with("topic ")).count() > 10);
        assert_same(&a, &b, &path.display().to_string());
    }
}

/// Field bytes of `sensor:uint64_t timestamp;float[3] x;int8_t mode;char[6] label;`.
fn sensor_record(t_us: u64, x: [f32; 3], mode: i8) -> Vec<u8> {
    let mut r = t_us.to_le_bytes().to_vec();
    for v in x {
        r.extend_from_slice(&v.to_le_bytes());
    }
    r.push(mode as u8);
    r.extend_from_slice(b"slung\0");
    r
}

/// Field bytes of `esc:uint64_t timestamp;motor[2] m;` with `motor:int32_t rpm;uint16_t err;`.
fn esc_record(t_us: u64, rpm: [i32; 2]) -> Vec<u8> {
    let mut r = t_us.to_le_bytes().to_vec();
    for (i, v) in rpm.into_iter().enumerate() {
        r.extend_from_slice(&v.to_le_bytes());
        r.extend_from_slice(&(i as u16 + 7).to_le_bytes());
        r.extend_from_slice(&[0, 0]);
    }
    r
}

fn write_test_log() -> Vec<u8> {
    let mut w = UlogWriter::new(Vec::new(), 5_000).unwrap();
    w.flag_bits([1, 0, 0, 0, 0, 0, 0, 0], [0; 8], [0; 3]).unwrap();
    w.format("sensor:uint64_t timestamp;float[3] x;int8_t mode;char[6] label;uint8_t _padding0;")
        .unwrap();
    w.format("motor:int32_t rpm;uint16_t err;uint8_t[2] _padding0;")
        .unwrap();
    w.format("esc:uint64_t timestamp;motor[2] m;").unwrap();
    w.info("sys_name", InfoValue::Chars(b"slung")).unwrap();
    w.info("ver_hw_rev", InfoValue::U32(0x0102)).unwrap();
    w.info("time_ref_utc", InfoValue::I32(-3600)).unwrap();
    w.info_multiple(false, "boot_log", InfoValue::Chars(b"line one, "))
        .unwrap();
    w.info_multiple(true, "boot_log", InfoValue::Chars(b"line two"))
        .unwrap();
    w.parameter("MPC_XY_VEL_MAX", InfoValue::F32(12.5)).unwrap();
    w.parameter("SYS_AUTOSTART", InfoValue::I32(4001)).unwrap();
    w.parameter_default(1, "MPC_XY_VEL_MAX", InfoValue::F32(12.0)).unwrap();
    w.parameter_default(2, "SYS_AUTOSTART", InfoValue::I32(0)).unwrap();
    w.add_logged(0, 0, "sensor").unwrap();
    w.add_logged(1, 1, "sensor").unwrap();
    w.add_logged(2, 0, "esc").unwrap();
    w.logging(b'6', 5_100, "takeoff").unwrap();
    for k in 0..50u64 {
        let t = 10_000 + 1_000 * k;
        let kf = k as f32;
        w.data(0, &sensor_record(t, [kf, -kf * 0.25, 1e-3 * kf], (k % 5) as i8 - 2))
            .unwrap();
        if k % 2 == 0 {
            w.data(1, &sensor_record(t + 1, [f32::MAX, f32::MIN_POSITIVE, -0.0], -128))
                .unwrap();
        }
        w.data(2, &esc_record(t + 2, [1_000 * k as i32, -(k as i32)])).unwrap();
        if k == 20 {
            w.dropout(35).unwrap();
            w.sync().unwrap();
            w.parameter("MPC_XY_VEL_MAX", InfoValue::F32(8.0)).unwrap();
            w.logging_tagged(b'4', 2, t, "battery low").unwrap();
        }
    }
    w.into_inner()
}

#[test]
fn pyulog_reads_our_log_with_the_values_written() {
    let bytes = write_test_log();
    let path = std::env::temp_dir().join(format!("slung-ulog-writer-{}.ulg", std::process::id()));
    std::fs::write(&path, &bytes).unwrap();
    let theirs = pyulog_dump(&path);
    std::fs::remove_file(&path).ok();

    // Values as written, independent of our reader.
    for line in [
        "topic sensor 0 0 50",
        "topic sensor 1 1 25",
        "topic esc 0 2 50",
        "fields esc 0 timestamp,m[0].rpm,m[0].err,m[0]._padding0[0],m[0]._padding0[1],m[1].rpm,m[1].err,m[1]._padding0[0],m[1]._padding0[1]",
        "fields sensor 0 timestamp,x[0],x[1],x[2],mode,label[0],label[1],label[2],label[3],label[4],label[5]",
        "value esc 0 m[1].rpm 49 i-49",
        "value esc 0 m[0].rpm 25 i25000",
        "value esc 0 m[1].err 0 i8",
        "value sensor 0 timestamp 25 i35000",
        "value sensor 0 mode 1 i-1",
        "value sensor 0 label[4] 0 i103",
        "value sensor 1 mode 24 i-128",
        "info sys_name s736c756e67",
        "info ver_hw_rev i258",
        "info time_ref_utc i-3600",
        "infom boot_log 0 1 s6c696e652074776f",
        "param SYS_AUTOSTART i4001",
        "default 0 MPC_XY_VEL_MAX f4028000000000000",
        "default 1 SYS_AUTOSTART i0",
        "changed 30002 MPC_XY_VEL_MAX f4020000000000000",
        "dropout 30002 35",
        "log - 54 5100 s74616b656f6666",
        "log 2 52 30000 s62617474657279206c6f77",
    ] {
        assert!(theirs.iter().any(|l| l == line), "pyulog lacks '{line}'");
    }
    let x1 = format!("value sensor 1 x[0] 12 f{:x}", f64::from(f32::MAX).to_bits());
    assert!(theirs.contains(&x1), "pyulog lacks '{x1}'");
    let x2 = format!("value sensor 0 x[1] 16 f{:x}", f64::from(-4.0f32).to_bits());
    assert!(theirs.contains(&x2), "pyulog lacks '{x2}'");

    // And everything pyulog reads equals what our reader reads.
    let ours = UlogFile::parse(&bytes).unwrap();
    assert_same(&dump(&ours), &theirs, "written log");
}
