//! Wire types of the SARP system: the envelope, every message on the bus, the codecs and the key
//! expressions.
//!
//! Everything that crosses a process boundary is defined here, in one place, so that a service,
//! the recorder and a replay tool can never disagree on a layout. The crate has no I/O and no
//! async: it is plain data plus pure functions, testable without Zenoh.
//!
//! * [`envelope`]: the header every internal message carries (schema version, sender, sequence
//!   number, time stamp), and [`envelope::SeqTracker`] that counts gaps and duplicates per sender.
//! * [`messages`]: the message bodies (local scene graph, global graph delta and snapshot,
//!   likelihood request and reply, observation, command, task, status).
//! * [`perception`]: the *foreign* perception input (JSON from a scene-graph network) and its
//!   validation into a [`messages::LocalSceneGraph`].
//! * [`codec`]: bincode 2 for internal traffic (with a size limit on decode), JSON for foreign
//!   input; decode failures are typed errors naming the key expression.
//! * [`keys`]: every key expression of the system, built from a fleet and robot id.
//! * [`validate`]: what a receiver refuses and why ([`validate::Reason`], counted as
//!   `rejected.<reason>`): the content checks of every message type and of its key.
//! * [`catalog`]: the registry of wire types by name, used to tag payloads and to turn any
//!   recorded payload back into JSON.

pub mod catalog;
pub mod codec;
pub mod envelope;
pub mod keys;
pub mod messages;
pub mod perception;
pub mod validate;

pub use codec::{DecodeError, Encoding};
pub use envelope::{Envelope, SeqTracker, OLDEST_READABLE_SCHEMA_VERSION, SCHEMA_VERSION};
pub use messages::*;
pub use validate::{Reason, Rejection, Validate};

/// A message type that travels on the bus. The name tags Zenoh payloads (`Encoding` schema) and
/// MCAP channels, so a recording can be decoded without knowing which service wrote it.
pub trait WireType: serde::Serialize + serde::de::DeserializeOwned {
    /// Stable, versioned type name, e.g. `sarp.LocalSceneGraph`.
    const TYPE_NAME: &'static str;

    /// Decodes bytes of an older schema version (at least
    /// [`OLDEST_READABLE_SCHEMA_VERSION`]) whose layout of this type differs from today's;
    /// `None` when the layout did not change (the bytes decode as today's).
    fn decode_older(_version: u16, _key: &str, _bytes: &[u8]) -> Option<Result<Self, DecodeError>> {
        None
    }
}
