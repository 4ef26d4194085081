//! A small log with every message type, written by the writer, for the unit tests.

use std::vec::Vec;

use super::InfoValue;
use super::writer::UlogWriter;

/// The formats of [`sample_log`]: a nested type, arrays, a char string, padding.
pub const FORMATS: [&str; 3] = [
    "motor:int32_t rpm;uint8_t state;uint8_t[3] _padding0;",
    "esc_status:uint64_t timestamp;float[2] current;motor[2] esc;char[4] tag;bool armed;uint8_t[3] _padding0;",
    "imu:uint64_t timestamp;double temp;int16_t[3] raw;",
];

/// The record bytes of `esc_status` (its trailing padding not written, as PX4 does).
pub fn esc_record(t_us: u64, k: i32) -> Vec<u8> {
    let mut r = Vec::new();
    r.extend_from_slice(&t_us.to_le_bytes());
    r.extend_from_slice(&(k as f32 * 0.5).to_le_bytes());
    r.extend_from_slice(&(-(k as f32)).to_le_bytes());
    for m in 0..2 {
        r.extend_from_slice(&(1000 * k + m).to_le_bytes());
        r.extend_from_slice(&[m as u8, 0, 0, 0]);
    }
    r.extend_from_slice(b"ab\0\0");
    r.push(u8::from(k % 2 == 1));
    r
}

/// The record bytes of `imu`.
pub fn imu_record(t_us: u64, temp: f64, raw: [i16; 3]) -> Vec<u8> {
    let mut r = Vec::new();
    r.extend_from_slice(&t_us.to_le_bytes());
    r.extend_from_slice(&temp.to_le_bytes());
    for v in raw {
        r.extend_from_slice(&v.to_le_bytes());
    }
    r
}

/// A log with every message type of the format.
pub fn sample_log() -> Vec<u8> {
    let mut w = UlogWriter::new(Vec::new(), 1_000).unwrap();
    w.flag_bits([1, 0, 0, 0, 0, 0, 0, 0], [0; 8], [0; 3]).unwrap();
    for f in FORMATS {
        w.format(f).unwrap();
    }
    w.info("sys_name", InfoValue::Chars(b"slung")).unwrap();
    w.info("ver_hw_rev", InfoValue::U32(7)).unwrap();
    w.info_multiple(false, "perf", InfoValue::Chars(b"part one ")).unwrap();
    w.info_multiple(true, "perf", InfoValue::Chars(b"part two")).unwrap();
    w.parameter("MPC_XY_VEL", InfoValue::F32(2.5)).unwrap();
    w.parameter("SYS_AUTOSTART", InfoValue::I32(4001)).unwrap();
    w.parameter_default(0b11, "MPC_XY_VEL", InfoValue::F32(3.0)).unwrap();
    w.add_logged(0, 0, "esc_status").unwrap();
    w.add_logged(1, 0, "imu").unwrap();
    w.add_logged(2, 1, "imu").unwrap();
    w.logging(b'6', 1_500, "armed").unwrap();
    for k in 0..4 {
        w.data(0, &esc_record(2_000 + 100 * k as u64, k)).unwrap();
        w.data(1, &imu_record(2_000 + 100 * k as u64, 20.0 + f64::from(k), [1, -2, 3]))
            .unwrap();
    }
    w.data(2, &imu_record(2_050, 30.5, [i16::MIN, 0, i16::MAX])).unwrap();
    w.sync().unwrap();
    w.dropout(25).unwrap();
    w.parameter("MPC_XY_VEL", InfoValue::F32(4.0)).unwrap();
    w.logging_tagged(b'4', 3, 2_400, "low battery").unwrap();
    w.remove_logged(2).unwrap();
    w.into_inner()
}
