//! Fusion behaviour on synthetic local graphs.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use sarp_fusion::*;
use sarp_wire::{Detection, GraphDelta, LocalSceneGraph, Relation};

fn pose(x: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, 1.5, z),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), yaw),
    )
}

/// A local graph seeing `objects` (label, world point) from `pose`, with `relations` by index.
fn local(
    robot: &str,
    seq: u64,
    pose: Isometry3<f64>,
    objects: &[(&str, Point3<f64>)],
    relations: &[(u32, &str, u32)],
) -> LocalSceneGraph {
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: seq,
        pose,
        detections: objects
            .iter()
            .map(|(l, p)| Detection {
                label: (*l).into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: pose.inverse_transform_point(p),
            })
            .collect(),
        relations: relations
            .iter()
            .map(|&(s, p, o)| Relation {
                subject: s,
                predicate: p.into(),
                object: o,
                score: 0.9,
            })
            .collect(),
    }
}

fn graph() -> GlobalGraph {
    GlobalGraph::new(FusionConfig::default()).unwrap()
}

#[test]
fn one_object_seen_from_different_poses_is_one_instance() {
    let mut g = graph();
    let apple = Point3::new(1.0, 0.9, 2.0);
    g.fuse(&local(
        "r1",
        0,
        pose(0.0, 0.0, 0.0),
        &[("Apple", apple)],
        &[],
    ))
    .unwrap();
    let noisy = apple + Vector3::new(0.1, -0.05, 0.08);
    let d = g
        .fuse(&local(
            "r2",
            0,
            pose(3.0, 1.0, 2.0),
            &[("Apple", noisy)],
            &[],
        ))
        .unwrap();
    assert_eq!(g.len(), 1);
    let inst = g.instance(0).unwrap();
    assert_eq!(inst.observations, 2);
    assert_eq!(inst.seen_by, ["r1", "r2"]);
    assert!((inst.position - Point3::new(1.05, 0.875, 2.04)).norm() < 1e-9);
    assert_eq!((d.base_version, d.version), (1, 2));
    assert_eq!(d.instances, vec![inst.clone()]);
}

#[test]
fn two_objects_of_one_label_a_metre_apart_are_two() {
    let mut g = graph();
    let a = Point3::new(0.0, 0.9, 0.0);
    let b = Point3::new(1.0, 0.9, 0.0);
    g.fuse(&local(
        "r",
        0,
        pose(0.5, 0.0, 0.0),
        &[("Mug", a), ("Mug", b)],
        &[],
    ))
    .unwrap();
    g.fuse(&local(
        "r",
        1,
        pose(0.0, 1.0, 1.0),
        &[("Mug", b), ("Mug", a)],
        &[],
    ))
    .unwrap();
    assert_eq!(g.len(), 2);
    assert!(g.instances().all(|i| i.observations == 2));
}

#[test]
fn one_image_never_merges_two_of_its_detections() {
    let mut g = graph();
    let a = Point3::new(0.0, 0.9, 0.0);
    let b = Point3::new(0.2, 0.9, 0.0);
    g.fuse(&local(
        "r",
        0,
        pose(0.0, 0.0, 0.0),
        &[("Mug", a), ("Mug", b)],
        &[],
    ))
    .unwrap();
    assert_eq!(g.len(), 2);
}

#[test]
fn a_detection_across_a_cell_boundary_matches_its_instance() {
    let mut g = graph();
    // Cells are 0.5 m: x = 0.49 is in cell 0, x = 0.51 in cell 1.
    g.fuse(&local(
        "r",
        0,
        pose(0.0, 0.0, 0.0),
        &[("Book", Point3::new(0.49, 0.9, 0.49))],
        &[],
    ))
    .unwrap();
    g.fuse(&local(
        "r",
        1,
        pose(0.0, 0.0, 0.0),
        &[("Book", Point3::new(0.51, 1.01, 0.51))],
        &[],
    ))
    .unwrap();
    assert_eq!(g.len(), 1);
    // A different label at the same place is another instance.
    g.fuse(&local(
        "r",
        2,
        pose(0.0, 0.0, 0.0),
        &[("Pen", Point3::new(0.5, 0.9, 0.5))],
        &[],
    ))
    .unwrap();
    assert_eq!(g.len(), 2);
}

#[test]
fn relations_map_onto_instances_and_count_per_image() {
    let mut g = graph();
    let objs = [
        ("Apple", Point3::new(0.0, 0.95, 0.0)),
        ("CounterTop", Point3::new(0.3, 0.9, 0.0)),
    ];
    g.fuse(&local(
        "r",
        0,
        pose(0.0, 0.0, 0.0),
        &objs,
        &[(0, "on", 1), (0, "on", 1)],
    ))
    .unwrap();
    let d = g
        .fuse(&local("r", 1, pose(1.0, 0.0, 0.5), &objs, &[(0, "on", 1)]))
        .unwrap();
    let rels: Vec<_> = g.relations().collect();
    assert_eq!(rels.len(), 1);
    assert_eq!(
        (rels[0].subject, rels[0].object, rels[0].observations),
        (0, 1, 2)
    );
    assert_eq!(d.relations, rels);
    assert_eq!(
        g.triplets(),
        vec![("Apple".into(), "on".into(), "CounterTop".into())]
    );
}

#[test]
fn bad_input_is_rejected_and_leaves_the_graph_unchanged() {
    let mut g = graph();
    let bad = local(
        "r",
        4,
        pose(0.0, 0.0, 0.0),
        &[("Apple", Point3::new(0.0, 1.0, 0.0))],
        &[(0, "on", 3)],
    );
    let err = g.fuse(&bad).unwrap_err().to_string();
    assert!(
        err.contains("r#4") && err.contains("relations[0].object"),
        "{err}"
    );
    assert_eq!((g.len(), g.version()), (0, 0));
    assert!(GlobalGraph::new(FusionConfig {
        cell_size_m: 0.0,
        ..FusionConfig::default()
    })
    .is_err());
    // An empty image changes nothing and does not bump the version.
    let d = g
        .fuse(&local("r", 5, pose(0.0, 0.0, 0.0), &[], &[]))
        .unwrap();
    assert_eq!((d.base_version, d.version, g.version()), (0, 0, 0));
}

#[test]
fn labels_near_uses_floor_distance() {
    let mut g = graph();
    let objs = [
        ("Cabinet", Point3::new(0.0, 2.0, 0.0)),
        ("Apple", Point3::new(1.0, 0.9, 0.0)),
        ("Apple", Point3::new(1.0, 0.9, 3.0)),
    ];
    g.fuse(&local("r", 0, pose(0.0, 0.0, 0.0), &objs, &[]))
        .unwrap();
    assert_eq!(
        g.labels_near(&Point3::new(0.0, 0.0, 0.0), 1.5),
        ["Apple", "Cabinet"]
    );
    assert_eq!(g.labels_near(&Point3::new(1.0, 0.0, 3.0), 0.5), ["Apple"]);
    assert_eq!(g.labels(), ["Apple", "Cabinet"]);
}

fn stream() -> Vec<LocalSceneGraph> {
    // Three robots walking past a row of objects, each seeing the ones within 2 m.
    let objects: Vec<(&str, Point3<f64>)> = (0..12)
        .map(|i| {
            let label = ["Apple", "Mug", "CounterTop"][i % 3];
            (label, Point3::new(i as f64 * 0.7, 0.9, (i % 2) as f64))
        })
        .collect();
    let mut out = Vec::new();
    for step in 0..10u64 {
        for (r, robot) in ["r1", "r2", "r3"].iter().enumerate() {
            let x = step as f64 * 0.9 + r as f64 * 0.3;
            let p = pose(x, 0.5, r as f64);
            let seen: Vec<(&str, Point3<f64>)> = objects
                .iter()
                .enumerate()
                .filter(|(_, (_, q))| (q.x - x).abs() < 2.0)
                .map(|(k, (l, q))| {
                    // Deterministic small error per (object, image).
                    let e = ((k as f64 + step as f64 * 3.1 + r as f64).sin()) * 0.1;
                    (*l, q + Vector3::new(e, -e, e * 0.5))
                })
                .collect();
            let rels: Vec<(u32, &str, u32)> =
                (1..seen.len() as u32).map(|i| (i - 1, "near", i)).collect();
            out.push(local(robot, step, p, &seen, &rels));
        }
    }
    out
}

#[test]
fn many_robots_feed_one_graph() {
    let mut g = graph();
    for l in stream() {
        g.fuse(&l).unwrap();
    }
    assert_eq!(g.len(), 12, "one instance per object");
    assert!(g.instances().all(|i| i.seen_by == ["r1", "r2", "r3"]));
    assert!(g
        .instances()
        .all(|i| i.position.y < 1.0 && i.position.y > 0.8));
}

#[test]
fn ids_are_deterministic() {
    let run = || {
        let mut g = graph();
        for l in stream() {
            g.fuse(&l).unwrap();
        }
        g.snapshot()
    };
    let a = run();
    assert_eq!(a, run());
    let ids: Vec<u64> = a.instances.iter().map(|i| i.id).collect();
    assert_eq!(ids, (0..12).collect::<Vec<_>>());
}

#[test]
fn a_follower_applying_deltas_equals_the_leader() {
    let mut leader = graph();
    let mut follower = graph();
    let mut deltas: Vec<GraphDelta> = Vec::new();
    for l in stream() {
        let d = leader.fuse(&l).unwrap();
        assert_eq!(follower.apply_delta(&d).unwrap(), Applied::Applied);
        deltas.push(d);
    }
    assert_eq!(follower.snapshot(), leader.snapshot());
    assert_eq!(follower.triplets(), leader.triplets());
    // A late joiner: snapshot at some version, then the rest of the deltas.
    let mut mid = graph();
    for d in &deltas[..7] {
        mid.apply_delta(d).unwrap();
    }
    let mut late = GlobalGraph::from_snapshot(&mid.snapshot(), FusionConfig::default()).unwrap();
    for d in &deltas {
        late.apply_delta(d).unwrap(); // the first 7 are ignored as already had
    }
    assert_eq!(late.snapshot(), leader.snapshot());
    // A follower that becomes leader continues with fresh ids.
    let mut promoted = late.clone();
    let extra = local(
        "r9",
        0,
        pose(50.0, 0.0, 0.0),
        &[("Apple", Point3::new(50.0, 1.0, 0.0))],
        &[],
    );
    let d1 = promoted.fuse(&extra).unwrap();
    let d2 = leader.fuse(&extra).unwrap();
    assert_eq!(d1, d2);
}

#[test]
fn a_missed_delta_is_a_gap() {
    let mut leader = graph();
    let deltas: Vec<GraphDelta> = stream()
        .iter()
        .take(3)
        .map(|l| leader.fuse(l).unwrap())
        .collect();
    let mut f = graph();
    f.apply_delta(&deltas[0]).unwrap();
    let err = f.apply_delta(&deltas[2]).unwrap_err();
    assert_eq!(err, FusionError::Gap { have: 1, base: 2 });
    assert_eq!(f.apply_delta(&deltas[0]).unwrap(), Applied::AlreadyHad);
    assert_eq!(f.version(), 1);
}

#[test]
fn a_delta_naming_unknown_instances_is_refused() {
    let mut g = graph();
    let d = GraphDelta {
        base_version: 0,
        version: 1,
        source_robot: "r".into(),
        source_seq: 0,
        instances: vec![],
        relations: vec![sarp_wire::InstanceRelation {
            subject: 3,
            predicate: "on".into(),
            object: 4,
            observations: 1,
        }],
        removed: vec![],
    };
    assert!(matches!(
        g.apply_delta(&d),
        Err(FusionError::Inconsistent { .. })
    ));
    assert_eq!(g.version(), 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// Whatever the detections, a follower applying every delta equals the leader, and every
    /// detection is counted by exactly one instance.
    #[test]
    fn followers_track_leaders(images in prop::collection::vec(
        (0usize..3, -1.0f64..4.0, -1.0f64..4.0, prop::collection::vec((0usize..3, -2.0f64..2.0, 0.0f64..2.0, -2.0f64..2.0), 0..6)), 1..25)) {
        let labels = ["Apple", "Mug", "Plate"];
        let mut leader = graph();
        let mut follower = graph();
        for (seq, (r, x, z, dets)) in images.iter().enumerate() {
            let p = pose(*x, *z, *x);
            let objs: Vec<(&str, Point3<f64>)> = dets.iter().map(|(l, dx, y, dz)| (labels[*l], Point3::new(x + dx, *y, z + dz))).collect();
            let rels: Vec<(u32, &str, u32)> = (1..objs.len() as u32).map(|i| (0, "near", i)).collect();
            let d = leader.fuse(&local(["a", "b", "c"][*r], seq as u64, p, &objs, &rels)).unwrap();
            follower.apply_delta(&d).unwrap();
        }
        prop_assert_eq!(follower.snapshot(), leader.snapshot());
        let total: u32 = leader.instances().map(|i| i.observations).sum();
        let n_det: usize = images.iter().map(|i| i.3.len()).sum();
        prop_assert_eq!(total as usize, n_det);
    }

    /// The cell size is the index's, not the matching's: whatever it is, the same images give
    /// the same deltas (matches, ids, relations, forgetting by window and by misses), with the
    /// match radius standing anywhere against the cells.
    #[test]
    fn the_cell_size_changes_nothing_but_the_cost(images in prop::collection::vec(
        (0usize..3, -1.0f64..3.0, -1.0f64..3.0, prop::collection::vec((0usize..2, -1.5f64..1.5, 0.0f64..1.0, -1.5f64..1.5), 0..8)), 1..30)) {
        let labels = ["Apple", "Mug"];
        let with_cell = |cell_size_m: f64| {
            GlobalGraph::new(FusionConfig {
                cell_size_m,
                forget_after_images: Some(6),
                misses: Some(MissForgetting { real_hit_rate: 0.5, false_hit_rate: 0.2, evidence: 2.0, ..MissForgetting::default() }),
                ..FusionConfig::default()
            })
            .unwrap()
        };
        let mut graphs: Vec<GlobalGraph> = [0.2, 0.5, 1.0, 1.7].into_iter().map(with_cell).collect();
        for (seq, (r, x, z, dets)) in images.iter().enumerate() {
            let p = pose(*x, *z, *x);
            let objs: Vec<(&str, Point3<f64>)> = dets.iter().map(|(l, dx, y, dz)| (labels[*l], Point3::new(x + dx, *y, z + dz))).collect();
            let rels: Vec<(u32, &str, u32)> = (1..objs.len() as u32).map(|i| (i - 1, ["on", "near"][i as usize % 2], i)).collect();
            let image = local(["a", "b", "c"][*r], seq as u64, p, &objs, &rels);
            let deltas: Vec<GraphDelta> = graphs.iter_mut().map(|g| g.fuse(&image).unwrap()).collect();
            for d in &deltas[1..] {
                prop_assert_eq!(d, &deltas[0]);
            }
        }
        // The index answers "what is near p" as a scan of every instance would.
        let snap = graphs[0].snapshot();
        for (k, (_, x, z, _)) in images.iter().enumerate() {
            let p = Point3::new(*x, 0.0, *z);
            let radius = [0.0, 0.3, 1.0, 1.5, 2.2, 1e9][k % 6];
            let scan: Vec<u64> = snap
                .instances
                .iter()
                .filter(|i| (i.position.x - p.x).hypot(i.position.z - p.z) <= radius)
                .map(|i| i.id)
                .collect();
            for g in &graphs {
                let ids: Vec<u64> = g.instances_near(&p, radius).map(|i| i.id).collect();
                prop_assert_eq!(&ids, &scan);
                let mut labels: Vec<String> = snap.instances.iter().filter(|i| scan.contains(&i.id)).map(|i| i.label.clone()).collect();
                labels.sort();
                labels.dedup();
                prop_assert_eq!(g.labels_near(&p, radius), labels);
            }
        }
        let first = graphs[0].snapshot();
        for g in &graphs[1..] {
            prop_assert_eq!(g.snapshot(), first.clone());
            prop_assert_eq!(g.triplets(), graphs[0].triplets());
        }
    }
}

#[test]
fn a_follower_resyncs_on_a_gap_and_on_a_restarted_leader_at_another_version() {
    let mut leader = graph();
    let mut follower = graph();
    let deltas: Vec<GraphDelta> = stream().iter().map(|l| leader.fuse(l).unwrap()).collect();
    for d in &deltas[..5] {
        assert_eq!(follower.follow(d).unwrap(), Followed::Applied);
    }
    assert_eq!(follower.follow(&deltas[3]).unwrap(), Followed::AlreadyHad);
    // Missed delta 5: a gap.
    assert_eq!(
        follower.follow(&deltas[6]).unwrap(),
        Followed::Resync {
            leader_behind: false
        }
    );
    let v = follower.version();
    // The leader restarted: at this version, ahead (the follower missed some), behind (the
    // leader lost some state).
    assert_eq!(
        follower.follow(&GraphDelta::announcement(v)).unwrap(),
        Followed::AlreadyHad
    );
    assert_eq!(
        follower.follow(&GraphDelta::announcement(v + 2)).unwrap(),
        Followed::Resync {
            leader_behind: false
        }
    );
    assert_eq!(
        follower.follow(&GraphDelta::announcement(v - 2)).unwrap(),
        Followed::Resync {
            leader_behind: true
        }
    );
    assert_eq!(follower.version(), v, "an announcement changes nothing");
    // An empty delta of a robot is not an announcement.
    let mut empty = GraphDelta::announcement(v - 2);
    empty.source_robot = "r1".into();
    assert_eq!(follower.follow(&empty).unwrap(), Followed::AlreadyHad);
}

/// A graph that forgets only by the seen-once window (no misses counted).
fn forgetting(window: Option<u64>) -> GlobalGraph {
    GlobalGraph::new(FusionConfig {
        forget_after_images: window,
        misses: None,
        ..FusionConfig::default()
    })
    .unwrap()
}

/// One image of `robot`: a steady Table (seen every time) plus, when `ghost` is given, a
/// one-off detection there with a relation to the table.
fn with_ghost(robot: &str, seq: u64, ghost: Option<(&str, Point3<f64>)>) -> LocalSceneGraph {
    let table = ("Table", Point3::new(0.0, 0.8, 3.0));
    match ghost {
        Some(g) => local(
            robot,
            seq,
            pose(0.0, 0.0, 0.0),
            &[table, g],
            &[(1, "on", 0)],
        ),
        None => local(robot, seq, pose(0.0, 0.0, 0.0), &[table], &[]),
    }
}

#[test]
fn an_instance_seen_once_is_forgotten_after_the_window_with_its_relations() {
    let mut g = forgetting(Some(3));
    let ghost = ("Mug", Point3::new(5.0, 0.9, 5.0));
    let d0 = g.fuse(&with_ghost("r1", 0, Some(ghost))).unwrap();
    assert_eq!(d0.instances.len(), 2);
    assert_eq!(g.relation_count(), 1);
    let mug = d0.instances.iter().find(|i| i.label == "Mug").unwrap().id;
    // Three more images without the mug: gone at the third, in that image's delta.
    for seq in 1..3 {
        let d = g.fuse(&with_ghost("r1", seq, None)).unwrap();
        assert!(d.removed.is_empty(), "image {seq}: {d:?}");
        assert!(g.instance(mug).is_some());
    }
    let before = g.version();
    let d = g.fuse(&with_ghost("r1", 3, None)).unwrap();
    assert_eq!(d.removed, vec![mug]);
    assert_eq!(d.version, before + 1);
    assert!(g.instance(mug).is_none());
    assert_eq!(g.relation_count(), 0, "the mug's relation went with it");
    assert_eq!(g.triplets(), Vec::<(String, String, String)>::new());
    assert_eq!(g.forgotten(), 1);
    // The table, seen in every image, stays for ever.
    for seq in 4..20 {
        assert!(g
            .fuse(&with_ghost("r1", seq, None))
            .unwrap()
            .removed
            .is_empty());
    }
    assert_eq!(g.labels(), vec!["Table".to_string()]);
}

#[test]
fn an_instance_seen_twice_is_kept_and_forgetting_off_keeps_everything() {
    let ghost = ("Mug", Point3::new(5.0, 0.9, 5.0));
    let mut g = forgetting(Some(3));
    g.fuse(&with_ghost("r1", 0, Some(ghost))).unwrap();
    g.fuse(&with_ghost("r2", 0, Some(ghost))).unwrap();
    for seq in 1..10 {
        g.fuse(&with_ghost("r1", seq, None)).unwrap();
    }
    assert_eq!(g.len(), 2, "seen twice: kept");
    let mut off = forgetting(None);
    off.fuse(&with_ghost("r1", 0, Some(ghost))).unwrap();
    for seq in 1..10 {
        off.fuse(&with_ghost("r1", seq, None)).unwrap();
    }
    assert_eq!((off.len(), off.forgotten()), (2, 0));
    assert!(GlobalGraph::new(FusionConfig {
        forget_after_images: Some(0),
        ..FusionConfig::default()
    })
    .is_err());
}

#[test]
fn a_follower_applying_deltas_with_removals_equals_the_leader() {
    let mut leader = forgetting(Some(5));
    let mut follower = forgetting(Some(5));
    let mut removed = 0;
    for seq in 0..200u64 {
        // A false positive at a new place in every other image.
        let ghost_at = Point3::new((seq % 17) as f64 * 1.3, 0.9, (seq / 17) as f64 * 1.1 + 10.0);
        let ghost = (seq % 2 == 0).then_some(("Apple", ghost_at));
        let d = leader.fuse(&with_ghost("r1", seq, ghost)).unwrap();
        removed += d.removed.len();
        follower.apply_delta(&d).unwrap();
        assert_eq!(follower.snapshot(), leader.snapshot(), "after image {seq}");
    }
    assert!(removed > 90, "{removed} forgotten");
    // A follower that starts from the leader's snapshot holds the same graph too.
    let late = GlobalGraph::from_snapshot(&leader.snapshot(), FusionConfig::default()).unwrap();
    assert_eq!(late.snapshot(), leader.snapshot());
}

#[test]
fn false_positives_no_longer_grow_the_graph_without_bound() {
    let window = 50;
    let mut g = forgetting(Some(window));
    let mut peak = 0;
    for seq in 0..5000u64 {
        // Every image a false positive somewhere new (a 100 x 50 m building, 1 m apart).
        let ghost_at = Point3::new((seq % 100) as f64, 0.9, (seq / 100) as f64 + 10.0);
        g.fuse(&with_ghost("r1", seq, Some(("Apple", ghost_at))))
            .unwrap();
        peak = peak.max(g.len());
    }
    // The table plus one window of ghosts, and their relations to the table.
    assert_eq!(peak, window as usize + 1);
    assert_eq!(g.forgotten(), 5000 - window);
    assert_eq!(g.relation_count(), window as usize);
}

#[test]
fn a_restored_graph_gives_every_instance_seen_once_a_whole_window() {
    let mut g = forgetting(Some(4));
    let ghost = ("Mug", Point3::new(5.0, 0.9, 5.0));
    g.fuse(&with_ghost("r1", 0, Some(ghost))).unwrap();
    g.fuse(&with_ghost("r1", 1, None)).unwrap();
    let mut restored = GlobalGraph::from_snapshot(&g.snapshot(), g.config().clone()).unwrap();
    for seq in 2..5 {
        assert!(restored
            .fuse(&with_ghost("r1", seq, None))
            .unwrap()
            .removed
            .is_empty());
    }
    let d = restored.fuse(&with_ghost("r1", 5, None)).unwrap();
    assert_eq!(d.removed.len(), 1, "four images after the restore: {d:?}");
}

/// A graph that forgets only by misses, with the default detector model.
fn by_misses() -> GlobalGraph {
    GlobalGraph::new(FusionConfig {
        forget_after_images: None,
        ..FusionConfig::default()
    })
    .unwrap()
}

/// Images the default model needs to forget an instance from `score` by misses alone.
fn misses_to_forget(score: f64) -> u64 {
    let m = MissForgetting::default();
    let miss = ((1.0 - m.real_hit_rate) / (1.0 - m.false_hit_rate)).ln();
    ((m.evidence + score) / -miss).ceil() as u64
}

#[test]
fn a_false_positive_in_view_that_images_keep_missing_is_forgotten_with_its_relation() {
    let mut g = by_misses();
    let mut follower = by_misses();
    // In view of the camera at the origin (1 m away in the floor plane), a Mug next to a
    // Table; later images see the Table but not the Mug.
    let table = ("Table", Point3::new(0.0, 0.8, 0.6));
    let mug = ("Mug", Point3::new(0.6, 0.9, 0.8));
    let d = g
        .fuse(&local(
            "r1",
            0,
            pose(0.0, 0.0, 0.0),
            &[table, mug],
            &[(1, "on", 0)],
        ))
        .unwrap();
    follower.apply_delta(&d).unwrap();
    let mug_id = d.instances.iter().find(|i| i.label == "Mug").unwrap().id;
    let n = misses_to_forget(0.0);
    assert_eq!(n, 26, "ln(1000) / -ln(0.75 / 0.98)");
    for seq in 1..n {
        let d = g
            .fuse(&local("r1", seq, pose(0.0, 0.0, 0.0), &[table], &[]))
            .unwrap();
        assert!(d.removed.is_empty(), "image {seq}: {d:?}");
        follower.apply_delta(&d).unwrap();
    }
    let d = g
        .fuse(&local("r2", n, pose(0.1, 0.0, 1.0), &[table], &[]))
        .unwrap();
    assert_eq!(d.removed, vec![mug_id], "the {n}th miss");
    follower.apply_delta(&d).unwrap();
    assert_eq!(follower.snapshot(), g.snapshot());
    assert_eq!((g.forgotten(), g.forgotten_by_misses()), (1, 1));
    assert_eq!(g.relation_count(), 0);
    assert_eq!(g.labels(), vec!["Table".to_string()]);
    // The table, seen in every image, stays.
    for seq in n + 1..n + 500 {
        g.fuse(&local("r1", seq, pose(0.0, 0.0, 0.0), &[table], &[]))
            .unwrap();
    }
    assert_eq!(g.len(), 1);
}

#[test]
fn a_real_object_seen_at_the_lowest_rate_stays_and_one_taken_away_goes() {
    let mut g = by_misses();
    let cup = ("Cup", Point3::new(0.5, 0.9, 0.5));
    // Seen in one image of four (0.25, the model's real hit rate) for 10,000 images.
    for seq in 0..10_000u64 {
        let seen: &[(&str, Point3<f64>)] = if seq % 4 == 0 { &[cup] } else { &[] };
        g.fuse(&local("r1", seq, pose(0.0, 0.0, 0.0), seen, &[]))
            .unwrap();
    }
    assert_eq!(g.len(), 1, "a real object is kept");
    // Now taken away. The last hit was image 9,996, at the cap; three misses followed.
    let m = MissForgetting::default();
    let miss = ((1.0 - m.real_hit_rate) / (1.0 - m.false_hit_rate)).ln();
    let n = misses_to_forget(m.evidence + 3.0 * miss);
    for k in 1..=n {
        let d = g
            .fuse(&local("r1", 10_000 + k, pose(0.0, 0.0, 0.0), &[], &[]))
            .unwrap();
        assert_eq!(d.removed.len(), usize::from(k == n), "miss {k} of {n}");
    }
    assert!(g.is_empty());
    assert!(n < 60, "a bounded number of misses: {n}");
}

/// `g` after an image from the origin showing a Mug at `at`, then 199 images showing nothing.
fn mug_then_nothing(mut g: GlobalGraph, at: Point3<f64>) -> GlobalGraph {
    g.fuse(&local("r1", 0, pose(0.0, 0.0, 0.0), &[("Mug", at)], &[]))
        .unwrap();
    for seq in 1..200 {
        g.fuse(&local("r1", seq, pose(0.0, 0.0, 0.0), &[], &[]))
            .unwrap();
    }
    g
}

#[test]
fn an_instance_beyond_the_view_or_at_its_edge_counts_no_miss() {
    let m = MissForgetting::default();
    let edge = m.view_range_m - m.edge_margin_m / 2.0;
    for at in [
        Point3::new(edge, 0.9, 0.0),
        Point3::new(0.0, 0.2, 5.0),
        Point3::new(-3.0, 0.2, -3.0),
    ] {
        assert_eq!(mug_then_nothing(by_misses(), at).len(), 1, "{at}");
    }
    // Height does not count: a Mug 1.2 m below the camera, right under it, is in view.
    let under = Point3::new(0.0, 0.3, 0.1);
    assert!(mug_then_nothing(by_misses(), under).is_empty());
    // Off: nothing is forgotten by misses.
    let off = GlobalGraph::new(FusionConfig {
        forget_after_images: None,
        misses: None,
        ..FusionConfig::default()
    })
    .unwrap();
    let off = mug_then_nothing(off, under);
    assert_eq!((off.len(), off.forgotten_by_misses()), (1, 0));
}

#[test]
fn a_restored_instance_starts_from_its_sightings() {
    let mut g = by_misses();
    let cup = ("Cup", Point3::new(0.5, 0.9, 0.5));
    let mug = ("Mug", Point3::new(-0.5, 0.9, 0.5));
    // The cup seen three times, the mug once.
    for seq in 0..3 {
        let seen: &[(&str, Point3<f64>)] = if seq == 0 { &[cup, mug] } else { &[cup] };
        g.fuse(&local("r1", seq, pose(5.0, 5.0, 0.0), seen, &[]))
            .unwrap();
    }
    let mut restored = GlobalGraph::from_snapshot(&g.snapshot(), g.config().clone()).unwrap();
    let m = MissForgetting::default();
    let hit = (m.real_hit_rate / m.false_hit_rate).ln();
    let (mug_after, cup_after) = (
        misses_to_forget(0.0),
        misses_to_forget((2.0 * hit).min(m.evidence)),
    );
    let mut removed_at = std::collections::BTreeMap::new();
    for k in 1..=cup_after {
        let d = restored
            .fuse(&local("r1", 10 + k, pose(0.0, 0.0, 0.0), &[], &[]))
            .unwrap();
        for id in d.removed {
            removed_at.insert(restored_label(&g, id), k);
        }
    }
    assert_eq!(
        removed_at,
        [
            ("Cup".to_string(), cup_after),
            ("Mug".to_string(), mug_after)
        ]
        .into(),
    );
}

fn restored_label(g: &GlobalGraph, id: u64) -> String {
    g.instance(id).unwrap().label.clone()
}

#[test]
fn a_bad_miss_model_is_refused_by_name() {
    for (m, what) in [
        (
            MissForgetting {
                view_range_m: 0.0,
                ..MissForgetting::default()
            },
            "view_range_m",
        ),
        (
            MissForgetting {
                view_range_m: f64::NAN,
                ..MissForgetting::default()
            },
            "view_range_m",
        ),
        (
            MissForgetting {
                edge_margin_m: 2.0,
                ..MissForgetting::default()
            },
            "edge_margin_m",
        ),
        (
            MissForgetting {
                real_hit_rate: 0.01,
                ..MissForgetting::default()
            },
            "false_hit_rate",
        ),
        (
            MissForgetting {
                false_hit_rate: 1.0,
                ..MissForgetting::default()
            },
            "false_hit_rate",
        ),
        (
            MissForgetting {
                evidence: -1.0,
                ..MissForgetting::default()
            },
            "evidence",
        ),
    ] {
        let err = GlobalGraph::new(FusionConfig {
            misses: Some(m.clone()),
            ..FusionConfig::default()
        })
        .unwrap_err()
        .to_string();
        assert!(err.contains(what), "{m:?}: {err}");
    }
}

/// A graph's distinct labels and triplets.
type Structure = (Vec<String>, Vec<(String, String, String)>);

/// The distinct labels and (subject label, predicate, object label) triplets of a snapshot,
/// sorted: what `labels` and `triplets` answer, by a scan of everything.
fn scanned_structure(g: &GlobalGraph) -> Structure {
    let snap = g.snapshot();
    let label = |id: u64| {
        snap.instances
            .iter()
            .find(|i| i.id == id)
            .map(|i| i.label.clone())
            .unwrap()
    };
    let mut labels: Vec<String> = snap.instances.iter().map(|i| i.label.clone()).collect();
    labels.sort();
    labels.dedup();
    let mut triplets: Vec<(String, String, String)> = snap
        .relations
        .iter()
        .map(|r| (label(r.subject), r.predicate.clone(), label(r.object)))
        .collect();
    triplets.sort();
    triplets.dedup();
    (labels, triplets)
}

type Seen = (Stamp, Vec<String>);

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// The graph's counted labels and triplets are what a scan finds, after fusing, forgetting
    /// (by window and by misses) and following; and a stamp that did not move vouches for an
    /// answer that did not change: the labels near each probe and the graph's structure.
    #[test]
    fn counted_structure_and_stamps_follow_every_change(images in prop::collection::vec(
        (0usize..3, -1.0f64..4.0, -1.0f64..4.0, prop::collection::vec((0usize..4, -2.0f64..2.0, 0.0f64..2.0, -2.0f64..2.0), 0..7)), 1..40)) {
        let labels = ["Apple", "Mug", "Plate", "Table"];
        let mut leader = GlobalGraph::new(FusionConfig {
            forget_after_images: Some(5),
            misses: Some(MissForgetting { real_hit_rate: 0.5, false_hit_rate: 0.2, evidence: 1.5, ..MissForgetting::default() }),
            ..FusionConfig::default()
        })
        .unwrap();
        let mut follower = graph();
        let probes: Vec<Point3<f64>> = (0..9).map(|k| Point3::new(f64::from(k % 3) * 1.4 - 0.5, 0.0, f64::from(k / 3) * 1.4 - 0.5)).collect();
        let mut near_seen: Vec<Vec<Option<Seen>>> = vec![vec![None; probes.len()]; 2];
        let mut structure_seen: Vec<Option<(Stamp, Structure)>> = vec![None, None];
        for (seq, (r, x, z, dets)) in images.iter().enumerate() {
            let p = pose(*x, *z, *x);
            let objs: Vec<(&str, Point3<f64>)> = dets.iter().map(|(l, dx, y, dz)| (labels[*l], Point3::new(x + dx, *y, z + dz))).collect();
            let rels: Vec<(u32, &str, u32)> = (1..objs.len() as u32).map(|i| (i - 1, ["on", "near"][i as usize % 2], i)).collect();
            let d = leader.fuse(&local(["a", "b", "c"][*r], seq as u64, p, &objs, &rels)).unwrap();
            follower.apply_delta(&d).unwrap();
            for (k, g) in [&leader, &follower].into_iter().enumerate() {
                let structure = (g.labels(), g.triplets());
                prop_assert_eq!(&structure, &scanned_structure(g));
                let stamp = g.structure_stamp();
                if let Some((before, seen)) = &structure_seen[k] {
                    if *before == stamp {
                        prop_assert_eq!(seen, &structure);
                    }
                }
                structure_seen[k] = Some((stamp, structure));
                let snap = g.snapshot();
                for (j, q) in probes.iter().enumerate() {
                    let (stamp, now) = (g.stamp_near(q, 1.5), g.labels_near(q, 1.5));
                    let mut scan: Vec<String> = snap.instances.iter().filter(|i| (i.position.x - q.x).hypot(i.position.z - q.z) <= 1.5).map(|i| i.label.clone()).collect();
                    scan.sort();
                    scan.dedup();
                    prop_assert_eq!(&now, &scan);
                    if let Some((before, seen)) = &near_seen[k][j] {
                        if *before == stamp {
                            prop_assert_eq!(seen, &now);
                        }
                    }
                    near_seen[k][j] = Some((stamp, now));
                }
            }
        }
        // Another graph's stamps never vouch for this one's, not even a clone's.
        let clone = leader.clone();
        prop_assert_ne!(clone.structure_stamp(), leader.structure_stamp());
        prop_assert_ne!(clone.stamp_near(&probes[0], 1.5), leader.stamp_near(&probes[0], 1.5));
        prop_assert_ne!(follower.structure_stamp(), leader.structure_stamp());
    }
}

/// A leader's delta that relabels an instance moves its relations to the new label's
/// triplets and moves both stamps.
#[test]
fn a_relabelled_instance_takes_its_relations_to_the_new_triplet() {
    let mut g = graph();
    let image = local(
        "a",
        1,
        pose(0.0, 0.0, 0.0),
        &[
            ("Apple", Point3::new(1.0, 0.9, 0.0)),
            ("Table", Point3::new(1.0, 0.5, 0.0)),
        ],
        &[(0, "on", 1)],
    );
    let d = g.fuse(&image).unwrap();
    let trip = |s: &str, o: &str| vec![(s.to_owned(), "on".to_owned(), o.to_owned())];
    assert_eq!(g.triplets(), trip("Apple", "Table"));
    let (structure, near) = (g.structure_stamp(), g.stamp_near(&Point3::origin(), 1.5));
    let mut follower = graph();
    follower.apply_delta(&d).unwrap();
    let mut pear = d.instances[0].clone();
    assert_eq!(pear.label, "Apple");
    pear.label = "Pear".into();
    let relabel = GraphDelta {
        base_version: d.version,
        version: d.version + 1,
        instances: vec![pear],
        relations: vec![],
        removed: vec![],
        ..d.clone()
    };
    let (f_structure, f_near) = (
        follower.structure_stamp(),
        follower.stamp_near(&Point3::origin(), 1.5),
    );
    follower.apply_delta(&relabel).unwrap();
    assert_eq!(follower.triplets(), trip("Pear", "Table"));
    assert_eq!(
        follower.labels(),
        vec!["Pear".to_owned(), "Table".to_owned()]
    );
    assert_eq!(
        scanned_structure(&follower),
        (follower.labels(), follower.triplets())
    );
    assert_ne!(follower.structure_stamp(), f_structure);
    assert_ne!(follower.stamp_near(&Point3::origin(), 1.5), f_near);
    // The leader did not change.
    assert_eq!(
        (g.structure_stamp(), g.stamp_near(&Point3::origin(), 1.5)),
        (structure, near)
    );
}
