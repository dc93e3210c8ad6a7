//! CDR (the DDS wire encoding ROS 2 stores in bags), read and written by
//! walking a [`Schema`]: no type's byte layout is written down anywhere
//! else.
//!
//! A message starts with a 4-byte encapsulation header: `00 00` big-endian
//! or `00 01` little-endian CDR (XCDR1; 8-byte values aligned to 8), `00 06`
//! / `00 07` plain XCDR2 (8-byte values aligned to 4), then two option
//! bytes. Every value is aligned to its size counted from the end of that
//! header; strings are a `uint32` length (with the terminating NUL), the
//! bytes and the NUL; sequences a `uint32` count and the elements; fixed
//! arrays the elements alone.

use crate::msg::{Arity, FieldType, Primitive, Schema};

/// A decoded value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// Signed integers.
    Int(i64),
    /// Unsigned integers (`uint8` arrays are [`Value::Bytes`]).
    UInt(u64),
    /// `float32` / `float64`.
    Float(f64),
    /// `string`.
    String(String),
    /// An array of `uint8` / `byte` / `char`.
    Bytes(Vec<u8>),
    /// Any other array.
    Array(Vec<Value>),
    /// A message: its fields in order.
    Struct(Vec<(String, Value)>),
}

impl Value {
    /// The value at a dot-separated field path (`header.stamp.sec`).
    pub fn get(&self, path: &str) -> Option<&Value> {
        path.split('.')
            .filter(|p| !p.is_empty())
            .try_fold(self, |v, name| match v {
                Value::Struct(fields) => fields.iter().find(|(n, _)| n == name).map(|(_, v)| v),
                _ => None,
            })
    }

    /// A number as `f64` (integers converted).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Float(x) => Some(x),
            Value::Int(i) => Some(i as f64),
            Value::UInt(u) => Some(u as f64),
            _ => None,
        }
    }

    /// A string's text.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::String(s) => Some(s),
            _ => None,
        }
    }

    /// The elements of an array (not of [`Value::Bytes`]).
    pub fn as_array(&self) -> Option<&[Value]> {
        match self {
            Value::Array(a) => Some(a),
            _ => None,
        }
    }

    /// Field names of a struct (empty for other values).
    pub fn field_names(&self) -> Vec<&str> {
        match self {
            Value::Struct(f) => f.iter().map(|(n, _)| n.as_str()).collect(),
            _ => Vec::new(),
        }
    }
}

/// Byte order of an encoded message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endian {
    /// Little-endian (what ROS 2 on x86 and ARM writes).
    Little,
    /// Big-endian.
    Big,
}

/// Why a message could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Fewer bytes than the schema needs.
    #[error(
        "the message ends at byte {len}, but {type_name}.{field} needs {need} bytes from byte {at}"
    )]
    Short {
        /// Type being decoded.
        type_name: String,
        /// Field being decoded.
        field: String,
        /// Bytes needed.
        need: usize,
        /// Offset (from the start of the message).
        at: usize,
        /// Length of the message.
        len: usize,
    },
    /// An encapsulation this decoder does not read.
    #[error("unknown CDR encapsulation {0:02x} {1:02x} (plain CDR is 00 00 / 00 01, XCDR2 00 06 / 00 07)")]
    Encapsulation(u8, u8),
    /// A string that is not UTF-8.
    #[error("{type_name}.{field} is not UTF-8 text")]
    NotUtf8 {
        /// Type being decoded.
        type_name: String,
        /// Field.
        field: String,
    },
    /// A value that does not fit the schema's type (encoding).
    #[error("{type_name}.{field}: {detail}")]
    Mismatch {
        /// Type being encoded.
        type_name: String,
        /// Field.
        field: String,
        /// What does not fit.
        detail: String,
    },
}

struct Reader<'a> {
    /// The body after the 4-byte header (alignment counts from here).
    buf: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize, align: usize, ty: &str, field: &str) -> Result<&[u8], CdrError> {
        let a = align.min(self.max_align);
        let start = self.pos.div_ceil(a) * a;
        let end = start.checked_add(n).filter(|&e| e <= self.buf.len());
        let Some(end) = end else {
            return Err(CdrError::Short {
                type_name: ty.into(),
                field: field.into(),
                need: n,
                at: start + 4,
                len: self.buf.len() + 4,
            });
        };
        self.pos = end;
        Ok(&self.buf[start..end])
    }

    fn fixed<const N: usize>(&mut self, ty: &str, field: &str) -> Result<[u8; N], CdrError> {
        let b = self.take(N, N, ty, field)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        if !self.little {
            out.reverse();
        }
        // `out` is now little-endian.
        Ok(out)
    }

    fn u32(&mut self, ty: &str, field: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.fixed::<4>(ty, field)?))
    }

    fn primitive(&mut self, p: Primitive, ty: &str, field: &str) -> Result<Value, CdrError> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.fixed::<1>(ty, field)?[0] != 0),
            Primitive::U8 => Value::UInt(self.fixed::<1>(ty, field)?[0].into()),
            Primitive::I8 => Value::Int(i8::from_le_bytes(self.fixed(ty, field)?).into()),
            Primitive::I16 => Value::Int(i16::from_le_bytes(self.fixed(ty, field)?).into()),
            Primitive::U16 => Value::UInt(u16::from_le_bytes(self.fixed(ty, field)?).into()),
            Primitive::I32 => Value::Int(i32::from_le_bytes(self.fixed(ty, field)?).into()),
            Primitive::U32 => Value::UInt(self.u32(ty, field)?.into()),
            Primitive::I64 => Value::Int(i64::from_le_bytes(self.fixed(ty, field)?)),
            Primitive::U64 => Value::UInt(u64::from_le_bytes(self.fixed(ty, field)?)),
            Primitive::F32 => Value::Float(f32::from_le_bytes(self.fixed(ty, field)?).into()),
            Primitive::F64 => Value::Float(f64::from_le_bytes(self.fixed(ty, field)?)),
            Primitive::String => {
                let n = self.u32(ty, field)? as usize;
                let bytes = self.take(n, 1, ty, field)?;
                let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
                Value::String(
                    std::str::from_utf8(text)
                        .map_err(|_| CdrError::NotUtf8 {
                            type_name: ty.into(),
                            field: field.into(),
                        })?
                        .to_string(),
                )
            }
        })
    }

    fn element(&mut self, s: &Schema, t: &FieldType, ty: &str, f: &str) -> Result<Value, CdrError> {
        match t {
            FieldType::Primitive(p) => self.primitive(*p, ty, f),
            FieldType::Nested(n) => self.message(s, n),
        }
    }

    fn message(&mut self, s: &Schema, name: &str) -> Result<Value, CdrError> {
        let mut out = Vec::new();
        for field in s.fields(name) {
            let f = field.name.as_str();
            let n = match field.arity {
                Arity::Single => {
                    out.push((field.name.clone(), self.element(s, &field.ty, name, f)?));
                    continue;
                }
                Arity::Fixed(n) => n,
                Arity::Sequence => self.u32(name, f)? as usize,
            };
            let v = if field.ty == FieldType::Primitive(Primitive::U8) {
                Value::Bytes(self.take(n, 1, name, f)?.to_vec())
            } else {
                // A count beyond the bytes left is corrupt: refuse it before allocating.
                if n > self.buf.len().saturating_sub(self.pos) {
                    return Err(CdrError::Short {
                        type_name: name.into(),
                        field: f.into(),
                        need: n,
                        at: self.pos + 4,
                        len: self.buf.len() + 4,
                    });
                }
                let mut items = Vec::with_capacity(n);
                for _ in 0..n {
                    items.push(self.element(s, &field.ty, name, f)?);
                }
                Value::Array(items)
            };
            out.push((field.name.clone(), v));
        }
        Ok(Value::Struct(out))
    }
}

/// Decodes one CDR message of the schema's root type.
pub fn decode(schema: &Schema, bytes: &[u8]) -> Result<Value, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::Short {
            type_name: schema.root.clone(),
            field: "(encapsulation header)".into(),
            need: 4,
            at: 0,
            len: bytes.len(),
        });
    }
    let (little, max_align) = match (bytes[0], bytes[1]) {
        (0, 0) => (false, 8),
        (0, 1) => (true, 8),
        (0, 6) => (false, 4),
        (0, 7) => (true, 4),
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    let mut r = Reader {
        buf: &bytes[4..],
        pos: 0,
        little,
        max_align,
    };
    r.message(schema, &schema.root)
}

struct Writer {
    buf: Vec<u8>,
    little: bool,
}

impl Writer {
    fn pad(&mut self, align: usize) {
        let body = self.buf.len() - 4;
        let start = body.div_ceil(align) * align;
        self.buf.resize(start + 4, 0);
    }

    fn put<const N: usize>(&mut self, mut le: [u8; N]) {
        self.pad(N);
        if !self.little {
            le.reverse();
        }
        self.buf.extend_from_slice(&le);
    }

    fn primitive(&mut self, p: Primitive, v: &Value, ty: &str, f: &str) -> Result<(), CdrError> {
        let mismatch = || CdrError::Mismatch {
            type_name: ty.into(),
            field: f.into(),
            detail: format!("{v:?} is not a {p:?}"),
        };
        let int = || match *v {
            Value::Int(i) => Some(i as i128),
            Value::UInt(u) => Some(u as i128),
            Value::Bool(b) => Some(b as i128),
            _ => None,
        };
        let range =
            |lo: i128, hi: i128| int().filter(|i| (lo..=hi).contains(i)).ok_or_else(mismatch);
        match p {
            Primitive::Bool => self.put([u8::from(range(0, 1)? == 1)]),
            Primitive::U8 => self.put([range(0, 255)? as u8]),
            Primitive::I8 => self.put((range(-128, 127)? as i8).to_le_bytes()),
            Primitive::I16 => {
                self.put((range(i16::MIN.into(), i16::MAX.into())? as i16).to_le_bytes())
            }
            Primitive::U16 => self.put((range(0, u16::MAX.into())? as u16).to_le_bytes()),
            Primitive::I32 => {
                self.put((range(i32::MIN.into(), i32::MAX.into())? as i32).to_le_bytes())
            }
            Primitive::U32 => self.put((range(0, u32::MAX.into())? as u32).to_le_bytes()),
            Primitive::I64 => {
                self.put((range(i64::MIN.into(), i64::MAX.into())? as i64).to_le_bytes())
            }
            Primitive::U64 => self.put((range(0, u64::MAX.into())? as u64).to_le_bytes()),
            Primitive::F32 => self.put((v.as_f64().ok_or_else(mismatch)? as f32).to_le_bytes()),
            Primitive::F64 => self.put(v.as_f64().ok_or_else(mismatch)?.to_le_bytes()),
            Primitive::String => {
                let s = v.as_str().ok_or_else(mismatch)?;
                let n = u32::try_from(s.len() + 1).map_err(|_| mismatch())?;
                self.put(n.to_le_bytes());
                self.buf.extend_from_slice(s.as_bytes());
                self.buf.push(0);
            }
        }
        Ok(())
    }

    fn element(
        &mut self,
        s: &Schema,
        t: &FieldType,
        v: &Value,
        ty: &str,
        f: &str,
    ) -> Result<(), CdrError> {
        match t {
            FieldType::Primitive(p) => self.primitive(*p, v, ty, f),
            FieldType::Nested(n) => self.message(s, n, v),
        }
    }

    fn message(&mut self, s: &Schema, name: &str, v: &Value) -> Result<(), CdrError> {
        for field in s.fields(name) {
            let f = field.name.as_str();
            let missing = || CdrError::Mismatch {
                type_name: name.into(),
                field: f.into(),
                detail: "no value given".into(),
            };
            let value = v.get(f).ok_or_else(missing)?;
            if field.arity == Arity::Single {
                self.element(s, &field.ty, value, name, f)?;
                continue;
            }
            let items: Vec<Value> = match value {
                Value::Bytes(b) => b.iter().map(|&x| Value::UInt(x.into())).collect(),
                Value::Array(a) => a.clone(),
                other => {
                    return Err(CdrError::Mismatch {
                        type_name: name.into(),
                        field: f.into(),
                        detail: format!("{other:?} is not an array"),
                    })
                }
            };
            match field.arity {
                Arity::Fixed(n) if n != items.len() => {
                    return Err(CdrError::Mismatch {
                        type_name: name.into(),
                        field: f.into(),
                        detail: format!("{} values for a [{n}] array", items.len()),
                    })
                }
                Arity::Sequence => {
                    let n = u32::try_from(items.len()).map_err(|_| missing())?;
                    self.put(n.to_le_bytes());
                }
                _ => {}
            }
            for item in &items {
                self.element(s, &field.ty, item, name, f)?;
            }
        }
        Ok(())
    }
}

/// Encodes `value` (a [`Value::Struct`] of the schema's root type) as plain
/// CDR (XCDR1) in the given byte order.
pub fn encode(schema: &Schema, value: &Value, endian: Endian) -> Result<Vec<u8>, CdrError> {
    let little = endian == Endian::Little;
    let mut w = Writer {
        buf: vec![0, u8::from(little), 0, 0],
        little,
    };
    w.message(schema, &schema.root, value)?;
    Ok(w.buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAMPED: &str = "std_msgs/Header header\nfloat64 x\nuint8 flag\nint16[] small\n\
        ===\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
        ===\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

    fn value() -> Value {
        let stamp = Value::Struct(vec![
            ("sec".into(), Value::Int(7)),
            ("nanosec".into(), Value::UInt(5)),
        ]);
        let header = Value::Struct(vec![
            ("stamp".into(), stamp),
            ("frame_id".into(), Value::String("ab".into())),
        ]);
        Value::Struct(vec![
            ("header".into(), header),
            ("x".into(), Value::Float(1.5)),
            ("flag".into(), Value::UInt(1)),
            (
                "small".into(),
                Value::Array(vec![Value::Int(-2), Value::Int(3)]),
            ),
        ])
    }

    /// The bytes CDR defines for this message, written out by hand: sec at
    /// 0, nanosec at 4, the string length 3 at 8 and "ab\0" at 12..15, then
    /// one pad byte so the float64 starts at 16 (8-aligned from the end of
    /// the encapsulation header), the flag at 24, pad to 28 for the count.
    #[test]
    fn little_endian_layout_matches_cdr_alignment() {
        let s = Schema::parse("pkg/msg/T", STAMPED).unwrap();
        let b = encode(&s, &value(), Endian::Little).unwrap();
        let mut want = vec![0u8, 1, 0, 0];
        want.extend_from_slice(&7i32.to_le_bytes());
        want.extend_from_slice(&5u32.to_le_bytes());
        want.extend_from_slice(&3u32.to_le_bytes());
        want.extend_from_slice(b"ab\0\0");
        want.extend_from_slice(&1.5f64.to_le_bytes());
        want.extend_from_slice(&[1, 0, 0, 0]);
        want.extend_from_slice(&2u32.to_le_bytes());
        want.extend_from_slice(&(-2i16).to_le_bytes());
        want.extend_from_slice(&3i16.to_le_bytes());
        assert_eq!(b, want);
        assert_eq!(decode(&s, &b).unwrap(), value());
    }

    #[test]
    fn big_endian_round_trips_and_differs_in_byte_order() {
        let s = Schema::parse("pkg/msg/T", STAMPED).unwrap();
        let b = encode(&s, &value(), Endian::Big).unwrap();
        assert_eq!(&b[..2], &[0, 0]);
        assert_eq!(&b[4..8], &7i32.to_be_bytes());
        assert_eq!(&b[20..28], &1.5f64.to_be_bytes());
        assert_eq!(decode(&s, &b).unwrap(), value());
    }

    #[test]
    fn short_and_unknown_messages_are_refused() {
        let s = Schema::parse("pkg/msg/T", STAMPED).unwrap();
        let b = encode(&s, &value(), Endian::Little).unwrap();
        let e = decode(&s, &b[..20]).unwrap_err();
        assert!(matches!(e, CdrError::Short { .. }), "{e}");
        let mut pl = b.clone();
        pl[1] = 3;
        assert_eq!(decode(&s, &pl).unwrap_err(), CdrError::Encapsulation(0, 3));
    }

    #[test]
    fn xcdr2_aligns_eight_byte_values_to_four() {
        let s = Schema::parse("pkg/msg/U", "uint8 a\nfloat64 x\n").unwrap();
        let mut b = vec![0u8, 7, 0, 0, 9, 0, 0, 0];
        b.extend_from_slice(&2.25f64.to_le_bytes());
        let v = decode(&s, &b).unwrap();
        assert_eq!(v.get("x"), Some(&Value::Float(2.25)));
        assert_eq!(v.get("a"), Some(&Value::UInt(9)));
    }
}
