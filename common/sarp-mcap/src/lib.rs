//! MCAP recording and reading of SARP bus traffic.
//!
//! Layout of a SARP recording (so that any MCAP tool can read it):
//! * one channel per (key expression, message encoding): the topic is the key expression, the
//!   message encoding is `bincode` (internal traffic) or `json` (foreign input), exactly the
//!   bytes that were on the bus;
//! * schema-less (`schema_id = 0`: bincode has no registered schema encoding), with channel
//!   metadata `sarp_type` (e.g. `sarp.LocalSceneGraph`), `bincode_config` (`standard`) and
//!   `zenoh_encoding` (the Zenoh encoding string as received);
//! * liveliness changes on topics `@liveliness/<token key>`, JSON `{"kind":"put"|"delete"}`;
//! * log time = when the recorder received the message; publish time = the envelope's stamp
//!   (or the JSON input's `stamp_ns`), else the log time;
//! * zstd chunks, message and chunk indexes, statistics and a summary (the defaults of
//!   `mcap::WriteOptions`).
//!
//! The writer is synchronous ([`writer::RecordingWriter`]): one thread owns it.
//!
//! [`foxglove`] adds Foxglove topics (`/map`, `/graph`, `/robots`, `/tf`, `/belief`,
//! `/belief/plot`, `/events`; JSON with Foxglove's JSON schemas) beside the raw channels, made
//! from the recorded messages: offline by [`foxglove::convert`], live by
//! [`writer::RecordingWriter::with_foxglove`]. The raw channels stay as they are.

pub mod foxglove;
pub mod reader;
pub mod ros2;
pub mod writer;

pub use reader::{RecordedMessage, Recording, RecordingInfo};
pub use writer::{Incoming, RecordingWriter};

/// Topic prefix of liveliness events.
pub const LIVELINESS_PREFIX: &str = "@liveliness/";

#[derive(Debug, thiserror::Error)]
pub enum McapError {
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{path}: not a readable MCAP file: {message}")]
    Format { path: String, message: String },
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
}
