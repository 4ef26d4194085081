//! Format definitions (`F` messages): `name:type field;type field;...`.
//!
//! A field type is a basic type ([`BaseType`]) or the name of another format (a nested type),
//! optionally an array `type[N]`.

/// The basic field types of ULog.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum BaseType {
    /// `int8_t`
    I8,
    /// `uint8_t`
    U8,
    /// `int16_t`
    I16,
    /// `uint16_t`
    U16,
    /// `int32_t`
    I32,
    /// `uint32_t`
    U32,
    /// `int64_t`
    I64,
    /// `uint64_t`
    U64,
    /// `float`
    F32,
    /// `double`
    F64,
    /// `bool` (one byte)
    Bool,
    /// `char` (one byte)
    Char,
}

impl BaseType {
    /// The type for its ULog name (`"uint16_t"`), or `None` for a nested type name.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "int8_t" => Self::I8,
            "uint8_t" => Self::U8,
            "int16_t" => Self::I16,
            "uint16_t" => Self::U16,
            "int32_t" => Self::I32,
            "uint32_t" => Self::U32,
            "int64_t" => Self::I64,
            "uint64_t" => Self::U64,
            "float" => Self::F32,
            "double" => Self::F64,
            "bool" => Self::Bool,
            "char" => Self::Char,
            _ => return None,
        })
    }

    /// The ULog name of the type.
    pub fn name(self) -> &'static str {
        match self {
            Self::I8 => "int8_t",
            Self::U8 => "uint8_t",
            Self::I16 => "int16_t",
            Self::U16 => "uint16_t",
            Self::I32 => "int32_t",
            Self::U32 => "uint32_t",
            Self::I64 => "int64_t",
            Self::U64 => "uint64_t",
            Self::F32 => "float",
            Self::F64 => "double",
            Self::Bool => "bool",
            Self::Char => "char",
        }
    }

    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 | Self::Bool | Self::Char => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }
}

/// One field of a format definition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FieldDef<'a> {
    /// The type name without the array suffix: a basic type or a nested format's name.
    pub type_name: &'a str,
    /// Array length; 0 for a scalar (as pyulog reads `type[0]` too).
    pub array_len: u16,
    /// The field name.
    pub name: &'a str,
}

impl FieldDef<'_> {
    /// The basic type, or `None` for a nested type.
    pub fn base_type(&self) -> Option<BaseType> {
        BaseType::from_name(self.type_name)
    }

    /// Whether the field is padding (`_padding0`), which carries no data.
    pub fn is_padding(&self) -> bool {
        self.name.starts_with("_padding")
    }
}

/// A parsed format definition: its name and the text of its fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct FormatDef<'a> {
    /// The format (message) name.
    pub name: &'a str,
    fields: &'a str,
}

/// Why a format definition does not parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FormatError {
    /// No `:` between name and fields.
    MissingColon,
    /// The format name is empty.
    EmptyName,
    /// A field is not `type name`.
    BadField,
    /// An array suffix is not `[N]` with `N <= 65535`.
    BadArrayLen,
}

impl FormatError {
    /// A short description for error messages.
    pub fn reason(self) -> &'static str {
        match self {
            Self::MissingColon => "format definition has no ':'",
            Self::EmptyName => "format name is empty",
            Self::BadField => "format field is not 'type name'",
            Self::BadArrayLen => "format field array length is not [N] with N <= 65535",
        }
    }
}

impl<'a> FormatDef<'a> {
    /// Parses and checks a whole definition (`name:type field;...`).
    pub fn parse(definition: &'a str) -> Result<Self, FormatError> {
        let (name, fields) = definition.split_once(':').ok_or(FormatError::MissingColon)?;
        if name.is_empty() {
            return Err(FormatError::EmptyName);
        }
        let def = Self { name, fields };
        for field in def.fields() {
            field?;
        }
        Ok(def)
    }

    /// A definition whose fields `fields` already passed [`FormatDef::parse`] (the whole-file
    /// reader keeps only that text).
    #[cfg(feature = "std")]
    pub(crate) fn checked(name: &'a str, fields: &'a str) -> Self {
        Self { name, fields }
    }

    /// The text of the fields (`type field;...`), as defined.
    pub fn fields_text(&self) -> &'a str {
        self.fields
    }

    /// The fields in order. Every item is `Ok` after a successful [`FormatDef::parse`].
    pub fn fields(self) -> impl Iterator<Item = Result<FieldDef<'a>, FormatError>> + 'a {
        self.fields.split(';').filter(|f| !f.is_empty()).map(parse_field)
    }
}

fn parse_field(text: &str) -> Result<FieldDef<'_>, FormatError> {
    let (type_text, name) = text.split_once(' ').ok_or(FormatError::BadField)?;
    if type_text.is_empty() || name.is_empty() || name.contains(' ') {
        return Err(FormatError::BadField);
    }
    let (type_name, array_len) = match type_text.split_once('[') {
        None => (type_text, 0),
        Some((base, rest)) => {
            let digits = rest.strip_suffix(']').ok_or(FormatError::BadArrayLen)?;
            let len = digits.parse::<u16>().map_err(|_| FormatError::BadArrayLen)?;
            (base, len)
        }
    };
    if type_name.is_empty() {
        return Err(FormatError::BadField);
    }
    Ok(FieldDef {
        type_name,
        array_len,
        name,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_scalars_arrays_and_nested_fields() {
        let def = FormatDef::parse("esc_status:uint64_t timestamp;float[4] rpm;esc_report[8] esc;").unwrap();
        assert_eq!(def.name, "esc_status");
        let fields: heapless::Vec<FieldDef<'_>, 4> = def.fields().map(Result::unwrap).collect();
        assert_eq!(
            fields[0],
            FieldDef {
                type_name: "uint64_t",
                array_len: 0,
                name: "timestamp"
            }
        );
        assert_eq!(fields[1].array_len, 4);
        assert_eq!(fields[1].base_type(), Some(BaseType::F32));
        assert_eq!(fields[2].type_name, "esc_report");
        assert_eq!(fields[2].base_type(), None);
        assert_eq!(fields.len(), 3);
    }

    #[test]
    fn rejects_definitions_without_colon_or_with_bad_fields() {
        assert_eq!(FormatDef::parse("abc"), Err(FormatError::MissingColon));
        assert_eq!(FormatDef::parse(":float x;"), Err(FormatError::EmptyName));
        assert_eq!(FormatDef::parse("a:float;"), Err(FormatError::BadField));
        assert_eq!(FormatDef::parse("a:float[x] y;"), Err(FormatError::BadArrayLen));
        assert_eq!(FormatDef::parse("a:float[70000] y;"), Err(FormatError::BadArrayLen));
        assert_eq!(FormatDef::parse("a:float[3 y;"), Err(FormatError::BadArrayLen));
    }

    #[test]
    fn base_type_names_round_trip() {
        for t in [
            BaseType::I8,
            BaseType::U8,
            BaseType::I16,
            BaseType::U16,
            BaseType::I32,
            BaseType::U32,
            BaseType::I64,
            BaseType::U64,
            BaseType::F32,
            BaseType::F64,
            BaseType::Bool,
            BaseType::Char,
        ] {
            assert_eq!(BaseType::from_name(t.name()), Some(t));
        }
    }
}
