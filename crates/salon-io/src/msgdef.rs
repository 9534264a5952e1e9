//! ROS message definitions, as carried in the files: the `message_definition` of a
//! ROS 1 connection header and the `ros2msg` schema of an MCAP file. Both are the
//! root type's `.msg` text followed by each dependency after a line of `=` and a
//! `MSG: package/Type` line.
//!
//! Names are normalised to `package/Type` (ROS 2's `package/msg/Type` loses `/msg`).
//! ROS 1's `time` and `duration` primitives become the records `sec`, `nanosec`,
//! so that a consumer reads `header.stamp` the same way from both.

use crate::error::{IoError, Result};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Primitive {
    Bool,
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
    String,
    /// ROS 1 `time`: uint32 sec, uint32 nsec.
    Time,
    /// ROS 1 `duration`: int32 sec, int32 nsec.
    Duration,
}

impl Primitive {
    fn parse(name: &str) -> Option<Primitive> {
        // ROS 1's `byte` is int8 and `char` uint8; ROS 2 maps both to 8-bit too.
        Some(match name {
            "bool" => Primitive::Bool,
            "int8" | "byte" => Primitive::Int8,
            "uint8" | "char" => Primitive::UInt8,
            "int16" => Primitive::Int16,
            "uint16" => Primitive::UInt16,
            "int32" => Primitive::Int32,
            "uint32" => Primitive::UInt32,
            "int64" => Primitive::Int64,
            "uint64" => Primitive::UInt64,
            "float32" => Primitive::Float32,
            "float64" => Primitive::Float64,
            "string" => Primitive::String,
            "time" => Primitive::Time,
            "duration" => Primitive::Duration,
            _ => return None,
        })
    }

    /// Size on the wire of a fixed-size primitive (strings: None).
    pub fn size(self) -> Option<usize> {
        Some(match self {
            Primitive::Bool | Primitive::Int8 | Primitive::UInt8 => 1,
            Primitive::Int16 | Primitive::UInt16 => 2,
            Primitive::Int32 | Primitive::UInt32 | Primitive::Float32 => 4,
            Primitive::Int64 | Primitive::UInt64 | Primitive::Float64 | Primitive::Time | Primitive::Duration => 8,
            Primitive::String => return None,
        })
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BaseType {
    Primitive(Primitive),
    /// A nested message, by its normalised `package/Type` name.
    Message(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arity {
    Single,
    /// `T[N]`: exactly N, no length on the wire.
    Fixed(usize),
    /// `T[]` or `T[<=N]`: a length then the elements.
    Sequence,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub base: BaseType,
    pub arity: Arity,
}

/// Every message type of one schema text, by normalised name.
#[derive(Debug, Clone, Default)]
pub struct Registry {
    pub types: BTreeMap<String, Vec<Field>>,
}

/// `pkg/msg/Type` → `pkg/Type`.
pub fn normalise(name: &str) -> String {
    name.trim().replace("/msg/", "/")
}

fn package_of(name: &str) -> &str {
    name.split_once('/').map_or("", |(p, _)| p)
}

impl Registry {
    /// Parses the schema of `root` (its definition first, then `MSG:` sections).
    pub fn parse(root: &str, text: &str) -> Result<Registry> {
        let root = normalise(root);
        let mut raw: Vec<(String, Vec<(String, String)>)> = vec![(root.clone(), vec![])];
        for line in text.lines() {
            let line = line.trim();
            if line.starts_with("==") {
                continue;
            }
            if let Some(name) = line.strip_prefix("MSG:") {
                raw.push((normalise(name), vec![]));
                continue;
            }
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let mut parts = line.split_whitespace();
            let (Some(ty), Some(name)) = (parts.next(), parts.next()) else {
                return Err(schema_error(&root, format!("cannot read the line `{line}`")));
            };
            // Constants (`int32 FOO=1`, `string X = "a"`) take no space on the wire.
            if name.contains('=') || parts.clone().next().is_some_and(|p| p.starts_with('=')) {
                continue;
            }
            // `raw` starts with the root's entry, so there is always a type to add the field to.
            if let Some(owner) = raw.last_mut() {
                owner.1.push((ty.to_string(), name.to_string()));
            }
        }
        let known: Vec<String> = raw.iter().map(|(n, _)| n.clone()).collect();
        let mut types = BTreeMap::new();
        for (owner, fields) in &raw {
            let mut parsed = vec![];
            for (ty, name) in fields {
                parsed.push(parse_field(owner, ty, name, &known)?);
            }
            types.insert(owner.clone(), parsed);
        }
        let registry = Registry { types };
        registry.check(&root)?;
        Ok(registry)
    }

    pub fn fields(&self, type_name: &str) -> Result<&[Field]> {
        self.types
            .get(type_name)
            .map(|f| f.as_slice())
            .ok_or_else(|| schema_error(type_name, "the type is used but not defined in the schema"))
    }

    /// Every nested type is defined.
    fn check(&self, root: &str) -> Result<()> {
        for fields in self.types.values() {
            for f in fields {
                if let BaseType::Message(m) = &f.base {
                    if !self.types.contains_key(m) {
                        return Err(schema_error(
                            root,
                            format!("field `{}` has type {m}, which is not defined", f.name),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

fn schema_error(type_name: &str, reason: impl Into<String>) -> IoError {
    IoError::Schema { type_name: type_name.to_string(), reason: reason.into() }
}

fn parse_field(owner: &str, ty: &str, name: &str, known: &[String]) -> Result<Field> {
    let (base, arity) = match ty.find('[') {
        None => (ty, Arity::Single),
        Some(open) => {
            let inside = ty[open + 1..]
                .strip_suffix(']')
                .ok_or_else(|| schema_error(owner, format!("field `{name}`: bad array type `{ty}`")))?;
            let arity = if inside.is_empty() || inside.starts_with("<=") {
                Arity::Sequence
            } else {
                Arity::Fixed(
                    inside
                        .parse()
                        .map_err(|_| schema_error(owner, format!("field `{name}`: bad array length `{inside}`")))?,
                )
            };
            (&ty[..open], arity)
        }
    };
    // Bounded strings `string<=10` are strings on the wire.
    let base_name = base.split("<=").next().unwrap_or(base);
    if base_name == "wstring" {
        return Err(schema_error(owner, format!("field `{name}`: wstring is not supported")));
    }
    let base = match Primitive::parse(base_name) {
        Some(p) => BaseType::Primitive(p),
        None => BaseType::Message(resolve(owner, base_name, known)),
    };
    Ok(Field { name: name.to_string(), base, arity })
}

/// A nested type's full name: as written when qualified, `std_msgs/Header` for ROS 1's
/// bare `Header`, else the owner's package, else any defined type of that short name.
fn resolve(owner: &str, name: &str, known: &[String]) -> String {
    let name = normalise(name);
    if name.contains('/') {
        return name;
    }
    if name == "Header" {
        return "std_msgs/Header".into();
    }
    let local = format!("{}/{name}", package_of(owner));
    if known.contains(&local) {
        return local;
    }
    known.iter().find(|k| k.rsplit('/').next() == Some(name.as_str())).cloned().unwrap_or(local)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_ros1_and_ros2_definitions() {
        let ros1 = "Header header\nfloat64[9] covariance # row-major\nuint8 FOO=3\nPoint p\n\
                    ================\nMSG: std_msgs/Header\nuint32 seq\ntime stamp\nstring frame_id\n\
                    ================\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
        let r = Registry::parse("geometry_msgs/Thing", ros1).unwrap();
        let f = r.fields("geometry_msgs/Thing").unwrap();
        assert_eq!(f.len(), 3, "the constant takes no space");
        assert_eq!(f[0].base, BaseType::Message("std_msgs/Header".into()));
        assert_eq!(f[1].arity, Arity::Fixed(9));
        assert_eq!(f[2].base, BaseType::Message("geometry_msgs/Point".into()));
        let ros2 = "builtin_interfaces/Time stamp\nstring<=8 name\nint32[<=4] values\nfloat64 x 1.5\n\
                    ===\nMSG: builtin_interfaces/msg/Time\nint32 sec\nuint32 nanosec\n";
        let r = Registry::parse("pkg/msg/T", ros2).unwrap();
        let f = r.fields("pkg/T").unwrap();
        assert_eq!(f[1].base, BaseType::Primitive(Primitive::String));
        assert_eq!(f[2].arity, Arity::Sequence);
        assert_eq!(f[3].name, "x", "a default value is not a constant");
        assert!(r.fields("builtin_interfaces/Time").is_ok());
    }

    #[test]
    fn undefined_nested_types_are_an_error() {
        let err = Registry::parse("a/B", "c/D d\n").unwrap_err().to_string();
        assert!(err.contains("c/D") && err.contains("`d`"), "{err}");
    }
}
