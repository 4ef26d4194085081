//! The byte encodings of messages, written once per field type.
//!
//! Two layouts share one mechanism:
//! - [`Layout::Cdr`]: XCDR1 little-endian as PX4's uXRCE-DDS bridge writes it: fields in declaration
//!   order, each primitive aligned to its own size from the start of the payload, fixed arrays without
//!   a length prefix.
//! - [`Layout::Packed`]: ULog data records: the same order with no padding.
//!
//! Generated code (see `build.rs`) only lists the fields; everything else lives here.

use core::fmt;

/// How fields are laid out in bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Layout {
    /// XCDR1 little-endian, primitives aligned to their size.
    Cdr,
    /// Little-endian with no padding (ULog).
    Packed,
}

/// The CDR encapsulation header for little-endian plain CDR, as DDS and ROS 2 put in front of a payload.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// What went wrong while encoding or decoding, and where.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct WireError {
    pub kind: WireErrorKind,
    /// The message type, e.g. `VehicleOdometry` (empty when not known).
    pub type_name: &'static str,
    /// The field being read or written (empty when not known).
    pub field: &'static str,
    /// Byte offset in the buffer where the problem is.
    pub offset: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum WireErrorKind {
    /// The output buffer is too small.
    BufferFull,
    /// The input ends inside a field.
    Truncated,
    /// The input is longer than the message.
    TrailingBytes,
    /// The encapsulation header is not little-endian plain CDR.
    BadEncapsulation,
    /// No message type of that name.
    UnknownType,
}

impl WireError {
    const fn at(kind: WireErrorKind, offset: usize) -> Self {
        Self {
            kind,
            type_name: "",
            field: "",
            offset,
        }
    }

    pub(crate) const fn unknown_type() -> Self {
        Self::at(WireErrorKind::UnknownType, 0)
    }
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.kind {
            WireErrorKind::BufferFull => "output buffer full",
            WireErrorKind::Truncated => "input ends inside the field",
            WireErrorKind::TrailingBytes => "bytes left over after the last field",
            WireErrorKind::BadEncapsulation => "encapsulation header is not CDR little-endian (00 01 00 00)",
            WireErrorKind::UnknownType => "unknown message type",
        };
        match (self.type_name.is_empty(), self.field.is_empty()) {
            (false, false) => write!(f, "{}.{} at byte {}: {what}", self.type_name, self.field, self.offset),
            (false, true) => write!(f, "{} at byte {}: {what}", self.type_name, self.offset),
            _ => write!(f, "at byte {}: {what}", self.offset),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for WireError {}

/// Writes fields into a caller-owned buffer.
pub struct Encoder<'a> {
    buf: &'a mut [u8],
    pos: usize,
    layout: Layout,
}

impl<'a> Encoder<'a> {
    pub fn new(buf: &'a mut [u8], layout: Layout) -> Self {
        Self { buf, pos: 0, layout }
    }

    /// Bytes written so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    fn put<const N: usize>(&mut self, bytes: [u8; N]) -> Result<(), WireError> {
        let start = match self.layout {
            Layout::Cdr => self.pos.next_multiple_of(N),
            Layout::Packed => self.pos,
        };
        let end = start + N;
        let out = self
            .buf
            .get_mut(self.pos..end)
            .ok_or(WireError::at(WireErrorKind::BufferFull, self.pos))?;
        // Padding bytes are zero, as ucdr leaves them in a zeroed buffer.
        let (pad, value) = out.split_at_mut(start - self.pos);
        pad.fill(0);
        value.copy_from_slice(&bytes);
        self.pos = end;
        Ok(())
    }

    /// Writes one field, naming it in any error.
    pub fn field<T: Wire>(&mut self, type_name: &'static str, field: &'static str, value: &T) -> Result<(), WireError> {
        value.encode(self).map_err(|e| WireError { type_name, field, ..e })
    }
}

/// Reads fields from a borrowed buffer.
pub struct Decoder<'a> {
    buf: &'a [u8],
    pos: usize,
    layout: Layout,
}

impl<'a> Decoder<'a> {
    pub fn new(buf: &'a [u8], layout: Layout) -> Self {
        Self { buf, pos: 0, layout }
    }

    /// Bytes consumed so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        let start = match self.layout {
            Layout::Cdr => self.pos.next_multiple_of(N),
            Layout::Packed => self.pos,
        };
        let bytes = self
            .buf
            .get(start..start + N)
            .ok_or(WireError::at(WireErrorKind::Truncated, self.pos))?;
        self.pos = start + N;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        Ok(out)
    }

    /// Reads one field, naming it in any error.
    pub fn field<T: Wire>(&mut self, type_name: &'static str, field: &'static str) -> Result<T, WireError> {
        T::decode(self).map_err(|e| WireError { type_name, field, ..e })
    }
}

/// A field type with a byte encoding: the primitives of the `.msg` syntax and fixed arrays of them.
pub trait Wire: Sized {
    fn encode(&self, e: &mut Encoder<'_>) -> Result<(), WireError>;
    fn decode(d: &mut Decoder<'_>) -> Result<Self, WireError>;
}

macro_rules! wire_number {
    ($($t:ty),*) => {$(
        impl Wire for $t {
            fn encode(&self, e: &mut Encoder<'_>) -> Result<(), WireError> {
                e.put(self.to_le_bytes())
            }
            fn decode(d: &mut Decoder<'_>) -> Result<Self, WireError> {
                d.take().map(<$t>::from_le_bytes)
            }
        }
    )*};
}
wire_number!(u8, i8, u16, i16, u32, i32, u64, i64, f32, f64);

impl Wire for bool {
    fn encode(&self, e: &mut Encoder<'_>) -> Result<(), WireError> {
        e.put([u8::from(*self)])
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self, WireError> {
        // CDR writes 0 or 1; any other byte is read as true, as C++ and pyulog do.
        d.take::<1>().map(|[b]| b != 0)
    }
}

impl<T: Wire + Copy + Default, const N: usize> Wire for [T; N] {
    fn encode(&self, e: &mut Encoder<'_>) -> Result<(), WireError> {
        self.iter().try_for_each(|x| x.encode(e))
    }
    fn decode(d: &mut Decoder<'_>) -> Result<Self, WireError> {
        let mut out = [T::default(); N];
        for x in out.iter_mut() {
            *x = T::decode(d)?;
        }
        Ok(out)
    }
}

/// A message defined in `msg/*.msg`. Implemented by generated code.
pub trait Message: Sized + Copy + Default {
    /// The `.msg` file's name, e.g. `VehicleOdometry`.
    const TYPE_NAME: &'static str;
    /// The uORB topics that carry this type; the first is the default (`vehicle_odometry`).
    const TOPICS: &'static [&'static str];
    /// The ULog format body: `uint64_t timestamp;float[3] position;...`.
    const ULOG_FIELDS: &'static str;
    /// The ULog format definition per topic, in the order of `TOPICS`: `vehicle_odometry:uint64_t ...`.
    const ULOG_FORMATS: &'static [&'static str];
    /// Bytes of the XCDR1 payload.
    const CDR_SIZE: usize;
    /// Bytes of the packed ULog record.
    const PACKED_SIZE: usize;

    fn encode_fields(&self, e: &mut Encoder<'_>) -> Result<(), WireError>;
    fn decode_fields(d: &mut Decoder<'_>) -> Result<Self, WireError>;

    /// The default topic name.
    fn topic() -> &'static str {
        Self::TOPICS[0]
    }

    /// Writes the XCDR1 payload as PX4's uXRCE-DDS bridge does; returns its length.
    fn encode_cdr(&self, buf: &mut [u8]) -> Result<usize, WireError> {
        encode_with(self, buf, Layout::Cdr)
    }

    /// Reads an XCDR1 payload that holds exactly this message.
    fn decode_cdr(buf: &[u8]) -> Result<Self, WireError> {
        decode_with(buf, Layout::Cdr)
    }

    /// Writes the payload behind a CDR little-endian encapsulation header, as DDS, ROS 2 and
    /// Zenoh-carried ROS messages expect; returns the total length.
    fn encode_cdr_encapsulated(&self, buf: &mut [u8]) -> Result<usize, WireError> {
        let (header, body) = buf.split_at_mut_checked(CDR_LE_HEADER.len()).ok_or(WireError {
            type_name: Self::TYPE_NAME,
            ..WireError::at(WireErrorKind::BufferFull, 0)
        })?;
        header.copy_from_slice(&CDR_LE_HEADER);
        encode_with(self, body, Layout::Cdr)
            .map(|n| n + CDR_LE_HEADER.len())
            .map_err(|e| WireError {
                offset: e.offset + CDR_LE_HEADER.len(),
                ..e
            })
    }

    /// Reads a payload behind a CDR little-endian encapsulation header.
    ///
    /// Up to three bytes of trailing alignment padding are accepted, as DDS writers add them.
    fn decode_cdr_encapsulated(buf: &[u8]) -> Result<Self, WireError> {
        let bad = WireError {
            type_name: Self::TYPE_NAME,
            ..WireError::at(WireErrorKind::BadEncapsulation, 0)
        };
        let (header, body) = buf.split_at_checked(CDR_LE_HEADER.len()).ok_or(bad)?;
        if header[..2] != CDR_LE_HEADER[..2] {
            return Err(bad);
        }
        let mut d = Decoder::new(body, Layout::Cdr);
        let message = Self::decode_fields(&mut d).map_err(|e| WireError {
            offset: e.offset + 4,
            ..e
        })?;
        if body.len() > d.position().next_multiple_of(4) {
            return Err(WireError {
                type_name: Self::TYPE_NAME,
                ..WireError::at(WireErrorKind::TrailingBytes, d.position() + 4)
            });
        }
        Ok(message)
    }

    /// Writes the packed ULog data record (without the ULog message header); returns its length.
    fn encode_ulog(&self, buf: &mut [u8]) -> Result<usize, WireError> {
        encode_with(self, buf, Layout::Packed)
    }

    /// Reads a packed ULog data record that holds exactly this message.
    fn decode_ulog(buf: &[u8]) -> Result<Self, WireError> {
        decode_with(buf, Layout::Packed)
    }
}

fn encode_with<M: Message>(message: &M, buf: &mut [u8], layout: Layout) -> Result<usize, WireError> {
    let mut e = Encoder::new(buf, layout);
    message.encode_fields(&mut e)?;
    Ok(e.position())
}

fn decode_with<M: Message>(buf: &[u8], layout: Layout) -> Result<M, WireError> {
    let mut d = Decoder::new(buf, layout);
    let message = M::decode_fields(&mut d)?;
    if d.position() != buf.len() {
        return Err(WireError {
            type_name: M::TYPE_NAME,
            ..WireError::at(WireErrorKind::TrailingBytes, d.position())
        });
    }
    Ok(message)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{AnyMessage, FlightPhase, MAX_CDR_SIZE, MAX_PACKED_SIZE, VehicleOdometry};
    use proptest::prelude::*;

    #[test]
    fn vehicle_odometry_cdr_layout_matches_px4_bridge_padding() {
        // By hand: u64 u64 u8 | pad 3 | f32[3] f32[4] | u8 | pad 3 | f32[3] x5 | u8 i8 = 114 bytes,
        // the ucdr_topic_size_vehicle_odometry() of PX4's generated bridge code.
        assert_eq!(VehicleOdometry::CDR_SIZE, 114);
        assert_eq!(VehicleOdometry::PACKED_SIZE, 8 + 8 + 1 + 12 + 16 + 1 + 12 * 5 + 2);
        let odometry = VehicleOdometry {
            timestamp: 0x0102_0304_0506_0708,
            pose_frame: VehicleOdometry::POSE_FRAME_NED,
            position: [1.0, 2.0, -3.0],
            quality: -1,
            ..Default::default()
        };
        let mut buf = [0xAAu8; 200];
        let len = odometry.encode_cdr(&mut buf).unwrap();
        assert_eq!(len, 114);
        assert_eq!(&buf[..8], &0x0102_0304_0506_0708u64.to_le_bytes());
        assert_eq!(buf[16], 1);
        assert_eq!(&buf[17..20], &[0, 0, 0], "padding is zeroed");
        assert_eq!(&buf[20..24], &1.0f32.to_le_bytes());
        assert_eq!(&buf[28..32], &(-3.0f32).to_le_bytes());
        assert_eq!(buf[113], 0xFF);
        assert_eq!(VehicleOdometry::decode_cdr(&buf[..len]).unwrap(), odometry);
    }

    #[test]
    fn short_buffer_error_names_type_field_and_offset() {
        let mut buf = [0u8; 18];
        let err = VehicleOdometry::default().encode_cdr(&mut buf).unwrap_err();
        assert_eq!(err.kind, WireErrorKind::BufferFull);
        assert_eq!(
            (err.type_name, err.field, err.offset),
            ("VehicleOdometry", "position", 17)
        );
        use std::string::ToString;
        assert_eq!(
            err.to_string(),
            "VehicleOdometry.position at byte 17: output buffer full"
        );
    }

    #[test]
    fn truncated_and_overlong_input_are_refused() {
        let mut buf = [0u8; 64];
        let len = FlightPhase::default().encode_cdr(&mut buf).unwrap();
        let err = FlightPhase::decode_cdr(&buf[..len - 1]).unwrap_err();
        assert_eq!((err.kind, err.field), (WireErrorKind::Truncated, "reason"));
        let err = FlightPhase::decode_cdr(&buf[..len + 1]).unwrap_err();
        assert_eq!((err.kind, err.offset), (WireErrorKind::TrailingBytes, len));
        let err = FlightPhase::decode_cdr_encapsulated(&[0x01, 0x00, 0, 0]).unwrap_err();
        assert_eq!(err.kind, WireErrorKind::BadEncapsulation);
    }

    #[test]
    fn unknown_type_name_is_an_error() {
        assert_eq!(
            AnyMessage::decode_cdr("NoSuchMessage", &[]).unwrap_err().kind,
            WireErrorKind::UnknownType
        );
    }

    fn any_record() -> impl Strategy<Value = (&'static str, std::vec::Vec<u8>)> {
        proptest::sample::select(AnyMessage::TYPE_NAMES).prop_flat_map(|name| {
            let size = AnyMessage::packed_size(name).expect("a generated type name");
            (Just(name), proptest::collection::vec(any::<u8>(), size))
        })
    }

    proptest! {
        #[test]
        fn every_message_round_trips_through_cdr_and_ulog((name, record) in any_record()) {
            let message = AnyMessage::decode_ulog(name, &record).unwrap();
            prop_assert_eq!(message.type_name(), name);
            // Bools read any non-zero byte as true and write 1, so compare against the canonical record.
            let mut canonical = [0u8; MAX_PACKED_SIZE];
            let len = message.encode_ulog(&mut canonical).unwrap();
            prop_assert_eq!(len, record.len());
            let mut cdr = [0u8; MAX_CDR_SIZE];
            let n = message.encode_cdr(&mut cdr).unwrap();
            let back = AnyMessage::decode_cdr(name, &cdr[..n]).unwrap();
            // Bytes, not values, are compared: NaN payloads must survive bit for bit.
            let mut packed = [0u8; MAX_PACKED_SIZE];
            let m = back.encode_ulog(&mut packed).unwrap();
            prop_assert_eq!(&packed[..m], &canonical[..len]);
        }

        #[test]
        fn decoding_arbitrary_bytes_never_panics(
            name in proptest::sample::select(AnyMessage::TYPE_NAMES),
            bytes in proptest::collection::vec(any::<u8>(), 0..400),
        ) {
            let _ = AnyMessage::decode_cdr(name, &bytes);
            let _ = AnyMessage::decode_ulog(name, &bytes);
        }
    }
}
