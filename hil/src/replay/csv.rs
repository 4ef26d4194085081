//! `slung-hil replay LOG --csv DIR`: one CSV per topic instance, laid out as pyulog's `ulog2csv`
//! lays it out, so scripts written for PX4 logs read ours: `<log>_<topic>_<multi_id>.csv`, a header
//! of pyulog's field names with `timestamp` first, `_padding` fields dropped and `char[N]` fields
//! as one text column, and numbers printed as numpy prints them (shortest exact digits, `nan`), so
//! the files equal `ulog2csv`'s byte for byte.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use slung_proto::ulog::file::{Column, Dataset, UlogFile};

/// What one CSV column is made of.
enum Cell<'a> {
    Number(&'a Column),
    /// A `char[N]` field: its element columns, read up to the first NUL.
    Text(Vec<&'a Column>),
}

struct Layout<'a> {
    header: Vec<String>,
    cells: Vec<Cell<'a>>,
}

fn layout(d: &Dataset) -> Layout<'_> {
    let mut header: Vec<String> = Vec::new();
    let mut cells: Vec<Cell<'_>> = Vec::new();
    for (f, c) in d.fields().iter().zip(d.columns()) {
        if f.name.starts_with("_padding") {
            continue;
        }
        if let (Column::Char(_), Some(base)) = (c, f.name.strip_suffix(']').and_then(|n| n.rsplit_once('['))) {
            let name = base.0;
            match header.iter().position(|h| h == name) {
                Some(i) => {
                    if let Cell::Text(parts) = &mut cells[i] {
                        parts.push(c);
                    }
                }
                None => {
                    header.push(name.to_string());
                    cells.push(Cell::Text(vec![c]));
                }
            }
            continue;
        }
        header.push(f.name.clone());
        cells.push(Cell::Number(c));
    }
    if let Some(i) = header.iter().position(|h| h == "timestamp") {
        let h = header.remove(i);
        let c = cells.remove(i);
        header.insert(0, h);
        cells.insert(0, c);
    }
    Layout { header, cells }
}

/// A float as numpy prints it (what pyulog writes): its shortest exact digits, positional for
/// 1e-4 <= |x| < `positional_below` with at least one decimal, scientific with a two-digit
/// exponent otherwise (numpy's scalar repr switches at 1e6 for float32, 1e16 for float64).
fn float<T: std::fmt::Display + std::fmt::LowerExp>(out: &mut String, x: T, value: f64, positional_below: f64) {
    if value.is_nan() {
        out.push_str("nan");
    } else if value.is_infinite() {
        let _ = write!(out, "{x}");
    } else if value == 0.0 || (1e-4..positional_below).contains(&value.abs()) {
        let start = out.len();
        let _ = write!(out, "{x}");
        if !out[start..].contains('.') {
            out.push_str(".0");
        }
    } else {
        let text = format!("{x:e}");
        let (mantissa, exponent) = text.split_once('e').unwrap_or((&text, "0"));
        let (sign, digits) = match exponent.strip_prefix('-') {
            Some(d) => ('-', d),
            None => ('+', exponent),
        };
        let _ = write!(out, "{mantissa}e{sign}{digits:0>2}");
    }
}

/// An f32 as numpy prints it. Where two shortest forms are equally near (17281.5625 as 17281.562
/// or 17281.563), numpy takes the even last digit and Rust the upper one: the even is chosen here.
fn float32(out: &mut String, x: f32) {
    let start = out.len();
    float(out, x, f64::from(x), 1e6);
    let text = &out[start..];
    let digits_end = text.find('e').unwrap_or(text.len());
    let Some(last) = text[..digits_end].bytes().last().filter(u8::is_ascii_digit) else {
        return;
    };
    if (last - b'0').is_multiple_of(2) {
        return;
    }
    let mut lower = text.to_string();
    lower.replace_range(digits_end - 1..digits_end, &char::from(last - 1).to_string());
    let exact = f64::from(x);
    let (Ok(ours), Ok(alt)) = (text.parse::<f64>(), lower.parse::<f64>()) else {
        return;
    };
    let tie = ((ours - exact).abs() - (alt - exact).abs()).abs() <= 1e-12 * exact.abs();
    if tie && lower.parse::<f32>() == Ok(x) {
        out.truncate(start);
        out.push_str(&lower);
    }
}

fn cell(out: &mut String, c: &Cell<'_>, i: usize) {
    match c {
        Cell::Number(col) => {
            let _ = match col {
                Column::I8(v) => write!(out, "{}", v[i]),
                Column::U8(v) | Column::Bool(v) => write!(out, "{}", v[i]),
                Column::Char(v) => write!(out, "{}", v[i]),
                Column::I16(v) => write!(out, "{}", v[i]),
                Column::U16(v) => write!(out, "{}", v[i]),
                Column::I32(v) => write!(out, "{}", v[i]),
                Column::U32(v) => write!(out, "{}", v[i]),
                Column::I64(v) => write!(out, "{}", v[i]),
                Column::U64(v) => write!(out, "{}", v[i]),
                // f32's own shortest form (0.1, not 0.10000000149011612), as numpy prints it.
                Column::F32(v) => {
                    float32(out, v[i]);
                    Ok(())
                }
                Column::F64(v) => {
                    float(out, v[i], v[i], 1e16);
                    Ok(())
                }
            };
        }
        Cell::Text(parts) => {
            for p in parts {
                let Column::Char(v) = p else { continue };
                let b = v[i] as u8;
                if b == 0 {
                    break;
                }
                out.push(char::from(b));
            }
        }
    }
}

/// Writes every topic instance of `file` into `dir` (created if missing), file names prefixed by
/// `prefix`; `progress` is told the rows written. Returns the files, in the log's topic order.
pub fn write(file: &UlogFile, dir: &Path, prefix: &str, progress: &dyn Fn(u64)) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating --csv directory {}", dir.display()))?;
    let mut written = Vec::new();
    for d in &file.datasets {
        let path = dir.join(format!("{prefix}_{}_{}.csv", d.name.replace('/', "_"), d.multi_id));
        let l = layout(d);
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        let mut line = l.header.join(",");
        line.push('\n');
        for i in 0..d.len() {
            for (k, c) in l.cells.iter().enumerate() {
                if k > 0 {
                    line.push(',');
                }
                cell(&mut line, c, i);
            }
            line.push('\n');
            if line.len() > 1 << 16 {
                out.write_all(line.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
                line.clear();
            }
        }
        out.write_all(line.as_bytes())
            .and_then(|()| out.flush())
            .with_context(|| format!("writing {}", path.display()))?;
        progress(d.len() as u64);
        written.push(path);
    }
    Ok(written)
}

/// Rows `write` will produce (for a progress bar's length).
pub fn rows(file: &UlogFile) -> u64 {
    file.datasets.iter().map(|d| d.len() as u64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_proto::flight_log::FlightLog;
    use slung_proto::msg::{FlightPhase, VehicleOdometry};

    #[test]
    fn topics_become_files_with_timestamp_first_and_exact_numbers() {
        let mut log = FlightLog::new(Vec::new(), 1_000).unwrap();
        let odometry = VehicleOdometry {
            timestamp: 2_000,
            position: [0.1, f32::NAN, -1.5],
            velocity: [0.0, 2.5e-5, 4.0e6],
            // 17_281.562 is 17281.5625 exactly: halfway between two shortest forms.
            angular_velocity: [17_281.562, 999_999.94, -0.25],
            ..Default::default()
        };
        log.log(&odometry, 2).unwrap();
        log.log(
            &FlightPhase {
                timestamp: 3_000,
                phase: FlightPhase::PHASE_HOVER,
                ..Default::default()
            },
            0,
        )
        .unwrap();
        let file = UlogFile::parse(&log.into_inner()).unwrap();
        let dir = std::env::temp_dir().join(format!("slung-csv-test-{}", std::process::id()));
        let rows = std::cell::Cell::new(0);
        let files = write(&file, &dir, "flight", &|n| rows.set(rows.get() + n)).unwrap();
        assert_eq!(rows.get(), 2);
        let odometry_csv = dir.join("flight_vehicle_odometry_2.csv");
        assert!(files.contains(&odometry_csv), "{files:?}");
        let text = std::fs::read_to_string(&odometry_csv).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let row: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header[0], "timestamp");
        assert_eq!(header.len(), row.len());
        let value = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        assert_eq!(value("timestamp"), "2000");
        assert_eq!(value("position[0]"), "0.1");
        assert_eq!(value("position[1]"), "nan");
        assert_eq!(value("position[2]"), "-1.5");
        assert_eq!(value("velocity[0]"), "0.0");
        assert_eq!(value("velocity[1]"), "2.5e-05");
        assert_eq!(value("velocity[2]"), "4e+06");
        assert_eq!(value("angular_velocity[0]"), "17281.562");
        assert_eq!(value("angular_velocity[1]"), "999999.94");
        assert_eq!(value("angular_velocity[2]"), "-0.25");
        assert!(lines.next().is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
