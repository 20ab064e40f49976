//! Type descriptions of ROS 2 messages, and what is derived from them: the RIHS01 type hash
//! (REP 2011) that rmw_zenoh puts in every key and token, the DDS type name of those keys, and
//! the `ros2msg` schema text that a rosbag2 MCAP embeds.
//!
//! Each message type is described once, in code ([`crate::msg`] holds the descriptions next to
//! the structs); the hash is computed from the description, never pasted, so a field written
//! wrong shows as a hash that differs from the published one (the crate's tests pin those).

use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// A primitive type of the ROS interface language.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Primitive {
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
    String,
}

impl Primitive {
    /// The `FieldType` id of `type_description_interfaces` (REP 2011).
    fn type_id(self) -> u32 {
        match self {
            Primitive::Int8 => 2,
            Primitive::UInt8 => 3,
            Primitive::Int16 => 4,
            Primitive::UInt16 => 5,
            Primitive::Int32 => 6,
            Primitive::UInt32 => 7,
            Primitive::Int64 => 8,
            Primitive::UInt64 => 9,
            Primitive::Float32 => 10,
            Primitive::Float64 => 11,
            Primitive::Char => 13,
            Primitive::Bool => 15,
            Primitive::Byte => 16,
            Primitive::String => 17,
        }
    }

    /// The name in `.msg` text.
    fn msg_name(self) -> &'static str {
        match self {
            Primitive::Bool => "bool",
            Primitive::Byte => "byte",
            Primitive::Char => "char",
            Primitive::Int8 => "int8",
            Primitive::UInt8 => "uint8",
            Primitive::Int16 => "int16",
            Primitive::UInt16 => "uint16",
            Primitive::Int32 => "int32",
            Primitive::UInt32 => "uint32",
            Primitive::Int64 => "int64",
            Primitive::UInt64 => "uint64",
            Primitive::Float32 => "float32",
            Primitive::Float64 => "float64",
            Primitive::String => "string",
        }
    }
}

/// What one element of a field is: a primitive or another message.
#[derive(Clone, Copy, Debug)]
pub enum Element {
    Primitive(Primitive),
    Nested(&'static TypeDescription),
}

/// A single value, a fixed-size array (`float64[36]`: no count on the wire), or an unbounded
/// sequence (`Point[]`: a u32 count first).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    Single,
    Array(u32),
    Sequence,
}

/// One field of a message, in wire order.
#[derive(Clone, Copy, Debug)]
pub struct Field {
    pub name: &'static str,
    pub element: Element,
    pub shape: Shape,
}

impl Field {
    /// A single primitive.
    pub const fn prim(name: &'static str, p: Primitive) -> Field {
        Field {
            name,
            element: Element::Primitive(p),
            shape: Shape::Single,
        }
    }

    /// A single nested message.
    pub const fn nested(name: &'static str, t: &'static TypeDescription) -> Field {
        Field {
            name,
            element: Element::Nested(t),
            shape: Shape::Single,
        }
    }

    /// The same element as an unbounded sequence.
    pub const fn sequence(self) -> Field {
        Field {
            shape: Shape::Sequence,
            ..self
        }
    }

    /// The same element as a fixed-size array.
    pub const fn array(self, n: u32) -> Field {
        Field {
            shape: Shape::Array(n),
            ..self
        }
    }

    fn type_id(&self) -> u32 {
        let base = match self.element {
            Element::Primitive(p) => p.type_id(),
            Element::Nested(_) => 1,
        };
        base + match self.shape {
            Shape::Single => 0,
            Shape::Array(_) => 48,
            Shape::Sequence => 144,
        }
    }

    fn msg_line(&self) -> String {
        let element = match self.element {
            Element::Primitive(p) => p.msg_name().to_string(),
            Element::Nested(t) => t.msg_name(),
        };
        let shape = match self.shape {
            Shape::Single => String::new(),
            Shape::Array(n) => format!("[{n}]"),
            Shape::Sequence => "[]".into(),
        };
        format!("{element}{shape} {}", self.name)
    }
}

/// A constant of a message (`int32 CUBE=1`): part of the `.msg` text, not of the hash.
#[derive(Clone, Copy, Debug)]
pub struct Constant {
    pub name: &'static str,
    pub primitive: Primitive,
    pub value: &'static str,
}

/// A message type: its full name (`geometry_msgs/msg/PoseStamped`) and its fields in wire order.
#[derive(Debug)]
pub struct TypeDescription {
    pub name: &'static str,
    pub fields: &'static [Field],
    pub constants: &'static [Constant],
}

impl TypeDescription {
    /// The package, `geometry_msgs`.
    pub fn package(&self) -> &'static str {
        self.name.split('/').next().unwrap_or(self.name)
    }

    /// The type's own name, `PoseStamped`.
    pub fn short_name(&self) -> &'static str {
        self.name.rsplit('/').next().unwrap_or(self.name)
    }

    /// The name `.msg` text and rosbag2 schemas use, `geometry_msgs/PoseStamped`.
    pub fn msg_name(&self) -> String {
        format!("{}/{}", self.package(), self.short_name())
    }

    /// The DDS type name in rmw_zenoh's keys and tokens,
    /// `geometry_msgs::msg::dds_::PoseStamped_`.
    pub fn dds_name(&self) -> String {
        format!("{}::msg::dds_::{}_", self.package(), self.short_name())
    }

    /// Every message type this one refers to, directly or not, once each, in the order of first
    /// appearance (depth first), itself excluded.
    pub fn referenced(&'static self) -> Vec<&'static TypeDescription> {
        fn visit(t: &'static TypeDescription, out: &mut Vec<&'static TypeDescription>) {
            for f in t.fields {
                if let Element::Nested(n) = f.element {
                    if !out.iter().any(|o| o.name == n.name) {
                        out.push(n);
                        visit(n, out);
                    }
                }
            }
        }
        let mut out = Vec::new();
        visit(self, &mut out);
        out.retain(|t| t.name != self.name);
        out
    }

    /// The type description as REP 2011 hashes it: JSON of `type_description` and the
    /// `referenced_type_descriptions` sorted by name, written with `", "` and `": "` as Python's
    /// `json.dumps` does (no default values, no constants).
    pub fn hash_json(&'static self) -> String {
        let mut refs = self.referenced();
        refs.sort_by_key(|t| t.name);
        let mut s = String::from("{\"type_description\": ");
        self.write_individual(&mut s);
        s.push_str(", \"referenced_type_descriptions\": [");
        for (i, t) in refs.iter().enumerate() {
            if i > 0 {
                s.push_str(", ");
            }
            t.write_individual(&mut s);
        }
        s.push_str("]}");
        s
    }

    fn write_individual(&self, s: &mut String) {
        // Names are ASCII identifiers and type names: nothing to escape.
        let _ = write!(s, "{{\"type_name\": \"{}\", \"fields\": [", self.name);
        let placeholder = [Field::prim(
            "structure_needs_at_least_one_member",
            Primitive::UInt8,
        )];
        let fields: &[Field] = if self.fields.is_empty() {
            &placeholder
        } else {
            self.fields
        };
        for (i, f) in fields.iter().enumerate() {
            if i > 0 {
                s.push_str(", ");
            }
            let capacity = match f.shape {
                Shape::Array(n) => n,
                _ => 0,
            };
            let nested = match f.element {
                Element::Nested(t) => t.name,
                Element::Primitive(_) => "",
            };
            let _ = write!(
                s,
                "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {capacity}, \
                 \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}",
                f.name,
                f.type_id()
            );
        }
        s.push_str("]}");
    }

    /// The RIHS01 type hash, `RIHS01_` and the hex SHA-256 of [`Self::hash_json`].
    pub fn rihs01(&'static self) -> String {
        let digest = Sha256::digest(self.hash_json().as_bytes());
        let mut s = String::with_capacity(7 + 64);
        s.push_str("RIHS01_");
        for b in digest {
            let _ = write!(s, "{b:02x}");
        }
        s
    }

    /// The type's own `.msg` text: constants, then fields, one a line.
    pub fn msg_text(&self) -> String {
        let mut s = String::new();
        for c in self.constants {
            let _ = writeln!(s, "{} {}={}", c.primitive.msg_name(), c.name, c.value);
        }
        for f in self.fields {
            s.push_str(&f.msg_line());
            s.push('\n');
        }
        s
    }

    /// The `ros2msg` schema of a rosbag2 MCAP: the type's `.msg` text, then each referenced
    /// type's after a line of 80 `=` and `MSG: pkg/Type`.
    pub fn ros2msg_schema(&'static self) -> String {
        let mut s = self.msg_text();
        for t in self.referenced() {
            let _ = write!(
                s,
                "{}\nMSG: {}\n{}",
                "=".repeat(80),
                t.msg_name(),
                t.msg_text()
            );
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    static INNER: TypeDescription = TypeDescription {
        name: "pkg/msg/Inner",
        fields: &[Field::prim("x", Primitive::Float64)],
        constants: &[],
    };
    static OUTER: TypeDescription = TypeDescription {
        name: "pkg/msg/Outer",
        fields: &[
            Field::nested("a", &INNER),
            Field::nested("b", &INNER).sequence(),
            Field::prim("c", Primitive::Float64).array(3),
        ],
        constants: &[Constant {
            name: "ONE",
            primitive: Primitive::Int32,
            value: "1",
        }],
    };

    #[test]
    fn names_split_as_rmw_zenoh_writes_them() {
        assert_eq!(OUTER.package(), "pkg");
        assert_eq!(OUTER.short_name(), "Outer");
        assert_eq!(OUTER.msg_name(), "pkg/Outer");
        assert_eq!(OUTER.dds_name(), "pkg::msg::dds_::Outer_");
    }

    #[test]
    fn a_type_referenced_twice_is_listed_once() {
        let refs: Vec<_> = OUTER.referenced().iter().map(|t| t.name).collect();
        assert_eq!(refs, ["pkg/msg/Inner"]);
    }

    #[test]
    fn the_hash_json_has_type_ids_capacities_and_nested_names() {
        let j = OUTER.hash_json();
        assert!(j.starts_with("{\"type_description\": {\"type_name\": \"pkg/msg/Outer\""));
        // nested 1, sequence of nested 145, array of float64 11 + 48 = 59 with capacity 3
        assert!(j.contains("\"name\": \"a\", \"type\": {\"type_id\": 1, \"capacity\": 0"));
        assert!(j.contains("\"name\": \"b\", \"type\": {\"type_id\": 145,"));
        assert!(j.contains("\"type_id\": 59, \"capacity\": 3"));
        assert!(j.ends_with("\"referenced_type_descriptions\": [{\"type_name\": \"pkg/msg/Inner\", \"fields\": [{\"name\": \"x\", \"type\": {\"type_id\": 11, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}]}"));
        assert_eq!(OUTER.rihs01().len(), 7 + 64);
    }

    #[test]
    fn the_schema_text_appends_each_dependency_once() {
        let s = OUTER.ros2msg_schema();
        assert_eq!(
            s,
            format!(
                "int32 ONE=1\npkg/Inner a\npkg/Inner[] b\nfloat64[3] c\n{}\nMSG: pkg/Inner\nfloat64 x\n",
                "=".repeat(80)
            )
        );
    }
}
