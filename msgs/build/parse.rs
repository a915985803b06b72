//! Parser for ROS 2 `.msg` files, following the rules of `rosidl_adapter.parser`.
//!
//! Each non-empty, non-comment line is either a field `TYPE NAME [DEFAULT]` or a constant
//! `TYPE NAME=VALUE`. `#` starts a comment (except inside a string constant's value).

use std::fmt;

/// A ROS 2 primitive (non-string) type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prim {
    Bool,
    Byte,
    Char,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
    Float32,
    Float64,
}

impl Prim {
    /// Maps a `.msg` type keyword to a primitive, if it is one.
    pub fn from_msg(name: &str) -> Option<Prim> {
        Some(match name {
            "bool" => Prim::Bool,
            "byte" => Prim::Byte,
            "char" => Prim::Char,
            "int8" => Prim::Int8,
            "uint8" => Prim::UInt8,
            "int16" => Prim::Int16,
            "uint16" => Prim::UInt16,
            "int32" => Prim::Int32,
            "uint32" => Prim::UInt32,
            "int64" => Prim::Int64,
            "uint64" => Prim::UInt64,
            "float32" => Prim::Float32,
            "float64" => Prim::Float64,
            _ => return None,
        })
    }

    /// Rust type used for this primitive (ROS 2 maps `byte` and `char` to 8-bit unsigned).
    pub fn rust(self) -> &'static str {
        match self {
            Prim::Bool => "bool",
            Prim::Byte | Prim::Char | Prim::UInt8 => "u8",
            Prim::Int8 => "i8",
            Prim::Int16 => "i16",
            Prim::UInt16 => "u16",
            Prim::Int32 => "i32",
            Prim::UInt32 => "u32",
            Prim::Int64 => "i64",
            Prim::UInt64 => "u64",
            Prim::Float32 => "f32",
            Prim::Float64 => "f64",
        }
    }

    /// Whether the primitive is a floating-point type.
    pub fn is_float(self) -> bool {
        matches!(self, Prim::Float32 | Prim::Float64)
    }
}

/// The element type of a field, without array designation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseType {
    Prim(Prim),
    /// `string` or `string<=N`.
    String {
        bound: Option<usize>,
    },
    /// A nested message, always resolved to its package.
    Nested {
        package: String,
        name: String,
    },
}

/// Array designation of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArrayKind {
    Scalar,
    /// `T[N]`
    Fixed(usize),
    /// `T[<=N]`
    Bounded(usize),
    /// `T[]`
    Unbounded,
}

/// A complete field type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldType {
    pub base: BaseType,
    pub array: ArrayKind,
    /// The type exactly as written in the `.msg` file.
    pub text: String,
}

/// A field line.
#[derive(Debug, Clone)]
pub struct Field {
    pub name: String,
    pub ty: FieldType,
    /// Default value text as written, if any.
    pub default: Option<String>,
    /// Comment lines directly above the field plus its trailing comment.
    pub comment: Vec<String>,
}

/// A constant line.
#[derive(Debug, Clone)]
pub struct Constant {
    pub name: String,
    pub ty: BaseType,
    pub value: String,
}

/// A parsed `.msg` file.
#[derive(Debug, Clone)]
pub struct MsgSpec {
    pub package: String,
    pub name: String,
    /// The file content, byte for byte.
    pub text: String,
    pub fields: Vec<Field>,
    pub constants: Vec<Constant>,
}

impl MsgSpec {
    /// `pkg/Type`, the form used in `.msg` files and rosbag2 `MSG:` separators.
    pub fn short_name(&self) -> String {
        format!("{}/{}", self.package, self.name)
    }

    /// `pkg/msg/Type`, the ROS 2 interface name.
    pub fn full_name(&self) -> String {
        format!("{}/msg/{}", self.package, self.name)
    }
}

/// A parse failure with file/line context.
#[derive(Debug)]
pub struct ParseError {
    pub context: String,
    pub message: String,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.context, self.message)
    }
}

impl std::error::Error for ParseError {}

/// Parses a `.msg` file's text.
pub fn parse_msg(package: &str, name: &str, text: &str) -> Result<MsgSpec, ParseError> {
    let mut fields = Vec::new();
    let mut constants = Vec::new();
    let mut pending_comment: Vec<String> = Vec::new();
    for (idx, raw_line) in text.lines().enumerate() {
        let err = |message: String| ParseError {
            context: format!("msg/{package}/{name}.msg:{}", idx + 1),
            message,
        };
        let line = raw_line.trim_end();
        if line.trim().is_empty() {
            pending_comment.clear();
            continue;
        }
        let (code, comment) = split_comment(line);
        let code = code.trim();
        if code.is_empty() {
            pending_comment.push(comment.unwrap_or_default());
            continue;
        }
        let (type_text, rest) = split_word(code);
        let rest = rest.trim_start();
        if rest.is_empty() {
            return Err(err(format!("missing name after type `{type_text}`")));
        }
        let is_constant = match rest.find('=') {
            Some(eq) => {
                // `=` belongs to the constant syntax only if it precedes any whitespace-separated
                // default value (constants are `NAME=VALUE` or `NAME = VALUE`).
                let before = &rest[..eq];
                before.split_whitespace().count() <= 1
            }
            None => false,
        };
        if is_constant {
            let (cname, value) = rest.split_once('=').unwrap_or((rest, ""));
            let cname = cname.trim().to_string();
            let base = parse_base(package, type_text).map_err(&err)?;
            if matches!(base, BaseType::Nested { .. }) {
                return Err(err(format!(
                    "constant `{cname}` must have a primitive type"
                )));
            }
            // A quoted string constant may contain `#`; take the value up to its closing quote.
            let value = if matches!(base, BaseType::String { .. }) {
                quoted_value(raw_after_eq(line)).unwrap_or_else(|| value.trim().to_string())
            } else {
                value.trim().to_string()
            };
            check_identifier(&cname).map_err(&err)?;
            constants.push(Constant {
                name: cname,
                ty: base,
                value,
            });
            pending_comment.clear();
        } else {
            let (fname, default) = split_word(rest);
            let default = default.trim();
            check_identifier(fname).map_err(&err)?;
            let ty = parse_type(package, type_text).map_err(&err)?;
            let mut comment = std::mem::take(&mut pending_comment);
            if let Some(c) = comment_after_code(line) {
                comment.push(c);
            }
            fields.push(Field {
                name: fname.to_string(),
                ty,
                default: (!default.is_empty()).then(|| default.to_string()),
                comment,
            });
        }
    }
    Ok(MsgSpec {
        package: package.to_string(),
        name: name.to_string(),
        text: text.to_string(),
        fields,
        constants,
    })
}

/// Text after the first `=` of a raw line.
fn raw_after_eq(line: &str) -> &str {
    line.split_once('=').map(|(_, v)| v.trim()).unwrap_or("")
}

/// A value that starts with a quote, up to and including its closing quote.
fn quoted_value(s: &str) -> Option<String> {
    let quote = s.chars().next().filter(|c| *c == '"' || *c == '\'')?;
    let end = s[1..].find(quote)?;
    Some(s[..end + 2].to_string())
}

/// Splits a line into code and comment text (without the leading `#`s).
fn split_comment(line: &str) -> (&str, Option<String>) {
    match line.find('#') {
        Some(i) => (
            &line[..i],
            Some(line[i..].trim_start_matches('#').trim().to_string()),
        ),
        None => (line, None),
    }
}

/// Trailing comment of a field line, if it has one.
fn comment_after_code(line: &str) -> Option<String> {
    let (_, comment) = split_comment(line);
    comment.filter(|c| !c.is_empty())
}

/// Splits off the first whitespace-delimited word.
fn split_word(s: &str) -> (&str, &str) {
    match s.find(char::is_whitespace) {
        Some(i) => (&s[..i], &s[i..]),
        None => (s, ""),
    }
}

/// Field and constant names: `[a-zA-Z][a-zA-Z0-9_]*`.
fn check_identifier(name: &str) -> Result<(), String> {
    let mut chars = name.chars();
    let first_ok = chars.next().is_some_and(|c| c.is_ascii_alphabetic());
    if first_ok && chars.all(|c| c.is_ascii_alphanumeric() || c == '_') {
        Ok(())
    } else {
        Err(format!("invalid name `{name}`"))
    }
}

/// Parses a full type with optional array designation.
fn parse_type(package: &str, text: &str) -> Result<FieldType, String> {
    let (base_text, array) = match text.find('[') {
        Some(open) => {
            let inner = text[open + 1..]
                .strip_suffix(']')
                .ok_or_else(|| format!("unterminated array in `{text}`"))?;
            let array = if inner.is_empty() {
                ArrayKind::Unbounded
            } else if let Some(bound) = inner.strip_prefix("<=") {
                ArrayKind::Bounded(parse_size(bound, text)?)
            } else {
                ArrayKind::Fixed(parse_size(inner, text)?)
            };
            (&text[..open], array)
        }
        None => (text, ArrayKind::Scalar),
    };
    Ok(FieldType {
        base: parse_base(package, base_text)?,
        array,
        text: text.to_string(),
    })
}

fn parse_size(s: &str, text: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(format!("invalid array size in `{text}`")),
    }
}

/// Parses an element type: primitive, (bounded) string or nested `pkg/Type` / `Type`.
fn parse_base(package: &str, text: &str) -> Result<BaseType, String> {
    if let Some(p) = Prim::from_msg(text) {
        return Ok(BaseType::Prim(p));
    }
    if text == "string" {
        return Ok(BaseType::String { bound: None });
    }
    if let Some(bound) = text.strip_prefix("string<=") {
        return Ok(BaseType::String {
            bound: Some(parse_size(bound, text)?),
        });
    }
    if text.starts_with("wstring") {
        return Err(format!(
            "`{text}`: wstring is not supported by this generator"
        ));
    }
    let (pkg, name) = match text.split_once('/') {
        Some((p, n)) => (p, n),
        None => (package, text),
    };
    let valid = |s: &str| {
        !s.is_empty()
            && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && s.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
    };
    if !valid(pkg) || !valid(name) || name.contains('/') {
        return Err(format!("invalid type `{text}`"));
    }
    Ok(BaseType::Nested {
        package: pkg.to_string(),
        name: name.to_string(),
    })
}
