//! Generates the Rust message types from `msg/*.msg` (PX4's message syntax) into `OUT_DIR`.
//!
//! Each `.msg` file is the single definition of one message. This script emits, per message, a
//! plain struct, its constants, and an implementation of `wire::Message` that lists the fields in
//! declaration order; the encodings themselves (XCDR1, ULog) are written once, per field type, in
//! `src/wire.rs`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

/// A primitive type of the `.msg` syntax, with its Rust, ULog and byte-size spellings.
#[derive(Clone, Copy)]
struct Primitive {
    msg: &'static str,
    rust: &'static str,
    ulog: &'static str,
    size: usize,
    zero: &'static str,
}

const PRIMITIVES: &[Primitive] = &[
    Primitive {
        msg: "bool",
        rust: "bool",
        ulog: "bool",
        size: 1,
        zero: "false",
    },
    Primitive {
        msg: "char",
        rust: "u8",
        ulog: "char",
        size: 1,
        zero: "0",
    },
    Primitive {
        msg: "byte",
        rust: "u8",
        ulog: "uint8_t",
        size: 1,
        zero: "0",
    },
    Primitive {
        msg: "uint8",
        rust: "u8",
        ulog: "uint8_t",
        size: 1,
        zero: "0",
    },
    Primitive {
        msg: "int8",
        rust: "i8",
        ulog: "int8_t",
        size: 1,
        zero: "0",
    },
    Primitive {
        msg: "uint16",
        rust: "u16",
        ulog: "uint16_t",
        size: 2,
        zero: "0",
    },
    Primitive {
        msg: "int16",
        rust: "i16",
        ulog: "int16_t",
        size: 2,
        zero: "0",
    },
    Primitive {
        msg: "uint32",
        rust: "u32",
        ulog: "uint32_t",
        size: 4,
        zero: "0",
    },
    Primitive {
        msg: "int32",
        rust: "i32",
        ulog: "int32_t",
        size: 4,
        zero: "0",
    },
    Primitive {
        msg: "uint64",
        rust: "u64",
        ulog: "uint64_t",
        size: 8,
        zero: "0",
    },
    Primitive {
        msg: "int64",
        rust: "i64",
        ulog: "int64_t",
        size: 8,
        zero: "0",
    },
    Primitive {
        msg: "float32",
        rust: "f32",
        ulog: "float",
        size: 4,
        zero: "0.0",
    },
    Primitive {
        msg: "float64",
        rust: "f64",
        ulog: "double",
        size: 8,
        zero: "0.0",
    },
];

struct Field {
    name: String,
    ty: Primitive,
    array_len: Option<usize>,
}

struct Constant {
    name: String,
    ty: Primitive,
    value: String,
}

struct MessageSpec {
    type_name: String,
    topics: Vec<String>,
    doc: Vec<String>,
    fields: Vec<Field>,
    constants: Vec<Constant>,
}

fn main() {
    let msg_dir =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR")).join("msg");
    println!("cargo:rerun-if-changed={}", msg_dir.display());

    let mut paths: Vec<PathBuf> = fs::read_dir(&msg_dir)
        .unwrap_or_else(|e| panic!("{}: {e}", msg_dir.display()))
        .map(|entry| entry.expect("a readable directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "msg"))
        .collect();
    paths.sort();

    let specs: Vec<MessageSpec> = paths.iter().map(|p| parse_msg(p)).collect();
    let mut out = String::new();
    for spec in &specs {
        println!(
            "cargo:rerun-if-changed={}",
            msg_dir.join(format!("{}.msg", spec.type_name)).display()
        );
        emit_message(&mut out, spec);
    }
    emit_any(&mut out, &specs);

    let out_path = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("messages.rs");
    fs::write(&out_path, out).unwrap_or_else(|e| panic!("{}: {e}", out_path.display()));
}

fn primitive(name: &str, path: &Path, line_no: usize) -> Primitive {
    *PRIMITIVES.iter().find(|p| p.msg == name).unwrap_or_else(|| {
        panic!(
            "{}:{line_no}: type `{name}` is not supported (primitives and fixed arrays only; nested and \
             variable-length types are not used by slung's topics)",
            path.display()
        )
    })
}

fn parse_msg(path: &Path) -> MessageSpec {
    let text = fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let type_name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .expect("a UTF-8 file name")
        .to_string();
    let mut spec = MessageSpec {
        topics: Vec::new(),
        doc: Vec::new(),
        fields: Vec::new(),
        constants: Vec::new(),
        type_name,
    };
    let mut in_header = true;
    for (index, raw) in text.lines().enumerate() {
        let line_no = index + 1;
        let trimmed = raw.trim();
        if let Some(comment) = trimmed.strip_prefix('#') {
            let comment = comment.trim();
            if let Some(topics) = comment.strip_prefix("TOPICS") {
                spec.topics.extend(topics.split_whitespace().map(str::to_string));
            } else if in_header {
                spec.doc.push(comment.to_string());
            }
            continue;
        }
        let line = trimmed.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        in_header = false;
        let (ty, rest) = line
            .split_once(char::is_whitespace)
            .unwrap_or_else(|| panic!("{}:{line_no}: expected `type name`", path.display()));
        let rest = rest.trim();
        if let Some((name, value)) = rest.split_once('=') {
            spec.constants.push(Constant {
                name: name.trim().to_string(),
                ty: primitive(ty, path, line_no),
                value: value.trim().to_string(),
            });
            continue;
        }
        let (base, array_len) = match ty.split_once('[') {
            Some((base, len)) => {
                let len = len.trim_end_matches(']');
                let len: usize = len.parse().unwrap_or_else(|_| {
                    panic!(
                        "{}:{line_no}: array length `{len}` must be a fixed number",
                        path.display()
                    )
                });
                (base, Some(len))
            }
            None => (ty, None),
        };
        spec.fields.push(Field {
            name: rest.to_string(),
            ty: primitive(base, path, line_no),
            array_len,
        });
    }
    let first = spec.fields.first();
    assert!(
        first.is_some_and(|f| f.name == "timestamp" && f.ty.msg == "uint64" && f.array_len.is_none()),
        "{}: the first field must be `uint64 timestamp` (ULog requires it)",
        path.display()
    );
    if spec.topics.is_empty() {
        spec.topics.push(snake_case(&spec.type_name));
    }
    spec
}

fn snake_case(camel: &str) -> String {
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

/// Rust keywords that appear as PX4 field names get a raw identifier.
fn ident(name: &str) -> String {
    match name {
        "type" | "mod" | "match" | "ref" | "move" | "loop" | "impl" | "yield" => format!("r#{name}"),
        _ => name.to_string(),
    }
}

fn rust_type(field: &Field) -> String {
    match field.array_len {
        Some(n) => format!("[{}; {n}]", field.ty.rust),
        None => field.ty.rust.to_string(),
    }
}

/// Size of the message as PX4's uXRCE-DDS bridge lays it out: fields in declaration order, each
/// aligned to its element size from the start of the payload (XCDR1, at most 8).
fn cdr_size(fields: &[Field]) -> usize {
    let mut offset = 0usize;
    for field in fields {
        let size = field.ty.size;
        offset += (size - offset % size) % size;
        offset += size * field.array_len.unwrap_or(1);
    }
    offset
}

fn packed_size(fields: &[Field]) -> usize {
    fields.iter().map(|f| f.ty.size * f.array_len.unwrap_or(1)).sum()
}

fn emit_message(out: &mut String, spec: &MessageSpec) {
    let name = &spec.type_name;
    for line in &spec.doc {
        writeln!(out, "/// {line}").unwrap();
    }
    writeln!(out, "#[derive(Debug, Clone, Copy, PartialEq)]").unwrap();
    writeln!(out, "#[cfg_attr(feature = \"defmt\", derive(defmt::Format))]").unwrap();
    writeln!(out, "pub struct {name} {{").unwrap();
    for field in &spec.fields {
        writeln!(out, "    pub {}: {},", ident(&field.name), rust_type(field)).unwrap();
    }
    writeln!(out, "}}\n").unwrap();

    writeln!(
        out,
        "impl Default for {name} {{\n    fn default() -> Self {{\n        Self {{"
    )
    .unwrap();
    for field in &spec.fields {
        let zero = match field.array_len {
            Some(n) => format!("[{}; {n}]", field.ty.zero),
            None => field.ty.zero.to_string(),
        };
        writeln!(out, "            {}: {zero},", ident(&field.name)).unwrap();
    }
    writeln!(out, "        }}\n    }}\n}}\n").unwrap();

    if !spec.constants.is_empty() {
        writeln!(out, "impl {name} {{").unwrap();
        for c in &spec.constants {
            writeln!(out, "    pub const {}: {} = {};", c.name, c.ty.rust, c.value).unwrap();
        }
        writeln!(out, "}}\n").unwrap();
    }

    let ulog_fields: String = spec
        .fields
        .iter()
        .map(|f| match f.array_len {
            Some(n) => format!("{}[{n}] {};", f.ty.ulog, f.name),
            None => format!("{} {};", f.ty.ulog, f.name),
        })
        .collect();
    let topics: Vec<String> = spec.topics.iter().map(|t| format!("{t:?}")).collect();
    let formats: Vec<String> = spec
        .topics
        .iter()
        .map(|t| format!("{:?}", format!("{t}:{ulog_fields}")))
        .collect();

    writeln!(out, "impl crate::wire::Message for {name} {{").unwrap();
    writeln!(out, "    const TYPE_NAME: &'static str = {name:?};").unwrap();
    writeln!(
        out,
        "    const TOPICS: &'static [&'static str] = &[{}];",
        topics.join(", ")
    )
    .unwrap();
    writeln!(out, "    const ULOG_FIELDS: &'static str = {ulog_fields:?};").unwrap();
    writeln!(
        out,
        "    const ULOG_FORMATS: &'static [&'static str] = &[{}];",
        formats.join(", ")
    )
    .unwrap();
    writeln!(out, "    const CDR_SIZE: usize = {};", cdr_size(&spec.fields)).unwrap();
    writeln!(out, "    const PACKED_SIZE: usize = {};", packed_size(&spec.fields)).unwrap();
    writeln!(
        out,
        "    fn encode_fields(&self, e: &mut crate::wire::Encoder<'_>) -> Result<(), crate::wire::WireError> {{"
    )
    .unwrap();
    for field in &spec.fields {
        writeln!(
            out,
            "        e.field({name:?}, {:?}, &self.{})?;",
            field.name,
            ident(&field.name)
        )
        .unwrap();
    }
    writeln!(out, "        Ok(())\n    }}").unwrap();
    writeln!(
        out,
        "    fn decode_fields(d: &mut crate::wire::Decoder<'_>) -> Result<Self, crate::wire::WireError> {{"
    )
    .unwrap();
    writeln!(out, "        Ok(Self {{").unwrap();
    for field in &spec.fields {
        writeln!(
            out,
            "            {}: d.field({name:?}, {:?})?,",
            ident(&field.name),
            field.name
        )
        .unwrap();
    }
    writeln!(out, "        }})\n    }}\n}}\n").unwrap();
}

/// One enum over every message, so logs and links can carry any of them as a stream.
fn emit_any(out: &mut String, specs: &[MessageSpec]) {
    let max_cdr = specs.iter().map(|s| cdr_size(&s.fields)).max().unwrap_or(0);
    let max_packed = specs.iter().map(|s| packed_size(&s.fields)).max().unwrap_or(0);
    writeln!(out, "/// The largest XCDR1 payload of any message, for sizing buffers.").unwrap();
    writeln!(out, "pub const MAX_CDR_SIZE: usize = {max_cdr};").unwrap();
    writeln!(
        out,
        "/// The largest ULog data record of any message (without its header)."
    )
    .unwrap();
    writeln!(out, "pub const MAX_PACKED_SIZE: usize = {max_packed};\n").unwrap();

    let mut by_topic = BTreeMap::new();
    for spec in specs {
        for topic in &spec.topics {
            assert!(
                by_topic.insert(topic.clone(), spec.type_name.clone()).is_none(),
                "topic {topic} defined twice"
            );
        }
    }

    writeln!(out, "/// Any slung message: a PX4 topic or one of slung's own.").unwrap();
    writeln!(out, "#[derive(Debug, Clone, Copy, PartialEq)]").unwrap();
    writeln!(out, "#[cfg_attr(feature = \"defmt\", derive(defmt::Format))]").unwrap();
    writeln!(out, "#[allow(clippy::large_enum_variant)]").unwrap();
    writeln!(out, "pub enum AnyMessage {{").unwrap();
    for spec in specs {
        writeln!(out, "    {0}({0}),", spec.type_name).unwrap();
    }
    writeln!(out, "}}\n").unwrap();

    writeln!(out, "impl AnyMessage {{").unwrap();
    writeln!(out, "    /// Every message type name, in definition-file order.").unwrap();
    let names: Vec<String> = specs.iter().map(|s| format!("{:?}", s.type_name)).collect();
    writeln!(
        out,
        "    pub const TYPE_NAMES: &'static [&'static str] = &[{}];",
        names.join(", ")
    )
    .unwrap();

    writeln!(
        out,
        "    /// The ULog format definition of every topic of every type, to write before any data."
    )
    .unwrap();
    let all_formats: Vec<String> = specs
        .iter()
        .map(|s| format!("<{} as crate::wire::Message>::ULOG_FORMATS", s.type_name))
        .collect();
    writeln!(
        out,
        "    pub const ULOG_FORMATS: &'static [&'static [&'static str]] = &[{}];",
        all_formats.join(", ")
    )
    .unwrap();
    let unknown = "_ => Err(crate::wire::WireError::unknown_type()),";
    emit_dispatch(
        out,
        specs,
        "The message's type name, as its `.msg` file is named.",
        "pub fn type_name(&self) -> &'static str",
        "self",
        |t, _| format!("Self::{t}(_) => {t:?},"),
        None,
    );
    emit_dispatch(
        out,
        specs,
        "Bytes of the packed ULog record of the named type.",
        "pub fn packed_size(type_name: &str) -> Option<usize>",
        "type_name",
        |t, _| format!("{t:?} => Some(<{t} as crate::wire::Message>::PACKED_SIZE),"),
        Some("_ => None,"),
    );
    emit_dispatch(
        out,
        specs,
        "The message's default topic.",
        "pub fn topic(&self) -> &'static str",
        "self",
        |t, topic| format!("Self::{t}(_) => {topic:?},"),
        None,
    );
    writeln!(out, "    /// The type that a PX4 or slung topic name carries.").unwrap();
    writeln!(
        out,
        "    pub fn type_of_topic(topic: &str) -> Option<&'static str> {{\n        match topic {{"
    )
    .unwrap();
    for (topic, ty) in &by_topic {
        writeln!(out, "            {topic:?} => Some({ty:?}),").unwrap();
    }
    writeln!(out, "            _ => None,\n        }}\n    }}").unwrap();

    emit_dispatch(
        out,
        specs,
        "XCDR1 little-endian, as PX4's uXRCE-DDS bridge writes it (no encapsulation header).",
        "pub fn encode_cdr(&self, buf: &mut [u8]) -> Result<usize, crate::wire::WireError>",
        "self",
        |t, _| format!("Self::{t}(m) => crate::wire::Message::encode_cdr(m, buf),"),
        None,
    );
    emit_dispatch(
        out,
        specs,
        "Decodes an XCDR1 payload of the named type.",
        "pub fn decode_cdr(type_name: &str, buf: &[u8]) -> Result<Self, crate::wire::WireError>",
        "type_name",
        |t, _| format!("{t:?} => <{t} as crate::wire::Message>::decode_cdr(buf).map(Self::{t}),"),
        Some(unknown),
    );
    emit_dispatch(
        out,
        specs,
        "Decodes a payload of the named type behind a CDR little-endian encapsulation header (DDS, ROS 2, Zenoh).",
        "pub fn decode_cdr_encapsulated(type_name: &str, buf: &[u8]) -> Result<Self, crate::wire::WireError>",
        "type_name",
        |t, _| format!("{t:?} => <{t} as crate::wire::Message>::decode_cdr_encapsulated(buf).map(Self::{t}),"),
        Some(unknown),
    );
    emit_dispatch(
        out,
        specs,
        "Decodes a packed ULog data record of the named type.",
        "pub fn decode_ulog(type_name: &str, buf: &[u8]) -> Result<Self, crate::wire::WireError>",
        "type_name",
        |t, _| format!("{t:?} => <{t} as crate::wire::Message>::decode_ulog(buf).map(Self::{t}),"),
        Some(unknown),
    );
    emit_dispatch(
        out,
        specs,
        "The packed little-endian ULog data record (without the message header).",
        "pub fn encode_ulog(&self, buf: &mut [u8]) -> Result<usize, crate::wire::WireError>",
        "self",
        |t, _| format!("Self::{t}(m) => crate::wire::Message::encode_ulog(m, buf),"),
        None,
    );
    writeln!(out, "}}").unwrap();

    for spec in specs {
        writeln!(
            out,
            "impl From<{0}> for AnyMessage {{\n    fn from(m: {0}) -> Self {{\n        Self::{0}(m)\n    }}\n}}",
            spec.type_name
        )
        .unwrap();
    }
}

/// Emits one method of `AnyMessage` that matches on `scrutinee` with an arm per message type;
/// `arm` gets the type name and its default topic.
fn emit_dispatch(
    out: &mut String,
    specs: &[MessageSpec],
    doc: &str,
    signature: &str,
    scrutinee: &str,
    arm: impl Fn(&str, &str) -> String,
    fallback: Option<&str>,
) {
    writeln!(out, "    /// {doc}\n    {signature} {{\n        match {scrutinee} {{").unwrap();
    for spec in specs {
        writeln!(out, "            {}", arm(&spec.type_name, &spec.topics[0])).unwrap();
    }
    if let Some(fallback) = fallback {
        writeln!(out, "            {fallback}").unwrap();
    }
    writeln!(out, "        }}\n    }}").unwrap();
}
