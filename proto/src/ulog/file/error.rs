//! Problems met reading a whole ULog file, each naming its byte offset (and the file).

use std::fmt;
use std::path::PathBuf;
use std::string::String;

use crate::ulog::UlogError;

/// Something wrong in a log. In lenient reading these are collected and the rest of the log is
/// read (as pyulog does); in strict reading the first one is the error.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    /// The byte stream itself (framing, a malformed message, truncation).
    Stream(UlogError),
    /// A subscription names a format whose layout cannot be built; its data is skipped.
    BadSubscription {
        /// Offset of the `A` message.
        offset: u64,
        /// Its msg_id.
        msg_id: u16,
        /// The format name.
        name: String,
        /// Why.
        reason: String,
    },
    /// A data record for a msg_id without subscription.
    UnknownMsgId {
        /// Offset of the `D` message.
        offset: u64,
        /// Its msg_id.
        msg_id: u16,
    },
    /// A data record whose size is not its format's.
    DataSize {
        /// Offset of the `D` message.
        offset: u64,
        /// Its msg_id.
        msg_id: u16,
        /// Record bytes found.
        len: usize,
        /// Record bytes of the format.
        expected: usize,
    },
}

impl Problem {
    /// The byte offset the problem refers to.
    pub fn offset(&self) -> u64 {
        match self {
            Self::Stream(e) => e.offset(),
            Self::BadSubscription { offset, .. }
            | Self::UnknownMsgId { offset, .. }
            | Self::DataSize { offset, .. } => *offset,
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Stream(e) => e.fmt(f),
            Self::BadSubscription {
                offset,
                msg_id,
                name,
                reason,
            } => write!(
                f,
                "subscription of msg_id {msg_id} to '{name}' at byte offset {offset}: {reason}"
            ),
            Self::UnknownMsgId { offset, msg_id } => write!(
                f,
                "data record at byte offset {offset} has msg_id {msg_id}, which has no subscription"
            ),
            Self::DataSize {
                offset,
                msg_id,
                len,
                expected,
            } => write!(
                f,
                "data record at byte offset {offset} (msg_id {msg_id}) has {len} bytes, its format {expected}"
            ),
        }
    }
}

/// Why a ULog file could not be read.
#[derive(Debug)]
pub enum UlogFileError {
    /// The file could not be read.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The content is not a readable log.
    Invalid {
        /// The file, if read from one.
        path: Option<PathBuf>,
        /// What is wrong, and where.
        problem: Problem,
    },
}

impl UlogFileError {
    pub(crate) fn with_path(self, p: &std::path::Path) -> Self {
        match self {
            Self::Invalid { problem, .. } => Self::Invalid {
                path: Some(p.to_path_buf()),
                problem,
            },
            io => io,
        }
    }
}

impl fmt::Display for UlogFileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Io { path, source } => write!(f, "{}: {source}", path.display()),
            Self::Invalid {
                path: Some(path),
                problem,
            } => write!(f, "{}: {problem}", path.display()),
            Self::Invalid { path: None, problem } => problem.fmt(f),
        }
    }
}

impl std::error::Error for UlogFileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::Io { source, .. } => Some(source),
            Self::Invalid {
                problem: Problem::Stream(e),
                ..
            } => Some(e),
            Self::Invalid { .. } => None,
        }
    }
}
