//! Every wire type survives bincode and JSON, and no byte string panics a decoder.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use proptest::prelude::*;
use sarp_wire::catalog::{to_json, TYPE_NAMES};
use sarp_wire::codec::{decode, decode_json, encode, encode_json};
use sarp_wire::perception::RawPerception;
use sarp_wire::*;

fn s() -> impl Strategy<Value = String> {
    "[A-Za-z0-9_./ -]{0,12}"
}
fn f() -> impl Strategy<Value = f64> {
    -1e6f64..1e6
}
fn pose() -> impl Strategy<Value = Isometry3<f64>> {
    (f(), f(), f(), -3.0f64..3.0, -3.0f64..3.0, -3.0f64..3.0).prop_map(|(x, y, z, r, p, w)| {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(r, p, w),
        )
    })
}
fn point() -> impl Strategy<Value = Point3<f64>> {
    (f(), f(), f()).prop_map(|(x, y, z)| Point3::new(x, y, z))
}
fn action() -> impl Strategy<Value = Action> {
    prop_oneof![
        any::<u32>().prop_map(Action::Go),
        any::<u32>().prop_map(Action::Report)
    ]
}
fn obs() -> impl Strategy<Value = TargetObservation> {
    prop_oneof![
        Just(TargetObservation::Detected),
        Just(TargetObservation::NotDetected),
        Just(TargetObservation::NotApplicable)
    ]
}
fn local() -> impl Strategy<Value = LocalSceneGraph> {
    let det = (s(), 0f32..1.0, prop::array::uniform4(0f32..1e4), point()).prop_map(
        |(label, score, bbox_xyxy, centroid_camera)| Detection {
            label,
            score,
            bbox_xyxy,
            centroid_camera,
        },
    );
    let rel = (any::<u32>(), s(), any::<u32>(), 0f32..1.0).prop_map(
        |(subject, predicate, object, score)| Relation {
            subject,
            predicate,
            object,
            score,
        },
    );
    (
        s(),
        any::<u64>(),
        any::<u64>(),
        pose(),
        prop::collection::vec(det, 0..5),
        prop::collection::vec(rel, 0..5),
    )
        .prop_map(
            |(robot_id, seq, stamp_ns, pose, detections, relations)| LocalSceneGraph {
                robot_id,
                seq,
                stamp_ns,
                pose,
                detections,
                relations,
            },
        )
}
fn instance() -> impl Strategy<Value = Instance> {
    (
        any::<u64>(),
        s(),
        point(),
        any::<u32>(),
        prop::collection::vec(s(), 0..3),
    )
        .prop_map(|(id, label, position, observations, seen_by)| Instance {
            id,
            label,
            position,
            observations,
            seen_by,
        })
}
fn irel() -> impl Strategy<Value = InstanceRelation> {
    (any::<u64>(), s(), any::<u64>(), any::<u32>()).prop_map(
        |(subject, predicate, object, observations)| InstanceRelation {
            subject,
            predicate,
            object,
            observations,
        },
    )
}
fn env<T: std::fmt::Debug + Clone>(
    body: impl Strategy<Value = T>,
) -> impl Strategy<Value = Envelope<T>> {
    (s(), any::<u64>(), any::<u64>(), body)
        .prop_map(|(sender, seq, stamp, b)| Envelope::new(sender, seq, stamp, b))
}

fn both<T: WireType + PartialEq + std::fmt::Debug>(v: &T) {
    let b = encode(v);
    assert_eq!(&decode::<T>("k", &b).unwrap(), v);
    let j = encode_json(v);
    assert_eq!(&decode_json::<T>("k", T::TYPE_NAME, &j).unwrap(), v);
    // The catalog decodes it too, to the same JSON.
    let via_catalog = to_json(T::TYPE_NAME, Encoding::Bincode, "k", &b).unwrap();
    assert_eq!(via_catalog, serde_json::to_value(v).unwrap());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn local_scene_graph(v in env(local())) { both(&v) }

    #[test]
    fn graph_delta_and_snapshot(v in (any::<u64>(), any::<u64>(), s(), any::<u64>(),
            prop::collection::vec(instance(), 0..4), prop::collection::vec(irel(), 0..4))) {
        let (base_version, version, source_robot, source_seq, instances, relations) = v;
        both(&Envelope::new("gf", 1, 2, GraphDelta { base_version, version, source_robot, source_seq,
            instances: instances.clone(), relations: relations.clone(), removed: vec![base_version, version] }));
        both(&Envelope::new("gf", 1, 2, GraphSnapshot { version, instances, relations }));
    }

    #[test]
    fn likelihoods(task_id in s(), rid in any::<u64>(), target in s(), v in any::<u64>(),
            wps in prop::collection::vec(point(), 0..6), radius_m in 0.0f64..5.0,
            lambda in prop::collection::vec(0.0f64..1.0, 0..6), converged in any::<bool>(), iterations in any::<u32>(),
            prior in any::<bool>(), images in prop::collection::vec((s(), any::<u64>()), 0..4),
            images_wait_ms in any::<u32>()) {
        let kind = if prior { LikelihoodKind::Prior } else { LikelihoodKind::Bias };
        both(&Envelope::new("p", 0, 0, LikelihoodRequest { task_id: task_id.clone(), kind, request_id: rid, target,
            min_graph_version: v, waypoints: wps, radius_m,
            images: images.into_iter().map(|(robot_id, seq)| ImageRef { robot_id, seq }).collect(), images_wait_ms }));
        both(&Envelope::new("i", 0, 0, LikelihoodReply { task_id, request_id: rid, graph_version: v, lambda,
            converged, iterations }));
    }

    #[test]
    fn observation_command_task(task_id in s(), robot_id in s(), step in any::<u32>(), a in action(),
            z in obs(), wp in any::<u32>(), p in pose(), cost in 0.0f64..1e4, lg in any::<Option<u64>>(),
            belief in prop::collection::vec(0.0f64..1.0, 0..8), biased in any::<bool>(), seed in any::<u64>()) {
        both(&Envelope::new("r", 1, 1, Observation { task_id: task_id.clone(), robot_id: robot_id.clone(), step,
            action: Some(a), observation: z, waypoint: wp, pose: p, cost, local_graph_seq: lg }));
        both(&Envelope::new("p", 1, 1, Command { task_id: task_id.clone(), robot_id: robot_id.clone(), step, action: a, belief, biased }));
        let spec = TaskSpec { task_id: task_id.clone(), scene: "FloorPlan1".into(), target: "Apple".into(),
            robots: vec![robot_id.clone()], start_waypoints: vec![wp], seed };
        both(&Envelope::new("s", 0, 0, TaskEvent::Assigned(spec)));
        both(&Envelope::new("s", 0, 0, TaskEvent::RobotLost { task_id: task_id.clone(), robot_id }));
        both(&Envelope::new("s", 0, 0, TaskEvent::Ended(TaskOutcome { task_id, reported_location: Some(wp),
            total_cost: cost, steps: step, reason: "reported".into() })));
    }

    #[test]
    fn status_and_ping(v in env((s(), any::<u64>(), prop::collection::vec((s(), any::<u64>()), 0..4),
            prop::collection::vec((s(), f()), 0..3), prop::collection::vec(any::<u8>(), 0..64)))) {
        let (service, n, last_seq, extra, payload) = v.body.clone();
        both(&Envelope::new(v.sender.clone(), v.seq, v.stamp_ns, Status { service, instance: "i".into(),
            uptime_s: 1.5, received: n, rejected: n / 2, published: n / 3, last_seq, gaps: 1, duplicates: 2, extra }));
        both(&Envelope::new(v.sender, v.seq, v.stamp_ns, Ping { index: n, payload }));
    }

    #[test]
    fn raw_perception_is_the_local_graph_in_foreign_form(g in local()) {
        let raw = RawPerception::from_local(&g);
        both(&raw);
    }

    #[test]
    fn random_bytes_never_panic_any_decoder(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        for name in TYPE_NAMES {
            let _ = to_json(name, Encoding::Bincode, "k", &bytes);
            let _ = to_json(name, Encoding::Json, "k", &bytes);
        }
        let _ = RawPerception::from_json(&bytes);
    }

    #[test]
    fn truncated_messages_are_errors(g in env(local()), cut in 0usize..1000) {
        let b = encode(&g);
        let cut = cut % b.len().max(1);
        if cut < b.len() {
            prop_assert!(decode::<Envelope<LocalSceneGraph>>("k", &b[..cut]).is_err());
        }
    }
}
