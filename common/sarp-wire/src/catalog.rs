//! The registry of wire types by name: how a recording is decoded without knowing its writer.

use crate::codec::{decode, decode_json, DecodeError, DecodeErrorKind, Encoding};
use crate::messages::*;
use crate::perception::RawPerception;
use crate::{Envelope, WireType};

/// Every type name the system publishes.
pub const TYPE_NAMES: &[&str] = &[
    <Envelope<LocalSceneGraph>>::TYPE_NAME,
    <Envelope<GraphDelta>>::TYPE_NAME,
    <Envelope<GraphSnapshot>>::TYPE_NAME,
    <Envelope<LikelihoodRequest>>::TYPE_NAME,
    <Envelope<LikelihoodReply>>::TYPE_NAME,
    <Envelope<Observation>>::TYPE_NAME,
    <Envelope<Command>>::TYPE_NAME,
    <Envelope<TaskEvent>>::TYPE_NAME,
    <Envelope<Status>>::TYPE_NAME,
    <Envelope<Ping>>::TYPE_NAME,
    RawPerception::TYPE_NAME,
];

fn to_value<T: serde::Serialize>(v: T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

fn via<T: WireType>(
    key: &str,
    enc: Encoding,
    bytes: &[u8],
) -> Result<serde_json::Value, DecodeError> {
    match enc {
        Encoding::Bincode => decode::<T>(key, bytes).map(to_value),
        Encoding::Json => decode_json::<T>(key, T::TYPE_NAME, bytes).map(to_value),
    }
}

/// Decodes a payload of the named type into JSON, e.g. for `sarp mcap cat`.
pub fn to_json(
    type_name: &str,
    encoding: Encoding,
    key: &str,
    bytes: &[u8],
) -> Result<serde_json::Value, DecodeError> {
    match type_name {
        "sarp.LocalSceneGraph" => via::<Envelope<LocalSceneGraph>>(key, encoding, bytes),
        "sarp.GraphDelta" => via::<Envelope<GraphDelta>>(key, encoding, bytes),
        "sarp.GraphSnapshot" => via::<Envelope<GraphSnapshot>>(key, encoding, bytes),
        "sarp.LikelihoodRequest" => via::<Envelope<LikelihoodRequest>>(key, encoding, bytes),
        "sarp.LikelihoodReply" => via::<Envelope<LikelihoodReply>>(key, encoding, bytes),
        "sarp.Observation" => via::<Envelope<Observation>>(key, encoding, bytes),
        "sarp.Command" => via::<Envelope<Command>>(key, encoding, bytes),
        "sarp.TaskEvent" => via::<Envelope<TaskEvent>>(key, encoding, bytes),
        "sarp.Status" => via::<Envelope<Status>>(key, encoding, bytes),
        "sarp.Ping" => via::<Envelope<Ping>>(key, encoding, bytes),
        "sarp.RawPerception" => via::<RawPerception>(key, encoding, bytes),
        _ if encoding == Encoding::Json => decode_json::<serde_json::Value>(key, type_name, bytes),
        _ => Err(DecodeError::new(
            key,
            type_name,
            DecodeErrorKind::UnknownType,
        )),
    }
}
