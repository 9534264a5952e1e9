//! A decoded message as a tree of values, walked by field name. Arrays of 8-bit
//! integers stay bytes (images, point clouds); other arrays are lists.

use crate::error::{message_error, Result};

#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Record(Vec<(String, Value)>),
}

impl Value {
    /// A record from `(name, value)` pairs.
    pub fn record<const N: usize>(fields: [(&str, Value); N]) -> Value {
        Value::Record(fields.into_iter().map(|(n, v)| (n.to_string(), v)).collect())
    }

    pub fn floats(values: impl IntoIterator<Item = f64>) -> Value {
        Value::List(values.into_iter().map(Value::Float).collect())
    }

    pub fn field(&self, name: &str) -> Option<&Value> {
        match self {
            Value::Record(fields) => fields.iter().find(|(n, _)| n == name).map(|(_, v)| v),
            _ => None,
        }
    }

    /// The value at a dotted path (`header.stamp.sec`), or an error naming the path.
    pub fn at(&self, path: &str) -> Result<&Value> {
        let mut v = self;
        for part in path.split('.') {
            v = v.field(part).ok_or_else(|| message_error(path, "no such field"))?;
        }
        Ok(v)
    }

    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Float(x) => Some(x),
            Value::Int(x) => Some(x as f64),
            Value::UInt(x) => Some(x as f64),
            Value::Bool(b) => Some(b as u8 as f64),
            _ => None,
        }
    }

    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Int(x) => Some(x),
            Value::UInt(x) => i64::try_from(x).ok(),
            Value::Bool(b) => Some(b as i64),
            _ => None,
        }
    }

    pub fn f64_at(&self, path: &str) -> Result<f64> {
        self.at(path)?.as_f64().ok_or_else(|| message_error(path, "is not a number"))
    }

    pub fn i64_at(&self, path: &str) -> Result<i64> {
        self.at(path)?.as_i64().ok_or_else(|| message_error(path, "is not an integer"))
    }

    pub fn str_at(&self, path: &str) -> Result<&str> {
        match self.at(path)? {
            Value::Str(s) => Ok(s),
            _ => Err(message_error(path, "is not a string")),
        }
    }

    pub fn bytes_at(&self, path: &str) -> Result<&[u8]> {
        match self.at(path)? {
            Value::Bytes(b) => Ok(b),
            _ => Err(message_error(path, "is not a byte array")),
        }
    }

    pub fn list_at(&self, path: &str) -> Result<&[Value]> {
        match self.at(path)? {
            Value::List(l) => Ok(l),
            _ => Err(message_error(path, "is not an array")),
        }
    }

    /// `[x, y, z]` of a record with those fields (Vector3, Point).
    pub fn xyz_at(&self, path: &str) -> Result<[f64; 3]> {
        let v = self.at(path)?;
        Ok([v.f64_at("x")?, v.f64_at("y")?, v.f64_at("z")?])
    }

    /// A `builtin_interfaces/Time` (or ROS 1 `time`) in nanoseconds.
    pub fn stamp_ns_at(&self, path: &str) -> Result<i64> {
        let t = self.at(path)?;
        Ok(t.i64_at("sec")? * 1_000_000_000 + t.i64_at("nanosec")?)
    }
}

/// A `builtin_interfaces/Time` value.
pub fn time_value(stamp_ns: i64) -> Value {
    Value::record([
        ("sec", Value::Int(stamp_ns.div_euclid(1_000_000_000))),
        ("nanosec", Value::UInt(stamp_ns.rem_euclid(1_000_000_000) as u64)),
    ])
}
