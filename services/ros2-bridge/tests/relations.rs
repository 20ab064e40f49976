//! With boxes at the true positions, the bridge's relations are the simulator's: every entity
//! of a real trial's scene (FloorPlan1, FloorPlan201, FloorPlan301, FloorPlan401, placement 0),
//! sent to `BridgeCore` as a Detection3DArray in ROS's map frame from a robot standing at a
//! waypoint, comes out of the look related exactly as the scene's ground truth relates it
//! (subject, predicate, object, by label and position), through the frame conversions, the
//! class labels and `sarp_world::support::relations`.

use nalgebra::Point3;
use ros2_bridge::core::{BridgeCore, Output, Vocabulary};
use ros2_bridge::{BridgeSettings, BridgeWorld};
use sarp_bus::core::Now;
use sarp_ros2::msg::builtin_interfaces::Time;
use sarp_ros2::msg::geometry_msgs::*;
use sarp_ros2::msg::std_msgs::Header;
use sarp_ros2::msg::vision_msgs::*;
use sarp_wire::{TaskEvent, TaskSpec};
use sarp_world::{DataDir, EntityKind, SearchMap, World};
use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::Duration;

fn header() -> Header {
    Header {
        stamp: Time::default(),
        frame_id: "map".into(),
    }
}

fn ros(p: &Point3<f64>) -> Point {
    Point::from_sarp(p.coords.into())
}

#[test]
fn boxes_at_the_true_positions_give_the_simulators_relations() {
    let dir = DataDir::resolve(Some(sarp_testkit::data_dir())).expect("the data directory");
    let world = Arc::new(World::load(&dir).expect("the world loads"));
    let bridge_world = BridgeWorld::of(world.clone());
    for plan in ["FloorPlan1", "FloorPlan201", "FloorPlan301", "FloorPlan401"] {
        let trial = world.trials(plan).next().expect("a trial");
        let scene = world.scene_of(trial).expect("its scene");
        let map = world.waypoints(plan).expect("waypoints");
        let words = Vocabulary {
            labels: &bridge_world.labels,
            receptacles: &bridge_world.receptacles,
        };
        let motion = sarp_sim::Motion::of(&bridge_world.model.params(map, (1, 1), 0));
        let mut core = BridgeCore::new(
            "r1",
            "/r1",
            plan,
            BridgeSettings::default(),
            map,
            words,
            motion,
        );
        let at = |s: f64| -> Now { Duration::from_secs_f64(s) };
        let start = map.position(0);
        core.on_pose(
            at(0.0),
            &PoseWithCovarianceStamped {
                header: header(),
                pose: PoseWithCovariance {
                    pose: Pose {
                        position: ros(&start),
                        orientation: Quaternion::default(),
                    },
                    covariance: [0.0; 36],
                },
            },
        );
        let spec = TaskSpec {
            task_id: "t".into(),
            scene: plan.into(),
            target: "Mug".into(),
            robots: vec!["r1".into()],
            start_waypoints: vec![0],
            seed: 1,
        };
        core.on_task_event(at(0.0), "k", &TaskEvent::Assigned(spec));
        let detections = scene
            .entities
            .iter()
            .map(|e| {
                Detection3D::single(
                    header(),
                    &e.label,
                    1.0,
                    ros(&e.position),
                    0.0,
                    e.key.clone(),
                )
            })
            .collect();
        let refused = core.on_detections(
            at(0.1),
            &Detection3DArray {
                header: header(),
                detections,
            },
        );
        assert!(refused.is_empty(), "{plan}: {refused:?}");
        let out = core.on_timer(at(1.0));
        let Some(Output::Perception(p)) = out.first() else {
            panic!("{plan}: no look: {out:?}")
        };
        assert_eq!(p.objects.len(), scene.entities.len(), "{plan}");
        // An entity by its label and its position to the millimetre.
        let key = |label: &str, at: &Point3<f64>| {
            let mm = |v: f64| (v * 1000.0).round() as i64;
            format!("{label}@{},{},{}", mm(at.x), mm(at.y), mm(at.z))
        };
        let truth: BTreeSet<(String, String, String)> = scene
            .relations
            .iter()
            .map(|r| {
                let (s, o) = (&scene.entities[r.subject], &scene.entities[r.object]);
                (
                    key(&s.label, &s.position),
                    r.predicate.as_str().to_owned(),
                    key(&o.label, &o.position),
                )
            })
            .collect();
        let (t, q) = (p.pose.position, p.pose.orientation_xyzw);
        let pose = nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(t[0], t[1], t[2]),
            nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q[3], q[0], q[1], q[2],
            )),
        );
        let world_of = |i: i64| {
            let o = &p.objects[i as usize];
            let c = pose * Point3::from(o.centroid_camera);
            key(&o.label, &c)
        };
        let bridge: BTreeSet<(String, String, String)> = p
            .relations
            .iter()
            .map(|r| (world_of(r.subject), r.predicate.clone(), world_of(r.object)))
            .collect();
        let receptacle_kinds = scene
            .entities
            .iter()
            .filter(|e| e.kind == EntityKind::Receptacle)
            .count();
        assert!(!truth.is_empty() && receptacle_kinds > 0, "{plan}");
        assert_eq!(bridge, truth, "{plan}");
    }
}
