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
    pub fn get_f64(&self, i: usize) -> Option<f64> {
        each!(self, v => v.get(i).map(|&x| AsF64::as_f64(x)))
    }

    /// All values as f64 (see [`Column::get_f64`]).
    pub fn to_f64_vec(&self) -> Vec<f64> {
        each!(self, v => v.iter().map(|&x| AsF64::as_f64(x)).collect())
    }

    /// The field of type `ty` at `offset` in each record starting at `records[i]` in `bytes`.
    ///
    /// A record that does not hold the field whole inside `bytes` reads as 0 rather than panic.
    /// (The reader gathers all columns at once with [`gather_columns`].)
    #[cfg(test)]
    fn gather(ty: BaseType, bytes: &[u8], records: &[usize], offset: usize) -> Self {
        let mut columns = gather_columns(&[(ty, offset)], offset + ty.size(), bytes, records);
        columns.pop().unwrap_or_else(|| Self::empty(ty, 0))
    }

    /// An empty column of type `ty` with room for `capacity` values.
    fn empty(ty: BaseType, capacity: usize) -> Self {
        match ty {
            BaseType::I8 => Self::I8(Vec::with_capacity(capacity)),
            BaseType::U8 => Self::U8(Vec::with_capacity(capacity)),
            BaseType::Bool => Self::Bool(Vec::with_capacity(capacity)),
            BaseType::Char => Self::Char(Vec::with_capacity(capacity)),
            BaseType::I16 => Self::I16(Vec::with_capacity(capacity)),
            BaseType::U16 => Self::U16(Vec::with_capacity(capacity)),
            BaseType::I32 => Self::I32(Vec::with_capacity(capacity)),
            BaseType::U32 => Self::U32(Vec::with_capacity(capacity)),
            BaseType::F32 => Self::F32(Vec::with_capacity(capacity)),
            BaseType::I64 => Self::I64(Vec::with_capacity(capacity)),
            BaseType::U64 => Self::U64(Vec::with_capacity(capacity)),
            BaseType::F64 => Self::F64(Vec::with_capacity(capacity)),
        }
    }

    /// Appends the field at `offset` of each of the `n` records of `size` bytes packed in `rows`.
    fn extend_from_rows(&mut self, rows: &[u8], n: usize, size: usize, offset: usize) {
        match self {
            Self::I8(v) | Self::Char(v) => extend(v, rows, n, size, offset, |[b]| b as i8),
            Self::U8(v) | Self::Bool(v) => extend(v, rows, n, size, offset, |[b]| b),
            Self::I16(v) => extend(v, rows, n, size, offset, i16::from_le_bytes),
            Self::U16(v) => extend(v, rows, n, size, offset, u16::from_le_bytes),
            Self::I32(v) => extend(v, rows, n, size, offset, i32::from_le_bytes),
            Self::U32(v) => extend(v, rows, n, size, offset, u32::from_le_bytes),
            Self::F32(v) => extend(v, rows, n, size, offset, f32::from_le_bytes),
            Self::I64(v) => extend(v, rows, n, size, offset, i64::from_le_bytes),
            Self::U64(v) => extend(v, rows, n, size, offset, u64::from_le_bytes),
            Self::F64(v) => extend(v, rows, n, size, offset, f64::from_le_bytes),
        }
    }
}

/// Lossless widening to f64 where the type allows it; one name for every element type, so the
/// `each!` arms need no cast (an `f64 as f64` would be one).
trait AsF64: Copy {
    fn as_f64(self) -> f64;
}

macro_rules! as_f64_from {
    ($($t:ty),*) => {$(impl AsF64 for $t {
        fn as_f64(self) -> f64 {
            f64::from(self)
        }
    })*};
}
as_f64_from!(i8, u8, i16, u16, i32, u32, f32, f64);

macro_rules! as_f64_cast {
    ($($t:ty),*) => {$(impl AsF64 for $t {
        // 64-bit integers above 2^53 round, as documented on `Column::get_f64`.
        fn as_f64(self) -> f64 {
            self as f64
        }
    })*};
}
as_f64_cast!(i64, u64);

/// Records decoded per block: the block is copied together first, so every column pass over it
/// reads from L1 cache with a fixed stride instead of chasing offsets through the whole file.
const BLOCK_BYTES: usize = 16 * 1024;

/// The columns of `fields` (type, offset) over the `size`-byte records starting at `records[i]`
/// in `bytes`. Every field lies inside the record (the layout's invariant); a record that does
/// not lie whole inside `bytes` reads as zeros rather than panic.
pub(crate) fn gather_columns(
    fields: &[(BaseType, usize)],
    size: usize,
    bytes: &[u8],
    records: &[usize],
) -> Vec<Column> {
    let mut columns: Vec<Column> = fields.iter().map(|&(ty, _)| Column::empty(ty, records.len())).collect();
    if size == 0 {
        return columns;
    }
    let rows_per_block = (BLOCK_BYTES / size).max(1);
    let mut block = std::vec![0u8; rows_per_block.min(records.len()) * size];
    for chunk in records.chunks(rows_per_block) {
        let rows = &mut block[..chunk.len() * size];
        for (row, &r) in rows.chunks_exact_mut(size).zip(chunk) {
            match bytes.get(r..r.saturating_add(size)) {
                Some(record) => row.copy_from_slice(record),
                None => row.fill(0),
            }
        }
        for (column, &(_, offset)) in columns.iter_mut().zip(fields) {
            column.extend_from_rows(rows, chunk.len(), size, offset);
        }
    }
    columns
}

#[inline(always)]
fn extend<T: Copy + Default, const W: usize>(
    out: &mut Vec<T>,
    rows: &[u8],
    n: usize,
    size: usize,
    offset: usize,
    from: impl Fn([u8; W]) -> T,
) {
    let start = out.len();
    // Sized first, then filled: the loop below writes without a capacity check per value.
    out.resize(start + n, T::default());
    // Checked once here, so the per-record check below folds away (each record is `size` long).
    let Some(end) = offset.checked_add(W).filter(|&end| end <= size) else {
        return;
    };
    for (value, record) in out[start..].iter_mut().zip(rows.chunks_exact(size)) {
        if let Some(src) = record.get(offset..end) {
            let mut b = [0u8; W];
            b.copy_from_slice(src);
            *value = from(b);
        }
    }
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
