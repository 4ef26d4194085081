//! MAVLink frames from a byte stream, and frames to bytes, with optional MAVLink 2 signing.
//!
//! The decoder is sans-I/O: feed it whatever a link delivered (partial frames, noise, several
//! frames at once) and take out the messages whose checksum (and, with a key, signature) holds.

use mavlink::dialects::common::MavMessage;
use mavlink::{
    MAVLinkV1MessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData,
};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const IFLAG_SIGNED: u8 = 0x01;
const IFLAG_SYSID32: u8 = 0x02;
const SIGNATURE_LEN: usize = 13;
/// More than this many undecoded bytes means the peer sends garbage; keep only the tail.
const MAX_BUFFERED: usize = 64 * 1024;

/// One received message and what its frame said about the sender.
#[derive(Debug, Clone)]
pub struct Received {
    pub system_id: u8,
    pub component_id: u8,
    pub signed: bool,
    pub message: MavMessage,
}

/// Why frames were dropped, for diagnostics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DropCounts {
    pub bad_crc: u64,
    pub unsigned: u64,
    pub bad_signature: u64,
    pub unknown_message: u64,
}

/// Splits a byte stream into checked MAVLink 1 and 2 frames.
pub struct FrameDecoder {
    buf: Vec<u8>,
    pub drops: DropCounts,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameDecoder {
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4096),
            drops: DropCounts::default(),
        }
    }

    /// Forgets a half-received frame (after a link reconnects).
    pub fn reset(&mut self) {
        self.buf.clear();
    }

    /// Appends `bytes` and decodes every complete frame into `out`. With `signing`, only frames
    /// with a valid signature pass (unsigned ones and MAVLink 1 are dropped, as PX4 does).
    pub fn push(&mut self, bytes: &[u8], signing: Option<&SigningData>, out: &mut Vec<Received>) {
        self.buf.extend_from_slice(bytes);
        if self.buf.len() > MAX_BUFFERED {
            let cut = self.buf.len() - MAX_BUFFERED;
            self.buf.drain(..cut);
        }
        let mut start = 0;
        while let Some(off) = self.buf[start..].iter().position(|b| *b == STX_V1 || *b == STX_V2) {
            start += off;
            match self.try_frame(start, signing) {
                Step::NeedMore => break,
                Step::Skip => start += 1,
                Step::Frame(len, received) => {
                    start += len;
                    if let Some(r) = received {
                        out.push(*r);
                    }
                }
            }
        }
        if start >= self.buf.len() || !self.buf[start..].contains(&STX_V1) && !self.buf[start..].contains(&STX_V2) {
            self.buf.clear();
        } else {
            self.buf.drain(..start);
        }
    }

    fn try_frame(&mut self, start: usize, signing: Option<&SigningData>) -> Step {
        let b = &self.buf[start..];
        if b.len() < 2 {
            return Step::NeedMore;
        }
        let payload_len = usize::from(b[1]);
        if b[0] == STX_V1 {
            let total = 6 + payload_len + 2;
            if b.len() < total {
                return Step::NeedMore;
            }
            let mut raw = MAVLinkV1MessageRaw::new();
            raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
            if !raw.has_valid_crc::<MavMessage>() {
                self.drops.bad_crc += 1;
                return Step::Skip;
            }
            if signing.is_some() {
                self.drops.unsigned += 1;
                return Step::Frame(total, None);
            }
            let parsed = MavMessage::parse(MavlinkVersion::V1, u32::from(raw.message_id()), raw.payload());
            return Step::Frame(total, self.received(parsed, raw.system_id(), raw.component_id(), false));
        }
        if b.len() < 3 {
            return Step::NeedMore;
        }
        let iflags = b[2];
        if iflags & !(IFLAG_SIGNED | IFLAG_SYSID32) != 0 {
            return Step::Skip;
        }
        let header = 10 + if iflags & IFLAG_SYSID32 != 0 { 3 } else { 0 };
        let signed = iflags & IFLAG_SIGNED != 0;
        let total = header + payload_len + 2 + if signed { SIGNATURE_LEN } else { 0 };
        if b.len() < total {
            return Step::NeedMore;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..total].copy_from_slice(&b[..total]);
        if !raw.has_valid_crc::<MavMessage>() {
            self.drops.bad_crc += 1;
            return Step::Skip;
        }
        if let Some(sign) = signing {
            if !signed {
                self.drops.unsigned += 1;
                return Step::Frame(total, None);
            }
            if !sign.verify_signature(&raw) {
                self.drops.bad_signature += 1;
                return Step::Frame(total, None);
            }
        }
        let Ok(system_id) = u8::try_from(raw.system_id()) else {
            return Step::Frame(total, None);
        };
        let parsed = MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload());
        Step::Frame(total, self.received(parsed, system_id, raw.component_id(), signed))
    }

    fn received<E>(
        &mut self,
        parsed: Result<MavMessage, E>,
        system_id: u8,
        component_id: u8,
        signed: bool,
    ) -> Option<Box<Received>> {
        match parsed {
            Ok(message) => Some(Box::new(Received {
                system_id,
                component_id,
                signed,
                message,
            })),
            Err(_) => {
                self.drops.unknown_message += 1;
                None
            }
        }
    }
}

enum Step {
    NeedMore,
    Skip,
    Frame(usize, Option<Box<Received>>),
}

/// Serialises messages as one MAVLink 2 component (sequence numbers, optional signing).
pub struct Encoder {
    system_id: u8,
    component_id: u8,
    sequence: u8,
}

impl Encoder {
    pub fn new(system_id: u8, component_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            sequence: 0,
        }
    }

    /// Appends the frame for `message` to `out`, signed when `signing` is given.
    pub fn push(&mut self, message: &MavMessage, signing: Option<&SigningData>, out: &mut Vec<u8>) {
        let header = MavHeader {
            system_id: u32::from(self.system_id),
            component_id: self.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match signing {
            Some(sign) => {
                raw.serialize_message_for_signing(header, message);
                sign.sign_message(&mut raw);
            }
            None => raw.serialize_message(header, message),
        }
        out.extend_from_slice(raw.raw_bytes());
    }
}

/// Signing state for a 32-byte secret key: sign everything sent, accept only signed frames.
pub fn signing_for_key(key: [u8; 32], link_id: u8) -> SigningData {
    SigningData::from_config(SigningConfig::new(key, link_id, true, false))
}

/// Parses a signing key given as 64 hex digits.
pub fn parse_signing_key(hex: &str) -> Result<[u8; 32], String> {
    let hex = hex.trim();
    if hex.len() != 64 {
        return Err(format!("signing key: expected 64 hex digits, got {}", hex.len()));
    }
    let mut key = [0u8; 32];
    for (i, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16)
            .map_err(|_| format!("signing key: bad hex digit at offset {}", 2 * i))?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    #[test]
    fn frames_split_across_pushes_and_noise_are_decoded() {
        let mut enc = Encoder::new(7, 1);
        let mut bytes = vec![0x00, 0xFD, 0x42];
        enc.push(&heartbeat(), None, &mut bytes);
        enc.push(&heartbeat(), None, &mut bytes);
        let mut dec = FrameDecoder::new();
        let mut out = Vec::new();
        for chunk in bytes.chunks(5) {
            dec.push(chunk, None, &mut out);
        }
        assert_eq!(out.len(), 2);
        assert_eq!((out[0].system_id, out[0].component_id, out[0].signed), (7, 1, false));
    }

    #[test]
    fn with_a_key_only_frames_signed_with_it_pass() {
        let key = [3u8; 32];
        let mut enc = Encoder::new(255, 190);
        let mut bytes = Vec::new();
        enc.push(&heartbeat(), None, &mut bytes);
        enc.push(&heartbeat(), Some(&signing_for_key([9u8; 32], 0)), &mut bytes);
        enc.push(&heartbeat(), Some(&signing_for_key(key, 0)), &mut bytes);
        let mut dec = FrameDecoder::new();
        let mut out = Vec::new();
        dec.push(&bytes, Some(&signing_for_key(key, 0)), &mut out);
        assert_eq!(out.len(), 1);
        assert!(out[0].signed);
        assert_eq!((dec.drops.unsigned, dec.drops.bad_signature), (1, 1));
    }

    #[test]
    fn signing_key_must_be_64_hex_digits() {
        assert!(parse_signing_key("00").is_err());
        assert!(parse_signing_key(&"zz".repeat(32)).unwrap_err().contains("offset 0"));
        assert_eq!(parse_signing_key(&"0a".repeat(32)).unwrap(), [10u8; 32]);
    }
}
