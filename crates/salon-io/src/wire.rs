//! The two wire formats, driven by a schema: ROS 1 serialisation (little-endian,
//! packed, u32 lengths) and CDR as ROS 2 uses it (a 4-byte encapsulation header,
//! each primitive aligned to its size counted from the end of that header, strings
//! with a terminating NUL in their length).

use crate::error::{decode_error, Result};
use crate::msgdef::{Arity, BaseType, Field, Primitive, Registry};
use crate::value::Value;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    Ros1,
    Cdr,
}

/// Arrays longer than this are refused: a corrupt length must not allocate gigabytes.
const MAX_ELEMENTS: usize = 1 << 28;

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Alignment is counted from here (CDR: after the encapsulation header).
    origin: usize,
    align: bool,
    big_endian: bool,
    type_name: &'a str,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.buf.len() - self.pos < n {
            return Err(decode_error(
                self.type_name,
                format!("needs {n} more bytes at offset {} of {}", self.pos, self.buf.len()),
            ));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn align_to(&mut self, size: usize) -> Result<()> {
        if self.align && size > 1 {
            let rel = (self.pos - self.origin) % size;
            if rel != 0 {
                self.take(size - rel)?;
            }
        }
        Ok(())
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N]> {
        self.align_to(N)?;
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N)?);
        if self.big_endian {
            b.reverse();
        }
        Ok(b)
    }

    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.fixed()?))
    }

    fn length(&mut self) -> Result<usize> {
        let n = self.u32()? as usize;
        if n > MAX_ELEMENTS || n > self.buf.len() {
            return Err(decode_error(self.type_name, format!("length {n} at offset {} is impossible", self.pos - 4)));
        }
        Ok(n)
    }

    fn primitive(&mut self, p: Primitive) -> Result<Value> {
        Ok(match p {
            Primitive::Bool => Value::Bool(self.fixed::<1>()?[0] != 0),
            Primitive::Int8 => Value::Int(self.fixed::<1>()?[0] as i8 as i64),
            Primitive::UInt8 => Value::UInt(self.fixed::<1>()?[0] as u64),
            Primitive::Int16 => Value::Int(i16::from_le_bytes(self.fixed()?) as i64),
            Primitive::UInt16 => Value::UInt(u16::from_le_bytes(self.fixed()?) as u64),
            Primitive::Int32 => Value::Int(i32::from_le_bytes(self.fixed()?) as i64),
            Primitive::UInt32 => Value::UInt(u32::from_le_bytes(self.fixed()?) as u64),
            Primitive::Int64 => Value::Int(i64::from_le_bytes(self.fixed()?)),
            Primitive::UInt64 => Value::UInt(u64::from_le_bytes(self.fixed()?)),
            Primitive::Float32 => Value::Float(f32::from_le_bytes(self.fixed()?) as f64),
            Primitive::Float64 => Value::Float(f64::from_le_bytes(self.fixed()?)),
            Primitive::String => {
                let n = self.length()?;
                let mut bytes = self.take(n)?;
                if self.align {
                    // CDR counts the terminating NUL.
                    bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
                }
                Value::Str(String::from_utf8_lossy(bytes).into_owned())
            }
            Primitive::Time | Primitive::Duration => {
                let sec = u32::from_le_bytes(self.fixed()?);
                let nsec = u32::from_le_bytes(self.fixed()?);
                if p == Primitive::Time {
                    Value::record([("sec", Value::Int(sec as i64)), ("nanosec", Value::UInt(nsec as u64))])
                } else {
                    Value::record([("sec", Value::Int(sec as i32 as i64)), ("nanosec", Value::Int(nsec as i32 as i64))])
                }
            }
        })
    }

    fn base(&mut self, base: &BaseType, registry: &Registry) -> Result<Value> {
        match base {
            BaseType::Primitive(p) => self.primitive(*p),
            BaseType::Message(m) => self.message(m, registry),
        }
    }

    fn field(&mut self, f: &Field, registry: &Registry) -> Result<Value> {
        let count = match f.arity {
            Arity::Single => return self.base(&f.base, registry),
            Arity::Fixed(n) => n,
            Arity::Sequence => self.length()?,
        };
        if matches!(f.base, BaseType::Primitive(Primitive::UInt8 | Primitive::Int8)) {
            return Ok(Value::Bytes(self.take(count)?.to_vec()));
        }
        let mut items = Vec::with_capacity(count.min(1 << 16));
        for _ in 0..count {
            items.push(self.base(&f.base, registry)?);
        }
        Ok(Value::List(items))
    }

    fn message(&mut self, type_name: &str, registry: &Registry) -> Result<Value> {
        let fields = registry.fields(type_name)?;
        let mut out = Vec::with_capacity(fields.len());
        for f in fields {
            out.push((f.name.clone(), self.field(f, registry)?));
        }
        Ok(Value::Record(out))
    }
}

/// Decodes one message of type `root` (defined in `registry`) from `bytes`.
pub fn decode(bytes: &[u8], root: &str, registry: &Registry, wire: Wire) -> Result<Value> {
    let (origin, big_endian) = match wire {
        Wire::Ros1 => (0, false),
        Wire::Cdr => {
            let header = bytes.get(..4).ok_or_else(|| decode_error(root, "shorter than the CDR header"))?;
            match header[1] {
                0 | 2 => (4, true),
                1 | 3 => (4, false),
                e => return Err(decode_error(root, format!("unknown CDR encapsulation {e}"))),
            }
        }
    };
    let mut r = Reader { buf: bytes, pos: origin, origin, align: wire == Wire::Cdr, big_endian, type_name: root };
    r.message(root, registry)
}

struct Writer<'a> {
    out: Vec<u8>,
    origin: usize,
    align: bool,
    type_name: &'a str,
}

impl Writer<'_> {
    fn align_to(&mut self, size: usize) {
        if self.align && size > 1 {
            while !(self.out.len() - self.origin).is_multiple_of(size) {
                self.out.push(0);
            }
        }
    }

    fn put(&mut self, bytes: &[u8]) {
        self.align_to(bytes.len());
        self.out.extend_from_slice(bytes);
    }

    fn wrong(&self, field: &str, expected: &str, got: &Value) -> crate::error::IoError {
        let got = match got {
            Value::Record(_) => "a record".to_string(),
            Value::List(l) => format!("a list of {}", l.len()),
            Value::Bytes(b) => format!("{} bytes", b.len()),
            other => format!("{other:?}"),
        };
        decode_error(self.type_name, format!("field `{field}` needs {expected}, got {got}"))
    }

    fn primitive(&mut self, field: &str, p: Primitive, v: &Value) -> Result<()> {
        let int = || v.as_i64().ok_or_else(|| self.wrong(field, "an integer", v));
        match p {
            Primitive::Bool => self.put(&[int()? as u8]),
            Primitive::Int8 | Primitive::UInt8 => self.put(&[int()? as u8]),
            Primitive::Int16 | Primitive::UInt16 => self.put(&(int()? as u16).to_le_bytes()),
            Primitive::Int32 | Primitive::UInt32 => self.put(&(int()? as u32).to_le_bytes()),
            Primitive::Int64 => self.put(&int()?.to_le_bytes()),
            Primitive::UInt64 => match v {
                Value::UInt(u) => self.put(&u.to_le_bytes()),
                _ => self.put(&(int()? as u64).to_le_bytes()),
            },
            Primitive::Float32 => {
                let x = v.as_f64().ok_or_else(|| self.wrong(field, "a number", v))?;
                self.put(&(x as f32).to_le_bytes())
            }
            Primitive::Float64 => {
                let x = v.as_f64().ok_or_else(|| self.wrong(field, "a number", v))?;
                self.put(&x.to_le_bytes())
            }
            Primitive::String => {
                let Value::Str(s) = v else { return Err(self.wrong(field, "a string", v)) };
                let nul = self.align as usize;
                self.put(&((s.len() + nul) as u32).to_le_bytes());
                self.out.extend_from_slice(s.as_bytes());
                if self.align {
                    self.out.push(0);
                }
            }
            Primitive::Time | Primitive::Duration => {
                let sec = v.i64_at("sec").map_err(|_| self.wrong(field, "a time record", v))?;
                let nsec = v.i64_at("nanosec").map_err(|_| self.wrong(field, "a time record", v))?;
                self.put(&(sec as u32).to_le_bytes());
                self.put(&(nsec as u32).to_le_bytes());
            }
        }
        Ok(())
    }

    fn base(&mut self, field: &str, base: &BaseType, v: &Value, registry: &Registry) -> Result<()> {
        match base {
            BaseType::Primitive(p) => self.primitive(field, *p, v),
            BaseType::Message(m) => self.message(m, v, registry),
        }
    }

    fn field(&mut self, f: &Field, v: &Value, registry: &Registry) -> Result<()> {
        if f.arity == Arity::Single {
            return self.base(&f.name, &f.base, v, registry);
        }
        let len = match v {
            Value::Bytes(b) => b.len(),
            Value::List(l) => l.len(),
            other => return Err(self.wrong(&f.name, "an array", other)),
        };
        match f.arity {
            Arity::Fixed(n) if n != len => {
                return Err(decode_error(self.type_name, format!("field `{}` needs {n} elements, got {len}", f.name)))
            }
            Arity::Sequence => self.put(&(len as u32).to_le_bytes()),
            _ => {}
        }
        match v {
            Value::Bytes(b) => {
                if !matches!(f.base, BaseType::Primitive(Primitive::UInt8 | Primitive::Int8)) {
                    return Err(self.wrong(&f.name, "a list", v));
                }
                self.out.extend_from_slice(b);
            }
            Value::List(items) => {
                for item in items {
                    self.base(&f.name, &f.base, item, registry)?;
                }
            }
            _ => unreachable!("checked above"),
        }
        Ok(())
    }

    fn message(&mut self, type_name: &str, v: &Value, registry: &Registry) -> Result<()> {
        for f in registry.fields(type_name)? {
            let item = v
                .field(&f.name)
                .ok_or_else(|| decode_error(type_name, format!("the value has no field `{}`", f.name)))?;
            self.field(f, item, registry)?;
        }
        Ok(())
    }
}

/// Encodes `value` as a message of type `root` (little-endian).
pub fn encode(value: &Value, root: &str, registry: &Registry, wire: Wire) -> Result<Vec<u8>> {
    let (out, origin) = match wire {
        Wire::Ros1 => (vec![], 0),
        Wire::Cdr => (vec![0, 1, 0, 0], 4),
    };
    let mut w = Writer { out, origin, align: wire == Wire::Cdr, type_name: root };
    w.message(root, value, registry)?;
    Ok(w.out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::value::time_value;

    const SCHEMA: &str = "std_msgs/Header header\nuint8 flag\nfloat64 x\nstring name\nint16[] shorts\nuint8[] blob\n\
        float32[2] pair\n===\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
        ===\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

    fn sample() -> Value {
        Value::record([
            ("header", Value::record([("stamp", time_value(3_000_000_007)), ("frame_id", Value::Str("abc".into()))])),
            ("flag", Value::UInt(1)),
            ("x", Value::Float(2.5)),
            ("name", Value::Str("xyz".into())),
            ("shorts", Value::List(vec![Value::Int(-2), Value::Int(7)])),
            ("blob", Value::Bytes(vec![9, 8])),
            ("pair", Value::floats([0.5, -1.0])),
        ])
    }

    #[test]
    fn cdr_layout_follows_the_alignment_rules() {
        let r = Registry::parse("t/M", SCHEMA).unwrap();
        let bytes = encode(&sample(), "t/M", &r, Wire::Cdr).unwrap();
        // Worked by hand, offsets after the 4-byte header: sec 0 | nanosec 4 | "abc\0" length 8, text 12
        // | flag 16 | 7 bytes of padding | x 24 | "xyz\0" 32 | shorts 40 | blob 48 | 2 bytes of padding | pair 56.
        let expected_len = 4 + 64;
        assert_eq!(bytes.len(), expected_len);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(i32::from_le_bytes(bytes[4..8].try_into().unwrap()), 3);
        assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 7);
        assert_eq!(u32::from_le_bytes(bytes[12..16].try_into().unwrap()), 4, "length counts the NUL");
        assert_eq!(f64::from_le_bytes(bytes[28..36].try_into().unwrap()), 2.5, "x is aligned to 8");
        assert_eq!(f32::from_le_bytes(bytes[64..68].try_into().unwrap()), -1.0);
        assert_eq!(decode(&bytes, "t/M", &r, Wire::Cdr).unwrap(), sample());
    }

    #[test]
    fn ros1_is_packed_and_round_trips() {
        let r = Registry::parse("t/M", SCHEMA).unwrap();
        let bytes = encode(&sample(), "t/M", &r, Wire::Ros1).unwrap();
        assert_eq!(bytes.len(), 8 + 7 + 1 + 8 + 7 + 8 + 6 + 8);
        assert_eq!(decode(&bytes, "t/M", &r, Wire::Ros1).unwrap(), sample());
    }

    #[test]
    fn truncated_and_lying_messages_are_errors_not_panics() {
        let r = Registry::parse("t/M", SCHEMA).unwrap();
        let bytes = encode(&sample(), "t/M", &r, Wire::Cdr).unwrap();
        for cut in 0..bytes.len() {
            assert!(decode(&bytes[..cut], "t/M", &r, Wire::Cdr).is_err(), "cut at {cut}");
        }
        let mut lying = bytes.clone();
        lying[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = decode(&lying, "t/M", &r, Wire::Cdr).unwrap_err().to_string();
        assert!(err.contains("impossible"), "{err}");
    }
}
