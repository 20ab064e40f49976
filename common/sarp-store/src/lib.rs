//! The durable global graph: what graph fusion writes to its `--state-dir`
//! so that a restart, also after a `kill -9`, comes back at the last version it published.
//!
//! # Layout of a state directory
//!
//! * `graph.snapshot`: the whole graph at one version (a [`GraphSnapshot`](sarp_wire::GraphSnapshot)),
//!   written to a temporary file, synced and renamed over the old one, so it is always whole.
//! * `deltas.log`: an append-only log of the [`GraphDelta`](sarp_wire::GraphDelta)s fused after a
//!   base version. A 24-byte header (magic `SARPDLOG`, format version, the base version), then
//!   one frame per delta: payload length (`u32` LE), CRC-32 of the payload (`u32` LE), the
//!   payload (the delta in bincode 2, standard config, as on the wire). Deltas that change
//!   nothing (`version == base_version`) are not logged.
//!
//! Format 2 (wire schema version 3) is written; format 1 (wire schema version 2, deltas without
//! `removed`) is still read, and a format-1 directory opened for writing is compacted at once
//! into format 2.
//!
//! Every `snapshot_every` deltas the store compacts: a new snapshot, then a new empty log whose
//! base is the snapshot's version. A crash between the two renames leaves the new snapshot and
//! the old log; its deltas up to the snapshot's version are skipped on the next open.
//!
//! # Recovery
//!
//! [`GraphStore::open`] loads the snapshot, then replays the log frame by frame. The first frame
//! that is torn (the process died in the middle of a write), fails its checksum, does not
//! decode, or does not follow the graph's version ends the replay: the log is cut there (the
//! file truncated to the last good frame) and the cut is reported in [`Recovery::cut`] with its
//! offset, the bytes dropped and why. Nothing after a bad frame is ever loaded. A snapshot that
//! fails its checksum, or a log that starts after the snapshot's version (deltas missing), is
//! an error: that is not a torn tail but lost data, and the caller must decide.
//!
//! # Why a log and snapshots rather than an embedded database
//!
//! The graph changes by whole deltas that already have a compact, versioned encoding (the wire
//! one), are applied in order, and are read back only at start-up: an append-only log is exactly
//! that access pattern. It needs no new heavy dependency (only `crc32fast`, already in the tree),
//! its recovery rule fits in a paragraph, and the files are readable by `sarp graph show
//! --state-dir`. An embedded database (redb, sled) would give transactions and random access
//! that nothing here uses, at the cost of a larger dependency and its own file format.
//!
//! # Durability
//!
//! A delta is appended before it is published (write-ahead), so no follower ever sees a version
//! the store does not hold. A `write` that returned survives the death of the process (the
//! page cache belongs to the kernel): `kill -9` loses nothing. With [`StoreOptions::fsync`] each
//! append is also synced to the disk, which survives a power cut at the cost of a disk flush per
//! fused image.
//!
//! One process per state directory: nothing locks it.
//!
//! This crate does synchronous file I/O and nothing else: no async, no Zenoh, no clock.

mod error;
mod frame;
mod store;

pub use error::{CutReason, StoreError, TailCut};
pub use store::{GraphStore, Recovery, StoreOptions, LOG_FILE, SNAPSHOT_FILE};
