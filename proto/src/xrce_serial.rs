//! The uXRCE-DDS serial framing, as PX4's `uxrce_dds_client` and the Micro XRCE-DDS Agent use it on a UART.
//!
//! A frame is `0x7E, source, destination, length (u16 LE), payload, CRC-16 (u16 LE)`; the CRC is
//! CRC-16/ARC (polynomial 0x8005 reflected, initial value 0) over the unescaped payload. Every byte
//! after the opening flag that equals 0x7E or 0x7D is sent as `0x7D, byte ^ 0x20`, so an unescaped
//! 0x7E always starts a frame: that is how the decoder resynchronises after garbage.

use core::fmt;

use crc::{CRC_16_ARC, Crc};

pub const FLAG: u8 = 0x7E;
pub const ESCAPE: u8 = 0x7D;
const ESCAPE_XOR: u8 = 0x20;
/// Header bytes after the flag: source, destination, length.
const HEADER_LEN: usize = 4;

const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_ARC);

/// CRC-16/ARC of a payload, as the framing carries it.
pub fn crc16(payload: &[u8]) -> u16 {
    CRC16.checksum(payload)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FramingError {
    /// The output buffer cannot hold the escaped frame.
    BufferFull { needed: usize },
    /// A payload longer than the u16 length field allows.
    PayloadTooLong { len: usize },
    /// A frame announced more payload than the decoder's buffer holds; it was dropped.
    FrameTooLong { len: usize, capacity: usize },
    /// The frame's CRC does not match its payload; it was dropped.
    BadCrc { received: u16, computed: u16 },
}

impl fmt::Display for FramingError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferFull { needed } => write!(f, "output buffer too small: the escaped frame needs {needed} bytes"),
            Self::PayloadTooLong { len } => write!(f, "payload of {len} bytes exceeds the 65535-byte frame limit"),
            Self::FrameTooLong { len, capacity } => {
                write!(
                    f,
                    "frame announces {len} payload bytes, more than the decoder's {capacity}; dropped"
                )
            }
            Self::BadCrc { received, computed } => {
                write!(
                    f,
                    "frame CRC {received:#06x} does not match payload CRC {computed:#06x}; dropped"
                )
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for FramingError {}

/// Writes one frame into `out`; returns the number of bytes written.
pub fn encode_frame(source: u8, destination: u8, payload: &[u8], out: &mut [u8]) -> Result<usize, FramingError> {
    let len = u16::try_from(payload.len()).map_err(|_| FramingError::PayloadTooLong { len: payload.len() })?;
    let crc = crc16(payload);
    let [len_lo, len_hi] = len.to_le_bytes();
    let [crc_lo, crc_hi] = crc.to_le_bytes();
    let body = [source, destination, len_lo, len_hi]
        .into_iter()
        .chain(payload.iter().copied())
        .chain([crc_lo, crc_hi]);

    let needed = 1 + body
        .clone()
        .map(|b| if b == FLAG || b == ESCAPE { 2 } else { 1 })
        .sum::<usize>();
    if out.len() < needed {
        return Err(FramingError::BufferFull { needed });
    }
    out[0] = FLAG;
    let mut pos = 1;
    for byte in body {
        if byte == FLAG || byte == ESCAPE {
            out[pos] = ESCAPE;
            out[pos + 1] = byte ^ ESCAPE_XOR;
            pos += 2;
        } else {
            out[pos] = byte;
            pos += 1;
        }
    }
    Ok(pos)
}

/// A frame the decoder has accepted; its payload is [`FrameDecoder::payload`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FrameHeader {
    pub source: u8,
    pub destination: u8,
    pub len: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Waiting for a flag.
    Idle,
    /// Reading header, payload and CRC; `read` counts unescaped bytes after the flag.
    InFrame { read: usize },
}

/// A streaming decoder: push bytes as they arrive, take frames as they complete.
///
/// `N` is the largest payload accepted (PX4's client uses an MTU of 512 on serial).
pub struct FrameDecoder<const N: usize> {
    state: State,
    escaped: bool,
    header: [u8; HEADER_LEN],
    crc: [u8; 2],
    payload: heapless::Vec<u8, N>,
    /// Frames dropped for a bad CRC or length since the decoder was made.
    pub dropped: u32,
}

impl<const N: usize> Default for FrameDecoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameDecoder<N> {
    pub const fn new() -> Self {
        Self {
            state: State::Idle,
            escaped: false,
            header: [0; HEADER_LEN],
            crc: [0; 2],
            payload: heapless::Vec::new(),
            dropped: 0,
        }
    }

    /// The payload of the frame that the last `push` returned; valid until the next `push`.
    pub fn payload(&self) -> &[u8] {
        &self.payload
    }

    fn announced_len(&self) -> usize {
        usize::from(u16::from_le_bytes([self.header[2], self.header[3]]))
    }

    fn restart(&mut self) {
        self.state = State::InFrame { read: 0 };
        self.escaped = false;
        self.payload.clear();
    }

    /// Feeds one byte. Returns a frame when one completes, an error when one is dropped.
    pub fn push(&mut self, byte: u8) -> Result<Option<FrameHeader>, FramingError> {
        if byte == FLAG {
            // An unescaped flag always begins a frame, even inside one that was cut short.
            self.restart();
            return Ok(None);
        }
        let State::InFrame { read } = self.state else {
            return Ok(None);
        };
        if byte == ESCAPE && !self.escaped {
            self.escaped = true;
            return Ok(None);
        }
        let byte = if core::mem::take(&mut self.escaped) {
            byte ^ ESCAPE_XOR
        } else {
            byte
        };
        self.state = State::InFrame { read: read + 1 };

        if read < HEADER_LEN {
            self.header[read] = byte;
            if read + 1 == HEADER_LEN && self.announced_len() > N {
                self.state = State::Idle;
                self.dropped += 1;
                return Err(FramingError::FrameTooLong {
                    len: self.announced_len(),
                    capacity: N,
                });
            }
            return Ok(None);
        }
        let len = self.announced_len();
        let in_payload = read - HEADER_LEN;
        if in_payload < len {
            // Capacity was checked against the announced length, so this push cannot fail.
            let _ = self.payload.push(byte);
            return Ok(None);
        }
        self.crc[in_payload - len] = byte;
        if in_payload - len == 0 {
            return Ok(None);
        }
        self.state = State::Idle;
        let received = u16::from_le_bytes(self.crc);
        let computed = crc16(&self.payload);
        if received != computed {
            self.dropped += 1;
            return Err(FramingError::BadCrc { received, computed });
        }
        Ok(Some(FrameHeader {
            source: self.header[0],
            destination: self.header[1],
            len,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::vec::Vec;

    type Decoder = FrameDecoder<512>;

    fn frames_of(decoder: &mut Decoder, bytes: &[u8]) -> Vec<(FrameHeader, Vec<u8>)> {
        let mut out = Vec::new();
        for &b in bytes {
            if let Ok(Some(header)) = decoder.push(b) {
                out.push((header, decoder.payload().to_vec()));
            }
        }
        out
    }

    fn encoded(source: u8, destination: u8, payload: &[u8]) -> Vec<u8> {
        let mut buf = std::vec![0u8; 2 * payload.len() + 16];
        let n = encode_frame(source, destination, payload, &mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    #[test]
    fn crc_is_crc16_arc() {
        // The standard check value of CRC-16/ARC.
        assert_eq!(crc16(b"123456789"), 0xBB3D);
    }

    #[test]
    fn flag_and_escape_bytes_are_escaped() {
        let frame = encoded(0x00, 0x01, &[0x7E, 0x7D, 0x10]);
        assert_eq!(&frame[..8], &[0x7E, 0x00, 0x01, 0x03, 0x00, 0x7D, 0x5E, 0x7D]);
        assert_eq!(frame[8], 0x5D);
        assert_eq!(
            frame.iter().skip(1).filter(|&&b| b == FLAG).count(),
            0,
            "no raw flag inside the frame"
        );
        let mut decoder = Decoder::new();
        let frames = frames_of(&mut decoder, &frame);
        assert_eq!(
            frames,
            [(
                FrameHeader {
                    source: 0,
                    destination: 1,
                    len: 3
                },
                std::vec![0x7E, 0x7D, 0x10]
            )]
        );
    }

    #[test]
    fn corrupted_payload_is_dropped_with_bad_crc() {
        let mut frame = encoded(1, 0, b"hello");
        frame[6] ^= 0x01;
        let mut decoder = Decoder::new();
        let results: Vec<_> = frame.iter().map(|&b| decoder.push(b)).collect();
        assert!(matches!(results.last(), Some(Err(FramingError::BadCrc { .. }))));
        assert_eq!(decoder.dropped, 1);
    }

    #[test]
    fn oversize_frame_is_dropped_and_the_next_one_decoded() {
        let mut decoder = FrameDecoder::<8>::new();
        let mut bytes = encoded(1, 0, &[0u8; 20]);
        bytes.extend(encoded(2, 0, b"ok"));
        let mut errors = 0;
        let mut frames = Vec::new();
        for &b in &bytes {
            match decoder.push(b) {
                Ok(Some(h)) => frames.push((h.source, decoder.payload().to_vec())),
                Err(FramingError::FrameTooLong { len: 20, capacity: 8 }) => errors += 1,
                Err(e) => panic!("unexpected {e}"),
                Ok(None) => {}
            }
        }
        assert_eq!((errors, frames), (1, std::vec![(2, b"ok".to_vec())]));
    }

    proptest! {
        #[test]
        fn decoder_never_panics_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
            let mut decoder = Decoder::new();
            for b in bytes {
                let _ = decoder.push(b);
            }
        }

        #[test]
        fn every_frame_buried_in_noise_is_recovered(
            chunks in proptest::collection::vec(
                (proptest::collection::vec(any::<u8>(), 0..64), any::<u8>(), proptest::collection::vec(any::<u8>(), 0..300)),
                1..12,
            ),
            tail in proptest::collection::vec(any::<u8>(), 0..64),
        ) {
            let mut stream = Vec::new();
            let mut sent = Vec::new();
            for (noise, source, payload) in &chunks {
                stream.extend(noise);
                stream.extend(encoded(*source, 0, payload));
                sent.push((*source, payload.clone()));
            }
            stream.extend(tail);
            let mut decoder = Decoder::new();
            let got: Vec<_> = frames_of(&mut decoder, &stream).into_iter().map(|(h, p)| (h.source, p)).collect();
            // Noise may itself hold a valid frame by chance; every sent frame must be there, in order.
            let mut it = got.iter();
            for frame in &sent {
                prop_assert!(it.any(|g| g == frame), "frame from {} lost", frame.0);
            }
        }
    }
}
