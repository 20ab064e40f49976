//! Stamps of where a graph changed, for readers that keep what they read off it.
//!
//! The context model asks the same questions of a graph request after request: the labels
//! near each waypoint, the graph's labels and relation triplets. One fused image changes a few
//! floor columns and seldom the set of labels or triplets, so a reader that keeps its answers
//! with a [`Stamp`] recomputes only where the stamp moved. A stamp names the graph object it
//! came from (its epoch: a fresh one for every new, restored or cloned graph) and a count of
//! the edits behind it, so stamps of two graphs never compare equal.

use std::sync::atomic::{AtomicU64, Ordering};

/// Where a graph stood when a reader read it: equal stamps of [`GlobalGraph`]'s
/// `structure_stamp` or `stamp_near` mean that what they cover has not changed.
///
/// [`GlobalGraph`]: crate::GlobalGraph
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Stamp {
    epoch: u64,
    edits: u64,
}

/// Epochs are drawn from one counter for the process: no two graph objects share one.
fn next_epoch() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Ordering::Relaxed)
}

/// A graph's edits: its epoch and a running count (each floor column keeps the count at its
/// last edit: `crate::tables::ColumnList::edited`).
#[derive(Debug)]
pub(crate) struct Edits {
    epoch: u64,
    count: u64,
}

impl Default for Edits {
    fn default() -> Self {
        Self {
            epoch: next_epoch(),
            count: 0,
        }
    }
}

/// A clone is another graph: it gets its own epoch, so that a stamp read on one never
/// vouches for the other once they part.
impl Clone for Edits {
    fn clone(&self) -> Self {
        Self {
            epoch: next_epoch(),
            count: self.count,
        }
    }
}

impl Edits {
    /// One more edit: its count.
    pub(crate) fn next(&mut self) -> u64 {
        self.count += 1;
        self.count
    }

    /// The count of the latest edit.
    pub(crate) fn count(&self) -> u64 {
        self.count
    }

    /// A stamp of this graph over a count the caller keeps.
    pub(crate) fn stamp(&self, edits: u64) -> Stamp {
        Stamp {
            epoch: self.epoch,
            edits,
        }
    }
}
