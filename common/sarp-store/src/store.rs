//! [`GraphStore`]: the snapshot and the delta log of one state directory.

use crate::error::{CutReason, StoreError, TailCut};
use crate::frame::{self, Next, MAX_PAYLOAD};
use sarp_fusion::{Applied, FusionConfig, GlobalGraph};
use sarp_wire::{GraphDelta, GraphDeltaV2, GraphSnapshot};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The delta log's file name in a state directory.
pub const LOG_FILE: &str = "deltas.log";
/// The snapshot's file name in a state directory.
pub const SNAPSHOT_FILE: &str = "graph.snapshot";

const LOG_MAGIC: &[u8; 8] = b"SARPDLOG";
const SNAPSHOT_MAGIC: &[u8; 8] = b"SARPSNAP";
/// Format 2: payloads are the `GraphDelta` / `GraphSnapshot` of wire schema version 3 (a delta
/// carries the instances it forgets). Format 1 (wire schema version 2) is still read: its
/// snapshot has today's layout, its deltas [`GraphDeltaV2`]'s; a directory opened for writing
/// with a format-1 log is compacted at once, so that one log never mixes two layouts.
const FORMAT: u16 = 2;
const OLDEST_FORMAT: u16 = 1;
/// magic (8), format (2), reserved zeros (6), base version (8).
const LOG_HEADER: usize = 24;
/// magic (8), format (2), reserved zeros (2), payload length (4), payload CRC-32 (4).
const SNAPSHOT_HEADER: usize = 20;
/// A snapshot may be larger than one message; this only guards the allocation.
const MAX_SNAPSHOT: usize = 1 << 30;

/// How the store writes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreOptions {
    /// Deltas between two snapshots (then the log starts afresh). At least 1.
    pub snapshot_every: u64,
    /// Sync every append to the disk (survives a power cut, not only a killed process).
    pub fsync: bool,
}

impl Default for StoreOptions {
    fn default() -> Self {
        Self {
            snapshot_every: 1000,
            fsync: false,
        }
    }
}

/// What [`GraphStore::open`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovery {
    /// The snapshot's version, if there was one.
    pub snapshot_version: Option<u64>,
    /// Deltas of the log applied on top of the snapshot.
    pub replayed: u64,
    /// Deltas of the log the snapshot already held (a crash during compaction).
    pub skipped: u64,
    /// The restored graph's version and instance count.
    pub version: u64,
    pub instances: usize,
    /// The log's bad tail, cut (or, read-only, ignored).
    pub cut: Option<TailCut>,
    /// Sizes of the files after the open.
    pub snapshot_bytes: u64,
    pub log_bytes: u64,
}

/// The persistent half of graph fusion: append each delta, compact now and then.
#[derive(Debug)]
pub struct GraphStore {
    dir: PathBuf,
    log: File,
    options: StoreOptions,
    /// Deltas in the current log.
    in_log: u64,
    log_bytes: u64,
    snapshots_written: u64,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn limited() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_SNAPSHOT>()
}

fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let (value, used) =
        bincode::serde::decode_from_slice::<T, _>(bytes, limited()).map_err(|e| e.to_string())?;
    if used != bytes.len() {
        return Err(format!("{} trailing bytes", bytes.len() - used));
    }
    Ok(value)
}

fn log_header(base_version: u64) -> [u8; LOG_HEADER] {
    let mut h = [0u8; LOG_HEADER];
    h[..8].copy_from_slice(LOG_MAGIC);
    h[8..10].copy_from_slice(&FORMAT.to_le_bytes());
    h[16..24].copy_from_slice(&base_version.to_le_bytes());
    h
}

/// Writes `bytes` to `path` whole or not at all: a synced temporary file renamed over it.
fn write_atomic(dir: &Path, path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = path.with_extension("tmp");
    let mut f = File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    drop(f);
    fs::rename(&tmp, path).map_err(io(path))?;
    // The rename itself is durable once the directory is synced.
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// Reads the snapshot file of `dir`, if there is one.
fn read_snapshot(dir: &Path) -> Result<Option<(GraphSnapshot, u64)>, StoreError> {
    let path = dir.join(SNAPSHOT_FILE);
    let bytes = match fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io(&path)(e)),
    };
    let corrupt = |problem: String| StoreError::CorruptSnapshot {
        path: path.clone(),
        problem,
    };
    let Some((head, payload)) = bytes.split_first_chunk::<SNAPSHOT_HEADER>() else {
        return Err(corrupt(format!(
            "{} bytes, shorter than its header",
            bytes.len()
        )));
    };
    if &head[..8] != SNAPSHOT_MAGIC {
        return Err(StoreError::NotOurs {
            path,
            what: "snapshot",
        });
    }
    let format = u16::from_le_bytes([head[8], head[9]]);
    if !(OLDEST_FORMAT..=FORMAT).contains(&format) {
        return Err(StoreError::Format {
            path,
            found: format,
            supported: FORMAT,
        });
    }
    let len = u32::from_le_bytes([head[12], head[13], head[14], head[15]]) as usize;
    let stored = u32::from_le_bytes([head[16], head[17], head[18], head[19]]);
    if len != payload.len() {
        return Err(corrupt(format!(
            "header says {len} payload bytes, the file has {}",
            payload.len()
        )));
    }
    let computed = crc32fast::hash(payload);
    if computed != stored {
        return Err(corrupt(format!(
            "checksum mismatch: header says {stored:#010x}, payload gives {computed:#010x}"
        )));
    }
    let snapshot = decode::<GraphSnapshot>(payload).map_err(corrupt)?;
    Ok(Some((snapshot, bytes.len() as u64)))
}

/// The log replayed onto `graph`; the offset where the good part ends and the cut, if any.
struct Replay {
    /// The log's format (today's when there was no header).
    format: u16,
    replayed: u64,
    skipped: u64,
    good_len: usize,
    cut: Option<TailCut>,
}

fn replay(path: &Path, bytes: &[u8], graph: &mut GlobalGraph) -> Result<Replay, StoreError> {
    let cut_at = |offset: usize, reason: CutReason| TailCut {
        offset: offset as u64,
        dropped_bytes: (bytes.len() - offset) as u64,
        reason,
    };
    let Some((head, _)) = bytes.split_first_chunk::<LOG_HEADER>() else {
        // Not even a header: nothing was ever logged after it. Start afresh.
        return Ok(Replay {
            format: FORMAT,
            replayed: 0,
            skipped: 0,
            good_len: 0,
            cut: (!bytes.is_empty())
                .then(|| cut_at(0, CutReason::TornHeader { have: bytes.len() })),
        });
    };
    if &head[..8] != LOG_MAGIC {
        return Err(StoreError::NotOurs {
            path: path.to_path_buf(),
            what: "delta log",
        });
    }
    let format = u16::from_le_bytes([head[8], head[9]]);
    if !(OLDEST_FORMAT..=FORMAT).contains(&format) {
        return Err(StoreError::Format {
            path: path.to_path_buf(),
            found: format,
            supported: FORMAT,
        });
    }
    let mut base = [0u8; 8];
    base.copy_from_slice(&head[16..24]);
    let log_base = u64::from_le_bytes(base);
    if log_base > graph.version() {
        return Err(StoreError::MissingDeltas {
            path: path.to_path_buf(),
            log_base,
            snapshot: graph.version(),
        });
    }
    let (mut replayed, mut skipped) = (0, 0);
    let mut at = LOG_HEADER;
    let cut = loop {
        let (payload, end) = match frame::next(bytes, at) {
            Next::End => break None,
            Next::Bad(reason) => break Some(cut_at(at, reason)),
            Next::Frame { payload, end } => (payload, end),
        };
        let decoded = if format == OLDEST_FORMAT {
            decode::<GraphDeltaV2>(payload).map(GraphDelta::from)
        } else {
            decode::<GraphDelta>(payload)
        };
        let delta = match decoded {
            Ok(d) => d,
            Err(m) => break Some(cut_at(at, CutReason::Undecodable(m))),
        };
        match graph.apply_delta(&delta) {
            Ok(Applied::Applied) => replayed += 1,
            Ok(Applied::AlreadyHad) => skipped += 1,
            Err(e) => break Some(cut_at(at, CutReason::DoesNotFollow(e.to_string()))),
        }
        at = end;
    };
    Ok(Replay {
        format,
        replayed,
        skipped,
        good_len: at.min(bytes.len()),
        cut,
    })
}

/// Loads the snapshot and replays the log; `repair` cuts a bad tail and (re)creates the log.
fn load(
    dir: &Path,
    config: FusionConfig,
    repair: bool,
) -> Result<(GlobalGraph, Recovery, u64, u16), StoreError> {
    let snapshot = read_snapshot(dir)?;
    let mut graph = match &snapshot {
        Some((s, _)) => GlobalGraph::from_snapshot(s, config),
        None => GlobalGraph::new(config),
    }
    .map_err(StoreError::Graph)?;
    let snapshot_version = snapshot.as_ref().map(|(s, _)| s.version);
    let snapshot_bytes = snapshot.as_ref().map_or(0, |(_, n)| *n);
    let path = dir.join(LOG_FILE);
    let bytes = match fs::read(&path) {
        Ok(b) => Some(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(io(&path)(e)),
    };
    let r = match &bytes {
        Some(b) => replay(&path, b, &mut graph)?,
        None => Replay {
            format: FORMAT,
            replayed: 0,
            skipped: 0,
            good_len: 0,
            cut: None,
        },
    };
    let mut log_bytes = r.good_len as u64;
    if repair {
        if r.good_len < LOG_HEADER {
            // No usable header (no log, or a torn one): a fresh log after the graph's version.
            write_atomic(dir, &path, &log_header(graph.version()))?;
            log_bytes = LOG_HEADER as u64;
        } else if r.cut.is_some() {
            let f = OpenOptions::new()
                .write(true)
                .open(&path)
                .map_err(io(&path))?;
            f.set_len(r.good_len as u64).map_err(io(&path))?;
            f.sync_all().map_err(io(&path))?;
        }
    }
    let recovery = Recovery {
        snapshot_version,
        replayed: r.replayed,
        skipped: r.skipped,
        version: graph.version(),
        instances: graph.len(),
        cut: r.cut,
        snapshot_bytes,
        log_bytes,
    };
    Ok((graph, recovery, r.replayed + r.skipped, r.format))
}

impl GraphStore {
    /// Opens (or creates) the state directory `dir` and restores its graph with `config`. A bad
    /// log tail is cut from the file and reported in the [`Recovery`].
    pub fn open(
        dir: &Path,
        config: FusionConfig,
        options: StoreOptions,
    ) -> Result<(Self, GlobalGraph, Recovery), StoreError> {
        fs::create_dir_all(dir).map_err(io(dir))?;
        let (graph, recovery, in_log, format) = load(dir, config, true)?;
        let path = dir.join(LOG_FILE);
        let log = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        let mut store = Self {
            dir: dir.to_path_buf(),
            log,
            options: StoreOptions {
                snapshot_every: options.snapshot_every.max(1),
                ..options
            },
            in_log,
            log_bytes: recovery.log_bytes,
            snapshots_written: 0,
        };
        if format != FORMAT {
            // Today's deltas must not follow an older layout's in one file.
            store.compact(&graph.snapshot())?;
        }
        Ok((store, graph, recovery))
    }

    /// The graph a state directory holds, read without changing anything (a bad tail is
    /// reported, not cut): what `sarp graph show --state-dir` prints.
    pub fn read(dir: &Path, config: FusionConfig) -> Result<(GlobalGraph, Recovery), StoreError> {
        let (graph, recovery, _, _) = load(dir, config, false)?;
        Ok((graph, recovery))
    }

    /// Appends one delta (before it is published). A delta that changes nothing is not
    /// logged: `Ok(false)`.
    pub fn append(&mut self, delta: &GraphDelta) -> Result<bool, StoreError> {
        if delta.version == delta.base_version {
            return Ok(false);
        }
        let path = self.dir.join(LOG_FILE);
        let payload = sarp_wire::codec::encode(delta);
        if payload.len() > MAX_PAYLOAD {
            return Err(io(&path)(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("a delta of {} bytes is over the frame limit", payload.len()),
            )));
        }
        let bytes = frame::frame(&payload);
        self.log.write_all(&bytes).map_err(io(&path))?;
        if self.options.fsync {
            self.log.sync_data().map_err(io(&path))?;
        }
        self.in_log += 1;
        self.log_bytes += bytes.len() as u64;
        Ok(true)
    }

    /// Whether the log holds enough deltas for a compaction.
    pub fn snapshot_due(&self) -> bool {
        self.in_log >= self.options.snapshot_every
    }

    /// Writes `snapshot` and starts an empty log after its version.
    pub fn compact(&mut self, snapshot: &GraphSnapshot) -> Result<(), StoreError> {
        let snap_path = self.dir.join(SNAPSHOT_FILE);
        let payload = sarp_wire::codec::encode(snapshot);
        let mut bytes = Vec::with_capacity(SNAPSHOT_HEADER + payload.len());
        bytes.extend_from_slice(SNAPSHOT_MAGIC);
        bytes.extend_from_slice(&FORMAT.to_le_bytes());
        bytes.extend_from_slice(&[0, 0]);
        bytes.extend_from_slice(&(payload.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
        bytes.extend_from_slice(&payload);
        write_atomic(&self.dir, &snap_path, &bytes)?;
        let log_path = self.dir.join(LOG_FILE);
        write_atomic(&self.dir, &log_path, &log_header(snapshot.version))?;
        self.log = OpenOptions::new()
            .append(true)
            .open(&log_path)
            .map_err(io(&log_path))?;
        self.in_log = 0;
        self.log_bytes = LOG_HEADER as u64;
        self.snapshots_written += 1;
        Ok(())
    }

    /// Appends `delta` (which `graph` already holds) and compacts to `graph` when due: what
    /// fusion calls for every fused image. `Ok(true)` when a snapshot was written.
    pub fn record(&mut self, delta: &GraphDelta, graph: &GlobalGraph) -> Result<bool, StoreError> {
        self.append(delta)?;
        if self.snapshot_due() {
            self.compact(&graph.snapshot())?;
            return Ok(true);
        }
        Ok(false)
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Bytes in the current log (header included).
    pub fn log_bytes(&self) -> u64 {
        self.log_bytes
    }

    /// Snapshots written since the store was opened.
    pub fn snapshots_written(&self) -> u64 {
        self.snapshots_written
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sarp_wire::{Instance, InstanceRelation};

    fn instance(id: u64) -> Instance {
        Instance {
            id,
            label: "Mug".into(),
            position: nalgebra::Point3::new(id as f64, 0.9, 1.0),
            observations: 1,
            seen_by: vec!["r1".into()],
        }
    }

    #[test]
    fn a_format_1_directory_is_read_and_compacted_into_today_s_format() {
        let dir = std::env::temp_dir().join(format!("sarp-store-v1-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        // A log as format 1 wrote it: header with format 1, frames of version-2 deltas.
        let mut log = log_header(0).to_vec();
        log[8..10].copy_from_slice(&1u16.to_le_bytes());
        for v in 1..=2u64 {
            let d = GraphDeltaV2 {
                base_version: v - 1,
                version: v,
                source_robot: "r1".into(),
                source_seq: v,
                instances: vec![instance(v)],
                relations: if v == 2 {
                    vec![InstanceRelation {
                        subject: 2,
                        predicate: "near".into(),
                        object: 1,
                        observations: 1,
                    }]
                } else {
                    vec![]
                },
            };
            log.extend(frame::frame(&sarp_wire::codec::encode(&d)));
        }
        fs::write(dir.join(LOG_FILE), &log).unwrap();
        let (read, rec) = GraphStore::read(&dir, FusionConfig::default()).unwrap();
        assert_eq!((rec.version, rec.instances, rec.replayed), (2, 2, 2));
        assert_eq!(read.relation_count(), 1);
        let (mut store, graph, rec) =
            GraphStore::open(&dir, FusionConfig::default(), StoreOptions::default()).unwrap();
        assert_eq!((rec.version, rec.cut.is_none()), (2, true));
        assert_eq!(graph.snapshot(), read.snapshot());
        // Compacted: today's format, so today's deltas can follow.
        let head = fs::read(dir.join(LOG_FILE)).unwrap();
        assert_eq!(u16::from_le_bytes([head[8], head[9]]), FORMAT);
        let mut next = GraphDelta::announcement(2);
        next.version = 3;
        next.source_robot = "r1".into();
        next.removed = vec![1];
        assert!(store.append(&next).unwrap());
        drop(store);
        let (again, rec) = GraphStore::read(&dir, FusionConfig::default()).unwrap();
        assert_eq!(
            (rec.version, again.len(), again.relation_count()),
            (3, 1, 0)
        );
        fs::remove_dir_all(&dir).unwrap();
    }
}
