//! ULog, PX4's log format (<https://docs.px4.io/main/en/dev_log/ulog_file_format.html>).
//!
//! Two layers:
//! - always compiled, no_std and allocation-free: [`stream::StreamParser`], a push parser that
//!   frames the byte stream into borrowed [`UlogMessage`]s with their byte offsets, and
//!   [`writer::UlogWriter`], which writes a log into any [`writer::ByteSink`];
//! - with the `std` feature: [`file::UlogFile`], the whole-file model pyulog gives (topics with
//!   decoded columns, info, parameters, logged strings, dropouts).

mod error;
pub mod format;
mod message;
pub mod stream;
pub mod writer;

#[cfg(feature = "std")]
pub mod file;

#[cfg(all(test, feature = "std"))]
mod testlog;

pub use error::UlogError;
pub use message::{FileHeader, FlagBits, InfoValue, UlogMessage};

/// The first 7 bytes of every ULog file: `"ULog"`, then `0x01 0x12 0x35`.
pub const MAGIC: [u8; 7] = [0x55, 0x4c, 0x6f, 0x67, 0x01, 0x12, 0x35];
/// The file header: magic, version byte, start timestamp (u64 microseconds).
pub const HEADER_LEN: usize = 16;
/// Every message starts with `u16 msg_size` (payload bytes, little-endian) and `u8 msg_type`.
pub const MESSAGE_HEADER_LEN: usize = 3;
/// The largest message the format can frame: header plus a `u16::MAX` payload.
pub const MAX_MESSAGE_LEN: usize = MESSAGE_HEADER_LEN + u16::MAX as usize;
/// The 8 magic bytes of a synchronisation message (`S`).
pub const SYNC_MAGIC: [u8; 8] = [0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12];
/// Incompat flag bit (byte 0, bit 0): the log has data appended at the flag bits' offsets.
pub const INCOMPAT_DATA_APPENDED: u8 = 0x01;
/// Compat flag bit (byte 0, bit 0): the log holds default parameters (`Q` messages).
pub const COMPAT_DEFAULT_PARAMETERS: u8 = 0x01;

/// The message type bytes of the format.
pub mod msg_type {
    /// Flag bits: compat/incompat flags and appended-data offsets.
    pub const FLAG_BITS: u8 = b'B';
    /// Format definition `name:type field;...`.
    pub const FORMAT: u8 = b'F';
    /// Information key/value.
    pub const INFO: u8 = b'I';
    /// Multi-part information key/value.
    pub const INFO_MULTIPLE: u8 = b'M';
    /// Parameter (initial in the definitions section, a change in the data section).
    pub const PARAMETER: u8 = b'P';
    /// Default parameter value.
    pub const PARAMETER_DEFAULT: u8 = b'Q';
    /// Subscription: a msg_id for a format name and multi-instance id.
    pub const ADD_LOGGED: u8 = b'A';
    /// End of a subscription.
    pub const REMOVE_LOGGED: u8 = b'R';
    /// A data record of a subscription.
    pub const DATA: u8 = b'D';
    /// A logged string.
    pub const LOGGING: u8 = b'L';
    /// A tagged logged string.
    pub const LOGGING_TAGGED: u8 = b'C';
    /// Synchronisation marker.
    pub const SYNC: u8 = b'S';
    /// Dropout: the logger lost data for a duration.
    pub const DROPOUT: u8 = b'O';
}
