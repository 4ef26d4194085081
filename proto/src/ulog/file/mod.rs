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
use std::sync::Arc;
use std::string::String;
use std::vec::Vec;

pub use column::Column;
pub use error::{Problem, UlogFileError};
pub use layout::{Field, Layout};

use super::format::FormatDef;
use super::stream::{Parsed, StreamParser};
use super::{FlagBits, InfoValue, UlogError, UlogMessage};

/// A format definition, owned.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Format {
    /// Format name.
    pub name: String,
    /// Its fields as defined (before flattening).
    pub fields: Vec<FormatField>,
}

/// One field of a [`Format`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatField {
    /// Basic type or nested format name, without array suffix.
    pub type_name: String,
    /// Array length, 0 for a scalar.
    pub array_len: u16,
    /// Field name.
    pub name: String,
}

impl Format {
    /// The owned copy of a parsed definition (whose fields all parsed).
    pub fn from_def(def: &FormatDef<'_>) -> Self {
        Self {
            name: def.name.into(),
            fields: def
                .fields()
                .flatten()
                .map(|f| FormatField {
                    type_name: f.type_name.into(),
                    array_len: f.array_len,
                    name: f.name.into(),
                })
                .collect(),
        }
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
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| UlogFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&bytes).map_err(|e| e.with_path(path))
    }

    /// Reads a file leniently ([`UlogFile::parse_lenient`]); errors name the file.
    pub fn open_lenient(path: impl AsRef<Path>) -> Result<Self, UlogFileError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| UlogFileError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_lenient(&bytes).map_err(|e| e.with_path(path))
    }

    /// The dataset of a topic instance.
    pub fn dataset(&self, name: &str, multi_id: u8) -> Option<&Dataset> {
        self.datasets
            .iter()
            .find(|d| d.name == name && d.multi_id == multi_id)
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
        let invalid = |problem| UlogFileError::Invalid {
            path: None,
            problem,
        };
        let mut reader = Reader::default();
        // Boxed: the parser's buffer holds a whole 64 KiB message.
        let mut parser: std::boxed::Box<StreamParser> = std::boxed::Box::default();
        let mut rest = bytes;
        while !rest.is_empty() {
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
        Ok(reader.finish())
    }
}

/// A subscription while reading: its layout and the raw records gathered so far.
struct Subscription {
    name: String,
    multi_id: u8,
    msg_id: u16,
    layout: Arc<Layout>,
    records: Vec<u8>,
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
    fn handle(&mut self, Parsed { offset, message }: Parsed<'_>) {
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
            UlogMessage::InfoMultiple {
                continued,
                key,
                value,
            } => {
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
            UlogMessage::AddLogged {
                multi_id,
                msg_id,
                name,
            } => {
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
        if self.by_msg_id.is_empty() {
            self.by_msg_id = std::vec![u32::MAX; usize::from(u16::MAX) + 1];
        }
        let sub = Subscription {
            name: name.into(),
            multi_id,
            msg_id,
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

    fn data(&mut self, offset: u64, msg_id: u16, data: &[u8]) {
        let sub = self
            .by_msg_id
            .get(usize::from(msg_id))
            .and_then(|&i| self.subs.get_mut(i as usize));
        let Some(sub) = sub else {
            self.problems.push(Problem::UnknownMsgId { offset, msg_id });
            return;
        };
        let layout = &*sub.layout;
        if data.len() != layout.size {
            self.problems.push(Problem::DataSize {
                offset,
                msg_id,
                len: data.len(),
                expected: layout.size,
            });
            return;
        }
        sub.records.extend_from_slice(data);
        if let Some(at) = layout.timestamp_offset {
            let mut ts = [0u8; 8];
            ts.copy_from_slice(&data[at..at + 8]);
            let ts = u64::from_le_bytes(ts);
            if ts > self.file.last_timestamp_us {
                self.file.last_timestamp_us = ts;
            }
        }
    }

    fn finish(mut self) -> UlogFile {
        let mut datasets: Vec<Dataset> = self
            .subs
            .into_iter()
            .filter(|s| !s.records.is_empty())
            .map(|s| {
                let stride = s.layout.size;
                let columns = s
                    .layout
                    .fields
                    .iter()
                    .map(|f| Column::decode(f.ty, &s.records, stride, f.offset))
                    .collect();
                Dataset {
                    len: s.records.len() / stride.max(1),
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
