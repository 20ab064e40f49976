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
/// the envelope's schema version.
pub fn decode<T: WireType>(key: &str, bytes: &[u8]) -> Result<T, DecodeError> {
    decode_as(key, T::TYPE_NAME, bytes)
}

/// Like [`decode`] but with an explicit type name for messages, for types outside the catalog.
pub fn decode_as<T: serde::de::DeserializeOwned>(
    key: &str,
    type_name: &str,
    bytes: &[u8],
) -> Result<T, DecodeError> {
    let err = |kind| DecodeError {
        key: key.to_owned(),
        type_name: type_name.to_owned(),
        kind,
    };
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(err(DecodeErrorKind::TooLarge { bytes: bytes.len() }));
    }
    // Every envelope starts with its schema version (a varint u16): check it first, so that a
    // peer on another version gets a clear message rather than a confusing field error.
    if type_name != "sarp.RawPerception" {
        if let Ok((found, _)) = bincode::decode_from_slice::<u16, _>(bytes, limited()) {
            if found != crate::SCHEMA_VERSION {
                return Err(err(DecodeErrorKind::SchemaVersion {
                    found,
                    expected: crate::SCHEMA_VERSION,
                }));
            }
        }
    }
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
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError {
            key: key.to_owned(),
            type_name: type_name.to_owned(),
            kind: DecodeErrorKind::TooLarge { bytes: bytes.len() },
        });
    }
    serde_json::from_slice(bytes).map_err(|e| DecodeError {
        key: key.to_owned(),
        type_name: type_name.to_owned(),
        kind: DecodeErrorKind::Json {
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        },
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
    fn decode_caps_huge_length_prefixes() {
        // this schema, sender length 2^40 as a varint: must fail fast, not allocate.
        let bytes = [crate::SCHEMA_VERSION as u8, 0xFD, 0, 0, 0, 0, 0, 1, 0];
        let e = decode::<Envelope<Ping>>("k", &bytes).unwrap_err();
        assert!(matches!(e.kind, DecodeErrorKind::Bincode(_)), "{e}");
    }
}
