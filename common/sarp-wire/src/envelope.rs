//! The envelope: the header that lets receivers detect loss, duplication and reordering.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Bumped whenever any wire type changes layout. Receivers reject other versions instead of
/// misreading bytes (bincode is not self-describing). Version 2 (2026-12-15): a
/// [`LikelihoodRequest`](crate::LikelihoodRequest) says what it asks for (`kind`). Version 3
/// (2026-12-20): a [`GraphDelta`](crate::GraphDelta) carries the instances it forgets
/// (`removed`).
pub const SCHEMA_VERSION: u16 = 3;

/// The oldest version this build still reads (the committed recordings and state directories
/// of version 2): [`crate::WireType::decode_older`] reads the types whose layout changed since.
/// Senders always write [`SCHEMA_VERSION`].
pub const OLDEST_READABLE_SCHEMA_VERSION: u16 = 2;

/// Header plus body. `seq` counts per sender from 0, so a receiver can tell a lost message from a
/// late one; `stamp_ns` is the sender's wall clock at publish time (Unix epoch, nanoseconds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope<T> {
    pub schema_version: u16,
    pub sender: String,
    pub seq: u64,
    pub stamp_ns: u64,
    pub body: T,
}

impl<T> Envelope<T> {
    pub fn new(sender: impl Into<String>, seq: u64, stamp_ns: u64, body: T) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            sender: sender.into(),
            seq,
            stamp_ns,
            body,
        }
    }
}

/// The envelope's header fields, readable from any envelope's bytes without knowing the body
/// type (bincode lays the header first). The recorder uses it for MCAP publish times.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EnvelopeHeader {
    pub schema_version: u16,
    pub sender: String,
    pub seq: u64,
    pub stamp_ns: u64,
}

/// Reads the header of a bincode envelope, if `bytes` starts with one of a schema version this
/// build reads.
pub fn peek_header(bytes: &[u8]) -> Option<EnvelopeHeader> {
    let config = bincode::config::standard().with_limit::<4096>();
    let (h, _): (EnvelopeHeader, usize) = bincode::serde::decode_from_slice(bytes, config).ok()?;
    (OLDEST_READABLE_SCHEMA_VERSION..=SCHEMA_VERSION)
        .contains(&h.schema_version)
        .then_some(h)
}

/// What [`SeqTracker::observe`] concluded about one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The next expected number (or the first message of a sender).
    InOrder,
    /// Numbers were skipped: `missing` messages are (so far) lost.
    Gap { missing: u64 },
    /// A number at or below the last seen one: a duplicate or a late arrival.
    Duplicate,
}

/// Per-sender sequence bookkeeping: counts gaps and duplicates, as the system rules require of
/// every receiver.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeqTracker {
    pub last_seq: BTreeMap<String, u64>,
    pub received: u64,
    pub gaps: u64,
    pub missing: u64,
    pub duplicates: u64,
}

impl SeqTracker {
    pub fn observe(&mut self, sender: &str, seq: u64) -> SeqVerdict {
        self.received += 1;
        let verdict = match self.last_seq.get(sender) {
            None => SeqVerdict::InOrder,
            Some(&last) if seq == last.wrapping_add(1) => SeqVerdict::InOrder,
            Some(&last) if seq > last => SeqVerdict::Gap {
                missing: seq - last - 1,
            },
            Some(_) => SeqVerdict::Duplicate,
        };
        match verdict {
            SeqVerdict::InOrder => {
                self.last_seq.insert(sender.to_owned(), seq);
            }
            SeqVerdict::Gap { missing } => {
                self.gaps += 1;
                self.missing += missing;
                self.last_seq.insert(sender.to_owned(), seq);
            }
            SeqVerdict::Duplicate => self.duplicates += 1,
        }
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_readable_from_any_envelope() {
        let e = Envelope::new("svc", 41, 99, vec![1u8, 2, 3]);
        let bytes = crate::codec::encode(&e);
        let h = peek_header(&bytes).unwrap();
        assert_eq!((h.sender.as_str(), h.seq, h.stamp_ns), ("svc", 41, 99));
        assert_eq!(peek_header(b"{\"json\": true}"), None);
    }

    #[test]
    fn tracker_counts_gaps_and_duplicates_per_sender() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe("a", 0), SeqVerdict::InOrder);
        assert_eq!(t.observe("a", 1), SeqVerdict::InOrder);
        assert_eq!(t.observe("b", 7), SeqVerdict::InOrder);
        assert_eq!(t.observe("a", 4), SeqVerdict::Gap { missing: 2 });
        assert_eq!(t.observe("a", 3), SeqVerdict::Duplicate);
        assert_eq!(t.observe("b", 8), SeqVerdict::InOrder);
        assert_eq!((t.received, t.gaps, t.missing, t.duplicates), (6, 1, 2, 1));
        assert_eq!(t.last_seq["a"], 4);
    }
}
