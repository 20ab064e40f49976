//! The envelope: the header that lets receivers detect loss, duplication and reordering.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Bumped whenever any wire type changes layout. Receivers reject other versions instead of
/// misreading bytes (bincode is not self-describing). Version 2: a
/// [`LikelihoodRequest`](crate::LikelihoodRequest) says what it asks for (`kind`). Version 3:
/// a [`GraphDelta`](crate::GraphDelta) carries the instances it forgets
/// (`removed`). Version 4: a [`LikelihoodRequest`](crate::LikelihoodRequest)
/// names the images its answer must include (`images`, `images_wait_ms`).
pub const SCHEMA_VERSION: u16 = 4;

/// The oldest version this build still reads (the committed recordings and state directories
/// of versions 2 and 3): [`crate::WireType::decode_older`] reads the types whose layout changed since.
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
    /// A number at or below the last accepted one, stamped no later than it: a duplicate or a
    /// late arrival, sent before what was already accepted (`stale_seq`).
    Duplicate { last: u64 },
    /// A number at or below the last accepted one but stamped later: the sender restarted
    /// (its numbers start again from 0) and this is its new count.
    Restart,
}

impl SeqVerdict {
    /// Whether the message is to be used: all but [`SeqVerdict::Duplicate`].
    pub fn is_fresh(self) -> bool {
        !matches!(self, SeqVerdict::Duplicate { .. })
    }
}

/// How many (sender, key) pairs a [`SeqTracker`] remembers: ids made up by a hostile peer
/// cannot grow it past this; beyond it the pair heard from least recently is forgotten (its
/// next message counts as a first one).
pub const MAX_TRACKED_SENDERS: usize = 4_096;

/// Per-sender sequence bookkeeping: counts gaps and duplicates, as the system rules require of
/// every receiver, and tells a stale message (sent before one already accepted) from a
/// restarted sender's.
///
/// The rule (`docs/design.md` §10): per id (a receiver uses `sender@key`), a message whose
/// `seq` is above the last accepted one is accepted (a gap is counted); one at or below it is
/// stale if its `stamp_ns` is not after the last accepted message's stamp, and accepted as a
/// restart otherwise. Senders number each key from 0 again when they restart, and stamp with
/// the wall clock, so a restarted sender is never locked out; a duplicate or a late arrival
/// (sent earlier, so stamped earlier or the same) is refused. Only accepted messages move the
/// record, so a refused one cannot lock a sender out either.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeqTracker {
    /// Per id: the last accepted seq.
    pub last_seq: BTreeMap<String, u64>,
    pub received: u64,
    pub gaps: u64,
    pub missing: u64,
    pub duplicates: u64,
    pub restarts: u64,
    /// Per id: the last accepted message's stamp, and when (in [`Self::received`] counts) it was
    /// last heard from.
    heard: BTreeMap<String, (u64, u64)>,
    /// The ids by when they were last heard from, for the eviction of the least recent.
    by_age: BTreeMap<u64, String>,
}

impl SeqTracker {
    /// [`Self::observe_stamped`] without a stamp (0): a number at or below the last is a
    /// duplicate.
    pub fn observe(&mut self, sender: &str, seq: u64) -> SeqVerdict {
        self.observe_stamped(sender, seq, 0)
    }

    /// Judges message `seq` stamped `stamp_ns` of `sender` (see the type's rule) and, unless it
    /// is stale, records it.
    pub fn observe_stamped(&mut self, sender: &str, seq: u64, stamp_ns: u64) -> SeqVerdict {
        self.received += 1;
        let last_stamp = self.heard.get(sender).map_or(0, |h| h.0);
        let verdict = match self.last_seq.get(sender) {
            None => SeqVerdict::InOrder,
            Some(&last) if seq == last.wrapping_add(1) => SeqVerdict::InOrder,
            Some(&last) if seq > last => SeqVerdict::Gap {
                missing: seq - last - 1,
            },
            Some(_) if stamp_ns > last_stamp => SeqVerdict::Restart,
            Some(&last) => SeqVerdict::Duplicate { last },
        };
        match verdict {
            SeqVerdict::Gap { missing } => {
                self.gaps += 1;
                self.missing += missing;
            }
            SeqVerdict::Restart => self.restarts += 1,
            SeqVerdict::Duplicate { .. } => {
                self.duplicates += 1;
                return verdict;
            }
            SeqVerdict::InOrder => {}
        }
        self.record(sender, seq, stamp_ns);
        verdict
    }

    fn record(&mut self, sender: &str, seq: u64, stamp_ns: u64) {
        let now = self.received;
        if let Some((_, heard)) = self.heard.get(sender) {
            self.by_age.remove(heard);
        } else if self.heard.len() >= MAX_TRACKED_SENDERS {
            if let Some((_, old)) = self.by_age.pop_first() {
                self.heard.remove(&old);
                self.last_seq.remove(&old);
            }
        }
        self.heard.insert(sender.to_owned(), (stamp_ns, now));
        self.by_age.insert(now, sender.to_owned());
        self.last_seq.insert(sender.to_owned(), seq);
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
        assert_eq!(t.observe("a", 3), SeqVerdict::Duplicate { last: 4 });
        assert_eq!(t.observe("b", 8), SeqVerdict::InOrder);
        assert_eq!((t.received, t.gaps, t.missing, t.duplicates), (6, 1, 2, 1));
        assert_eq!(t.last_seq["a"], 4);
    }

    #[test]
    fn a_stale_message_is_refused_and_a_restarted_sender_is_not() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe_stamped("a", 5, 100), SeqVerdict::InOrder);
        assert_eq!(t.observe_stamped("a", 6, 110), SeqVerdict::InOrder);
        // The same message again, and one sent before it: stale.
        assert_eq!(
            t.observe_stamped("a", 6, 110),
            SeqVerdict::Duplicate { last: 6 }
        );
        assert_eq!(
            t.observe_stamped("a", 2, 90),
            SeqVerdict::Duplicate { last: 6 }
        );
        assert!(!SeqVerdict::Duplicate { last: 6 }.is_fresh());
        // Restarted: numbers from 0 again, stamped later.
        assert_eq!(t.observe_stamped("a", 0, 200), SeqVerdict::Restart);
        assert_eq!(t.observe_stamped("a", 1, 210), SeqVerdict::InOrder);
        // A refused message does not move the record: a forged huge seq locks nobody out.
        assert_eq!(t.last_seq["a"], 1);
        assert_eq!((t.duplicates, t.restarts), (2, 1));
    }

    #[test]
    fn the_tracker_forgets_the_least_recently_heard_beyond_its_bound() {
        let mut t = SeqTracker::default();
        t.observe_stamped("real", 0, 1);
        for i in 0..MAX_TRACKED_SENDERS + 10 {
            t.observe_stamped(&format!("fake{i}"), 0, 1);
            if i % 100 == 0 {
                // The real sender keeps talking: it stays.
                t.observe_stamped("real", (i / 100 + 1) as u64, 1);
            }
        }
        assert_eq!(t.last_seq.len(), MAX_TRACKED_SENDERS);
        assert_eq!(t.heard.len(), MAX_TRACKED_SENDERS);
        assert_eq!(t.by_age.len(), MAX_TRACKED_SENDERS);
        assert!(t.last_seq.contains_key("real"));
        assert!(!t.last_seq.contains_key("fake0"));
    }
}
