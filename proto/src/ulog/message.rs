//! The messages of the format, decoded from one framed payload without copying.

use super::format::{BaseType, FormatDef};
use super::{INCOMPAT_DATA_APPENDED, UlogError, msg_type};

/// The 16-byte file header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FileHeader {
    /// File format version (0 or 1 in PX4 logs).
    pub version: u8,
    /// Start of logging, microseconds.
    pub timestamp_us: u64,
}

/// The flag bits message (`B`), first after the header in version 1 logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FlagBits {
    /// Flags a reader may ignore if unknown.
    pub compat: [u8; 8],
    /// Flags a reader must know to read the log.
    pub incompat: [u8; 8],
    /// File offsets of appended data (0 = unused).
    pub appended_offsets: [u64; 3],
}

impl FlagBits {
    /// Whether data is appended at [`FlagBits::appended_offsets`].
    pub fn has_appended_data(&self) -> bool {
        self.incompat[0] & INCOMPAT_DATA_APPENDED != 0
    }

    /// Whether an incompat flag is set that this reader does not know.
    pub fn has_unknown_incompat(&self) -> bool {
        self.incompat[0] & !INCOMPAT_DATA_APPENDED != 0 || self.incompat[1..].iter().any(|&b| b != 0)
    }
}

/// The value of an info (`I`, `M`) or parameter (`P`, `Q`) message.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum InfoValue<'a> {
    /// `int8_t`
    I8(i8),
    /// `uint8_t`
    U8(u8),
    /// `int16_t`
    I16(i16),
    /// `uint16_t`
    U16(u16),
    /// `int32_t` (integer parameters)
    I32(i32),
    /// `uint32_t`
    U32(u32),
    /// `int64_t`
    I64(i64),
    /// `uint64_t`
    U64(u64),
    /// `float` (float parameters)
    F32(f32),
    /// `double`
    F64(f64),
    /// `bool`
    Bool(bool),
    /// `char`
    Char(u8),
    /// `char[N]`: a string of N bytes (usually UTF-8).
    Chars(&'a [u8]),
    /// Any other type (arrays such as `uint8_t[16]`): its type name and raw bytes.
    Raw {
        /// The type as written in the key, e.g. `uint8_t[16]`.
        type_name: &'a str,
        /// The value bytes.
        bytes: &'a [u8],
    },
}

impl<'a> InfoValue<'a> {
    /// Decodes a value given its key type; `None` if a basic type has the wrong byte count.
    pub fn decode(type_name: &'a str, bytes: &'a [u8]) -> Option<Self> {
        if type_name.starts_with("char[") {
            return Some(Self::Chars(bytes));
        }
        let Some(base) = BaseType::from_name(type_name) else {
            return Some(Self::Raw { type_name, bytes });
        };
        if bytes.len() != base.size() {
            return None;
        }
        let mut b8 = [0u8; 8];
        b8[..bytes.len()].copy_from_slice(bytes);
        let [b0, b1, b2, b3, ..] = b8;
        Some(match base {
            BaseType::I8 => Self::I8(b0 as i8),
            BaseType::U8 => Self::U8(b0),
            BaseType::Bool => Self::Bool(b0 != 0),
            BaseType::Char => Self::Char(b0),
            BaseType::I16 => Self::I16(i16::from_le_bytes([b0, b1])),
            BaseType::U16 => Self::U16(u16::from_le_bytes([b0, b1])),
            BaseType::I32 => Self::I32(i32::from_le_bytes([b0, b1, b2, b3])),
            BaseType::U32 => Self::U32(u32::from_le_bytes([b0, b1, b2, b3])),
            BaseType::F32 => Self::F32(f32::from_le_bytes([b0, b1, b2, b3])),
            BaseType::I64 => Self::I64(i64::from_le_bytes(b8)),
            BaseType::U64 => Self::U64(u64::from_le_bytes(b8)),
            BaseType::F64 => Self::F64(f64::from_le_bytes(b8)),
        })
    }
}

/// One ULog message, borrowing its strings and payload from the input.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum UlogMessage<'a> {
    /// The file header (not a framed message; always first, at offset 0).
    Header(FileHeader),
    /// `B`: flag bits.
    FlagBits(FlagBits),
    /// `F`: a format definition (checked to parse).
    Format(FormatDef<'a>),
    /// `I`: information.
    Info {
        /// The key name (without its type).
        key: &'a str,
        /// The value.
        value: InfoValue<'a>,
    },
    /// `M`: one part of a multi-part information.
    InfoMultiple {
        /// Whether this part continues the previous message of the same key.
        continued: bool,
        /// The key name (without its type).
        key: &'a str,
        /// The value.
        value: InfoValue<'a>,
    },
    /// `P`: a parameter (initial value in the definitions section, a change later).
    Parameter {
        /// Parameter name.
        key: &'a str,
        /// Value (`I32` or `F32` in PX4 logs).
        value: InfoValue<'a>,
    },
    /// `Q`: a default parameter value.
    ParameterDefault {
        /// Bit 0: system default, bit 1: current-setup default.
        default_types: u8,
        /// Parameter name.
        key: &'a str,
        /// Default value.
        value: InfoValue<'a>,
    },
    /// `A`: subscription of `msg_id` to the format `name`, instance `multi_id`.
    AddLogged {
        /// Instance of a multi-instance topic.
        multi_id: u8,
        /// Id the data records use.
        msg_id: u16,
        /// Format name.
        name: &'a str,
    },
    /// `R`: end of a subscription.
    RemoveLogged {
        /// The msg_id no longer used.
        msg_id: u16,
    },
    /// `D`: a data record.
    Data {
        /// The subscription's msg_id.
        msg_id: u16,
        /// Packed little-endian field bytes of the format.
        data: &'a [u8],
    },
    /// `L`: a logged string.
    Logging {
        /// Log level, ASCII `'0'` (emergency) to `'7'` (debug).
        level: u8,
        /// Microseconds.
        timestamp_us: u64,
        /// The text (usually UTF-8).
        text: &'a [u8],
    },
    /// `C`: a tagged logged string.
    LoggingTagged {
        /// Log level, as for `Logging`.
        level: u8,
        /// Tag (e.g. the process).
        tag: u16,
        /// Microseconds.
        timestamp_us: u64,
        /// The text (usually UTF-8).
        text: &'a [u8],
    },
    /// `S`: synchronisation marker.
    Sync,
    /// `O`: the logger dropped data for this long.
    Dropout {
        /// Milliseconds.
        duration_ms: u16,
    },
    /// A message type this reader does not know; skipped by its size.
    Unknown {
        /// The type byte.
        msg_type: u8,
        /// The payload.
        payload: &'a [u8],
    },
}

/// Decodes the payload of one framed message whose header starts at `offset`.
#[inline(always)]
pub(crate) fn decode(kind: u8, payload: &[u8], offset: u64) -> Result<UlogMessage<'_>, UlogError> {
    // Data records are nearly every message of a log: decoded inline.
    if kind == msg_type::DATA
        && let Some((id, data)) = payload.split_first_chunk::<2>()
    {
        return Ok(UlogMessage::Data {
            msg_id: u16::from_le_bytes(*id),
            data,
        });
    }
    decode_any(kind, payload, offset)
}

#[inline(never)]
fn decode_any(kind: u8, payload: &[u8], offset: u64) -> Result<UlogMessage<'_>, UlogError> {
    let bad = |reason| UlogError::Malformed {
        offset,
        msg_type: kind,
        reason,
    };
    let too_short = |min: usize| {
        if payload.len() < min {
            Err(bad("payload too short"))
        } else {
            Ok(())
        }
    };
    Ok(match kind {
        msg_type::DATA => {
            too_short(2)?;
            UlogMessage::Data {
                msg_id: u16_at(payload, 0),
                data: &payload[2..],
            }
        }
        msg_type::FLAG_BITS => {
            too_short(40)?;
            let mut flags = FlagBits::default();
            flags.compat.copy_from_slice(&payload[0..8]);
            flags.incompat.copy_from_slice(&payload[8..16]);
            for (i, o) in flags.appended_offsets.iter_mut().enumerate() {
                *o = u64_at(payload, 16 + 8 * i);
            }
            UlogMessage::FlagBits(flags)
        }
        msg_type::FORMAT => {
            let text = core::str::from_utf8(payload).map_err(|_| bad("format is not UTF-8"))?;
            UlogMessage::Format(FormatDef::parse(text).map_err(|e| bad(e.reason()))?)
        }
        msg_type::INFO => {
            let (key, value) = key_value(payload).ok_or_else(|| bad("bad key or value"))?;
            UlogMessage::Info { key, value }
        }
        msg_type::INFO_MULTIPLE => {
            too_short(1)?;
            let (key, value) = key_value(&payload[1..]).ok_or_else(|| bad("bad key or value"))?;
            UlogMessage::InfoMultiple {
                continued: payload[0] != 0,
                key,
                value,
            }
        }
        msg_type::PARAMETER => {
            let (key, value) = key_value(payload).ok_or_else(|| bad("bad key or value"))?;
            UlogMessage::Parameter { key, value }
        }
        msg_type::PARAMETER_DEFAULT => {
            too_short(1)?;
            let (key, value) = key_value(&payload[1..]).ok_or_else(|| bad("bad key or value"))?;
            UlogMessage::ParameterDefault {
                default_types: payload[0],
                key,
                value,
            }
        }
        msg_type::ADD_LOGGED => {
            too_short(3)?;
            let name = core::str::from_utf8(&payload[3..]).map_err(|_| bad("message name is not UTF-8"))?;
            UlogMessage::AddLogged {
                multi_id: payload[0],
                msg_id: u16_at(payload, 1),
                name,
            }
        }
        msg_type::REMOVE_LOGGED => {
            too_short(2)?;
            UlogMessage::RemoveLogged {
                msg_id: u16_at(payload, 0),
            }
        }
        msg_type::LOGGING => {
            too_short(9)?;
            UlogMessage::Logging {
                level: payload[0],
                timestamp_us: u64_at(payload, 1),
                text: &payload[9..],
            }
        }
        msg_type::LOGGING_TAGGED => {
            too_short(11)?;
            UlogMessage::LoggingTagged {
                level: payload[0],
                tag: u16_at(payload, 1),
                timestamp_us: u64_at(payload, 3),
                text: &payload[11..],
            }
        }
        msg_type::SYNC => UlogMessage::Sync,
        msg_type::DROPOUT => {
            if payload.len() != 2 {
                return Err(bad("dropout payload is not 2 bytes"));
            }
            UlogMessage::Dropout {
                duration_ms: u16_at(payload, 0),
            }
        }
        _ => UlogMessage::Unknown {
            msg_type: kind,
            payload,
        },
    })
}

/// `u8 key_len, key "type name", value`.
fn key_value(payload: &[u8]) -> Option<(&str, InfoValue<'_>)> {
    let (&key_len, rest) = payload.split_first()?;
    let key_bytes = rest.get(..usize::from(key_len))?;
    let value = &rest[usize::from(key_len)..];
    let key = core::str::from_utf8(key_bytes).ok()?;
    let (type_name, name) = key.split_once(' ')?;
    Some((name, InfoValue::decode(type_name, value)?))
}

/// Callers check the length first.
fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

/// Callers check the length first.
fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut v = [0u8; 8];
    v.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_value_decodes_basic_strings_and_raw_types() {
        assert_eq!(
            InfoValue::decode("int32_t", &7i32.to_le_bytes()),
            Some(InfoValue::I32(7))
        );
        assert_eq!(InfoValue::decode("char[3]", b"abc"), Some(InfoValue::Chars(b"abc")));
        assert_eq!(
            InfoValue::decode("uint8_t[2]", &[1, 2]),
            Some(InfoValue::Raw {
                type_name: "uint8_t[2]",
                bytes: &[1, 2]
            })
        );
        assert_eq!(InfoValue::decode("float", &[0, 0]), None);
    }

    #[test]
    fn short_payloads_are_malformed_with_their_offset() {
        for kind in *b"DBIMPQARLCO" {
            let err = decode(kind, &[], 1234).unwrap_err();
            assert_eq!(err.offset(), 1234, "type {}", kind as char);
            assert!(err.is_recoverable());
        }
    }

    #[test]
    fn unknown_types_keep_their_payload() {
        assert_eq!(
            decode(b'Z', &[1, 2, 3], 0),
            Ok(UlogMessage::Unknown {
                msg_type: b'Z',
                payload: &[1, 2, 3]
            })
        );
    }
}
