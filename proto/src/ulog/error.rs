//! The error of the no_std ULog layer; every variant names the byte offset it refers to.

use core::fmt;

/// What went wrong reading ULog bytes, and where (`offset` is the absolute byte offset in the
/// log of the header or message concerned).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum UlogError {
    /// The input ended before any byte arrived.
    Empty,
    /// The first 7 bytes are not the ULog magic.
    BadMagic {
        /// Always 0: the magic starts the file.
        offset: u64,
    },
    /// The input ended inside the 16-byte file header.
    TruncatedHeader {
        /// Bytes of the header that arrived.
        len: usize,
    },
    /// The input ended inside a message.
    Truncated {
        /// Offset of the message header.
        offset: u64,
        /// Bytes of the message (header included) that arrived.
        have: usize,
        /// Bytes the message needs (header included); 3 if its header was cut.
        need: usize,
    },
    /// A message is larger than the parser's buffer; it was skipped.
    TooLarge {
        /// Offset of the message header.
        offset: u64,
        /// Header plus payload bytes of the message.
        len: usize,
        /// The parser's buffer capacity.
        capacity: usize,
    },
    /// A message of a known type whose payload does not fit its type; it was skipped.
    Malformed {
        /// Offset of the message header.
        offset: u64,
        /// The message type byte.
        msg_type: u8,
        /// What does not fit.
        reason: &'static str,
    },
    /// The flag bits set an incompat flag this reader does not know, so the log cannot be read.
    UnknownIncompatFlags {
        /// Offset of the flag bits message.
        offset: u64,
        /// The incompat flag bytes.
        flags: [u8; 8],
    },
}

impl UlogError {
    /// Whether the parser can go on after this error (the offending message was skipped).
    pub fn is_recoverable(&self) -> bool {
        matches!(self, Self::TooLarge { .. } | Self::Malformed { .. })
    }

    /// The byte offset the error refers to.
    pub fn offset(&self) -> u64 {
        match *self {
            Self::Empty | Self::TruncatedHeader { .. } => 0,
            Self::BadMagic { offset }
            | Self::Truncated { offset, .. }
            | Self::TooLarge { offset, .. }
            | Self::Malformed { offset, .. }
            | Self::UnknownIncompatFlags { offset, .. } => offset,
        }
    }
}

impl fmt::Display for UlogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Empty => write!(f, "empty input at byte offset 0: not a ULog file"),
            Self::BadMagic { offset } => {
                write!(f, "bad ULog magic at byte offset {offset}: not a ULog file")
            }
            Self::TruncatedHeader { len } => write!(f, "ULog header truncated at byte offset {len}: {len} of 16 bytes"),
            Self::Truncated { offset, have, need } => write!(
                f,
                "ULog message at byte offset {offset} truncated: input ends after {have} of its {need} bytes"
            ),
            Self::TooLarge { offset, len, capacity } => write!(
                f,
                "ULog message at byte offset {offset} has {len} bytes, more than the parser buffer of {capacity}"
            ),
            Self::Malformed {
                offset,
                msg_type,
                reason,
            } => write!(
                f,
                "malformed ULog message '{}' (0x{msg_type:02x}) at byte offset {offset}: {reason}",
                char::from(msg_type).escape_default()
            ),
            Self::UnknownIncompatFlags { offset, flags } => write!(
                f,
                "ULog flag bits at byte offset {offset} set unknown incompat flags {flags:02x?}: cannot read the log"
            ),
        }
    }
}

impl core::error::Error for UlogError {}
