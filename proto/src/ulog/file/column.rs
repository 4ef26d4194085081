//! Typed columns of one field over all records of a subscription.

use std::vec::Vec;

use crate::ulog::format::BaseType;

/// The values of one field, one per record, in the field's own type (`bool` and `char` as the
/// raw byte, as pyulog gives them).
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// `int8_t`
    I8(Vec<i8>),
    /// `uint8_t`
    U8(Vec<u8>),
    /// `int16_t`
    I16(Vec<i16>),
    /// `uint16_t`
    U16(Vec<u16>),
    /// `int32_t`
    I32(Vec<i32>),
    /// `uint32_t`
    U32(Vec<u32>),
    /// `int64_t`
    I64(Vec<i64>),
    /// `uint64_t`
    U64(Vec<u64>),
    /// `float`
    F32(Vec<f32>),
    /// `double`
    F64(Vec<f64>),
    /// `bool` (raw byte)
    Bool(Vec<u8>),
    /// `char` (raw byte, signed as pyulog's int8)
    Char(Vec<i8>),
}

macro_rules! each {
    ($self:expr, $v:ident => $e:expr) => {
        match $self {
            Column::I8($v) => $e,
            Column::U8($v) => $e,
            Column::I16($v) => $e,
            Column::U16($v) => $e,
            Column::I32($v) => $e,
            Column::U32($v) => $e,
            Column::I64($v) => $e,
            Column::U64($v) => $e,
            Column::F32($v) => $e,
            Column::F64($v) => $e,
            Column::Bool($v) => $e,
            Column::Char($v) => $e,
        }
    };
}

impl Column {
    /// Number of values.
    pub fn len(&self) -> usize {
        each!(self, v => v.len())
    }

    /// Whether there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The field type.
    pub fn base_type(&self) -> BaseType {
        match self {
            Self::I8(_) => BaseType::I8,
            Self::U8(_) => BaseType::U8,
            Self::I16(_) => BaseType::I16,
            Self::U16(_) => BaseType::U16,
            Self::I32(_) => BaseType::I32,
            Self::U32(_) => BaseType::U32,
            Self::I64(_) => BaseType::I64,
            Self::U64(_) => BaseType::U64,
            Self::F32(_) => BaseType::F32,
            Self::F64(_) => BaseType::F64,
            Self::Bool(_) => BaseType::Bool,
            Self::Char(_) => BaseType::Char,
        }
    }

    /// Value `i` as f64 (exact for all types but 64-bit integers above 2^53).
    // One cast for every element type, f64 included.
    #[allow(clippy::unnecessary_cast)]
    pub fn get_f64(&self, i: usize) -> Option<f64> {
        each!(self, v => v.get(i).map(|&x| x as f64))
    }

    /// All values as f64 (see [`Column::get_f64`]).
    #[allow(clippy::unnecessary_cast)]
    pub fn to_f64_vec(&self) -> Vec<f64> {
        each!(self, v => v.iter().map(|&x| x as f64).collect())
    }

    /// The field of type `ty` at `offset` in each record starting at `records[i]` in `bytes`.
    ///
    /// Every record lies whole in `bytes` and holds the field (the layout's invariant); a value
    /// outside `bytes` would read as 0 rather than panic.
    pub(crate) fn gather(ty: BaseType, bytes: &[u8], records: &[usize], offset: usize) -> Self {
        let at = |r: usize| r + offset;
        match ty {
            BaseType::I8 => Self::I8(collect(bytes, records, at, |[b]| b as i8)),
            BaseType::U8 => Self::U8(collect(bytes, records, at, |[b]| b)),
            BaseType::Bool => Self::Bool(collect(bytes, records, at, |[b]| b)),
            BaseType::Char => Self::Char(collect(bytes, records, at, |[b]| b as i8)),
            BaseType::I16 => Self::I16(collect(bytes, records, at, i16::from_le_bytes)),
            BaseType::U16 => Self::U16(collect(bytes, records, at, u16::from_le_bytes)),
            BaseType::I32 => Self::I32(collect(bytes, records, at, i32::from_le_bytes)),
            BaseType::U32 => Self::U32(collect(bytes, records, at, u32::from_le_bytes)),
            BaseType::F32 => Self::F32(collect(bytes, records, at, f32::from_le_bytes)),
            BaseType::I64 => Self::I64(collect(bytes, records, at, i64::from_le_bytes)),
            BaseType::U64 => Self::U64(collect(bytes, records, at, u64::from_le_bytes)),
            BaseType::F64 => Self::F64(collect(bytes, records, at, f64::from_le_bytes)),
        }
    }
}

#[inline(always)]
fn collect<T, const W: usize>(
    bytes: &[u8],
    records: &[usize],
    at: impl Fn(usize) -> usize,
    from: impl Fn([u8; W]) -> T,
) -> Vec<T> {
    records
        .iter()
        .map(|&r| {
            let start = at(r);
            let mut b = [0u8; W];
            if let Some(src) = bytes.get(start..start + W) {
                b.copy_from_slice(src);
            }
            from(b)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::vec;

    #[test]
    fn gathers_little_endian_fields_of_records_in_place() {
        // Two records of (u16, f32).
        let mut rec = Vec::new();
        for (a, b) in [(1u16, 0.5f32), (513, -2.0)] {
            rec.extend_from_slice(&a.to_le_bytes());
            rec.extend_from_slice(&b.to_le_bytes());
        }
        let records = [0, 6];
        let a = Column::gather(BaseType::U16, &rec, &records, 0);
        let c = Column::gather(BaseType::F32, &rec, &records, 2);
        assert_eq!(a, Column::U16(vec![1, 513]));
        assert_eq!(Column::gather(BaseType::U64, &rec, &[8], 0), Column::U64(vec![0]));
        assert_eq!(c, Column::F32(vec![0.5, -2.0]));
        assert_eq!(c.get_f64(1), Some(-2.0));
        assert_eq!(c.len(), 2);
    }
}
