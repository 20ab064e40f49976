//! Writing bus traffic to MCAP.

use crate::foxglove::{Converter, FoxgloveChannels};
use crate::ros2::{Ros2Channels, Ros2Converter};
use crate::{McapError, LIVELINESS_PREFIX};
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

/// Uncompressed chunk size: 256 KiB, about a second of a busy 20-robot fleet.
pub const DEFAULT_CHUNK_SIZE: u64 = 256 * 1024;

/// One message as the recorder received it.
#[derive(Debug, Clone)]
pub struct Incoming {
    pub key: String,
    /// The Zenoh encoding string, e.g. `application/octet-stream;sarp.Status`.
    pub zenoh_encoding: String,
    pub payload: Vec<u8>,
    pub log_time_ns: u64,
}

impl Incoming {
    /// A liveliness change of token `key` (`alive` = put, else delete).
    pub fn liveliness(key: &str, alive: bool, log_time_ns: u64) -> Self {
        let kind = if alive { "put" } else { "delete" };
        Self {
            key: format!("{LIVELINESS_PREFIX}{key}"),
            zenoh_encoding: "application/json;sarp.Liveliness".into(),
            payload: format!("{{\"kind\":\"{kind}\"}}").into_bytes(),
            log_time_ns,
        }
    }
}

/// How an incoming message is classified for its channel: (MCAP message encoding, sarp type).
pub(crate) fn classify<'a>(key: &str, zenoh_encoding: &'a str) -> (&'a str, Option<String>) {
    let (mime, schema) = match zenoh_encoding.split_once(';') {
        Some((m, s)) if !s.is_empty() => (m, Some(s.to_owned())),
        Some((m, _)) => (m, None),
        None => (zenoh_encoding, None),
    };
    let sarp_type = schema.or_else(|| sarp_wire::keys::type_of_key(key).map(str::to_owned));
    let encoding = match mime {
        "application/octet-stream" if sarp_type.is_some() => "bincode",
        "application/json" | "text/json" => "json",
        other => other,
    };
    (encoding, sarp_type)
}

impl Converter {
    /// One message as it came off the bus: its key (or `@liveliness/<key>`, see
    /// [`Incoming::liveliness`]), its Zenoh encoding string and its bytes. What
    /// `recorder --foxglove` and the live view (`fleet-monitor --foxglove-ws`) feed in.
    pub fn on_sample(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Vec<crate::foxglove::FoxgloveMessage> {
        let (encoding, sarp_type) = classify(key, zenoh_encoding);
        self.on_message(key, sarp_type.as_deref(), encoding, payload, log_time_ns)
    }
}

fn publish_time(payload: &[u8], encoding: &str, log_time_ns: u64) -> u64 {
    match encoding {
        "bincode" => sarp_wire::envelope::peek_header(payload).map(|h| h.stamp_ns),
        "json" => serde_json::from_slice::<serde_json::Value>(payload)
            .ok()
            .and_then(|v| v.get("stamp_ns").and_then(|s| s.as_u64())),
        _ => None,
    }
    .unwrap_or(log_time_ns)
}

/// One channel of a recording: its id, the last sequence number, its MCAP message encoding.
struct Channel {
    id: u16,
    sequence: u32,
    bincode: bool,
    json: bool,
}

/// Writes messages to an MCAP file, one channel per (key, Zenoh encoding).
///
/// The channel of a message is found by two lookups on borrowed strings (key, then encoding),
/// so a message on a known channel costs no allocation: the writer is on the recorder's hot
/// path (`sarp bench recorder` measures it against a bare `mcap::Writer`).
pub struct RecordingWriter<W: Write + Seek> {
    writer: Writer<W>,
    channels: HashMap<String, Vec<(String, Channel)>>,
    written: u64,
    foxglove: Option<(Converter, FoxgloveChannels)>,
    ros2: Option<(Ros2Converter, Ros2Channels)>,
    /// Messages the ROS 2 view could not decode (their raw copies are written).
    ros2_undecodable: u64,
}

impl<W: Write + Seek> RecordingWriter<W> {
    /// A writer with [`DEFAULT_CHUNK_SIZE`] chunks.
    pub fn new(w: W) -> Result<Self, McapError> {
        Self::with_chunk_size(w, DEFAULT_CHUNK_SIZE)
    }

    /// Smaller chunks lose less when the recorder is killed (the open chunk is in memory);
    /// larger ones compress better.
    pub fn with_chunk_size(w: W, chunk_size: u64) -> Result<Self, McapError> {
        let writer = WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(chunk_size))
            .profile("sarp")
            .library(concat!("sarp-mcap ", env!("CARGO_PKG_VERSION")))
            .create(w)?;
        Ok(Self {
            writer,
            channels: HashMap::new(),
            written: 0,
            foxglove: None,
            ros2: None,
            ros2_undecodable: 0,
        })
    }

    /// Also writes the Foxglove topics each message causes, right after it (live
    /// `recorder --foxglove`). The raw channels are written exactly as without it, and
    /// [`written`](Self::written) still counts raw messages only.
    pub fn with_foxglove(mut self, converter: Converter) -> Self {
        self.foxglove = Some((converter, FoxgloveChannels::default()));
        self
    }

    /// Also writes the ROS 2 topics each message causes (`sarp_mcap::ros2`: CDR channels with
    /// `ros2msg` schemas), right after it (live `recorder --ros2`).
    pub fn with_ros2(mut self, converter: Ros2Converter) -> Self {
        self.ros2 = Some((converter, Ros2Channels::default()));
        self
    }

    /// Appends one message.
    pub fn write(&mut self, msg: &Incoming) -> Result<(), McapError> {
        self.write_parts(&msg.key, &msg.zenoh_encoding, &msg.payload, msg.log_time_ns)
    }

    /// Appends one message given by its parts (what [`Incoming`] holds), borrowed.
    pub fn write_parts(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<(), McapError> {
        let known = self
            .channels
            .get_mut(key)
            .and_then(|v| v.iter_mut().find(|(e, _)| e == zenoh_encoding))
            .map(|(_, c)| {
                c.sequence += 1;
                (c.id, c.sequence, c.bincode, c.json)
            });
        let (channel_id, sequence, bincode, json) = match known {
            Some(c) => c,
            None => self.add_channel(key, zenoh_encoding)?,
        };
        let encoding = if bincode {
            "bincode"
        } else if json {
            "json"
        } else {
            ""
        };
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time: log_time_ns,
            publish_time: publish_time(payload, encoding, log_time_ns),
        };
        self.writer.write_to_known_channel(&header, payload)?;
        self.written += 1;
        if let Some((converter, channels)) = self.foxglove.as_mut() {
            for m in converter.on_sample(key, zenoh_encoding, payload, log_time_ns) {
                channels.write(&mut self.writer, &m)?;
            }
        }
        if let Some((converter, channels)) = self.ros2.as_mut() {
            match converter.on_sample(key, zenoh_encoding, payload, log_time_ns) {
                Ok(out) => {
                    for m in out {
                        channels.write(&mut self.writer, &m)?;
                    }
                }
                Err(_) => self.ros2_undecodable += 1,
            }
        }
        Ok(())
    }

    fn add_channel(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
    ) -> Result<(u16, u32, bool, bool), McapError> {
        let (encoding, sarp_type) = classify(key, zenoh_encoding);
        let mut metadata = BTreeMap::new();
        if let Some(t) = &sarp_type {
            metadata.insert("sarp_type".to_owned(), t.clone());
        }
        if encoding == "bincode" {
            metadata.insert("bincode_config".to_owned(), "standard".to_owned());
        }
        metadata.insert("zenoh_encoding".to_owned(), zenoh_encoding.to_owned());
        let id = self.writer.add_channel(0, key, encoding, &metadata)?;
        let channel = Channel {
            id,
            sequence: 0,
            bincode: encoding == "bincode",
            json: encoding == "json",
        };
        let out = (id, 0, channel.bincode, channel.json);
        self.channels
            .entry(key.to_owned())
            .or_default()
            .push((zenoh_encoding.to_owned(), channel));
        Ok(out)
    }

    /// Raw messages written.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Foxglove messages written (0 without [`with_foxglove`](Self::with_foxglove)).
    pub fn foxglove_written(&self) -> u64 {
        self.foxglove.as_ref().map_or(0, |(_, c)| c.written())
    }

    /// ROS 2 messages written (0 without [`with_ros2`](Self::with_ros2)).
    pub fn ros2_written(&self) -> u64 {
        self.ros2.as_ref().map_or(0, |(_, c)| c.written())
    }

    /// Closes the open chunk and flushes the sink: everything written so far survives a
    /// killed process (a reader without the summary reads up to the last complete chunk).
    pub fn flush(&mut self) -> Result<(), McapError> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the summary and index; the file is complete after this. Returns the sink.
    pub fn finish(mut self) -> Result<W, McapError> {
        self.writer.finish()?;
        Ok(self.writer.into_inner())
    }
}
