//! Reading SARP recordings (and any MCAP file) back.

use crate::{McapError, LIVELINESS_PREFIX};
use mcap::read::Options;
use sarp_wire::codec::{DecodeError, Encoding};
use std::collections::BTreeMap;
use std::path::Path;

/// One recorded message, owned.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    pub topic: String,
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub message_encoding: String,
    /// The channel's `sarp_type` metadata, if any.
    pub sarp_type: Option<String>,
    pub zenoh_encoding: Option<String>,
    pub data: Vec<u8>,
}

impl RecordedMessage {
    pub fn is_liveliness(&self) -> bool {
        self.topic.starts_with(LIVELINESS_PREFIX)
    }

    /// The message as JSON: decoded with the wire catalog when its type is known, parsed when
    /// it is JSON, else an error.
    pub fn to_json(&self) -> Result<serde_json::Value, DecodeError> {
        let enc = Encoding::from_mcap_name(&self.message_encoding);
        match (&self.sarp_type, enc) {
            (Some(t), Some(enc)) if t != "sarp.Liveliness" => {
                sarp_wire::catalog::to_json(t, enc, &self.topic, &self.data)
            }
            (_, Some(Encoding::Json)) => {
                sarp_wire::codec::decode_json(&self.topic, "json", &self.data)
            }
            _ => Err(DecodeError::new(
                &self.topic,
                self.sarp_type.as_deref().unwrap_or_default(),
                sarp_wire::codec::DecodeErrorKind::UnknownType,
            )),
        }
    }
}

/// Per-channel figures of a recording.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub sarp_type: Option<String>,
    pub messages: u64,
}

/// What `sarp mcap info` prints.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RecordingInfo {
    pub messages: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub channels: Vec<ChannelInfo>,
    /// Whether the file had a summary (a recorder that was killed leaves none).
    pub has_summary: bool,
    /// The summary's message count, when there is one.
    pub summary_messages: Option<u64>,
    /// Why reading stopped early, for a truncated file.
    pub truncated: Option<String>,
}

/// A whole recording in memory.
pub struct Recording {
    pub messages: Vec<RecordedMessage>,
    pub info: RecordingInfo,
}

impl Recording {
    pub fn open(path: &Path) -> Result<Self, McapError> {
        let bytes = std::fs::read(path).map_err(|e| McapError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_bytes(&bytes).map_err(|e| match e {
            McapError::Mcap(m) => McapError::Format {
                path: path.display().to_string(),
                message: m.to_string(),
            },
            McapError::Format { message, .. } => McapError::Format {
                path: path.display().to_string(),
                message,
            },
            other => other,
        })
    }

    /// Reads every message in file order. A file without a summary or cut short is read up to
    /// the last complete record; `info.truncated` says why it stopped.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, McapError> {
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(McapError::Format {
                path: String::new(),
                message: "not an MCAP file (it does not start with the MCAP magic bytes)".into(),
            });
        }
        let summary = mcap::Summary::read(bytes).ok().flatten();
        let stream = mcap::MessageStream::new_with_options(bytes, Options::IgnoreEndMagic.into())?;
        let mut messages = Vec::new();
        let mut truncated = None;
        for m in stream {
            match m {
                Ok(m) => {
                    let meta = &m.channel.metadata;
                    messages.push(RecordedMessage {
                        topic: m.channel.topic.clone(),
                        channel_id: m.channel.id,
                        sequence: m.sequence,
                        log_time_ns: m.log_time,
                        publish_time_ns: m.publish_time,
                        message_encoding: m.channel.message_encoding.clone(),
                        sarp_type: meta.get("sarp_type").cloned(),
                        zenoh_encoding: meta.get("zenoh_encoding").cloned(),
                        data: m.data.into_owned(),
                    });
                }
                Err(e) => {
                    truncated = Some(e.to_string());
                    break;
                }
            }
        }
        if summary.is_none() && truncated.is_none() {
            truncated = Some("no summary section (the recorder did not finish the file)".into());
        }
        let mut per_channel: BTreeMap<u16, ChannelInfo> = BTreeMap::new();
        for m in &messages {
            per_channel
                .entry(m.channel_id)
                .or_insert_with(|| ChannelInfo {
                    id: m.channel_id,
                    topic: m.topic.clone(),
                    message_encoding: m.message_encoding.clone(),
                    sarp_type: m.sarp_type.clone(),
                    messages: 0,
                })
                .messages += 1;
        }
        let info = RecordingInfo {
            messages: messages.len() as u64,
            start_ns: messages.iter().map(|m| m.log_time_ns).min(),
            end_ns: messages.iter().map(|m| m.log_time_ns).max(),
            channels: per_channel.into_values().collect(),
            has_summary: summary.is_some(),
            summary_messages: summary
                .as_ref()
                .and_then(|s| s.stats.as_ref())
                .map(|s| s.message_count),
            truncated,
        };
        Ok(Self { messages, info })
    }

    /// Messages whose topic matches a Zenoh-style key expression (`*` one chunk, `**` any).
    pub fn matching<'a>(&'a self, pattern: &str) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        let pattern = pattern.to_owned();
        self.messages
            .iter()
            .filter(move |m| key_matches(&pattern, &m.topic))
    }
}

/// Whether `key` matches the key expression `pattern` (`*` = one chunk, `**` = zero or more
/// chunks). Enough for topic filters; Zenoh's full syntax (`$*`) is not needed here.
pub fn key_matches(pattern: &str, key: &str) -> bool {
    fn go(p: &[&str], k: &[&str]) -> bool {
        match (p.first(), k.first()) {
            (None, None) => true,
            (Some(&"**"), _) => go(&p[1..], k) || (!k.is_empty() && go(p, &k[1..])),
            (Some(&"*"), Some(_)) => go(&p[1..], &k[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &k[1..]),
            _ => false,
        }
    }
    let p: Vec<&str> = pattern.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    go(&p, &k)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{Incoming, RecordingWriter};
    use sarp_wire::codec::encode;
    use sarp_wire::{Envelope, Ping};
    use std::io::Cursor;

    fn ping(i: u64) -> Incoming {
        Incoming {
            key: "sarp/f/selftest".into(),
            zenoh_encoding: "application/octet-stream;sarp.Ping".into(),
            payload: encode(&Envelope::new(
                "t",
                i,
                1_000 + i,
                Ping {
                    index: i,
                    payload: vec![i as u8; 64],
                },
            )),
            log_time_ns: 2_000 + i,
        }
    }

    fn record(n: u64) -> Vec<u8> {
        let mut w = RecordingWriter::with_chunk_size(Cursor::new(Vec::new()), 16 * 1024).unwrap();
        for i in 0..n {
            w.write(&ping(i)).unwrap();
        }
        w.write(&Incoming {
            key: "sarp/f/robot/r1/perception/raw".into(),
            zenoh_encoding: "application/json".into(),
            payload: br#"{"robot_id":"r1","stamp_ns":77}"#.to_vec(),
            log_time_ns: 5,
        })
        .unwrap();
        w.write(&Incoming::liveliness("sarp/f/robot/r1/alive", true, 6))
            .unwrap();
        w.finish().unwrap().into_inner()
    }

    #[test]
    fn what_is_written_reads_back_with_types_and_times() {
        let bytes = record(50);
        let rec = Recording::from_bytes(&bytes).unwrap();
        assert_eq!(rec.info.messages, 52);
        assert_eq!(rec.info.summary_messages, Some(52));
        assert!(rec.info.truncated.is_none());
        let pings: Vec<_> = rec.matching("sarp/*/selftest").collect();
        assert_eq!(pings.len(), 50);
        for (i, m) in pings.iter().enumerate() {
            assert_eq!(m.sarp_type.as_deref(), Some("sarp.Ping"));
            assert_eq!(m.message_encoding, "bincode");
            assert_eq!(m.sequence as usize, i);
            assert_eq!(m.publish_time_ns, 1_000 + i as u64);
            assert_eq!(m.to_json().unwrap()["body"]["index"], i as u64);
        }
        let raw = rec.matching("sarp/**/raw").next().unwrap();
        assert_eq!(raw.message_encoding, "json");
        assert_eq!(raw.sarp_type.as_deref(), Some("sarp.RawPerception"));
        assert_eq!(raw.publish_time_ns, 77);
        assert!(rec.messages.last().unwrap().is_liveliness());
    }

    #[test]
    fn a_truncated_file_reads_up_to_the_cut() {
        let bytes = record(3000);
        let cut = &bytes[..bytes.len() / 2];
        let rec = Recording::from_bytes(cut).unwrap();
        assert!(rec.info.truncated.is_some());
        assert!(!rec.info.has_summary);
        assert!(rec.info.messages < 3002);
        assert!(
            rec.info.messages > 100,
            "only {} messages survived",
            rec.info.messages
        );
        // What was read is an in-order prefix.
        for (i, m) in rec.messages.iter().enumerate() {
            assert_eq!(m.sequence as usize, i);
        }
    }

    #[test]
    fn a_file_that_is_not_mcap_is_an_error() {
        for bytes in [&b""[..], b"not an mcap file at all", b"\x89MCA"] {
            assert!(matches!(
                Recording::from_bytes(bytes),
                Err(McapError::Format { .. })
            ));
        }
    }

    #[test]
    fn key_patterns() {
        assert!(key_matches("sarp/**", "sarp/f/graph/delta"));
        assert!(key_matches("sarp/*/graph/delta", "sarp/f/graph/delta"));
        assert!(!key_matches("sarp/*/delta", "sarp/f/graph/delta"));
        assert!(key_matches(
            "sarp/f/**/raw",
            "sarp/f/robot/r1/perception/raw"
        ));
        assert!(key_matches("**", "a"));
    }
}
