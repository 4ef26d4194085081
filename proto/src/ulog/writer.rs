//! A no_std ULog writer into any [`ByteSink`].
//!
//! The writer frames each message (`u16 size, u8 type, payload`) and keeps no buffer of its own:
//! a message's bytes go to the sink in a few `write_all` calls. The caller keeps the order the
//! format wants: header (by [`UlogWriter::new`]), flag bits, formats, info and initial parameters,
//! then subscriptions and data.

use core::fmt;

use super::{HEADER_LEN, InfoValue, MAGIC, SYNC_MAGIC, msg_type};

/// Where written bytes go.
pub trait ByteSink {
    /// The sink's error.
    type Error;
    /// Writes all of `bytes` or fails.
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Self::Error>;
}

impl<S: ByteSink + ?Sized> ByteSink for &mut S {
    type Error = S::Error;
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Self::Error> {
        (**self).write_all(bytes)
    }
}

/// The sink is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SinkFull;

impl fmt::Display for SinkFull {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("the sink is full")
    }
}

impl<const N: usize> ByteSink for heapless::Vec<u8, N> {
    type Error = SinkFull;
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), SinkFull> {
        self.extend_from_slice(bytes).map_err(|_| SinkFull)
    }
}

#[cfg(feature = "std")]
impl ByteSink for std::vec::Vec<u8> {
    type Error = core::convert::Infallible;
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Self::Error> {
        self.extend_from_slice(bytes);
        Ok(())
    }
}

/// Adapts a [`std::io::Write`] (a file, a `BufWriter`) to a [`ByteSink`].
#[cfg(feature = "std")]
#[derive(Debug)]
pub struct IoSink<W>(pub W);

#[cfg(feature = "std")]
impl<W: std::io::Write> ByteSink for IoSink<W> {
    type Error = std::io::Error;
    fn write_all(&mut self, bytes: &[u8]) -> Result<(), Self::Error> {
        self.0.write_all(bytes)
    }
}

/// Why a message could not be written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum WriteError<E> {
    /// The sink failed.
    Sink(E),
    /// The payload of a message of this type would exceed 65535 bytes.
    TooLong {
        /// The message type byte.
        msg_type: u8,
        /// The payload length asked for.
        len: usize,
    },
    /// A key or type name is longer than 255 bytes, or a basic info value's key is malformed.
    BadKey {
        /// The message type byte.
        msg_type: u8,
    },
}

impl<E: fmt::Display> fmt::Display for WriteError<E> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Sink(e) => write!(f, "ULog sink failed: {e}"),
            Self::TooLong { msg_type, len } => write!(
                f,
                "ULog message '{}' payload of {len} bytes exceeds 65535",
                char::from(*msg_type).escape_default()
            ),
            Self::BadKey { msg_type } => write!(
                f,
                "ULog message '{}' key longer than 255 bytes",
                char::from(*msg_type).escape_default()
            ),
        }
    }
}

impl<E: fmt::Debug + fmt::Display> core::error::Error for WriteError<E> {}

/// Writes a ULog stream into a sink.
#[derive(Debug)]
pub struct UlogWriter<S: ByteSink> {
    sink: S,
    written: u64,
}

type WResult<T, E> = core::result::Result<T, WriteError<E>>;

impl<S: ByteSink> UlogWriter<S> {
    /// Writes the file header (format version 1) with the start time.
    pub fn new(sink: S, start_timestamp_us: u64) -> WResult<Self, S::Error> {
        let mut w = Self { sink, written: 0 };
        let mut header = [0u8; HEADER_LEN];
        header[..MAGIC.len()].copy_from_slice(&MAGIC);
        header[7] = 1;
        header[8..].copy_from_slice(&start_timestamp_us.to_le_bytes());
        w.put(&header)?;
        Ok(w)
    }

    /// Bytes written so far (the offset of the next message).
    pub fn bytes_written(&self) -> u64 {
        self.written
    }

    /// The sink back.
    pub fn into_inner(self) -> S {
        self.sink
    }

    /// The sink, e.g. to drain a buffer into a file between messages.
    pub fn sink_mut(&mut self) -> &mut S {
        &mut self.sink
    }

    /// `B`: flag bits; write it first after the header. Appended offsets are honoured by readers
    /// only when `incompat[0]` has [`INCOMPAT_DATA_APPENDED`](super::INCOMPAT_DATA_APPENDED).
    pub fn flag_bits(
        &mut self,
        compat: [u8; 8],
        incompat: [u8; 8],
        appended_offsets: [u64; 3],
    ) -> WResult<(), S::Error> {
        let mut offsets = [0u8; 24];
        for (chunk, o) in offsets.chunks_exact_mut(8).zip(appended_offsets) {
            chunk.copy_from_slice(&o.to_le_bytes());
        }
        self.message(msg_type::FLAG_BITS, &[&compat, &incompat, &offsets])
    }

    /// `F`: a format definition, `"name:type field;type field;..."`.
    pub fn format(&mut self, definition: &str) -> WResult<(), S::Error> {
        self.message(msg_type::FORMAT, &[definition.as_bytes()])
    }

    /// `I`: information `key` with a typed value.
    pub fn info(&mut self, key: &str, value: InfoValue<'_>) -> WResult<(), S::Error> {
        self.key_value(msg_type::INFO, &[], key, value)
    }

    /// `M`: one part of a multi-part information; `continued` for every part after the first.
    pub fn info_multiple(&mut self, continued: bool, key: &str, value: InfoValue<'_>) -> WResult<(), S::Error> {
        self.key_value(msg_type::INFO_MULTIPLE, &[u8::from(continued)], key, value)
    }

    /// `P`: a parameter (PX4 uses `InfoValue::I32` and `InfoValue::F32`).
    pub fn parameter(&mut self, name: &str, value: InfoValue<'_>) -> WResult<(), S::Error> {
        self.key_value(msg_type::PARAMETER, &[], name, value)
    }

    /// `Q`: a default parameter value; `default_types` bit 0 system, bit 1 current setup.
    pub fn parameter_default(&mut self, default_types: u8, name: &str, value: InfoValue<'_>) -> WResult<(), S::Error> {
        self.key_value(msg_type::PARAMETER_DEFAULT, &[default_types], name, value)
    }

    /// `A`: subscribes `msg_id` to the format `name`, instance `multi_id`.
    pub fn add_logged(&mut self, msg_id: u16, multi_id: u8, name: &str) -> WResult<(), S::Error> {
        let id = msg_id.to_le_bytes();
        self.message(msg_type::ADD_LOGGED, &[&[multi_id], &id, name.as_bytes()])
    }

    /// `R`: ends the subscription `msg_id`.
    pub fn remove_logged(&mut self, msg_id: u16) -> WResult<(), S::Error> {
        self.message(msg_type::REMOVE_LOGGED, &[&msg_id.to_le_bytes()])
    }

    /// `D`: a data record: the packed little-endian field bytes of the subscription's format.
    pub fn data(&mut self, msg_id: u16, fields: &[u8]) -> WResult<(), S::Error> {
        self.message(msg_type::DATA, &[&msg_id.to_le_bytes(), fields])
    }

    /// `L`: a logged string; `level` is ASCII `b'0'` (emergency) to `b'7'` (debug).
    pub fn logging(&mut self, level: u8, timestamp_us: u64, text: &str) -> WResult<(), S::Error> {
        let ts = timestamp_us.to_le_bytes();
        self.message(msg_type::LOGGING, &[&[level], &ts, text.as_bytes()])
    }

    /// `C`: a tagged logged string.
    pub fn logging_tagged(&mut self, level: u8, tag: u16, timestamp_us: u64, text: &str) -> WResult<(), S::Error> {
        let (tag, ts) = (tag.to_le_bytes(), timestamp_us.to_le_bytes());
        self.message(msg_type::LOGGING_TAGGED, &[&[level], &tag, &ts, text.as_bytes()])
    }

    /// `S`: a synchronisation marker.
    pub fn sync(&mut self) -> WResult<(), S::Error> {
        self.message(msg_type::SYNC, &[&SYNC_MAGIC])
    }

    /// `O`: the logger dropped data for `duration_ms`.
    pub fn dropout(&mut self, duration_ms: u16) -> WResult<(), S::Error> {
        self.message(msg_type::DROPOUT, &[&duration_ms.to_le_bytes()])
    }

    /// Writes `key_len, "type key", value` after the `prefix` bytes.
    fn key_value(&mut self, kind: u8, prefix: &[u8], key: &str, value: InfoValue<'_>) -> WResult<(), S::Error> {
        let mut num = [0u8; 8];
        // "char[65535]" is the longest type text made here.
        let mut type_text = heapless::String::<16>::new();
        let (type_name, bytes): (&str, &[u8]) = match value {
            InfoValue::Chars(s) => {
                if s.len() > usize::from(u16::MAX) {
                    return Err(WriteError::TooLong {
                        msg_type: kind,
                        len: s.len(),
                    });
                }
                fmt::write(&mut type_text, format_args!("char[{}]", s.len()))
                    .map_err(|_| WriteError::BadKey { msg_type: kind })?;
                (type_text.as_str(), s)
            }
            InfoValue::Raw { type_name, bytes } => (type_name, bytes),
            scalar => {
                let (name, n) = scalar_bytes(scalar, &mut num);
                (name, &num[..n])
            }
        };
        let key_len = type_name.len() + 1 + key.len();
        let key_len = u8::try_from(key_len).map_err(|_| WriteError::BadKey { msg_type: kind })?;
        self.message(
            kind,
            &[prefix, &[key_len], type_name.as_bytes(), b" ", key.as_bytes(), bytes],
        )
    }

    fn message(&mut self, kind: u8, parts: &[&[u8]]) -> WResult<(), S::Error> {
        let len: usize = parts.iter().map(|p| p.len()).sum();
        let size = u16::try_from(len).map_err(|_| WriteError::TooLong { msg_type: kind, len })?;
        let [lo, hi] = size.to_le_bytes();
        self.put(&[lo, hi, kind])?;
        for part in parts {
            self.put(part)?;
        }
        Ok(())
    }

    fn put(&mut self, bytes: &[u8]) -> WResult<(), S::Error> {
        self.sink.write_all(bytes).map_err(WriteError::Sink)?;
        self.written += bytes.len() as u64;
        Ok(())
    }
}

/// The type name and little-endian bytes of a scalar value (`Chars`/`Raw` are handled apart).
fn scalar_bytes(value: InfoValue<'_>, out: &mut [u8; 8]) -> (&'static str, usize) {
    fn put<const K: usize>(out: &mut [u8; 8], b: [u8; K]) -> usize {
        out[..K].copy_from_slice(&b);
        K
    }
    match value {
        InfoValue::I8(v) => ("int8_t", put(out, v.to_le_bytes())),
        InfoValue::U8(v) => ("uint8_t", put(out, [v])),
        InfoValue::I16(v) => ("int16_t", put(out, v.to_le_bytes())),
        InfoValue::U16(v) => ("uint16_t", put(out, v.to_le_bytes())),
        InfoValue::I32(v) => ("int32_t", put(out, v.to_le_bytes())),
        InfoValue::U32(v) => ("uint32_t", put(out, v.to_le_bytes())),
        InfoValue::I64(v) => ("int64_t", put(out, v.to_le_bytes())),
        InfoValue::U64(v) => ("uint64_t", put(out, v.to_le_bytes())),
        InfoValue::F32(v) => ("float", put(out, v.to_le_bytes())),
        InfoValue::F64(v) => ("double", put(out, v.to_le_bytes())),
        InfoValue::Bool(v) => ("bool", put(out, [u8::from(v)])),
        InfoValue::Char(v) => ("char", put(out, [v])),
        InfoValue::Chars(_) | InfoValue::Raw { .. } => ("", 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_messages_have_the_documented_bytes() {
        let mut w = UlogWriter::new(heapless::Vec::<u8, 64>::new(), 0x0102).unwrap();
        w.dropout(300).unwrap();
        w.parameter("A", InfoValue::I32(-1)).unwrap();
        assert_eq!(w.bytes_written(), 16 + 5 + 3 + 1 + 9 + 4);
        let bytes = w.into_inner();
        assert_eq!(&bytes[..8], b"ULog\x01\x12\x35\x01");
        assert_eq!(&bytes[8..16], &0x0102u64.to_le_bytes());
        assert_eq!(&bytes[16..21], &[2, 0, b'O', 44, 1]);
        assert_eq!(&bytes[21..24], &[14, 0, b'P']);
        assert_eq!(&bytes[24..34], b"\x09int32_t A");
        assert_eq!(&bytes[34..], &[0xff; 4]);
    }

    #[test]
    fn oversized_payloads_long_keys_and_full_sinks_are_errors() {
        let mut w = UlogWriter::new(std::vec::Vec::new(), 0).unwrap();
        let big = [0u8; 65534];
        assert_eq!(
            w.data(1, &big),
            Err(WriteError::TooLong {
                msg_type: b'D',
                len: 65536
            })
        );
        let key = "k".repeat(250);
        assert_eq!(
            w.info(&key, InfoValue::U8(1)),
            Err(WriteError::BadKey { msg_type: b'I' })
        );
        assert_eq!(w.bytes_written(), 16, "nothing written by a refused message");
        let mut small = UlogWriter::new(heapless::Vec::<u8, 20>::new(), 0).unwrap();
        assert_eq!(small.sync(), Err(WriteError::Sink(SinkFull)));
        let text = std::format!("{}", WriteError::<SinkFull>::BadKey { msg_type: b'I' });
        assert!(text.contains("'I'"), "{text}");
    }
}
