//! A push parser for the ULog byte stream.
//!
//! The caller feeds bytes in chunks of any size; the parser yields each message with its absolute
//! byte offset. A message that lies whole in the fed chunk is borrowed from it (no copy); one
//! split across chunks is gathered in a fixed-capacity buffer of `N` bytes. The default `N` holds
//! the largest message the format can frame, so no valid log is refused.
//!
//! Appended data (incompat flag bit 0) is handled as pyulog does: a message that would run past an
//! appended offset is dropped and parsing resumes at that offset.

use super::message::{FileHeader, decode};
use super::{HEADER_LEN, MAGIC, MAX_MESSAGE_LEN, MESSAGE_HEADER_LEN, UlogError, UlogMessage, msg_type};

/// One message and the absolute byte offset of its header in the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parsed<'a> {
    /// Offset of the message (its 3-byte header; 0 for the file header).
    pub offset: u64,
    /// The message.
    pub message: UlogMessage<'a>,
}

/// The result of one [`StreamParser::feed`]: how much input was used, and what came of it.
#[derive(Debug)]
pub struct Step<'a> {
    /// Bytes of the input consumed; feed the rest next.
    pub consumed: usize,
    /// A message or an error, if one completed. After a recoverable error
    /// ([`UlogError::is_recoverable`]) parsing goes on; after any other the parser is done.
    pub item: Option<Result<Parsed<'a>, UlogError>>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Header,
    Messages,
    Failed(UlogError),
}

/// Parse state apart from the buffer, so it can change while a message borrows the buffer.
#[derive(Debug, Clone)]
struct Control {
    state: State,
    /// Absolute offset of the next input byte.
    pos: u64,
    /// Input bytes to discard before framing resumes (an oversized message, or a jump to an
    /// appended-data offset).
    skip: u64,
    appended: [u64; 3],
    next_appended: usize,
    flags_seen: bool,
}

impl Control {
    /// The appended-data offset a message at `start` of `len` bytes would run past, if any.
    fn crossing(&mut self, start: u64, len: usize) -> Option<u64> {
        while let Some(&at) = self.appended.get(self.next_appended) {
            if at == 0 || at <= start {
                self.next_appended += 1;
            } else {
                return (at < start + len as u64).then_some(at);
            }
        }
        None
    }

    /// Applies what the parser must know from the flag bits.
    fn observe<'m>(
        &mut self,
        item: Result<UlogMessage<'m>, UlogError>,
        offset: u64,
    ) -> Result<UlogMessage<'m>, UlogError> {
        if let Ok(UlogMessage::FlagBits(flags)) = item {
            if flags.has_unknown_incompat() {
                let err = UlogError::UnknownIncompatFlags {
                    offset,
                    flags: flags.incompat,
                };
                self.state = State::Failed(err);
                return Err(err);
            }
            if !self.flags_seen && flags.has_appended_data() {
                self.appended = flags.appended_offsets;
                self.next_appended = 0;
            }
            self.flags_seen = true;
        }
        item
    }
}

/// A push parser of ULog bytes with a fixed buffer of `N` bytes (at least 16).
#[derive(Debug, Clone)]
pub struct StreamParser<const N: usize = MAX_MESSAGE_LEN> {
    buf: heapless::Vec<u8, N>,
    /// `buf` holds a message already handed out; it is cleared on the next feed.
    buf_done: bool,
    ctl: Control,
}

impl<const N: usize> Default for StreamParser<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> StreamParser<N> {
    /// A parser expecting the file header next.
    pub fn new() -> Self {
        const { assert!(N >= HEADER_LEN, "the buffer must hold the 16-byte file header") };
        Self {
            buf: heapless::Vec::new(),
            buf_done: false,
            ctl: Control {
                state: State::Header,
                pos: 0,
                skip: 0,
                appended: [0; 3],
                next_appended: 0,
                flags_seen: false,
            },
        }
    }

    /// Absolute offset of the next byte the parser expects.
    pub fn position(&self) -> u64 {
        self.ctl.pos
    }

    /// Feeds input; returns how much was consumed and the message (or error) that completed.
    ///
    /// Call again with the unconsumed rest until it is empty. Consumes at least one byte of a
    /// non-empty input.
    #[inline]
    pub fn feed<'a>(&'a mut self, input: &'a [u8]) -> Step<'a> {
        if self.buf_done {
            self.buf.clear();
            self.buf_done = false;
        }
        // Most messages lie whole in the input: frame them inline (in the caller's loop), the
        // rest (file header, split messages, skips, errors) in the general path.
        if self.buf.is_empty()
            && let Some(step) = Self::in_place(&mut self.ctl, input)
        {
            return step;
        }
        self.feed_general(input)
    }

    /// Frames the run of whole data records (`D`) at the start of `input` in place, handing each
    /// one's offset, msg_id and record bytes to `on_data`; returns the bytes consumed. It stops
    /// before anything else (another message type, a split or malformed message, an appended-data
    /// offset), which [`StreamParser::feed`] then takes as usual.
    ///
    /// For the whole-file reader ([`crate::ulog::file`]), where data records are nearly every
    /// message: the same result as feeding them one by one, without building a [`Step`] for each.
    #[cfg(feature = "std")]
    pub(crate) fn data_run(&mut self, input: &[u8], mut on_data: impl FnMut(u64, u16, &[u8])) -> usize {
        if self.buf_done {
            self.buf.clear();
            self.buf_done = false;
        }
        let ctl = &mut self.ctl;
        if !self.buf.is_empty() || !matches!(ctl.state, State::Messages) || ctl.skip > 0 {
            return 0;
        }
        let mut rest = input;
        while let &[lo, hi, msg_type::DATA, ..] = rest {
            let total = MESSAGE_HEADER_LEN + usize::from(u16::from_le_bytes([lo, hi]));
            let Some((id, data)) = rest
                .get(MESSAGE_HEADER_LEN..total)
                .and_then(|payload| payload.split_first_chunk::<2>())
            else {
                break;
            };
            let start = ctl.pos;
            if total > N || ctl.crossing(start, total).is_some() {
                break;
            }
            on_data(start, u16::from_le_bytes(*id), data);
            ctl.pos += total as u64;
            rest = &rest[total..];
        }
        input.len() - rest.len()
    }

    /// A whole, ordinary message at the start of `input`, decoded in place; `None` where the
    /// general path must decide.
    #[inline(always)]
    fn in_place<'a>(ctl: &mut Control, input: &'a [u8]) -> Option<Step<'a>> {
        if !matches!(ctl.state, State::Messages) || ctl.skip > 0 {
            return None;
        }
        let &[lo, hi, kind, ..] = input else {
            return None;
        };
        let total = MESSAGE_HEADER_LEN + usize::from(u16::from_le_bytes([lo, hi]));
        let payload = input.get(MESSAGE_HEADER_LEN..total)?;
        let start = ctl.pos;
        if total > N || kind == msg_type::FLAG_BITS || ctl.crossing(start, total).is_some() {
            return None;
        }
        ctl.pos += total as u64;
        Some(Step {
            consumed: total,
            item: Some(decode(kind, payload, start).map(|message| Parsed { offset: start, message })),
        })
    }

    #[inline(never)]
    fn feed_general<'a>(&'a mut self, input: &'a [u8]) -> Step<'a> {
        let ctl = &mut self.ctl;
        if let State::Failed(_) = ctl.state {
            ctl.pos += input.len() as u64;
            return Step {
                consumed: input.len(),
                item: None,
            };
        }
        if ctl.skip > 0 {
            let n = input.len().min(usize::try_from(ctl.skip).unwrap_or(usize::MAX));
            ctl.skip -= n as u64;
            ctl.pos += n as u64;
            return Step {
                consumed: n,
                item: None,
            };
        }
        if input.is_empty() {
            return Step {
                consumed: 0,
                item: None,
            };
        }
        if ctl.state == State::Header {
            return self.feed_header(input);
        }

        // Fast path: a whole message at the start of the input is decoded in place.
        if self.buf.is_empty() && input.len() >= MESSAGE_HEADER_LEN {
            let total = MESSAGE_HEADER_LEN + usize::from(u16::from_le_bytes([input[0], input[1]]));
            let start = ctl.pos;
            if let Some(at) = ctl.crossing(start, total) {
                return Self::jump(ctl, at, input.len());
            }
            if total > N {
                let take = total.min(input.len());
                ctl.pos += take as u64;
                ctl.skip = (total - take) as u64;
                return Step {
                    consumed: take,
                    item: Some(Err(UlogError::TooLarge {
                        offset: start,
                        len: total,
                        capacity: N,
                    })),
                };
            }
            if input.len() >= total {
                ctl.pos += total as u64;
                let kind = input[2];
                let mut item = decode(kind, &input[MESSAGE_HEADER_LEN..total], start);
                if kind == msg_type::FLAG_BITS {
                    item = ctl.observe(item, start);
                }
                return Step {
                    consumed: total,
                    item: Some(item.map(|message| Parsed { offset: start, message })),
                };
            }
        }

        // Slow path: gather the message in the buffer.
        let start = ctl.pos - self.buf.len() as u64;
        let mut consumed = 0;
        if self.buf.len() < MESSAGE_HEADER_LEN {
            consumed = (MESSAGE_HEADER_LEN - self.buf.len()).min(input.len());
            self.extend(&input[..consumed]);
            if self.buf.len() < MESSAGE_HEADER_LEN {
                return Step { consumed, item: None };
            }
            let total = self.message_len();
            let ctl = &mut self.ctl;
            if let Some(at) = ctl.crossing(start, total) {
                if at <= ctl.pos {
                    // The offset lies inside this header: the bytes after it start the next one.
                    let from = usize::try_from(at - start).unwrap_or(0);
                    let mut rest = [0u8; MESSAGE_HEADER_LEN];
                    let n = self.buf.len() - from;
                    rest[..n].copy_from_slice(&self.buf[from..]);
                    self.buf.clear();
                    self.buf.extend_from_slice(&rest[..n]).ok();
                } else {
                    self.buf.clear();
                    Self::jump(ctl, at, 0);
                }
                return Step { consumed, item: None };
            }
            if total > N {
                self.buf.clear();
                ctl.skip = (total - MESSAGE_HEADER_LEN) as u64;
                return Step {
                    consumed,
                    item: Some(Err(UlogError::TooLarge {
                        offset: start,
                        len: total,
                        capacity: N,
                    })),
                };
            }
        }
        let total = self.message_len();
        let take = (total - self.buf.len()).min(input.len() - consumed);
        self.extend(&input[consumed..consumed + take]);
        consumed += take;
        if self.buf.len() < total {
            return Step { consumed, item: None };
        }
        self.buf_done = true;
        let kind = self.buf[2];
        let mut item = decode(kind, &self.buf[MESSAGE_HEADER_LEN..total], start);
        if kind == msg_type::FLAG_BITS {
            item = self.ctl.observe(item, start);
        }
        Step {
            consumed,
            item: Some(item.map(|message| Parsed { offset: start, message })),
        }
    }

    /// Feeds a whole chunk, handing every message or error to `on_item` in order.
    pub fn push(&mut self, mut chunk: &[u8], mut on_item: impl FnMut(Result<Parsed<'_>, UlogError>)) {
        while !chunk.is_empty() {
            let step = self.feed(chunk);
            chunk = &chunk[step.consumed..];
            if let Some(item) = step.item {
                on_item(item);
            }
        }
    }

    /// Declares the end of input: `Ok` if it ended between messages, else the error naming the
    /// offset where it was cut (or the fatal error met before).
    pub fn finish(&self) -> Result<(), UlogError> {
        match self.ctl.state {
            State::Failed(err) => Err(err),
            State::Header if self.ctl.pos == 0 => Err(UlogError::Empty),
            State::Header => Err(UlogError::TruncatedHeader { len: self.buf.len() }),
            State::Messages if self.buf.is_empty() || self.buf_done => Ok(()),
            State::Messages => Err(UlogError::Truncated {
                offset: self.ctl.pos - self.buf.len() as u64,
                have: self.buf.len(),
                need: if self.buf.len() < MESSAGE_HEADER_LEN {
                    MESSAGE_HEADER_LEN
                } else {
                    self.message_len()
                },
            }),
        }
    }

    fn feed_header<'a>(&'a mut self, input: &[u8]) -> Step<'a> {
        let take = (HEADER_LEN - self.buf.len()).min(input.len());
        self.extend(&input[..take]);
        if self.buf.len() < HEADER_LEN {
            return Step {
                consumed: take,
                item: None,
            };
        }
        let header = &self.buf[..HEADER_LEN];
        let item = if header[..MAGIC.len()] == MAGIC {
            let mut ts = [0u8; 8];
            ts.copy_from_slice(&header[8..16]);
            self.ctl.state = State::Messages;
            Ok(Parsed {
                offset: 0,
                message: UlogMessage::Header(FileHeader {
                    version: header[7],
                    timestamp_us: u64::from_le_bytes(ts),
                }),
            })
        } else {
            let err = UlogError::BadMagic { offset: 0 };
            self.ctl.state = State::Failed(err);
            Err(err)
        };
        self.buf.clear();
        Step {
            consumed: take,
            item: Some(item),
        }
    }

    /// Discards input up to the appended-data offset `at`, `available` bytes being at hand.
    fn jump<'a>(ctl: &mut Control, at: u64, available: usize) -> Step<'a> {
        let gap = at - ctl.pos;
        let take = available.min(usize::try_from(gap).unwrap_or(usize::MAX));
        ctl.pos += take as u64;
        ctl.skip = gap - take as u64;
        Step {
            consumed: take,
            item: None,
        }
    }

    /// Header plus payload length of the buffered message; needs its 3 header bytes.
    fn message_len(&self) -> usize {
        MESSAGE_HEADER_LEN + usize::from(u16::from_le_bytes([self.buf[0], self.buf[1]]))
    }

    /// Callers never take more than the buffer has room for: the header (16 <= N), a message
    /// header (3 <= N), or a message checked against N.
    fn extend(&mut self, bytes: &[u8]) {
        let n = bytes.len().min(N - self.buf.len());
        self.buf.extend_from_slice(&bytes[..n]).ok();
        self.ctl.pos += n as u64;
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use std::format;
    use std::string::String;
    use std::vec::Vec;

    use proptest::prelude::*;

    use super::*;
    use crate::ulog::testlog::{FORMATS, esc_record, sample_log};
    use crate::ulog::writer::UlogWriter;
    use crate::ulog::{FlagBits, InfoValue};

    /// Every item as text (messages borrow the input), and how the input ended.
    fn parse_chunks<const N: usize>(chunks: &[&[u8]]) -> (Vec<String>, Result<(), UlogError>) {
        let mut p = StreamParser::<N>::new();
        let mut out = Vec::new();
        for chunk in chunks {
            p.push(chunk, |item| out.push(format!("{item:?}")));
        }
        (out, p.finish())
    }

    fn offsets(log: &[u8]) -> Vec<u64> {
        let mut p = StreamParser::<MAX_MESSAGE_LEN>::new();
        let mut out = Vec::new();
        p.push(log, |item| out.push(item.unwrap().offset));
        out
    }

    #[test]
    fn every_message_type_round_trips_through_the_writer() {
        let log = sample_log();
        let mut p = StreamParser::<MAX_MESSAGE_LEN>::new();
        let mut kinds = String::new();
        let mut seen = Vec::new();
        p.push(&log, |item| {
            let Parsed { offset, message } = item.unwrap();
            let kind = match message {
                UlogMessage::Header(h) => {
                    assert_eq!((offset, h.version, h.timestamp_us), (0, 1, 1_000));
                    'h'
                }
                UlogMessage::FlagBits(f) => {
                    assert_eq!(offset, 16);
                    assert_eq!(f.compat[0], 1);
                    assert!(!f.has_appended_data());
                    'B'
                }
                UlogMessage::Format(f) => {
                    seen.push(format!("F {}", f.name));
                    'F'
                }
                UlogMessage::Info { key, value } => {
                    seen.push(format!("I {key} {value:?}"));
                    'I'
                }
                UlogMessage::InfoMultiple { continued, key, value } => {
                    seen.push(format!("M {continued} {key} {value:?}"));
                    'M'
                }
                UlogMessage::Parameter { key, value } => {
                    seen.push(format!("P {key} {value:?}"));
                    'P'
                }
                UlogMessage::ParameterDefault {
                    default_types,
                    key,
                    value,
                } => {
                    seen.push(format!("Q {default_types} {key} {value:?}"));
                    'Q'
                }
                UlogMessage::AddLogged { multi_id, msg_id, name } => {
                    seen.push(format!("A {msg_id} {multi_id} {name}"));
                    'A'
                }
                UlogMessage::RemoveLogged { msg_id } => {
                    seen.push(format!("R {msg_id}"));
                    'R'
                }
                UlogMessage::Data { msg_id, data } => {
                    if msg_id == 0 && data[..8] == 2_100u64.to_le_bytes() {
                        assert_eq!(data, esc_record(2_100, 1).as_slice());
                    }
                    'D'
                }
                UlogMessage::Logging {
                    level,
                    timestamp_us,
                    text,
                } => {
                    seen.push(format!(
                        "L {} {timestamp_us} {}",
                        level as char,
                        String::from_utf8_lossy(text)
                    ));
                    'L'
                }
                UlogMessage::LoggingTagged {
                    level,
                    tag,
                    timestamp_us,
                    text,
                } => {
                    seen.push(format!(
                        "C {} {tag} {timestamp_us} {}",
                        level as char,
                        String::from_utf8_lossy(text)
                    ));
                    'C'
                }
                UlogMessage::Sync => 'S',
                UlogMessage::Dropout { duration_ms } => {
                    seen.push(format!("O {duration_ms}"));
                    'O'
                }
                UlogMessage::Unknown { .. } => 'U',
            };
            kinds.push(kind);
        });
        p.finish().unwrap();
        assert_eq!(kinds, "hBFFFIIMMPPQAAALDDDDDDDDDSOPCR");
        let expected = [
            "F motor",
            "F esc_status",
            "F imu",
            "I sys_name Chars([115, 108, 117, 110, 103])",
            "I ver_hw_rev U32(7)",
            "M false perf Chars([112, 97, 114, 116, 32, 111, 110, 101, 32])",
            "M true perf Chars([112, 97, 114, 116, 32, 116, 119, 111])",
            "P MPC_XY_VEL F32(2.5)",
            "P SYS_AUTOSTART I32(4001)",
            "Q 3 MPC_XY_VEL F32(3.0)",
            "A 0 0 esc_status",
            "A 1 0 imu",
            "A 2 1 imu",
            "L 6 1500 armed",
            "O 25",
            "P MPC_XY_VEL F32(4.0)",
            "C 4 3 2400 low battery",
            "R 2",
        ];
        assert_eq!(seen, expected);
        assert_eq!(FORMATS.len(), 3);
    }

    #[test]
    fn unknown_message_types_are_skipped_by_size() {
        let mut log = sample_log();
        let at = log.len() as u64;
        log.extend_from_slice(&[3, 0, b'Z', 1, 2, 3]);
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.dropout(7).unwrap();
        log.extend_from_slice(&w.into_inner()[16..]);
        let (items, end) = parse_chunks::<MAX_MESSAGE_LEN>(&[&log]);
        end.unwrap();
        let n = items.len();
        assert_eq!(
            items[n - 2],
            format!(
                "{:?}",
                Ok::<_, UlogError>(Parsed {
                    offset: at,
                    message: UlogMessage::Unknown {
                        msg_type: b'Z',
                        payload: &[1, 2, 3]
                    }
                })
            )
        );
        assert!(items[n - 1].contains("Dropout { duration_ms: 7 }"));
    }

    #[test]
    fn every_split_point_gives_the_same_messages() {
        let log = sample_log();
        let whole = parse_chunks::<MAX_MESSAGE_LEN>(&[&log]);
        assert!(whole.1.is_ok());
        for k in 0..=log.len() {
            let split = parse_chunks::<MAX_MESSAGE_LEN>(&[&log[..k], &log[k..]]);
            assert_eq!(split, whole, "split at {k}");
        }
        let bytes: Vec<&[u8]> = log.chunks(1).collect();
        assert_eq!(parse_chunks::<MAX_MESSAGE_LEN>(&bytes), whole);
        // A buffer just big enough for the largest message of the log works as well.
        let small: Vec<&[u8]> = log.chunks(7).collect();
        assert_eq!(parse_chunks::<128>(&small), whole);
    }

    #[test]
    fn truncated_input_names_the_offset_of_the_cut_message() {
        let log = sample_log();
        let starts = offsets(&log);
        for len in 0..log.len() {
            let (_, end) = parse_chunks::<MAX_MESSAGE_LEN>(&[&log[..len]]);
            let boundary = starts.iter().rposition(|&s| s <= len as u64).unwrap();
            let expected = if len == 0 {
                Err(UlogError::Empty)
            } else if len < HEADER_LEN {
                Err(UlogError::TruncatedHeader { len })
            } else if starts[boundary] == len as u64 {
                Ok(())
            } else {
                let start = starts[boundary] as usize;
                let need = if len - start < 3 {
                    3
                } else {
                    3 + usize::from(u16::from_le_bytes([log[start], log[start + 1]]))
                };
                Err(UlogError::Truncated {
                    offset: start as u64,
                    have: len - start,
                    need,
                })
            };
            assert_eq!(end, expected, "cut at {len}");
            if let Err(e) = end {
                assert!(format!("{e}").contains("byte offset"), "{e}");
            }
        }
    }

    #[test]
    fn bad_magic_is_fatal_at_offset_zero() {
        let mut log = sample_log();
        log[0] = b'X';
        let (items, end) = parse_chunks::<MAX_MESSAGE_LEN>(&[&log]);
        assert_eq!(
            items,
            [format!("{:?}", Err::<Parsed<'_>, _>(UlogError::BadMagic { offset: 0 }))]
        );
        assert_eq!(end, Err(UlogError::BadMagic { offset: 0 }));
        assert_eq!(
            format!("{}", UlogError::BadMagic { offset: 0 }),
            "bad ULog magic at byte offset 0: not a ULog file"
        );
    }

    #[test]
    fn malformed_message_is_skipped_and_parsing_goes_on() {
        let log = sample_log();
        let mut bad = log[..HEADER_LEN].to_vec();
        bad.extend_from_slice(&[1, 0, b'A', 9]);
        bad.extend_from_slice(&log[HEADER_LEN..]);
        let mut p = StreamParser::<MAX_MESSAGE_LEN>::new();
        let mut errors = Vec::new();
        let mut count = 0;
        p.push(&bad, |item| match item {
            Ok(_) => count += 1,
            Err(e) => errors.push(e),
        });
        assert_eq!(
            errors,
            [UlogError::Malformed {
                offset: 16,
                msg_type: b'A',
                reason: "payload too short"
            }]
        );
        assert_eq!(count, offsets(&log).len());
        assert!(p.finish().is_ok());
    }

    #[test]
    fn message_larger_than_the_buffer_is_skipped_with_an_error() {
        let log = sample_log();
        let (items, end) = parse_chunks::<40>(&[&log]);
        end.unwrap();
        let too_large = items.iter().filter(|i| i.contains("TooLarge")).count();
        assert!(too_large >= 3, "{items:?}");
        let whole = parse_chunks::<MAX_MESSAGE_LEN>(&[&log]).0;
        // Whatever fits is still read, in chunks or not.
        let fitting: Vec<&String> = whole
            .iter()
            .filter(|i| i.contains("Sync") || i.contains("Dropout"))
            .collect();
        assert_eq!(fitting.len(), 2);
        for f in fitting {
            assert!(items.contains(f));
        }
        let bytes: Vec<&[u8]> = log.chunks(5).collect();
        assert_eq!(parse_chunks::<40>(&bytes).0, items);
    }

    /// A log whose flag bits point at appended data after `garbage` bytes of a cut message.
    fn appended_log(garbage: &[u8]) -> (Vec<u8>, u64) {
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.flag_bits([0; 8], [1, 0, 0, 0, 0, 0, 0, 0], [0; 3]).unwrap();
        w.format("t:uint64_t timestamp;").unwrap();
        w.add_logged(0, 0, "t").unwrap();
        w.data(0, &1u64.to_le_bytes()).unwrap();
        let mut log = w.into_inner();
        log.extend_from_slice(garbage);
        let at = log.len() as u64;
        log[35..43].copy_from_slice(&at.to_le_bytes());
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.data(0, &2u64.to_le_bytes()).unwrap();
        log.extend_from_slice(&w.into_inner()[HEADER_LEN..]);
        (log, at)
    }

    #[test]
    fn appended_data_resumes_at_the_appended_offset() {
        for garbage in [&[][..], &[9], &[40, 0], &[40, 0, b'D', 0, 0, 0]] {
            let (log, at) = appended_log(garbage);
            let whole = parse_chunks::<MAX_MESSAGE_LEN>(&[&log]);
            whole.1.unwrap();
            let data: Vec<&String> = whole.0.iter().filter(|i| i.contains("Data")).collect();
            assert_eq!(data.len(), 2, "garbage {garbage:?}: {:?}", whole.0);
            assert!(data[1].contains(&format!("offset: {at}")), "{}", data[1]);
            for k in 0..=log.len() {
                assert_eq!(
                    parse_chunks::<MAX_MESSAGE_LEN>(&[&log[..k], &log[k..]]),
                    whole,
                    "split at {k}"
                );
            }
        }
    }

    #[test]
    fn unknown_incompat_flags_are_fatal() {
        let mut w = UlogWriter::new(Vec::new(), 0).unwrap();
        w.flag_bits([0; 8], [0, 2, 0, 0, 0, 0, 0, 0], [0; 3]).unwrap();
        w.sync().unwrap();
        let (items, end) = parse_chunks::<MAX_MESSAGE_LEN>(&[&w.into_inner()]);
        let err = UlogError::UnknownIncompatFlags {
            offset: 16,
            flags: [0, 2, 0, 0, 0, 0, 0, 0],
        };
        assert_eq!(items.len(), 2, "nothing after the fatal error: {items:?}");
        assert_eq!(end, Err(err));
        assert!(
            FlagBits {
                incompat: [2, 0, 0, 0, 0, 0, 0, 0],
                ..FlagBits::default()
            }
            .has_unknown_incompat()
        );
        let _ = InfoValue::Bool(true);
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(
            bytes in proptest::collection::vec(any::<u8>(), 0..2048),
            with_header in any::<bool>(),
            chunk in 1usize..300,
        ) {
            let mut input = Vec::new();
            if with_header {
                input.extend_from_slice(&sample_log()[..HEADER_LEN]);
            }
            input.extend_from_slice(&bytes);
            let chunks: Vec<&[u8]> = input.chunks(chunk).collect();
            let whole = parse_chunks::<MAX_MESSAGE_LEN>(&[&input]);
            prop_assert_eq!(parse_chunks::<MAX_MESSAGE_LEN>(&chunks), whole);
            let _ = parse_chunks::<64>(&chunks);
        }

        #[test]
        fn corrupted_logs_parse_the_same_in_any_chunks(
            flips in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
            chunk in 1usize..64,
        ) {
            let mut log = sample_log();
            for (at, v) in flips {
                let n = log.len();
                log[at % n] = v;
            }
            let chunks: Vec<&[u8]> = log.chunks(chunk).collect();
            prop_assert_eq!(
                parse_chunks::<MAX_MESSAGE_LEN>(&chunks),
                parse_chunks::<MAX_MESSAGE_LEN>(&[&log])
            );
        }
    }
}
