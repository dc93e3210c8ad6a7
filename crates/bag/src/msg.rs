//! ROS 2 message definitions (`ros2msg`): the text a bag stores as a
//! channel's schema, parsed into types the CDR codec walks.
//!
//! A schema is the root type's `.msg` text followed by the definitions it
//! uses, each after a line of `=` and a `MSG: pkg/Name` line (rosbag2's
//! concatenation). Type names are kept as `pkg/Name`; `pkg/msg/Name` in a
//! schema name or `MSG:` line is the same type, and a field type without a
//! package is looked up in the package of the type that uses it (`Header`
//! alone also as `std_msgs/Header`).

use std::collections::BTreeMap;

use crate::BagError;

/// A primitive (built-in) field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    /// `bool` (one byte, 0 or 1).
    Bool,
    /// `byte`, `char`, `uint8`.
    U8,
    /// `int8`.
    I8,
    /// `int16`.
    I16,
    /// `uint16`.
    U16,
    /// `int32`.
    I32,
    /// `uint32`.
    U32,
    /// `int64`.
    I64,
    /// `uint64`.
    U64,
    /// `float32`.
    F32,
    /// `float64`.
    F64,
    /// `string` (bounded `string<=N` too).
    String,
}

impl Primitive {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Primitive::Bool,
            "byte" | "char" | "uint8" => Primitive::U8,
            "int8" => Primitive::I8,
            "int16" => Primitive::I16,
            "uint16" => Primitive::U16,
            "int32" => Primitive::I32,
            "uint32" => Primitive::U32,
            "int64" => Primitive::I64,
            "uint64" => Primitive::U64,
            "float32" => Primitive::F32,
            "float64" => Primitive::F64,
            "string" => Primitive::String,
            _ => return None,
        })
    }

    /// Size in bytes of one value in CDR (strings: their length prefix).
    pub fn size(self) -> usize {
        match self {
            Primitive::Bool | Primitive::U8 | Primitive::I8 => 1,
            Primitive::I16 | Primitive::U16 => 2,
            Primitive::I32 | Primitive::U32 | Primitive::F32 | Primitive::String => 4,
            Primitive::I64 | Primitive::U64 | Primitive::F64 => 8,
        }
    }
}

/// What one field holds, before any array.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FieldType {
    /// A built-in type.
    Primitive(Primitive),
    /// Another message type, by its full name `pkg/Name`.
    Nested(String),
}

/// Whether a field is one value or an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arity {
    /// One value.
    Single,
    /// `T[N]`: exactly N values, no length in the data.
    Fixed(usize),
    /// `T[]` or `T[<=N]`: a length, then that many values.
    Sequence,
}

/// One field of a message type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    /// Field name.
    pub name: String,
    /// Element type.
    pub ty: FieldType,
    /// One value or an array.
    pub arity: Arity,
}

/// A parsed schema: the root type and every type it uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// Full name of the root type (`pkg/Name`).
    pub root: String,
    /// Fields of every type, by full name.
    pub types: BTreeMap<String, Vec<Field>>,
}

/// `pkg/msg/Name` → `pkg/Name`; other names unchanged.
pub fn normalize(name: &str) -> String {
    let parts: Vec<&str> = name.trim().split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", n] => format!("{pkg}/{n}"),
        _ => name.trim().to_string(),
    }
}

fn package(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

fn is_identifier(s: &str) -> bool {
    let mut c = s.chars();
    c.next().is_some_and(|f| f.is_ascii_alphabetic())
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
}

impl Schema {
    /// Parses the ros2msg text `text` of the type `type_name` (its MCAP
    /// schema name).
    pub fn parse(type_name: &str, text: &str) -> Result<Self, BagError> {
        let root = normalize(type_name);
        let bad = |detail: String| BagError::Schema {
            message_type: type_name.to_string(),
            detail,
        };
        // Sections: (type name, field lines).
        let mut sections: Vec<(String, Vec<(usize, &str)>)> = vec![(root.clone(), Vec::new())];
        let mut expect_name = false;
        for (i, line) in text.lines().enumerate() {
            let t = line.trim();
            if t.len() >= 3 && t.chars().all(|c| c == '=') {
                expect_name = true;
                continue;
            }
            if expect_name {
                if t.is_empty() {
                    continue;
                }
                let Some(name) = t.strip_prefix("MSG:") else {
                    return Err(bad(format!(
                        "line {}: a `MSG: pkg/Name` line must follow a `===` separator, found '{t}'",
                        i + 1
                    )));
                };
                sections.push((normalize(name), Vec::new()));
                expect_name = false;
                continue;
            }
            if let Some(s) = sections.last_mut() {
                s.1.push((i + 1, t));
            }
        }
        let mut types = BTreeMap::new();
        let names: Vec<String> = sections.iter().map(|s| s.0.clone()).collect();
        for (name, lines) in &sections {
            let mut fields = Vec::new();
            for &(line_no, t) in lines {
                if t.is_empty() || t.starts_with('#') {
                    continue;
                }
                let mut tok = t.split_whitespace();
                let (Some(ty), Some(field)) = (tok.next(), tok.next()) else {
                    return Err(bad(format!(
                        "line {line_no}: '{t}' is not `type name` (in {name})"
                    )));
                };
                // Constants (`int32 X=1`, `int32 X = 1`) are not in the data.
                if field.contains('=') || tok.next().is_some_and(|n| n.starts_with('=')) {
                    continue;
                }
                if !is_identifier(field) {
                    return Err(bad(format!(
                        "line {line_no}: '{field}' is not a field name (in {name})"
                    )));
                }
                let (base, arity) = match ty.find('[') {
                    None => (ty, Arity::Single),
                    Some(k) => {
                        let inner = ty[k..]
                            .strip_prefix('[')
                            .and_then(|r| r.strip_suffix(']'))
                            .ok_or_else(|| bad(format!("line {line_no}: bad array type '{ty}'")))?;
                        let arity = if inner.is_empty() || inner.starts_with("<=") {
                            Arity::Sequence
                        } else {
                            Arity::Fixed(inner.parse().map_err(|_| {
                                bad(format!("line {line_no}: bad array length in '{ty}'"))
                            })?)
                        };
                        (&ty[..k], arity)
                    }
                };
                // Bounded strings `string<=N`.
                let base = base.split("<=").next().unwrap_or(base);
                let ty = match Primitive::parse(base) {
                    Some(p) => FieldType::Primitive(p),
                    None if base == "wstring" || base == "time" || base == "duration" => {
                        return Err(bad(format!(
                            "line {line_no}: field type '{base}' is not supported"
                        )))
                    }
                    None => FieldType::Nested(resolve(base, name, &names)),
                };
                fields.push(Field {
                    name: field.to_string(),
                    ty,
                    arity,
                });
            }
            types.insert(name.clone(), fields);
        }
        // Every nested type must be defined.
        for (name, fields) in &types {
            for f in fields {
                if let FieldType::Nested(n) = &f.ty {
                    if !types.contains_key(n) {
                        return Err(bad(format!(
                            "{name}.{} uses {n}, whose definition is not in the schema",
                            f.name
                        )));
                    }
                }
            }
        }
        let schema = Self { root, types };
        schema.check_acyclic(&schema.root, &mut Vec::new())?;
        Ok(schema)
    }

    fn check_acyclic(&self, name: &str, stack: &mut Vec<String>) -> Result<(), BagError> {
        if stack.iter().any(|s| s == name) {
            return Err(BagError::Schema {
                message_type: self.root.clone(),
                detail: format!("{name} contains itself"),
            });
        }
        stack.push(name.to_string());
        for f in &self.types[name] {
            if let FieldType::Nested(n) = &f.ty {
                self.check_acyclic(n, stack)?;
            }
        }
        stack.pop();
        Ok(())
    }

    /// Fields of the type `name`.
    pub fn fields(&self, name: &str) -> &[Field] {
        self.types.get(name).map_or(&[], Vec::as_slice)
    }
}

/// Full name of a field type `base` used inside `owner`.
fn resolve(base: &str, owner: &str, defined: &[String]) -> String {
    if base.contains('/') {
        return normalize(base);
    }
    let local = format!("{}/{base}", package(owner));
    if base == "Header" && !defined.contains(&local) {
        return "std_msgs/Header".into();
    }
    local
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_nested_sections_arrays_constants_and_comments() {
        let text = "# a comment\nstd_msgs/Header header\nstring[] name\nfloat64[] position\n\
                    float64[3] fixed # trailing\nint32 LIMIT=5\nuint8 MODE = 2\nstring<=8 tag\n\
                    ================================================================================\n\
                    MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
                    ================================================================================\n\
                    MSG: builtin_interfaces/msg/Time\nint32 sec\nuint32 nanosec\n";
        let s = Schema::parse("sensor_msgs/msg/JointState", text).unwrap();
        assert_eq!(s.root, "sensor_msgs/JointState");
        let f = s.fields("sensor_msgs/JointState");
        let names: Vec<&str> = f.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(names, ["header", "name", "position", "fixed", "tag"]);
        assert_eq!(f[0].ty, FieldType::Nested("std_msgs/Header".into()));
        assert_eq!(f[1].arity, Arity::Sequence);
        assert_eq!(f[3].arity, Arity::Fixed(3));
        assert_eq!(f[4].ty, FieldType::Primitive(Primitive::String));
        assert_eq!(s.fields("builtin_interfaces/Time").len(), 2);
    }

    #[test]
    fn a_missing_definition_is_named() {
        let e = Schema::parse("geometry_msgs/msg/PointStamped", "std_msgs/Header header\n")
            .unwrap_err();
        assert!(e.to_string().contains("std_msgs/Header"), "{e}");
    }
}
