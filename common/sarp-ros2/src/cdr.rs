//! CDR (XCDR1, plain) payloads as rmw_zenoh sends them: the 4-byte encapsulation header, then
//! the message with each primitive aligned to its size counted from after the header.
//!
//! The body's layout is serde's, through the `cdr-encoding` crate (RustDDS's CDR); this module
//! adds the header, a size limit, and errors that name the field a decode failed in (through
//! `serde_path_to_error`). Padding bytes are skipped unread (Fast-CDR leaves garbage in them);
//! a string's or sequence's declared length is only believed as far as the payload's bytes go,
//! so a hostile count fails at the end of the input, not in an allocation.

use crate::msg::Message;
use crate::types::{Element, Shape, TypeDescription};
use byteorder::{BigEndian, LittleEndian};
use cdr_encoding::CdrDeserializer;
use thiserror::Error;

/// The encapsulation header of little-endian plain CDR, what rmw_zenoh writes.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Big-endian plain CDR: read, never written.
pub const HEADER_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// The largest payload decoded: well above any message sarp reads (a Detection3DArray of a
/// thousand boxes with ten hypotheses each is about 4 MB), far below what hurts a service.
pub const MAX_PAYLOAD_BYTES: usize = 16 << 20;

/// Trailing bytes accepted after a message: serializers pad the payload to 4 bytes.
const MAX_TRAILING_PADDING: usize = 3;

/// Why a payload is not a message of the type asked for. Every variant names the type; a body
/// error also names the field path (`detections[0].results[2].hypothesis.class_id`).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CdrError {
    #[error("{type_name}: {len} bytes is shorter than the 4-byte CDR encapsulation header")]
    NoHeader { type_name: &'static str, len: usize },
    #[error("{type_name}: encapsulation {found:02x?} is not plain CDR (00 00 or 00 01)")]
    Encapsulation {
        type_name: &'static str,
        found: [u8; 2],
    },
    #[error("{type_name}: {len} bytes is over the limit of {limit}")]
    TooLarge {
        type_name: &'static str,
        len: usize,
        limit: usize,
    },
    #[error("{type_name}: field `{field}`: {reason}")]
    Field {
        type_name: &'static str,
        field: String,
        reason: String,
    },
    #[error("{type_name}: {trailing} bytes left after the message (a wrong type?)")]
    Trailing {
        type_name: &'static str,
        trailing: usize,
    },
}

/// The CDR payload of `msg`: header and body, little endian.
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&HEADER_LE);
    // Writing to a Vec cannot fail, and every message type here has a fixed serde layout.
    cdr_encoding::to_writer::<M, LittleEndian, _>(&mut out, msg)
        .expect("CDR into a Vec of a fixed-layout message");
    out
}

/// The message of type `M` in `payload`, or why not.
pub fn decode<M: Message>(payload: &[u8]) -> Result<M, CdrError> {
    let type_name = M::description().name;
    if payload.len() < 4 {
        return Err(CdrError::NoHeader {
            type_name,
            len: payload.len(),
        });
    }
    if payload.len() > MAX_PAYLOAD_BYTES {
        return Err(CdrError::TooLarge {
            type_name,
            len: payload.len(),
            limit: MAX_PAYLOAD_BYTES,
        });
    }
    let body = &payload[4..];
    let (msg, used) = match [payload[0], payload[1]] {
        [0x00, 0x01] => body_of::<M, LittleEndian>(body),
        [0x00, 0x00] => body_of::<M, BigEndian>(body),
        found => return Err(CdrError::Encapsulation { type_name, found }),
    }
    .map_err(|(path, reason)| CdrError::Field {
        type_name,
        field: field_path(M::description(), &path),
        reason,
    })?;
    let trailing = body.len() - used;
    if trailing > MAX_TRAILING_PADDING {
        return Err(CdrError::Trailing {
            type_name,
            trailing,
        });
    }
    Ok(msg)
}

fn body_of<M: Message, BO: byteorder::ByteOrder>(
    body: &[u8],
) -> Result<(M, usize), (serde_path_to_error::Path, String)> {
    let mut de = CdrDeserializer::<BO>::new(body);
    match serde_path_to_error::deserialize::<_, M>(&mut de) {
        Ok(m) => Ok((m, de.bytes_consumed())),
        Err(e) => {
            let path = e.path().clone();
            Err((path, e.into_inner().to_string()))
        }
    }
}

/// The field names of a serde path. CDR has no field names, so serde sees every struct as a
/// tuple and the path as indices (`[1][0][3]`); the type description turns them back into
/// names (`detections[0].id`).
fn field_path(ty: &'static TypeDescription, path: &serde_path_to_error::Path) -> String {
    enum At {
        Struct(&'static TypeDescription),
        Elements(Element),
        Leaf,
    }
    let inside = |e: Element| match e {
        Element::Nested(t) => At::Struct(t),
        Element::Primitive(_) => At::Leaf,
    };
    let mut out = String::new();
    let mut at = At::Struct(ty);
    for seg in path.iter() {
        let serde_path_to_error::Segment::Seq { index } = seg else {
            out.push_str(&format!("{seg}"));
            continue;
        };
        at = match at {
            At::Struct(t) => match t.fields.get(*index) {
                Some(f) => {
                    if !out.is_empty() {
                        out.push('.');
                    }
                    out.push_str(f.name);
                    match f.shape {
                        Shape::Single => inside(f.element),
                        Shape::Array(_) | Shape::Sequence => At::Elements(f.element),
                    }
                }
                None => {
                    out.push_str(&format!("[{index}]"));
                    At::Leaf
                }
            },
            At::Elements(e) => {
                out.push_str(&format!("[{index}]"));
                inside(e)
            }
            At::Leaf => {
                out.push_str(&format!("[{index}]"));
                At::Leaf
            }
        };
    }
    if out.is_empty() {
        out.push_str("(the message)");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::geometry_msgs::{Point, PoseStamped};
    use crate::msg::std_msgs::{Header, String as RosString};
    use crate::msg::vision_msgs::{Detection3D, Detection3DArray};

    #[test]
    fn a_string_is_its_length_with_the_nul_then_the_bytes() {
        let b = encode(&RosString { data: "hi".into() });
        assert_eq!(b, [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
        assert_eq!(decode::<RosString>(&b).unwrap().data, "hi");
    }

    #[test]
    fn float64_aligns_to_eight_from_after_the_header() {
        let m = PoseStamped {
            header: Header {
                frame_id: "m".into(),
                ..Header::default()
            },
            ..PoseStamped::default()
        };
        let b = encode(&m);
        // sec, nanosec (8) + len (4) + "m\0" (2) = 14, padded to 16, then 7 float64
        assert_eq!(b.len(), 4 + 16 + 7 * 8);
        assert_eq!(&b[4 + 14..4 + 16], [0, 0]);
        assert_eq!(decode::<PoseStamped>(&b).unwrap(), m);
    }

    #[test]
    fn padding_bytes_are_ignored() {
        let m = PoseStamped {
            header: Header {
                frame_id: "m".into(),
                ..Header::default()
            },
            ..PoseStamped::default()
        };
        let mut b = encode(&m);
        b[4 + 14] = 0xAB;
        b[4 + 15] = 0xCD;
        assert_eq!(decode::<PoseStamped>(&b).unwrap(), m);
    }

    #[test]
    fn big_endian_payloads_decode() {
        let p = Point {
            x: 1.5,
            y: -2.0,
            z: 3.25,
        };
        let mut b = vec![0, 0, 0, 0];
        for v in [p.x, p.y, p.z] {
            b.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(decode::<Point>(&b).unwrap(), p);
    }

    #[test]
    fn errors_name_the_type_and_the_field() {
        let m = Detection3DArray {
            detections: vec![Detection3D {
                id: "box".into(),
                ..Detection3D::default()
            }],
            ..Detection3DArray::default()
        };
        let b = encode(&m);
        let e = decode::<Detection3DArray>(&b[..b.len() - 3]).unwrap_err();
        match &e {
            CdrError::Field {
                type_name, field, ..
            } => {
                assert_eq!(*type_name, "vision_msgs/msg/Detection3DArray");
                assert_eq!(field, "detections[0].id");
            }
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().contains("detections[0].id"), "{e}");
    }

    #[test]
    fn a_million_declared_hypotheses_fail_at_the_end_of_the_input() {
        let m = Detection3DArray {
            detections: vec![Detection3D::default()],
            ..Detection3DArray::default()
        };
        let mut b = encode(&m);
        // header 4 + stamp 8 + "" (4 + 1, padded to 16) + count 4 = 24: the first detection's
        // header is 8 + 5 -> padded, then its results count.
        let results_at = 4 + 8 + 8 + 4 + 8 + 8;
        assert_eq!(&b[results_at..results_at + 4], [0, 0, 0, 0]);
        b[results_at..results_at + 4].copy_from_slice(&1_000_000u32.to_le_bytes());
        let e = decode::<Detection3DArray>(&b).unwrap_err();
        assert!(
            matches!(&e, CdrError::Field { field, .. } if field.starts_with("detections[0].results")),
            "{e}"
        );
    }

    #[test]
    fn headers_sizes_and_trailing_bytes_are_checked() {
        let b = encode(&RosString { data: "x".into() });
        assert!(matches!(
            decode::<RosString>(&b[..2]),
            Err(CdrError::NoHeader { len: 2, .. })
        ));
        let mut bad = b.clone();
        bad[1] = 7;
        assert!(matches!(
            decode::<RosString>(&bad),
            Err(CdrError::Encapsulation { .. })
        ));
        let mut padded = b.clone();
        padded.extend_from_slice(&[0, 0, 0]);
        assert!(decode::<RosString>(&padded).is_ok());
        padded.push(0);
        assert!(matches!(
            decode::<RosString>(&padded),
            Err(CdrError::Trailing { trailing: 4, .. })
        ));
        let huge = vec![0u8; MAX_PAYLOAD_BYTES + 1];
        assert!(matches!(
            decode::<RosString>(&huge),
            Err(CdrError::TooLarge { .. })
        ));
    }
}
