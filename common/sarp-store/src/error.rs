//! Store errors, and the report of a log tail that was cut.

use sarp_fusion::FusionError;
use std::fmt;
use std::path::PathBuf;

/// Why the store could not be opened or written.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a sarp graph {what} (bad magic bytes)", path.display())]
    NotOurs { path: PathBuf, what: &'static str },
    #[error("{}: format version {found}, this build reads version {supported}", path.display())]
    Format {
        path: PathBuf,
        found: u16,
        supported: u16,
    },
    #[error("{}: corrupt snapshot: {problem}", path.display())]
    CorruptSnapshot { path: PathBuf, problem: String },
    #[error(
        "{}: the log starts after version {log_base} but the snapshot is at version {snapshot}: \
         deltas {first_missing}..={log_base} are missing",
        path.display(), first_missing = snapshot + 1
    )]
    MissingDeltas {
        path: PathBuf,
        log_base: u64,
        snapshot: u64,
    },
    #[error("the stored graph")]
    Graph(#[source] FusionError),
}

/// Why the replay of the log stopped before its end.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CutReason {
    /// The file ends inside the log header.
    TornHeader { have: usize },
    /// The file ends inside a frame header (8 bytes).
    TornFrameHeader { have: usize },
    /// The file ends inside a frame's payload.
    TornPayload { len: u32, have: usize },
    /// A frame claims a payload larger than any delta may be.
    Oversized { len: u32 },
    /// The payload's CRC-32 is not the one stored in its frame.
    Checksum { stored: u32, computed: u32 },
    /// The payload is not a delta.
    Undecodable(String),
    /// The delta does not apply to the graph replayed so far.
    DoesNotFollow(String),
}

impl fmt::Display for CutReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TornHeader { have } => write!(f, "torn log header ({have} of 24 bytes)"),
            Self::TornFrameHeader { have } => {
                write!(f, "torn frame header ({have} of 8 bytes)")
            }
            Self::TornPayload { len, have } => {
                write!(f, "torn frame: payload of {len} bytes, {have} present")
            }
            Self::Oversized { len } => write!(f, "frame length {len} exceeds the limit"),
            Self::Checksum { stored, computed } => write!(
                f,
                "checksum mismatch: frame says {stored:#010x}, payload gives {computed:#010x}"
            ),
            Self::Undecodable(m) => write!(f, "payload is not a graph delta: {m}"),
            Self::DoesNotFollow(m) => write!(f, "delta does not follow the graph: {m}"),
        }
    }
}

/// A log tail that was cut on open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TailCut {
    /// Byte offset of the first bad frame: the log's new length.
    pub offset: u64,
    /// Bytes dropped from `offset` to the old end of the file.
    pub dropped_bytes: u64,
    pub reason: CutReason,
}

impl fmt::Display for TailCut {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "log cut at byte {} ({} bytes dropped): {}",
            self.offset, self.dropped_bytes, self.reason
        )
    }
}
