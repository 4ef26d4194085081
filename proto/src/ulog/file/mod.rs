//! The whole-file model of a ULog log, as pyulog gives it: topics (one [`Dataset`] per
//! subscription with data) with decoded columns, info, parameters, logged strings and dropouts.
//!
//! Reading frames the file with [`StreamParser`](super::stream::StreamParser) (in place, without
//! copying), gathers each subscription's records in one buffer, and decodes the columns at the
//! end with the format's precomputed (offset, type) table.

mod column;
mod error;
mod layout;

use std::collections::BTreeMap;
use std::path::Path;
use std::string::String;
use std::sync::Arc;
use std::vec::Vec;

pub use column::Column;
pub use error::{Problem, UlogFileError};
pub use layout::{Field, Layout};

use super::format::{FieldDef, FormatDef};
use super::stream::{Parsed, StreamParser};
use super::{FlagBits, InfoValue, UlogError, UlogMessage};

/// A format definition, owned: its name and the text of its fields, which were checked when the
/// definition was read. Kept as text (two strings, not two per field) because a log defines
/// hundreds of formats and reading them was a sixth of reading a small log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Format {
    /// Format name.
    pub name: String,
    fields: String,
}

impl Format {
    /// The owned copy of a parsed definition (whose fields all parsed).
    pub fn from_def(def: &FormatDef<'_>) -> Self {
        Self {
            name: def.name.into(),
            fields: def.fields_text().into(),
        }
    }

    /// Its fields as defined (before flattening), in order.
    pub fn fields(&self) -> impl Iterator<Item = FieldDef<'_>> {
        FormatDef::checked(&self.name, &self.fields).fields().flatten()
    }
}

/// An info or parameter value, owned. Strings drop invalid UTF-8 bytes, as pyulog does.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Any integer type up to 64-bit signed, `bool` and `char`.
    Int(i64),
    /// `uint64_t`.
    U64(u64),
    /// `float`.
    F32(f32),
    /// `double`.
    F64(f64),
    /// `char[N]`.
    Str(String),
    /// Any other type: its raw bytes.
    Bytes(Vec<u8>),
}

impl Value {
    fn from_info(v: InfoValue<'_>) -> Self {
        match v {
            InfoValue::I8(x) => Self::Int(x.into()),
            InfoValue::U8(x) | InfoValue::Char(x) => Self::Int(x.into()),
            InfoValue::I16(x) => Self::Int(x.into()),
            InfoValue::U16(x) => Self::Int(x.into()),
            InfoValue::I32(x) => Self::Int(x.into()),
            InfoValue::U32(x) => Self::Int(x.into()),
            InfoValue::I64(x) => Self::Int(x),
            InfoValue::U64(x) => Self::U64(x),
            InfoValue::F32(x) => Self::F32(x),
            InfoValue::F64(x) => Self::F64(x),
            InfoValue::Bool(x) => Self::Int(x.into()),
            InfoValue::Chars(s) => Self::Str(utf8_ignoring_invalid(s)),
            InfoValue::Raw { bytes, .. } => Self::Bytes(bytes.to_vec()),
        }
    }

    /// The value as f64 if it is a number.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Self::Int(x) => Some(x as f64),
            Self::U64(x) => Some(x as f64),
            Self::F32(x) => Some(x.into()),
            Self::F64(x) => Some(x),
            Self::Str(_) | Self::Bytes(_) => None,
        }
    }
}

/// Text with invalid UTF-8 sequences dropped (pyulog decodes with `errors='ignore'`).
fn utf8_ignoring_invalid(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len());
    for chunk in bytes.utf8_chunks() {
        s.push_str(chunk.valid());
    }
    s
}

/// A parameter change in the data section.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamChange {
    /// The last data timestamp before the change, microseconds.
    pub timestamp_us: u64,
    /// Parameter name.
    pub name: String,
    /// New value.
    pub value: Value,
}

/// A logged string (`L`, or `C` with a tag).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LoggedString {
    /// Log level, ASCII `'0'` (emergency) to `'7'` (debug).
    pub level: u8,
    /// The tag of a tagged string.
    pub tag: Option<u16>,
    /// Microseconds.
    pub timestamp_us: u64,
    /// The text.
    pub text: String,
}

/// A dropout: the logger lost data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dropout {
    /// The last data timestamp before it, microseconds.
    pub timestamp_us: u64,
    /// Milliseconds lost.
    pub duration_ms: u16,
}

/// The data of one subscription (topic name and instance), decoded per field.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Topic (format) name.
    pub name: String,
    /// Instance of a multi-instance topic.
    pub multi_id: u8,
    /// The msg_id of its records.
    pub msg_id: u16,
    layout: Arc<Layout>,
    columns: Vec<Column>,
    len: usize,
}

impl Dataset {
    /// Number of records.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are no records (never for a dataset of a [`UlogFile`]).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The flattened fields, in record order, with pyulog's names.
    pub fn fields(&self) -> &[Field] {
        &self.layout.fields
    }

    /// The columns, one per field of [`Dataset::fields`].
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// The column of a field by its pyulog name (`"timestamp"`, `"esc[0].esc_rpm"`).
    pub fn column(&self, name: &str) -> Option<&Column> {
        let i = self.layout.fields.iter().position(|f| f.name == name)?;
        self.columns.get(i)
    }

    /// The `timestamp` column (microseconds), if the format has a `uint64_t timestamp`.
    pub fn timestamps_us(&self) -> Option<&[u64]> {
        match self.column("timestamp")? {
            Column::U64(v) => Some(v),
            _ => None,
        }
    }
}

/// A whole ULog log.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UlogFile {
    /// Format version from the header.
    pub version: u8,
    /// Start of logging from the header, microseconds.
    pub start_timestamp_us: u64,
    /// The largest data timestamp (or the start), microseconds.
    pub last_timestamp_us: u64,
    /// The flag bits (all zero if the log has none).
    pub flags: FlagBits,
    /// Format definitions by name.
    pub formats: BTreeMap<String, Format>,
    /// Info messages by key.
    pub info: BTreeMap<String, Value>,
    /// Multi-part info by key: a list of value lists (a new list where a part is not continued).
    pub info_multiple: BTreeMap<String, Vec<Vec<Value>>>,
    /// Parameters of the definitions section.
    pub initial_params: BTreeMap<String, Value>,
    /// Parameter changes of the data section, in order.
    pub changed_params: Vec<ParamChange>,
    /// Default parameters by default type (bit index: 0 system, 1 current setup), then name.
    pub default_params: BTreeMap<u8, BTreeMap<String, Value>>,
    /// Logged strings, tagged and untagged, in log order.
    pub logged: Vec<LoggedString>,
    /// Dropouts in log order.
    pub dropouts: Vec<Dropout>,
    /// Number of sync messages.
    pub sync_count: usize,
    /// Topics with data, sorted by (name, multi_id) as pyulog sorts them.
    pub datasets: Vec<Dataset>,
    /// What lenient reading skipped (always empty after strict reading).
    pub problems: Vec<Problem>,
}

impl UlogFile {
    /// Reads a log strictly: the first problem (corrupt or truncated message, data without
    /// subscription) is the error.
    pub fn parse(bytes: &[u8]) -> Result<Self, UlogFileError> {
        Self::read(bytes, true)
    }

    /// Reads a log as pyulog does: skips what is corrupt and reads on, listing what it skipped in
    /// [`UlogFile::problems`]. Only an unreadable header or unknown incompat flags fail.
    pub fn parse_lenient(bytes: &[u8]) -> Result<Self, UlogFileError> {
        Self::read(bytes, false)
    }

    /// Reads a file strictly ([`UlogFile::parse`]); errors name the file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, UlogFileError> {
        Self::open_with(path.as_ref(), Self::parse)
    }

    /// Reads a file leniently ([`UlogFile::parse_lenient`]); errors name the file.
    pub fn open_lenient(path: impl AsRef<Path>) -> Result<Self, UlogFileError> {
        Self::open_with(path.as_ref(), Self::parse_lenient)
    }

    fn open_with(path: &Path, parse: fn(&[u8]) -> Result<Self, UlogFileError>) -> Result<Self, UlogFileError> {
        let bytes = std::fs::read(path).map_err(|source| UlogFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        parse(&bytes).map_err(|e| e.with_path(path))
    }

    /// The dataset of a topic instance.
    pub fn dataset(&self, name: &str, multi_id: u8) -> Option<&Dataset> {
        self.datasets.iter().find(|d| d.name == name && d.multi_id == multi_id)
    }

    /// Whether the log has appended data (incompat flag bit 0).
    pub fn has_appended_data(&self) -> bool {
        self.flags.has_appended_data()
    }

    /// Total dropout duration, milliseconds.
    pub fn dropout_total_ms(&self) -> u64 {
        self.dropouts.iter().map(|d| u64::from(d.duration_ms)).sum()
    }

    fn read(bytes: &[u8], strict: bool) -> Result<Self, UlogFileError> {
        let invalid = |problem| UlogFileError::Invalid { path: None, problem };
        let mut reader = Reader::default();
        // Boxed: the parser's buffer holds a whole 64 KiB message.
        let mut parser: std::boxed::Box<StreamParser> = std::boxed::Box::default();
        let mut rest = bytes;
        while !rest.is_empty() {
            let run = parser.data_run(rest, |offset, msg_id, data| reader.data(offset, msg_id, data));
            rest = &rest[run..];
            if strict && let Some(p) = reader.problems.first() {
                return Err(invalid(p.clone()));
            }
            if rest.is_empty() {
                break;
            }
            let step = parser.feed(rest);
            rest = &rest[step.consumed..];
            match step.item {
                Some(Ok(parsed)) => reader.handle(parsed),
                Some(Err(e)) if e.is_recoverable() => reader.problems.push(Problem::Stream(e)),
                Some(Err(e)) => return Err(invalid(Problem::Stream(e))),
                None => {}
            }
            if strict && let Some(p) = reader.problems.first() {
                return Err(invalid(p.clone()));
            }
        }
        match parser.finish() {
            Ok(()) => {}
            Err(e @ (UlogError::Truncated { .. } | UlogError::TooLarge { .. })) => {
                if strict {
                    return Err(invalid(Problem::Stream(e)));
                }
                reader.problems.push(Problem::Stream(e));
            }
            Err(e) => return Err(invalid(Problem::Stream(e))),
        }
        Ok(reader.finish(bytes))
    }
}

/// A subscription while reading: its layout and the raw records gathered so far.
struct Subscription {
    name: String,
    multi_id: u8,
    msg_id: u16,
    layout: Arc<Layout>,
    /// The layout's record size and timestamp offset, at hand for every record.
    size: usize,
    timestamp_offset: Option<usize>,
    /// File offsets of the records: decoding waits until their count is known, and reads them
    /// in place rather than copying them.
    records: Vec<usize>,
}

#[derive(Default)]
struct Reader {
    file: UlogFile,
    problems: Vec<Problem>,
    /// Past the definitions section (the first `A`, `L` or `C` ends it, as for pyulog).
    in_data: bool,
    subs: Vec<Subscription>,
    /// Index into `subs` by msg_id (`u32::MAX`: none); a flat table keeps the per-record lookup cheap.
    by_msg_id: Vec<u32>,
    layouts: BTreeMap<String, Arc<Layout>>,
}

impl Reader {
    #[inline(always)]
    fn handle(&mut self, Parsed { offset, message }: Parsed<'_>) {
        // Data records are nearly every message: handled inline in the read loop.
        match message {
            UlogMessage::Data { msg_id, data } => self.data(offset, msg_id, data),
            message => self.handle_other(offset, message),
        }
    }

    #[inline(never)]
    fn handle_other(&mut self, offset: u64, message: UlogMessage<'_>) {
        let f = &mut self.file;
        match message {
            UlogMessage::Data { msg_id, data } => self.data(offset, msg_id, data),
            UlogMessage::Header(h) => {
                f.version = h.version;
                f.start_timestamp_us = h.timestamp_us;
                f.last_timestamp_us = h.timestamp_us;
            }
            UlogMessage::FlagBits(flags) => f.flags = flags,
            UlogMessage::Format(def) => {
                let format = Format::from_def(&def);
                f.formats.insert(format.name.clone(), format);
            }
            UlogMessage::Info { key, value } => {
                f.info.insert(key.into(), Value::from_info(value));
            }
            UlogMessage::InfoMultiple { continued, key, value } => {
                let value = Value::from_info(value);
                match f.info_multiple.get_mut(key) {
                    Some(lists) => match lists.last_mut() {
                        Some(last) if continued => last.push(value),
                        _ => lists.push(std::vec![value]),
                    },
                    None => {
                        f.info_multiple.insert(key.into(), std::vec![std::vec![value]]);
                    }
                }
            }
            UlogMessage::Parameter { key, value } => {
                let value = Value::from_info(value);
                if self.in_data {
                    f.changed_params.push(ParamChange {
                        timestamp_us: f.last_timestamp_us,
                        name: key.into(),
                        value,
                    });
                } else {
                    f.initial_params.insert(key.into(), value);
                }
            }
            UlogMessage::ParameterDefault {
                default_types,
                key,
                value,
            } => {
                let value = Value::from_info(value);
                for bit in (0..8u8).filter(|b| default_types & (1 << b) != 0) {
                    f.default_params
                        .entry(bit)
                        .or_default()
                        .insert(key.into(), value.clone());
                }
            }
            UlogMessage::AddLogged { multi_id, msg_id, name } => {
                self.in_data = true;
                self.subscribe(offset, multi_id, msg_id, name);
            }
            UlogMessage::Logging {
                level,
                timestamp_us,
                text,
            } => {
                self.in_data = true;
                f.logged.push(LoggedString {
                    level,
                    tag: None,
                    timestamp_us,
                    text: utf8_ignoring_invalid(text),
                });
            }
            UlogMessage::LoggingTagged {
                level,
                tag,
                timestamp_us,
                text,
            } => {
                self.in_data = true;
                f.logged.push(LoggedString {
                    level,
                    tag: Some(tag),
                    timestamp_us,
                    text: utf8_ignoring_invalid(text),
                });
            }
            UlogMessage::Dropout { duration_ms } => f.dropouts.push(Dropout {
                timestamp_us: f.last_timestamp_us,
                duration_ms,
            }),
            UlogMessage::Sync => f.sync_count += 1,
            // pyulog keeps a removed subscription's data and id; so does this model.
            UlogMessage::RemoveLogged { .. } | UlogMessage::Unknown { .. } => {}
        }
    }

    fn subscribe(&mut self, offset: u64, multi_id: u8, msg_id: u16, name: &str) {
        let layout = match self.layouts.get(name) {
            Some(l) => l.clone(),
            None => match Layout::build(name, &self.file.formats) {
                Ok(l) => {
                    let l = Arc::new(l);
                    self.layouts.insert(name.into(), l.clone());
                    l
                }
                Err(e) => {
                    self.problems.push(Problem::BadSubscription {
                        offset,
                        msg_id,
                        name: name.into(),
                        reason: e.describe(),
                    });
                    return;
                }
            },
        };
        // Grown to the largest msg_id seen (logs number them from 0), not the whole u16 range.
        if self.by_msg_id.len() <= usize::from(msg_id) {
            self.by_msg_id.resize(usize::from(msg_id) + 1, u32::MAX);
        }
        let sub = Subscription {
            name: name.into(),
            multi_id,
            msg_id,
            size: layout.size,
            timestamp_offset: layout.timestamp_offset,
            layout,
            records: Vec::new(),
        };
        let slot = &mut self.by_msg_id[usize::from(msg_id)];
        match self.subs.get_mut(*slot as usize) {
            // pyulog replaces a subscription whose msg_id is reused, dropping its data.
            Some(old) => *old = sub,
            None => {
                *slot = self.subs.len() as u32;
                self.subs.push(sub);
            }
        }
    }

    #[inline]
    fn data(&mut self, offset: u64, msg_id: u16, data: &[u8]) {
        let sub = self
            .by_msg_id
            .get(usize::from(msg_id))
            .and_then(|&i| self.subs.get_mut(i as usize));
        let Some(sub) = sub else {
            self.problems.push(Problem::UnknownMsgId { offset, msg_id });
            return;
        };
        if data.len() != sub.size {
            self.problems.push(Problem::DataSize {
                offset,
                msg_id,
                len: data.len(),
                expected: sub.size,
            });
            return;
        }
        // The record follows the message header and the msg_id.
        sub.records.push(offset as usize + 5);
        if let Some(ts) = sub.timestamp_offset.and_then(|at| data.get(at..)?.first_chunk::<8>()) {
            let ts = u64::from_le_bytes(*ts);
            if ts > self.file.last_timestamp_us {
                self.file.last_timestamp_us = ts;
            }
        }
    }

    fn finish(mut self, bytes: &[u8]) -> UlogFile {
        let mut datasets: Vec<Dataset> = self
            .subs
            .into_iter()
            .filter(|s| !s.records.is_empty())
            .map(|s| {
                let fields: Vec<_> = s.layout.fields.iter().map(|f| (f.ty, f.offset)).collect();
                let columns = column::gather_columns(&fields, s.layout.size, bytes, &s.records);
                Dataset {
                    len: s.records.len(),
                    name: s.name,
                    multi_id: s.multi_id,
                    msg_id: s.msg_id,
                    layout: s.layout,
                    columns,
                }
            })
            .collect();
        datasets.sort_by(|a, b| (&a.name, a.multi_id).cmp(&(&b.name, b.multi_id)));
        self.file.datasets = datasets;
        self.file.problems = self.problems;
        self.file
    }
}

#[cfg(test)]
mod tests {
    use std::format;
    use std::vec;

    use super::*;
    use crate::ulog::testlog::{FORMATS, esc_record, imu_record, sample_log};
    use crate::ulog::writer::UlogWriter;

    #[test]
    fn sample_log_gives_topics_columns_info_and_params() {
        let u = UlogFile::parse(&sample_log()).unwrap();
        assert_eq!((u.version, u.start_timestamp_us), (1, 1_000));
        assert_eq!(u.last_timestamp_us, 2_300);
        assert_eq!(u.formats.len(), FORMATS.len());
        let topics: Vec<(&str, u8, usize)> = u
            .datasets
            .iter()
            .map(|d| (d.name.as_str(), d.multi_id, d.len()))
            .collect();
        assert_eq!(topics, [("esc_status", 0, 4), ("imu", 0, 4), ("imu", 1, 1)]);
        let esc = u.dataset("esc_status", 0).unwrap();
        assert_eq!(esc.timestamps_us().unwrap(), &[2_000, 2_100, 2_200, 2_300]);
        assert_eq!(esc.column("esc[1].rpm"), Some(&Column::I32(vec![1, 1001, 2001, 3001])));
        assert_eq!(
            esc.column("current[1]"),
            Some(&Column::F32(vec![-0.0, -1.0, -2.0, -3.0]))
        );
        assert_eq!(esc.column("tag[1]"), Some(&Column::Char(vec![98; 4])));
        assert_eq!(esc.column("armed"), Some(&Column::Bool(vec![0, 1, 0, 1])));
        assert!(esc.column("esc[0]._padding0[2]").is_some());
        assert!(esc.column("_padding0[0]").is_none(), "trailing padding dropped");
        let imu1 = u.dataset("imu", 1).unwrap();
        assert_eq!(imu1.column("temp").unwrap().get_f64(0), Some(30.5));
        assert_eq!(imu1.column("raw[0]"), Some(&Column::I16(vec![i16::MIN])));
        assert_eq!(u.info["sys_name"], Value::Str("slung".into()));
        assert_eq!(u.info["ver_hw_rev"], Value::Int(7));
        assert_eq!(
            u.info_multiple["perf"],
            [vec![Value::Str("part one ".into()), Value::Str("part two".into())]]
        );
        assert_eq!(u.initial_params["MPC_XY_VEL"], Value::F32(2.5));
        assert_eq!(u.initial_params["SYS_AUTOSTART"], Value::Int(4001));
        assert_eq!(
            u.changed_params,
            [ParamChange {
                timestamp_us: 2_300,
                name: "MPC_XY_VEL".into(),
                value: Value::F32(4.0)
            }]
        );
        assert_eq!(u.default_params[&0]["MPC_XY_VEL"], Value::F32(3.0));
        assert_eq!(u.default_params[&1]["MPC_XY_VEL"], Value::F32(3.0));
        assert_eq!(u.logged.len(), 2);
        assert_eq!(u.logged[1].tag, Some(3));
        assert_eq!(u.logged[1].text, "low battery");
        assert_eq!(
            u.dropouts,
            [Dropout {
                timestamp_us: 2_300,
                duration_ms: 25
            }]
        );
        assert_eq!(u.dropout_total_ms(), 25);
        assert_eq!(u.sync_count, 1);
        assert!(u.problems.is_empty());
    }

    #[test]
    fn truncated_file_is_an_error_when_strict_and_a_problem_when_lenient() {
        let log = sample_log();
        let cut = &log[..log.len() - 4];
        let err = UlogFile::parse(cut).unwrap_err();
        let text = format!("{err}");
        assert!(text.contains("byte offset 875"), "{text}");
        let u = UlogFile::parse_lenient(cut).unwrap();
        assert_eq!(u.problems.len(), 1);
        assert_eq!(u.problems[0].offset(), 875);
        assert_eq!(u.datasets.len(), 3);
    }

    #[test]
    fn empty_and_foreign_files_are_errors() {
        let e = UlogFile::parse(&[]).unwrap_err();
        assert!(format!("{e}").contains("empty"), "{e}");
        let e = UlogFile::parse_lenient(b"PNG\x89 not a log at all").unwrap_err();
        assert!(format!("{e}").contains("bad ULog magic at byte offset 0"), "{e}");
        let path = std::env::temp_dir().join("slung-ulog-missing-file.ulg");
        let e = UlogFile::open(&path).unwrap_err();
        assert!(format!("{e}").contains("slung-ulog-missing-file.ulg"), "{e}");
    }

    #[test]
    fn records_of_unknown_ids_or_wrong_size_are_problems() {
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.format("imu:uint64_t timestamp;double temp;int16_t[3] raw;").unwrap();
        w.add_logged(4, 0, "imu").unwrap();
        w.add_logged(5, 0, "missing").unwrap();
        w.data(4, &imu_record(10, 1.0, [0; 3])).unwrap();
        w.data(9, &imu_record(11, 1.0, [0; 3])).unwrap();
        w.data(4, &esc_record(12, 0)).unwrap();
        let log = w.into_inner();
        let u = UlogFile::parse_lenient(&log).unwrap();
        assert_eq!(u.datasets.len(), 1);
        assert_eq!(u.datasets[0].len(), 1);
        let kinds: Vec<String> = u.problems.iter().map(|p| format!("{p}")).collect();
        assert_eq!(kinds.len(), 3, "{kinds:?}");
        assert!(kinds[0].contains("'missing'") && kinds[0].contains("unknown type"));
        assert!(kinds[1].contains("msg_id 9"));
        assert!(kinds[2].contains("has 37 bytes, its format 22"));
        let strict = UlogFile::parse(&log).unwrap_err();
        assert!(format!("{strict}").contains("byte offset"));
    }

    #[test]
    fn reused_msg_id_replaces_the_subscription_as_pyulog_does() {
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.format("a:uint64_t timestamp;").unwrap();
        w.format("b:uint64_t timestamp;float x;").unwrap();
        w.add_logged(1, 0, "a").unwrap();
        w.data(1, &5u64.to_le_bytes()).unwrap();
        w.add_logged(1, 0, "b").unwrap();
        let mut rec = 6u64.to_le_bytes().to_vec();
        rec.extend_from_slice(&1.5f32.to_le_bytes());
        w.data(1, &rec).unwrap();
        let u = UlogFile::parse(&w.into_inner()).unwrap();
        assert_eq!(u.datasets.len(), 1);
        assert_eq!(u.datasets[0].name, "b");
        assert_eq!(u.datasets[0].column("x"), Some(&Column::F32(vec![1.5])));
    }

    #[test]
    fn appended_data_is_read_after_the_cut_message() {
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.flag_bits([0; 8], [1, 0, 0, 0, 0, 0, 0, 0], [0; 3]).unwrap();
        w.format("t:uint64_t timestamp;").unwrap();
        w.add_logged(0, 0, "t").unwrap();
        w.data(0, &1u64.to_le_bytes()).unwrap();
        let mut log = w.into_inner();
        log.extend_from_slice(&[10, 0, b'D', 0]);
        let at = log.len() as u64;
        log[35..43].copy_from_slice(&at.to_le_bytes());
        let mut w = UlogWriter::new(log, 0).unwrap();
        w.data(0, &2u64.to_le_bytes()).unwrap();
        let mut log = w.into_inner();
        // The second header the writer put there is not part of the log.
        log.drain(at as usize..at as usize + 16);
        let u = UlogFile::parse(&log).unwrap();
        assert!(u.has_appended_data());
        assert_eq!(u.flags.appended_offsets[0], at);
        assert_eq!(u.datasets[0].timestamps_us().unwrap(), &[1, 2], "{:?}", u.problems);
    }
}
