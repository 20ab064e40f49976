//! Codecs: bincode 2 (standard config) for internal traffic, JSON for foreign input.
//!
//! Decoding is where untrusted bytes enter a service, so it never panics: every failure is a
//! [`DecodeError`] naming the key expression, the expected type and what was wrong, and the input
//! size is capped before bincode allocates anything.

use crate::WireType;
use bincode::config::{self, Configuration, Limit, LittleEndian, Varint};
use serde::Serialize;
use std::fmt;

/// Largest payload a service will decode (16 MiB). A global snapshot of thousands of instances
/// is well under 1 MiB; anything larger is a bug or an attack.
pub const MAX_MESSAGE_BYTES: usize = 16 * 1024 * 1024;

type Limited = Configuration<LittleEndian, Varint, Limit<MAX_MESSAGE_BYTES>>;

fn limited() -> Limited {
    config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

/// How a payload is encoded on the bus. Mirrors the Zenoh encoding and the MCAP message encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// bincode 2, standard config; MCAP message encoding `bincode`.
    Bincode,
    /// UTF-8 JSON; MCAP message encoding `json`.
    Json,
}

impl Encoding {
    /// The MCAP `message_encoding` string.
    pub fn mcap_name(self) -> &'static str {
        match self {
            Encoding::Bincode => "bincode",
            Encoding::Json => "json",
        }
    }

    pub fn from_mcap_name(name: &str) -> Option<Self> {
        match name {
            "bincode" => Some(Encoding::Bincode),
            "json" => Some(Encoding::Json),
            _ => None,
        }
    }
}

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("cannot decode {type_name} from {key}: {kind}")]
pub struct DecodeError {
    /// The key expression the payload arrived on (or the MCAP topic).
    pub key: String,
    pub type_name: String,
    pub kind: DecodeErrorKind,
}

impl DecodeError {
    /// What went wrong with a payload of `type_name` on `key`.
    pub fn new(key: &str, type_name: &str, kind: DecodeErrorKind) -> Self {
        Self {
            key: key.to_owned(),
            type_name: type_name.to_owned(),
            kind,
        }
    }
}

/// The size cap every decoder checks first.
fn check_size(key: &str, type_name: &str, bytes: &[u8]) -> Result<(), DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        let kind = DecodeErrorKind::TooLarge { bytes: bytes.len() };
        return Err(DecodeError::new(key, type_name, kind));
    }
    Ok(())
}

#[derive(Debug, Clone, PartialEq)]
pub enum DecodeErrorKind {
    TooLarge {
        bytes: usize,
    },
    Bincode(String),
    TrailingBytes {
        consumed: usize,
        total: usize,
    },
    Json {
        line: usize,
        column: usize,
        message: String,
    },
    SchemaVersion {
        found: u16,
        expected: u16,
    },
    UnknownType,
    Invalid(String),
}

impl fmt::Display for DecodeErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooLarge { bytes } => {
                write!(
                    f,
                    "payload of {bytes} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit"
                )
            }
            Self::Bincode(m) => write!(f, "invalid bincode: {m}"),
            Self::TrailingBytes { consumed, total } => {
                write!(
                    f,
                    "{} trailing bytes after a valid message of {consumed} bytes",
                    total - consumed
                )
            }
            Self::Json {
                line,
                column,
                message,
            } => {
                write!(f, "invalid JSON at line {line} column {column}: {message}")
            }
            Self::SchemaVersion { found, expected } => {
                write!(f, "schema version {found}, this build speaks {expected}")
            }
            Self::UnknownType => write!(f, "unknown wire type"),
            Self::Invalid(m) => write!(f, "{m}"),
        }
    }
}

/// Encodes with bincode 2, standard config.
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    // Encoding our own types cannot fail: they hold only strings, numbers, vectors and enums
    // (no maps with non-string keys, no serde attributes that bincode rejects). A failure here
    // is a programming error in this crate, caught by the round-trip property tests.
    bincode::serde::encode_to_vec(value, config::standard())
        .expect("wire types always encode with bincode")
}

/// Decodes a bincode payload of type `T` received on `key`, checking size, trailing bytes and
/// the envelope's schema version. Bytes of an older version this build still reads
/// ([`OLDEST_READABLE_SCHEMA_VERSION`](crate::OLDEST_READABLE_SCHEMA_VERSION)) decode with that
/// version's layout where `T`'s changed since ([`WireType::decode_older`]).
pub fn decode<T: WireType>(key: &str, bytes: &[u8]) -> Result<T, DecodeError> {
    let found = check_size_and_version(key, T::TYPE_NAME, bytes)?;
    if let Some(found) = found.filter(|&v| v != crate::SCHEMA_VERSION) {
        if let Some(older) = T::decode_older(found, key, bytes) {
            return older;
        }
    }
    decode_body_as(key, T::TYPE_NAME, bytes)
}

/// Like [`decode`] but with an explicit type name for messages, for types outside the catalog
/// (read with today's layout only).
pub fn decode_as<T: serde::de::DeserializeOwned>(
    key: &str,
    type_name: &str,
    bytes: &[u8],
) -> Result<T, DecodeError> {
    check_size_and_version(key, type_name, bytes)?;
    decode_body_as(key, type_name, bytes)
}

/// The size cap, and the schema version every envelope starts with (a varint u16): checked
/// first, so that a peer on another version gets a clear message rather than a confusing field
/// error. Returns the version found (`None` for the foreign perception input, which has none,
/// or bytes too short to hold one).
fn check_size_and_version(
    key: &str,
    type_name: &str,
    bytes: &[u8],
) -> Result<Option<u16>, DecodeError> {
    check_size(key, type_name, bytes)?;
    if type_name == "sarp.RawPerception" {
        return Ok(None);
    }
    match bincode::decode_from_slice::<u16, _>(bytes, limited()) {
        Ok((found, _)) => {
            if !(crate::OLDEST_READABLE_SCHEMA_VERSION..=crate::SCHEMA_VERSION).contains(&found) {
                let kind = DecodeErrorKind::SchemaVersion {
                    found,
                    expected: crate::SCHEMA_VERSION,
                };
                return Err(DecodeError::new(key, type_name, kind));
            }
            Ok(Some(found))
        }
        Err(_) => Ok(None),
    }
}

/// Decodes an envelope whose body has an older layout `Old` and converts the body to today's
/// `New`, keeping the header as it came (the older schema version included): what every
/// [`WireType::decode_older`] does once it knows the version's layout.
pub fn decode_older_as<Old, New>(
    key: &str,
    type_name: &str,
    bytes: &[u8],
) -> Result<crate::Envelope<New>, DecodeError>
where
    Old: serde::de::DeserializeOwned + Into<New>,
{
    decode_body_as::<crate::Envelope<Old>>(key, type_name, bytes).map(|e| crate::Envelope {
        schema_version: e.schema_version,
        sender: e.sender,
        seq: e.seq,
        stamp_ns: e.stamp_ns,
        body: e.body.into(),
    })
}

/// Decodes `bytes` as `T` with no version logic: the size cap and trailing bytes only. For the
/// readers of older layouts ([`WireType::decode_older`]).
pub fn decode_body_as<T: serde::de::DeserializeOwned>(
    key: &str,
    type_name: &str,
    bytes: &[u8],
) -> Result<T, DecodeError> {
    check_size(key, type_name, bytes)?;
    let err = |kind| DecodeError::new(key, type_name, kind);
    let (value, consumed) = bincode::serde::decode_from_slice::<T, _>(bytes, limited())
        .map_err(|e| err(DecodeErrorKind::Bincode(e.to_string())))?;
    if consumed != bytes.len() {
        return Err(err(DecodeErrorKind::TrailingBytes {
            consumed,
            total: bytes.len(),
        }));
    }
    Ok(value)
}

/// Encodes as compact JSON.
pub fn encode_json<T: Serialize>(value: &T) -> Vec<u8> {
    serde_json::to_vec(value).expect("wire types always encode as JSON")
}

/// Decodes a JSON payload of type `T` received on `key`.
pub fn decode_json<T: serde::de::DeserializeOwned>(
    key: &str,
    type_name: &str,
    bytes: &[u8],
) -> Result<T, DecodeError> {
    check_size(key, type_name, bytes)?;
    serde_json::from_slice(bytes).map_err(|e| {
        let kind = DecodeErrorKind::Json {
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        };
        DecodeError::new(key, type_name, kind)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Envelope, Ping};

    #[test]
    fn decode_rejects_trailing_bytes_and_other_schema_versions() {
        let msg = Envelope::new(
            "t",
            3,
            4,
            Ping {
                index: 1,
                payload: vec![1, 2, 3],
            },
        );
        let mut bytes = encode(&msg);
        assert_eq!(decode::<Envelope<Ping>>("k", &bytes).unwrap(), msg);
        bytes.push(0);
        let e = decode::<Envelope<Ping>>("sarp/f/selftest", &bytes).unwrap_err();
        assert!(
            matches!(e.kind, DecodeErrorKind::TrailingBytes { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("sarp/f/selftest"));
        let mut other = msg.clone();
        other.schema_version = 99;
        let e = decode::<Envelope<Ping>>("k", &encode(&other)).unwrap_err();
        assert_eq!(
            e.kind,
            DecodeErrorKind::SchemaVersion {
                found: 99,
                expected: crate::SCHEMA_VERSION
            }
        );
    }

    #[test]
    fn version_2_bytes_still_decode_and_older_ones_are_refused() {
        use crate::{GraphDelta, GraphDeltaV2};
        let v2 = GraphDeltaV2 {
            base_version: 4,
            version: 5,
            source_robot: "r1".into(),
            source_seq: 9,
            instances: vec![],
            relations: vec![],
        };
        let mut old = Envelope::new("gf", 7, 8, v2.clone());
        old.schema_version = 2;
        let got = decode::<Envelope<GraphDelta>>("k", &encode(&old)).unwrap();
        assert_eq!(got.body, GraphDelta::from(v2));
        assert!(got.body.removed.is_empty());
        assert_eq!((got.schema_version, got.seq), (2, 7));
        // Versions 2 and 3 of a likelihood request named no images.
        let v3 = crate::LikelihoodRequestV3 {
            task_id: "t".into(),
            kind: crate::LikelihoodKind::Bias,
            request_id: 3,
            target: "Apple".into(),
            min_graph_version: 5,
            waypoints: vec![nalgebra::Point3::new(1.0, 0.0, 2.0)],
            radius_m: 1.5,
        };
        for version in [2, 3] {
            let mut old = Envelope::new("policy.0", 2, 3, v3.clone());
            old.schema_version = version;
            let got = decode::<Envelope<crate::LikelihoodRequest>>("k", &encode(&old)).unwrap();
            assert_eq!(got.body, crate::LikelihoodRequest::from(v3.clone()));
            assert!(got.body.images.is_empty() && got.body.images_wait_ms == 0);
        }
        // A type whose layout did not change reads as today's.
        let mut ping = Envelope::new(
            "t",
            1,
            2,
            Ping {
                index: 3,
                payload: vec![],
            },
        );
        ping.schema_version = 2;
        assert_eq!(decode::<Envelope<Ping>>("k", &encode(&ping)).unwrap(), ping);
        // Today's delta is not misread as version 2's, nor version 2's as today's.
        let mut today = Envelope::new("gf", 1, 1, GraphDelta::announcement(3));
        today.body.removed = vec![1, 2];
        today.schema_version = 2;
        assert!(decode::<Envelope<GraphDelta>>("k", &encode(&today)).is_err());
        ping.schema_version = 1;
        let e = decode::<Envelope<Ping>>("k", &encode(&ping)).unwrap_err();
        assert!(
            matches!(e.kind, DecodeErrorKind::SchemaVersion { found: 1, .. }),
            "{e}"
        );
    }

    #[test]
    fn decode_caps_huge_length_prefixes() {
        // this schema, sender length 2^40 as a varint: must fail fast, not allocate.
        let bytes = [crate::SCHEMA_VERSION as u8, 0xFD, 0, 0, 0, 0, 0, 1, 0];
        let e = decode::<Envelope<Ping>>("k", &bytes).unwrap_err();
        assert!(matches!(e.kind, DecodeErrorKind::Bincode(_)), "{e}");
    }
}
