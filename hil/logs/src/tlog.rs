//! MAVLink telemetry logs (`.tlog`): records of an 8-byte big-endian Unix timestamp in microseconds
//! followed by one raw MAVLink 1 or 2 frame. rust-mavlink's file reader drops the timestamps, so the
//! records are split here and each frame is checked and parsed with rust-mavlink.

use std::fmt;
use std::path::{Path, PathBuf};

use mavlink::dialects::common::MavMessage;
use mavlink::error::ParserError;
use mavlink::{MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// MAVLink 2 incompatibility flag: a 13-byte signature follows the checksum.
const IFLAG_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;
const TIMESTAMP_LEN: usize = 8;

/// One logged frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TlogRecord {
    /// When the logger received the frame, microseconds since the Unix epoch.
    pub timestamp_us: u64,
    /// Byte offset of the record (its timestamp) in the file.
    pub offset: u64,
    pub system_id: u8,
    pub component_id: u8,
    pub message: MavMessage,
}

impl TlogRecord {
    /// The message name as pymavlink spells it, e.g. `ATTITUDE_QUATERNION`.
    pub fn name(&self) -> &'static str {
        self.message.message_name()
    }
}

/// A whole log: the frames rust-mavlink's common dialect knows, and a count of the others.
#[derive(Debug, Clone)]
pub struct Tlog {
    pub path: PathBuf,
    pub records: Vec<TlogRecord>,
    /// Frames with a valid layout whose message id the common dialect does not define.
    pub unknown_messages: usize,
}

impl Tlog {
    pub fn duration_s(&self) -> f64 {
        match (self.records.first(), self.records.last()) {
            (Some(a), Some(b)) => (b.timestamp_us.saturating_sub(a.timestamp_us)) as f64 * 1e-6,
            _ => 0.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlogError {
    pub path: PathBuf,
    pub offset: u64,
    pub kind: TlogErrorKind,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TlogErrorKind {
    Io(String),
    Empty,
    /// The file ends inside a record.
    Truncated {
        needed: usize,
        available: usize,
    },
    /// The byte after a timestamp is not a MAVLink start marker.
    NoStartMarker(u8),
    BadCrc {
        message_id: u32,
    },
    /// The frame's payload does not parse as its message.
    BadPayload {
        message_id: u32,
        reason: String,
    },
}

impl fmt::Display for TlogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: byte {}: ", self.path.display(), self.offset)?;
        match &self.kind {
            TlogErrorKind::Io(e) => write!(f, "{e}"),
            TlogErrorKind::Empty => write!(f, "empty file"),
            TlogErrorKind::Truncated { needed, available } => {
                write!(f, "file ends inside a record ({needed} bytes needed, {available} left)")
            }
            TlogErrorKind::NoStartMarker(b) => {
                write!(f, "expected a MAVLink start marker (0xFD or 0xFE), found {b:#04x}")
            }
            TlogErrorKind::BadCrc { message_id } => write!(f, "message {message_id}: checksum does not match"),
            TlogErrorKind::BadPayload { message_id, reason } => write!(f, "message {message_id}: {reason}"),
        }
    }
}

impl std::error::Error for TlogError {}

pub fn read(path: &Path) -> Result<Tlog, TlogError> {
    let bytes = std::fs::read(path).map_err(|e| TlogError {
        path: path.to_path_buf(),
        offset: 0,
        kind: TlogErrorKind::Io(e.to_string()),
    })?;
    parse(&bytes, path)
}

/// Parses the bytes of a tlog; `path` names it in errors.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Tlog, TlogError> {
    let mut log = Tlog {
        path: path.to_path_buf(),
        records: Vec::new(),
        unknown_messages: 0,
    };
    if bytes.is_empty() {
        return Err(TlogError {
            path: path.to_path_buf(),
            offset: 0,
            kind: TlogErrorKind::Empty,
        });
    }
    let mut pos = 0usize;
    while pos < bytes.len() {
        let error = |offset: usize, kind| TlogError {
            path: path.to_path_buf(),
            offset: offset as u64,
            kind,
        };
        let rest = &bytes[pos..];
        let frame_at = pos + TIMESTAMP_LEN;
        let (timestamp, frame) = rest
            .split_at_checked(TIMESTAMP_LEN + 3)
            .map(|_| rest.split_at(TIMESTAMP_LEN))
            .ok_or(error(
                pos,
                TlogErrorKind::Truncated {
                    needed: TIMESTAMP_LEN + 3,
                    available: rest.len(),
                },
            ))?;
        let timestamp_us = u64::from_be_bytes(timestamp.try_into().expect("split at 8 bytes"));
        let frame_len = match frame[0] {
            STX_V2 => {
                let signed = frame.get(2).is_some_and(|flags| flags & IFLAG_SIGNED != 0);
                12 + usize::from(frame[1]) + if signed { SIGNATURE_LEN } else { 0 }
            }
            STX_V1 => 8 + usize::from(frame[1]),
            other => return Err(error(frame_at, TlogErrorKind::NoStartMarker(other))),
        };
        let frame = frame.get(..frame_len).ok_or(error(
            frame_at,
            TlogErrorKind::Truncated {
                needed: frame_len,
                available: frame.len(),
            },
        ))?;
        match parse_frame(frame) {
            Ok(Some((system_id, component_id, message))) => log.records.push(TlogRecord {
                timestamp_us,
                offset: pos as u64,
                system_id,
                component_id,
                message,
            }),
            Ok(None) => log.unknown_messages += 1,
            Err(kind) => return Err(error(frame_at, kind)),
        }
        pos = frame_at + frame_len;
    }
    Ok(log)
}

/// Checks and parses one frame; `None` for a message the common dialect does not define.
fn parse_frame(frame: &[u8]) -> Result<Option<(u8, u8, MavMessage)>, TlogErrorKind> {
    let (version, message_id, system_id, component_id, crc_ok, payload) = if frame[0] == STX_V2 {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
        let id = raw.message_id();
        let crc_ok = raw.has_valid_crc::<MavMessage>();
        (
            MavlinkVersion::V2,
            id,
            raw.system_id() as u8,
            raw.component_id(),
            crc_ok,
            raw.payload().to_vec(),
        )
    } else {
        let mut raw = MAVLinkV1MessageRaw::new();
        raw.as_mut_slice()[..frame.len()].copy_from_slice(frame);
        let id = u32::from(raw.message_id());
        let crc_ok = raw.has_valid_crc::<MavMessage>();
        (
            MavlinkVersion::V1,
            id,
            raw.system_id(),
            raw.component_id(),
            crc_ok,
            raw.payload().to_vec(),
        )
    };
    match MavMessage::parse(version, message_id, &payload) {
        Err(ParserError::UnknownMessage { .. }) => Ok(None),
        _ if !crc_ok => Err(TlogErrorKind::BadCrc { message_id }),
        Ok(message) => Ok(Some((system_id, component_id, message))),
        Err(e) => Err(TlogErrorKind::BadPayload {
            message_id,
            reason: e.to_string(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MavHeader;
    use mavlink::dialects::common::{HEARTBEAT_DATA, SYSTEM_TIME_DATA};

    fn record(timestamp_us: u64, system_id: u8, message: &MavMessage) -> Vec<u8> {
        let mut out = timestamp_us.to_be_bytes().to_vec();
        let header = MavHeader {
            system_id: u32::from(system_id),
            component_id: 1,
            sequence: 0,
        };
        mavlink::write_v2_msg(&mut out, header, message).expect("writing to a Vec cannot fail");
        out
    }

    fn sample() -> Vec<u8> {
        let mut bytes = record(1_000_000, 1, &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        bytes.extend(record(
            1_500_000,
            2,
            &MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: 7,
                time_boot_ms: 8,
            }),
        ));
        bytes
    }

    #[test]
    fn keeps_timestamps_offsets_and_senders() {
        let log = parse(&sample(), Path::new("t.tlog")).unwrap();
        let got: Vec<_> = log
            .records
            .iter()
            .map(|r| (r.timestamp_us, r.offset, r.system_id, r.name()))
            .collect();
        assert_eq!(got, [(1_000_000, 0, 1, "HEARTBEAT"), (1_500_000, 29, 2, "SYSTEM_TIME")]);
        assert!((log.duration_s() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn truncation_and_corruption_name_the_byte() {
        let bytes = sample();
        let err = parse(&bytes[..bytes.len() - 3], Path::new("t.tlog")).unwrap_err();
        assert_eq!(err.offset, 37, "the second frame starts after its timestamp");
        assert!(matches!(err.kind, TlogErrorKind::Truncated { .. }));

        let mut corrupt = bytes.clone();
        corrupt[20] ^= 0xFF;
        let err = parse(&corrupt, Path::new("t.tlog")).unwrap_err();
        assert_eq!(
            (err.offset, err.kind.clone()),
            (8, TlogErrorKind::BadCrc { message_id: 0 })
        );
        assert!(err.to_string().starts_with("t.tlog: byte 8: message 0: checksum"));

        let mut shifted = bytes.clone();
        shifted[8] = 0x00;
        assert_eq!(
            parse(&shifted, Path::new("t.tlog")).unwrap_err().kind,
            TlogErrorKind::NoStartMarker(0)
        );
        assert_eq!(parse(&[], Path::new("t.tlog")).unwrap_err().kind, TlogErrorKind::Empty);
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600)) {
            let _ = parse(&bytes, Path::new("noise.tlog"));
        }
    }
}
