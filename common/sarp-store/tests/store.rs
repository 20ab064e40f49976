//! The store on real files: round trips, torn and corrupt tails, compaction and its crash window.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_store::{CutReason, GraphStore, StoreError, StoreOptions, LOG_FILE, SNAPSHOT_FILE};
use sarp_wire::{Detection, GraphDelta, LocalSceneGraph, Relation};
use std::path::Path;

const LABELS: [&str; 5] = ["Apple", "Mug", "CounterTop", "Bowl", "Knife"];

/// Image `seq` of robot `r`: a walk along a row of objects plus one false positive somewhere new,
/// so the graph keeps growing (as the detector's false positives make it grow).
fn image(robot: usize, seq: u64) -> LocalSceneGraph {
    let x = seq as f64 * 0.4 + robot as f64;
    let pose = Isometry3::from_parts(
        Translation3::new(x, 1.5, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), robot as f64),
    );
    let mut world: Vec<(String, Point3<f64>)> = (0..4)
        .map(|k| {
            let i = (x / 0.8).floor() as usize + k;
            let e = ((i as f64 + seq as f64 * 1.7).sin()) * 0.05;
            (
                LABELS[i % LABELS.len()].to_string(),
                Point3::new(i as f64 * 0.8 + e, 0.9, (i % 2) as f64 - e),
            )
        })
        .collect();
    world.push((
        LABELS[(seq as usize * 7 + robot) % LABELS.len()].to_string(),
        Point3::new(x, 0.2, 5.0 + seq as f64),
    ));
    LocalSceneGraph {
        robot_id: format!("r{robot}"),
        seq,
        stamp_ns: seq,
        pose,
        detections: world
            .iter()
            .map(|(label, p)| Detection {
                label: label.clone(),
                score: 0.8,
                bbox_xyxy: [0.0; 4],
                centroid_camera: pose.inverse_transform_point(p),
            })
            .collect(),
        relations: (1..world.len() as u32)
            .map(|i| Relation {
                subject: i - 1,
                predicate: "near".into(),
                object: i,
                score: 0.5,
            })
            .collect(),
    }
}

fn images(n: u64) -> impl Iterator<Item = LocalSceneGraph> {
    (0..n).flat_map(|s| (0..2).map(move |r| image(r, s)))
}

fn config() -> FusionConfig {
    FusionConfig::default()
}

/// Fuses `n` rounds into a fresh graph and the store of `dir`; returns the graph and its deltas.
fn fill(dir: &Path, n: u64, options: StoreOptions) -> (GlobalGraph, Vec<GraphDelta>) {
    let (mut store, mut graph, recovery) = GraphStore::open(dir, config(), options).unwrap();
    assert_eq!(recovery.version, 0);
    let mut deltas = Vec::new();
    for l in images(n) {
        let d = graph.fuse(&l).unwrap();
        store.record(&d, &graph).unwrap();
        deltas.push(d);
    }
    (graph, deltas)
}

/// The deltas the log holds: those that moved the version (a delta that changed nothing is
/// not logged).
fn logged(deltas: &[GraphDelta]) -> Vec<&GraphDelta> {
    deltas
        .iter()
        .filter(|d| d.version > d.base_version)
        .collect()
}

/// The log of `dir`: its path, its bytes and where each of its frames ends.
fn read_log(dir: &Path) -> (std::path::PathBuf, Vec<u8>, Vec<usize>) {
    let path = dir.join(LOG_FILE);
    let full = std::fs::read(&path).unwrap();
    let ends = frame_ends(&full);
    (path, full, ends)
}

/// The byte offsets where each logged frame ends, from the log's own bytes.
fn frame_ends(log: &[u8]) -> Vec<usize> {
    let mut ends = Vec::new();
    let mut at = 24;
    while at + 8 <= log.len() {
        let len = u32::from_le_bytes(log[at..at + 4].try_into().unwrap()) as usize;
        at += 8 + len;
        ends.push(at);
    }
    ends
}

#[test]
fn snapshot_and_log_replay_equal_the_graph_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let options = StoreOptions {
        snapshot_every: 37,
        fsync: false,
    };
    let (mut graph, deltas) = fill(dir.path(), 60, options.clone());
    let logged = logged(&deltas);
    let n = logged.len() as u64;
    assert!(n > 37 * 2, "{n} deltas logged");
    assert!(graph.len() > 60, "the graph grows: {}", graph.len());
    let (mut store, mut restored, rec) =
        GraphStore::open(dir.path(), config(), options.clone()).unwrap();
    assert_eq!(rec.cut, None);
    let last_snapshot = (n / 37 * 37) as usize;
    assert_eq!(
        rec.snapshot_version,
        Some(logged[last_snapshot - 1].version)
    );
    assert_eq!(rec.replayed, n % 37);
    assert_eq!((rec.version, rec.instances), (graph.version(), graph.len()));
    assert_eq!(restored.snapshot(), graph.snapshot());
    // The restored graph fuses the next image exactly as the one that never stopped: same ids
    // (the next id), same matches (the cell index), same delta.
    let next = image(0, 1000);
    let (a, b) = (graph.fuse(&next).unwrap(), restored.fuse(&next).unwrap());
    assert_eq!(a, b);
    store.record(&b, &restored).unwrap();
    drop(store);
    let (_, again, rec) = GraphStore::open(dir.path(), config(), options).unwrap();
    assert_eq!(again.snapshot(), graph.snapshot());
    assert_eq!(rec.replayed, n % 37 + 1);
}

#[test]
fn a_fresh_directory_and_a_graph_without_changes_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("state/fusion");
    let (mut store, graph, rec) =
        GraphStore::open(&sub, config(), StoreOptions::default()).unwrap();
    assert_eq!(
        (rec.version, rec.instances, rec.snapshot_version),
        (0, 0, None)
    );
    assert!(sub.join(LOG_FILE).exists());
    let empty = GraphDelta {
        base_version: 0,
        version: 0,
        source_robot: "r1".into(),
        source_seq: 4,
        instances: vec![],
        relations: vec![],
        removed: vec![],
    };
    assert!(
        !store.append(&empty).unwrap(),
        "an empty delta is not logged"
    );
    assert_eq!(store.log_bytes(), 24);
    drop((store, graph));
    let (_, graph, rec) = GraphStore::open(&sub, config(), StoreOptions::default()).unwrap();
    assert_eq!((graph.version(), rec.replayed, rec.cut), (0, 0, None));
}

#[test]
fn a_torn_tail_is_cut_reported_and_the_log_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let (_, deltas) = fill(dir.path(), 10, StoreOptions::default());
    let logged = logged(&deltas);
    let (path, full, ends) = read_log(dir.path());
    assert_eq!(ends.len(), logged.len());
    assert_eq!(*ends.last().unwrap(), full.len());
    // The process died 5 bytes into writing the last frame's payload.
    let torn = ends[ends.len() - 2] + 8 + 5;
    std::fs::write(&path, &full[..torn]).unwrap();
    let (mut store, mut graph, rec) =
        GraphStore::open(dir.path(), config(), StoreOptions::default()).unwrap();
    let cut = rec.cut.clone().expect("the torn frame is reported");
    assert_eq!(cut.offset as usize, ends[ends.len() - 2]);
    assert_eq!(cut.dropped_bytes, 13);
    assert!(
        matches!(cut.reason, CutReason::TornPayload { have: 5, .. }),
        "{cut}"
    );
    assert!(cut.to_string().contains("torn frame"), "{cut}");
    assert_eq!(rec.version, logged[logged.len() - 2].version);
    assert_eq!(
        std::fs::metadata(&path).unwrap().len() as usize,
        ends[ends.len() - 2],
        "the file is cut at the last good frame"
    );
    // Fusion goes on from there; the next open sees a whole log.
    let d = graph.fuse(&image(1, 99)).unwrap();
    store.record(&d, &graph).unwrap();
    drop(store);
    let (_, again, rec) = GraphStore::open(dir.path(), config(), StoreOptions::default()).unwrap();
    assert_eq!(rec.cut, None);
    assert_eq!(again.snapshot(), graph.snapshot());
}

#[test]
fn every_truncation_of_the_log_restores_the_last_whole_delta() {
    let dir = tempfile::tempdir().unwrap();
    let (_, deltas) = fill(dir.path(), 3, StoreOptions::default());
    let logged = logged(&deltas);
    let (path, full, ends) = read_log(dir.path());
    for len in 0..=full.len() {
        std::fs::write(&path, &full[..len]).unwrap();
        let (graph, rec) = GraphStore::read(dir.path(), config()).unwrap();
        let whole = ends.iter().filter(|&&e| e <= len).count();
        let want = if whole == 0 {
            0
        } else {
            logged[whole - 1].version
        };
        assert_eq!(graph.version(), want, "log cut to {len} bytes");
        let boundary = len == 0 || len == 24 || ends.contains(&len);
        assert_eq!(
            rec.cut.is_none(),
            boundary,
            "log cut to {len} bytes: {:?}",
            rec.cut
        );
    }
    // Read-only: the file was not touched.
    assert_eq!(std::fs::read(&path).unwrap(), full);
}

#[test]
fn a_corrupt_checksum_is_cut_and_nothing_after_it_is_loaded() {
    let dir = tempfile::tempdir().unwrap();
    let (_, deltas) = fill(dir.path(), 10, StoreOptions::default());
    let logged = logged(&deltas);
    let (path, mut bytes, ends) = read_log(dir.path());
    let k = 4; // frame k (0-based) gets one flipped bit in its payload
    bytes[ends[k - 1] + 8 + 3] ^= 0x04;
    std::fs::write(&path, &bytes).unwrap();
    let (_, graph, rec) = GraphStore::open(dir.path(), config(), StoreOptions::default()).unwrap();
    let cut = rec.cut.expect("a bad checksum is reported");
    assert!(matches!(cut.reason, CutReason::Checksum { .. }), "{cut}");
    assert_eq!(cut.offset as usize, ends[k - 1]);
    assert_eq!(cut.dropped_bytes as usize, bytes.len() - ends[k - 1]);
    assert_eq!(
        graph.version(),
        logged[k - 1].version,
        "frames after the bad one are not loaded"
    );
    assert_eq!(rec.replayed as usize, k);
}

#[test]
fn a_frame_that_does_not_follow_is_cut() {
    let dir = tempfile::tempdir().unwrap();
    let (_, deltas) = fill(dir.path(), 3, StoreOptions::default());
    let logged: Vec<GraphDelta> = deltas
        .into_iter()
        .filter(|d| d.version > d.base_version)
        .collect();
    // A well-framed delta from elsewhere: it skips versions.
    let mut stray = logged[0].clone();
    stray.base_version = 1000;
    stray.version = 1001;
    let payload = sarp_wire::codec::encode(&stray);
    let path = dir.path().join(LOG_FILE);
    let mut bytes = std::fs::read(&path).unwrap();
    let good = bytes.len();
    bytes.extend((payload.len() as u32).to_le_bytes());
    bytes.extend(crc32fast_hash(&payload).to_le_bytes());
    bytes.extend(&payload);
    std::fs::write(&path, &bytes).unwrap();
    let (_, graph, rec) = GraphStore::open(dir.path(), config(), StoreOptions::default()).unwrap();
    let cut = rec.cut.expect("reported");
    assert!(matches!(cut.reason, CutReason::DoesNotFollow(_)), "{cut}");
    assert_eq!(cut.offset as usize, good);
    assert_eq!(graph.version(), logged.last().unwrap().version);
}

/// CRC-32 (IEEE), bitwise: an independent check of the frames' checksums.
fn crc32fast_hash(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn a_crash_between_the_snapshot_and_the_new_log_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let options = StoreOptions {
        snapshot_every: 1_000_000,
        fsync: true,
    };
    let (graph, _) = fill(dir.path(), 8, options.clone());
    let path = dir.path().join(LOG_FILE);
    let old_log = std::fs::read(&path).unwrap();
    {
        let (mut store, g, _) = GraphStore::open(dir.path(), config(), options.clone()).unwrap();
        store.compact(&g.snapshot()).unwrap();
    }
    // The crash: the snapshot was renamed, the new log was not.
    std::fs::write(&path, &old_log).unwrap();
    let (_, restored, rec) = GraphStore::open(dir.path(), config(), options).unwrap();
    assert_eq!(rec.snapshot_version, Some(graph.version()));
    assert_eq!(rec.replayed, 0);
    assert!(rec.skipped > 0);
    assert_eq!(rec.cut, None);
    assert_eq!(restored.snapshot(), graph.snapshot());
}

#[test]
fn a_damaged_snapshot_or_a_foreign_file_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _) = fill(
        dir.path(),
        10,
        StoreOptions {
            snapshot_every: 5,
            fsync: false,
        },
    );
    let snap = dir.path().join(SNAPSHOT_FILE);
    let mut bytes = std::fs::read(&snap).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 0xFF;
    std::fs::write(&snap, &bytes).unwrap();
    let e = GraphStore::open(dir.path(), config(), StoreOptions::default()).unwrap_err();
    assert!(matches!(e, StoreError::CorruptSnapshot { .. }), "{e}");
    assert!(e.to_string().contains(SNAPSHOT_FILE), "{e}");

    let other = tempfile::tempdir().unwrap();
    std::fs::write(
        other.path().join(LOG_FILE),
        b"{\"not\": \"a log of deltas\"}",
    )
    .unwrap();
    let e = GraphStore::open(other.path(), config(), StoreOptions::default()).unwrap_err();
    assert!(matches!(e, StoreError::NotOurs { .. }), "{e}");
}

#[test]
fn a_log_starting_after_the_snapshot_is_missing_deltas() {
    let dir = tempfile::tempdir().unwrap();
    let (_, _) = fill(
        dir.path(),
        10,
        StoreOptions {
            snapshot_every: 6,
            fsync: false,
        },
    );
    std::fs::remove_file(dir.path().join(SNAPSHOT_FILE)).unwrap();
    let e = GraphStore::open(dir.path(), config(), StoreOptions::default()).unwrap_err();
    assert!(matches!(e, StoreError::MissingDeltas { .. }), "{e}");
}
