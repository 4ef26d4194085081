//! The musls slung-load logger's text files (`data/musls/`, see FORMAT.md there).
//!
//! Each data line holds 95 numbers at about 10 Hz: the load's desired pose, its motion-capture truth,
//! the quasi-static estimate, and for each of three drones its desired and true pose; the error
//! columns repeat the others, so each line checks itself. Positions and attitudes are converted from
//! ENU (FLU bodies) to NED (FRD bodies) here, at import.

use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};

use super::frames::{attitude_enu_rpy_to_ned, position_enu_to_ned};

/// Numbers on one data line.
pub const COLUMNS: usize = 95;
/// Drones on the rig.
pub const DRONES: usize = 3;
/// Largest disagreement tolerated between a logged error column and the difference it repeats:
/// the logger prints six significant digits.
const SELF_CHECK_TOLERANCE: f64 = 1e-3;

/// A pose in NED, FRD body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub pos_ned_m: Vector3<f64>,
    pub att: UnitQuaternion<f64>,
}

impl Pose {
    fn from_enu(columns: &[f64], first: usize) -> Self {
        let c = &columns[first..first + 6];
        Self {
            pos_ned_m: position_enu_to_ned([c[0], c[1], c[2]]),
            att: attitude_enu_rpy_to_ned(c[3], c[4], c[5]),
        }
    }
}

/// One logged instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Mission clock, seconds.
    pub t_s: f64,
    /// The stage in force (the last `MISSION_STAGE` line before this one), if any yet.
    pub stage: Option<Stage>,
    pub load_desired: Pose,
    pub load_truth: Pose,
    pub load_quasi_static: Pose,
    pub drone_desired: [Pose; DRONES],
    pub drone_truth: [Pose; DRONES],
    /// Motion capture repeated the previous line's load truth exactly (a dropout).
    pub truth_repeated: bool,
}

/// A mission stage as the logger names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stage {
    pub id: u32,
    pub name: StageName,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageName {
    Circle,
    LinearShm,
    TensionEngage,
    YawEngage,
    Linear,
    Hold,
    Other,
}

impl StageName {
    /// The logger writes `MISSION_LINEAR_SHM`; FORMAT.md calls it `LINEAR_SHM`.
    fn parse(name: &str) -> Self {
        match name.strip_prefix("MISSION_").unwrap_or(name) {
            "CIRCLE" => Self::Circle,
            "LINEAR_SHM" => Self::LinearShm,
            "TENSION_ENGAGE" => Self::TensionEngage,
            "YAW_ENGAGE" => Self::YawEngage,
            "LINEAR" => Self::Linear,
            "HOLD" => Self::Hold,
            _ => Self::Other,
        }
    }
}

/// A whole log.
#[derive(Debug, Clone)]
pub struct MuslsLog {
    pub path: PathBuf,
    /// Simulated runs are named `sim_*`, real flights `real_*`.
    pub simulated: bool,
    pub samples: Vec<Sample>,
}

impl MuslsLog {
    pub fn duration_s(&self) -> f64 {
        match (self.samples.first(), self.samples.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        }
    }

    /// RMS distance (m) between the motion-capture load position and the quasi-static estimate
    /// over the stages with this name; `None` if the log has none.
    pub fn quasi_static_rms_m(&self, stage: StageName) -> Option<f64> {
        let (sum, n) = self
            .in_stage(stage)
            .map(|s| (s.load_truth.pos_ned_m - s.load_quasi_static.pos_ned_m).norm_squared())
            .fold((0.0, 0usize), |(sum, n), e| (sum + e, n + 1));
        (n > 0).then(|| (sum / n as f64).sqrt())
    }

    /// Samples of the stages with this name.
    pub fn in_stage(&self, name: StageName) -> impl Iterator<Item = &Sample> {
        self.samples
            .iter()
            .filter(move |s| s.stage.is_some_and(|st| st.name == name))
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct MuslsError {
    pub path: PathBuf,
    pub line: usize,
    pub kind: MuslsErrorKind,
}

#[derive(Debug, Clone, PartialEq)]
pub enum MuslsErrorKind {
    Io(String),
    Empty,
    ColumnCount(usize),
    NotANumber {
        column: usize,
        text: String,
    },
    BadStage(String),
    /// An error column disagrees with the difference of the columns it repeats.
    SelfCheck {
        column: usize,
        logged: f64,
        computed: f64,
    },
    TimeGoesBack {
        previous_s: f64,
        now_s: f64,
    },
}

impl fmt::Display for MuslsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: ", self.path.display(), self.line)?;
        match &self.kind {
            MuslsErrorKind::Io(e) => write!(f, "{e}"),
            MuslsErrorKind::Empty => write!(f, "no data lines"),
            MuslsErrorKind::ColumnCount(n) => write!(f, "{n} numbers on a data line, expected {COLUMNS}"),
            MuslsErrorKind::NotANumber { column, text } => write!(f, "column {column}: `{text}` is not a number"),
            MuslsErrorKind::BadStage(line) => write!(f, "`{line}`: expected `MISSION_STAGE <number> <NAME>`"),
            MuslsErrorKind::SelfCheck {
                column,
                logged,
                computed,
            } => {
                write!(f, "column {column} reads {logged} but its columns give {computed}")
            }
            MuslsErrorKind::TimeGoesBack { previous_s, now_s } => {
                write!(f, "time goes back from {previous_s} s to {now_s} s")
            }
        }
    }
}

impl std::error::Error for MuslsError {}

/// Reads a musls log file.
pub fn read(path: &Path) -> Result<MuslsLog, MuslsError> {
    let text = std::fs::read_to_string(path).map_err(|e| MuslsError {
        path: path.to_path_buf(),
        line: 0,
        kind: MuslsErrorKind::Io(e.to_string()),
    })?;
    parse(&text, path)
}

/// Parses the text of a musls log; `path` names it in errors.
pub fn parse(text: &str, path: &Path) -> Result<MuslsLog, MuslsError> {
    let error = |line: usize, kind| MuslsError {
        path: path.to_path_buf(),
        line,
        kind,
    };
    let mut stage = None;
    let mut samples: Vec<Sample> = Vec::new();
    let mut columns = Vec::with_capacity(COLUMNS);
    for (index, raw) in text.lines().enumerate() {
        let line_no = index + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if let Some(rest) = line.strip_prefix("MISSION_STAGE") {
            let mut parts = rest.split_whitespace();
            let id = parts.next().and_then(|n| n.parse().ok());
            let name = parts.next();
            match (id, name) {
                (Some(id), Some(name)) => {
                    stage = Some(Stage {
                        id,
                        name: StageName::parse(name),
                    })
                }
                _ => return Err(error(line_no, MuslsErrorKind::BadStage(line.to_string()))),
            }
            continue;
        }
        columns.clear();
        for (column, word) in line.split_whitespace().enumerate() {
            let value = word.parse::<f64>().map_err(|_| {
                error(
                    line_no,
                    MuslsErrorKind::NotANumber {
                        column,
                        text: word.to_string(),
                    },
                )
            })?;
            columns.push(value);
        }
        if columns.len() != COLUMNS {
            return Err(error(line_no, MuslsErrorKind::ColumnCount(columns.len())));
        }
        self_check(&columns).map_err(|kind| error(line_no, kind))?;
        let sample = sample_of(&columns, stage, samples.last());
        if let Some(previous) = samples.last()
            && sample.t_s < previous.t_s
        {
            return Err(error(
                line_no,
                MuslsErrorKind::TimeGoesBack {
                    previous_s: previous.t_s,
                    now_s: sample.t_s,
                },
            ));
        }
        samples.push(sample);
    }
    if samples.is_empty() {
        return Err(error(0, MuslsErrorKind::Empty));
    }
    let simulated = path
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("sim"));
    Ok(MuslsLog {
        path: path.to_path_buf(),
        simulated,
        samples,
    })
}

/// Column 13 + k = column 7 + k - column 1 + k, and so on for the quasi-static and drone errors.
fn self_check(c: &[f64]) -> Result<(), MuslsErrorKind> {
    let mut checks: Vec<(usize, usize, usize)> = (0..3).map(|k| (13 + k, 7 + k, 1 + k)).collect();
    checks.extend((0..3).map(|k| (27 + k, 7 + k, 21 + k)));
    for drone in 0..DRONES {
        let base = 35 + 20 * drone;
        checks.extend((0..3).map(|k| (base + 12 + k, base + 6 + k, base + k)));
    }
    for (logged, truth, reference) in checks {
        let computed = c[truth] - c[reference];
        if (c[logged] - computed).abs() > SELF_CHECK_TOLERANCE {
            return Err(MuslsErrorKind::SelfCheck {
                column: logged,
                logged: c[logged],
                computed,
            });
        }
    }
    Ok(())
}

fn sample_of(c: &[f64], stage: Option<Stage>, previous: Option<&Sample>) -> Sample {
    let load_truth = Pose::from_enu(c, 7);
    Sample {
        t_s: c[0],
        stage,
        load_desired: Pose::from_enu(c, 1),
        truth_repeated: previous.is_some_and(|p| p.load_truth == load_truth),
        load_truth,
        load_quasi_static: Pose::from_enu(c, 21),
        drone_desired: [0, 1, 2].map(|i| Pose::from_enu(c, 35 + 20 * i)),
        drone_truth: [0, 1, 2].map(|i| Pose::from_enu(c, 35 + 20 * i + 6)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data_line(t: f64, load_z_enu: f64) -> String {
        join(&data_columns(t, load_z_enu))
    }

    fn join(c: &[f64]) -> String {
        c.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(" ")
    }

    fn data_columns(t: f64, load_z_enu: f64) -> [f64; COLUMNS] {
        let mut c = [0.0f64; COLUMNS];
        c[0] = t;
        c[1] = 0.5;
        c[7] = 0.6;
        c[9] = load_z_enu;
        c[13] = c[7] - c[1];
        c[15] = c[9] - c[3];
        c[27] = c[7] - c[21];
        c[29] = c[9] - c[23];
        for d in 0..DRONES {
            let base = 35 + 20 * d;
            c[base + 8] = 2.5;
            c[base + 14] = 2.5;
        }
        c
    }

    #[test]
    fn reads_stages_and_converts_to_ned() {
        let text = format!(
            "# source: test\n{}\nMISSION_STAGE 2 MISSION_LINEAR_SHM\n\n{}\n{}\n",
            data_line(1.0, 0.4),
            data_line(1.1, 0.45),
            data_line(1.2, 0.45)
        );
        let log = parse(&text, Path::new("real_test.txt")).unwrap();
        assert_eq!(log.samples.len(), 3);
        assert_eq!(log.samples[0].stage, None);
        assert_eq!(
            log.samples[1].stage,
            Some(Stage {
                id: 2,
                name: StageName::LinearShm
            })
        );
        let truth = log.samples[1].load_truth.pos_ned_m;
        assert_eq!(
            (truth.x, truth.y, truth.z),
            (0.0, 0.6, -0.45),
            "ENU (0.6, 0, 0.45) is NED (0, 0.6, -0.45)"
        );
        assert_eq!(log.samples[0].drone_truth[2].pos_ned_m.z, -2.5);
        assert!(!log.samples[1].truth_repeated && log.samples[2].truth_repeated);
        assert!(!log.simulated);
        assert!((log.duration_s() - 0.2).abs() < 1e-12);
        assert_eq!(log.in_stage(StageName::LinearShm).count(), 2);
    }

    #[test]
    fn bad_lines_name_file_and_line() {
        let short = parse("1 2 3\n", Path::new("x.txt")).unwrap_err();
        assert_eq!((short.line, short.kind.clone()), (1, MuslsErrorKind::ColumnCount(3)));
        assert_eq!(short.to_string(), "x.txt:1: 3 numbers on a data line, expected 95");

        let word = data_line(1.0, 0.4).replacen("0.5", "abc", 1);
        let err = parse(&format!("\n{word}\n"), Path::new("x.txt")).unwrap_err();
        assert_eq!(err.line, 2);
        assert!(matches!(err.kind, MuslsErrorKind::NotANumber { column: 1, .. }));

        let mut inconsistent = data_columns(1.0, 0.4);
        inconsistent[13] = 0.9;
        let err = parse(&join(&inconsistent), Path::new("x.txt")).unwrap_err();
        assert!(
            matches!(err.kind, MuslsErrorKind::SelfCheck { column: 13, .. }),
            "{err}"
        );

        let stage = parse("MISSION_STAGE two\n", Path::new("x.txt")).unwrap_err();
        assert!(matches!(stage.kind, MuslsErrorKind::BadStage(_)));
        assert_eq!(
            parse("# nothing\n", Path::new("x.txt")).unwrap_err().kind,
            MuslsErrorKind::Empty
        );
    }

    #[test]
    fn time_going_back_is_refused() {
        let text = format!("{}\n{}\n", data_line(2.0, 0.4), data_line(1.0, 0.4));
        let err = parse(&text, Path::new("x.txt")).unwrap_err();
        assert_eq!(
            (err.line, err.kind),
            (
                2,
                MuslsErrorKind::TimeGoesBack {
                    previous_s: 2.0,
                    now_s: 1.0
                }
            )
        );
    }
}
