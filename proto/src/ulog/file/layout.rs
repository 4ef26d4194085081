//! Flattening a format (with nested types and arrays) into a table of packed fields, named as
//! pyulog names them (`esc[0].esc_rpm`, `q[3]`).

use std::collections::BTreeMap;
use std::string::String;
use std::vec::Vec;

use super::Format;
use crate::ulog::format::BaseType;

/// One flattened field: a basic value at a byte offset in the data record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// pyulog's name: nested names joined by `.`, array elements as `[i]`.
    pub name: String,
    /// The value type.
    pub ty: BaseType,
    /// Byte offset in the record (after the msg_id).
    pub offset: usize,
}

/// The flattened fields of a format and the record size they make.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// Fields in record order; trailing `_padding` fields are dropped, as pyulog does.
    pub fields: Vec<Field>,
    /// Bytes a data record of this layout has.
    pub size: usize,
    /// Offset of the `uint64_t timestamp` field, if there is one at the top level.
    pub timestamp_offset: Option<usize>,
}

/// More field visits than this cannot make a record of at most 65535 bytes worth reading.
const MAX_VISITS: usize = 1 << 20;
/// Nesting deeper than this is taken for a cycle in the definitions.
const MAX_DEPTH: usize = 32;

/// Why a layout cannot be built.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LayoutError {
    /// A format names a type that is neither basic nor defined.
    UnknownType(String),
    /// Nesting deeper than 32 levels (a cycle).
    TooDeep,
    /// The record would exceed the 65535-byte message size.
    TooLarge,
}

impl LayoutError {
    /// A short description.
    pub fn describe(&self) -> String {
        match self {
            Self::UnknownType(t) => std::format!("unknown type '{t}'"),
            Self::TooDeep => String::from("nested types deeper than 32 levels (a cycle?)"),
            Self::TooLarge => String::from("record larger than 65535 bytes"),
        }
    }
}

impl Layout {
    /// Flattens the format `name`.
    pub fn build(name: &str, formats: &BTreeMap<String, Format>) -> Result<Self, LayoutError> {
        let mut layout = Self {
            fields: Vec::new(),
            size: 0,
            timestamp_offset: None,
        };
        let mut prefix = String::new();
        let mut budget = MAX_VISITS;
        layout.flatten(name, &mut prefix, formats, 0, &mut budget)?;
        while layout.fields.last().is_some_and(|f| f.name.starts_with("_padding")) {
            layout.fields.pop();
        }
        layout.size = layout.fields.last().map_or(0, |f| f.offset + f.ty.size());
        layout.timestamp_offset = layout
            .fields
            .iter()
            .find(|f| f.name == "timestamp" && f.ty == BaseType::U64)
            .map(|f| f.offset);
        Ok(layout)
    }

    fn flatten(
        &mut self,
        type_name: &str,
        prefix: &mut String,
        formats: &BTreeMap<String, Format>,
        depth: usize,
        budget: &mut usize,
    ) -> Result<(), LayoutError> {
        if depth > MAX_DEPTH {
            return Err(LayoutError::TooDeep);
        }
        let format = formats
            .get(type_name)
            .ok_or_else(|| LayoutError::UnknownType(type_name.into()))?;
        for field in format.fields() {
            let base = field.base_type();
            let count = usize::from(field.array_len.max(1));
            for i in 0..count {
                // Arrays of empty nested types add no bytes but could take forever.
                *budget = budget.checked_sub(1).ok_or(LayoutError::TooLarge)?;
                let len_before = prefix.len();
                prefix.push_str(field.name);
                if field.array_len > 0 {
                    prefix.push('[');
                    prefix.push_str(itoa(i, &mut [0u8; 8]));
                    prefix.push(']');
                }
                match base {
                    Some(ty) => {
                        if self.size + ty.size() > usize::from(u16::MAX) {
                            return Err(LayoutError::TooLarge);
                        }
                        self.fields.push(Field {
                            name: prefix.clone(),
                            ty,
                            offset: self.size,
                        });
                        self.size += ty.size();
                    }
                    None => {
                        prefix.push('.');
                        self.flatten(field.type_name, prefix, formats, depth + 1, budget)?;
                    }
                }
                prefix.truncate(len_before);
            }
        }
        Ok(())
    }
}

/// Decimal text of `n` (< 10^8, array indices are below 65536) without allocating.
fn itoa(mut n: usize, buf: &mut [u8; 8]) -> &str {
    let mut at = buf.len();
    loop {
        at -= 1;
        buf[at] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 || at == 0 {
            break;
        }
    }
    core::str::from_utf8(&buf[at..]).unwrap_or("?")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ulog::format::FormatDef;

    fn formats(defs: &[&str]) -> BTreeMap<String, Format> {
        defs.iter()
            .map(|d| {
                let f = Format::from_def(&FormatDef::parse(d).unwrap());
                (f.name.clone(), f)
            })
            .collect()
    }

    #[test]
    fn nested_arrays_flatten_with_pyulog_names_and_offsets() {
        let f = formats(&[
            "esc_report:int32_t esc_rpm;uint8_t esc_state;uint8_t[3] _padding0;",
            "esc_status:uint64_t timestamp;uint16_t count;uint8_t[2] _padding0;esc_report[2] esc;uint8_t[4] _padding1;",
        ]);
        let l = Layout::build("esc_status", &f).unwrap();
        let names: Vec<&str> = l.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "timestamp",
                "count",
                "_padding0[0]",
                "_padding0[1]",
                "esc[0].esc_rpm",
                "esc[0].esc_state",
                "esc[0]._padding0[0]",
                "esc[0]._padding0[1]",
                "esc[0]._padding0[2]",
                "esc[1].esc_rpm",
                "esc[1].esc_state",
                "esc[1]._padding0[0]",
                "esc[1]._padding0[1]",
                "esc[1]._padding0[2]",
            ]
        );
        assert_eq!(l.fields[9].offset, 20);
        assert_eq!(l.size, 28, "trailing padding is not part of the record");
        assert_eq!(l.timestamp_offset, Some(0));
    }

    #[test]
    fn cycles_and_unknown_types_are_errors() {
        let f = formats(&["a:uint64_t timestamp;b x;", "b:a y;"]);
        assert_eq!(Layout::build("a", &f), Err(LayoutError::TooDeep));
        let f = formats(&["a:uint64_t timestamp;nope x;"]);
        assert_eq!(Layout::build("a", &f), Err(LayoutError::UnknownType("nope".into())));
        let f = formats(&["a:double[9000] x;"]);
        assert_eq!(Layout::build("a", &f), Err(LayoutError::TooLarge));
        let f = formats(&["a:b[65535] x;", "b:c[65535] y;", "c:"]);
        assert_eq!(Layout::build("a", &f), Err(LayoutError::TooLarge));
    }

    #[test]
    fn itoa_writes_decimal() {
        assert_eq!(itoa(0, &mut [0; 8]), "0");
        assert_eq!(itoa(65535, &mut [0; 8]), "65535");
    }
}
