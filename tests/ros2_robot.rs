//! Two ROS 2 robots played by an independent peer (raw `eclipse-zenoh` and `rosbags`, no sarp
//! code: `tests/scripts/ros2_robot.py`) are sent on a search by the base station through
//! `ros2-bridge`, and the search ends with a report at the target's waypoint. The peer takes
//! every goal on its `goal_pose` key with a valid attachment and decodes it to a waypoint's
//! pose, publishes its pose and the boxes visible from where it stands (class ids through the
//! bridge's class table, one unknown class the bridge drops and counts), and its liveliness
//! query lists the bridge's node and entities with the types and hashes rosbags computes. The
//! robots' poses come on `amcl_pose`, or (a second search) as their transforms on `/<ns>/tf`.

use nalgebra::{Isometry3, Point3};
use ros2_bridge::PoseSource;
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::Bus;
use sarp_ros2::frame;
use sarp_system::{drive_task, plan_task, run_base_station};
use sarp_tests::{python_with, repo_root, skip_outside_ci, unique_fleet};
use sarp_wire::{Detection, LocalSceneGraph};
use sarp_world::{SearchMap, TaskScene};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(30);
const SCENE: &str = "FloorPlan1";
const SEED: u64 = 1;

fn ros(p: &Point3<f64>) -> [f64; 3] {
    frame::point_to_ros([p.x, p.y, p.z])
}

/// What the peer's robots see: per waypoint, every entity of the task's scene whose position
/// lies in that waypoint's region (the rule the bridge decides a detection by), labelled with
/// the class id the table maps back; plus a box of a class the table does not know.
fn world_file(
    map: &impl SearchMap,
    scene: &sarp_world::Scene,
    starts: &[(String, usize)],
) -> Value {
    let in_region = |label: &str, at: Point3<f64>, i: usize| {
        let g = LocalSceneGraph {
            robot_id: String::new(),
            seq: 0,
            stamp_ns: 0,
            pose: Isometry3::identity(),
            detections: vec![Detection {
                label: label.into(),
                score: 1.0,
                bbox_xyxy: [0.0; 4],
                centroid_camera: at,
            }],
            relations: Vec::new(),
        };
        map.detected_at(&g, label, i)
    };
    let visible: Vec<Value> = (0..map.len())
        .map(|i| {
            let mut boxes: Vec<Value> = scene
                .entities
                .iter()
                .filter(|e| in_region(&e.label, e.position, i))
                .map(|e| {
                    let [x, y, z] = ros(&e.position);
                    json!({ "class_id": e.label.to_lowercase(), "x": x, "y": y, "z": z })
                })
                .collect();
            let [x, y, z] = ros(&map.position(i));
            boxes.push(json!({ "class_id": "tripod", "x": x, "y": y, "z": z + 0.5 }));
            Value::from(boxes)
        })
        .collect();
    json!({
        "domain": 0,
        "robots": starts
            .iter()
            .map(|(r, w)| json!({ "ns": format!("/{r}"), "start": ros(&map.position(*w)) }))
            .collect::<Vec<_>>(),
        "waypoints": (0..map.len()).map(|i| ros(&map.position(i))).collect::<Vec<_>>(),
        "visible": visible,
    })
}

#[tokio::test(flavor = "multi_thread")]
async fn a_python_ros2_fleet_searches_to_a_report_through_the_bridge() {
    search_with(PoseSource::AmclPose).await;
}

/// The same with the robots' poses from their transforms (`map -> r1/odom -> r1/base_link` on
/// `/r1/tf`) instead of `amcl_pose`.
#[tokio::test(flavor = "multi_thread")]
async fn a_python_ros2_fleet_with_poses_on_tf_searches_to_a_report() {
    search_with(PoseSource::Tf).await;
}

async fn search_with(pose_source: PoseSource) {
    let Some(py) = python_with(&["zenoh", "rosbags", "numpy"]) else {
        skip_outside_ci("no Python with eclipse-zenoh and rosbags");
        return;
    };
    sarp_tests::log_service_warnings();
    let setup = sarp_tests::system_setup();
    let net = sarp_tests::loopback_router(&unique_fleet("ros2-robot")).await;
    let planned = plan_task(&setup, SCENE, None, 2, SEED).expect("the task plans");
    let task_scene = TaskScene::resolve(&setup.world, SCENE).expect("the scene");
    let scenes = sarp_sim::scenes_seen(&setup.world, &task_scene, &planned.placements)
        .expect("the task's scene");
    let map = setup.world.waypoints(SCENE).expect("waypoints");
    let starts: Vec<(String, usize)> = planned
        .spec
        .robots
        .iter()
        .cloned()
        .zip(planned.spec.start_waypoints.iter().map(|&w| w as usize))
        .collect();
    let dir = tempfile::tempdir().expect("a temporary directory");
    let world_path = dir.path().join("world.json");
    std::fs::write(
        &world_path,
        world_file(map, &scenes[0], &starts).to_string(),
    )
    .expect("the world file");

    let (stop_all, stop) = Shutdown::new();
    let base = tokio::spawn({
        let (client, setup, stop) = (net.client.clone(), setup.clone(), stop.clone());
        async move { run_base_station(&client, setup, Default::default(), stop).await }
    });
    let bridge_world = Arc::new(ros2_bridge::BridgeWorld::of(setup.world.clone()));
    let settings = ros2_bridge::BridgeSettings {
        classes: scenes[0]
            .entities
            .iter()
            .map(|e| (e.label.to_lowercase(), e.label.clone()))
            .collect(),
        pose_source,
        tf_topic: "tf".into(),
        ..Default::default()
    };
    let mut bridges = Vec::new();
    for (r, _) in &starts {
        let bus = Bus::open(&net.client, &format!("ros2-bridge.{r}"))
            .await
            .expect("a session");
        let ctx = ServiceContext::for_robot(bus, "ros2-bridge", r, stop.clone());
        let counters = ctx.counters.clone();
        let binding = ros2_bridge::RobotBinding {
            id: r.clone(),
            namespace: format!("/{r}"),
        };
        let (world, settings) = (bridge_world.clone(), settings.clone());
        let handle =
            tokio::spawn(
                async move { ros2_bridge::run(ctx, &world, SCENE, binding, settings).await },
            );
        bridges.push((r.clone(), counters, handle));
    }
    let hub = Bus::open(&net.client, "tester.0").await.expect("a session");
    let keys = hub.keys().clone();
    // The bridges subscribe before their node's entity tokens, which the peer's goals need.
    sarp_tests::wait_for_tokens(&hub, "@ros2_lv/0/*/*/*/MS/%/*/sarp_bridge/**", 4, WAIT).await;

    let pose_arg = match pose_source {
        PoseSource::AmclPose => "amcl_pose",
        PoseSource::Tf => "tf",
    };
    let mut peer = Command::new(py)
        .arg(repo_root().join("tests/scripts/ros2_robot.py"))
        .args(["--connect", &net.endpoint, "--world"])
        .arg(&world_path)
        .args(["--pose", pose_arg])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python runs");
    let mut up: Vec<String> = ["perception-relay", "graph-fusion", "inference", "policy"]
        .iter()
        .map(|s| keys.service_alive(s, "0"))
        .collect();
    // A bridge declares its robot's sarp token once the robot's pose has come.
    up.extend(starts.iter().map(|(r, _)| keys.robot_alive(r)));
    hub.wait_alive(&up, WAIT)
        .await
        .expect("the base station comes up and the peer's poses reach the bridges");
    let run = tokio::time::timeout(
        Duration::from_secs(100),
        drive_task(
            &hub,
            &planned.spec,
            Duration::from_secs(90),
            |_| {},
            || None,
        ),
    )
    .await
    .expect("the search ends in time")
    .expect("the search runs");
    drop(peer.stdin.take());
    let out = tokio::task::spawn_blocking(move || peer.wait_with_output())
        .await
        .expect("the peer is waited for")
        .expect("the peer's output");
    assert!(
        out.status.success(),
        "the peer failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("the peer's JSON");

    // The search ended with a report at the target.
    let reported = run.outcome.reported_location.expect("a report");
    assert!(
        planned.truth.contains(&reported),
        "reported {reported}, the target is at {:?}",
        planned.truth
    );
    assert!(run.lost.is_empty(), "robots lost: {:?}", run.lost);

    // Every goal arrived with a valid attachment and decoded to a waypoint's pose in `map`.
    let mut goal_waypoints: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    for (r, _) in &starts {
        let goals = report["robots"][r]["goals"].as_array().expect("goals");
        assert!(!goals.is_empty(), "{r} got no goal");
        let gid = &goals[0]["gid"];
        for (k, g) in goals.iter().enumerate() {
            assert_eq!(g["frame_id"], "map", "{g}");
            assert_eq!(g["attachment_len"], 33, "{g}");
            assert_eq!(g["seq"], k as u64 + 1, "{r}: sequence numbers from 1: {g}");
            assert_eq!(&g["gid"], gid, "{r}: one publisher GID: {g}");
            assert_eq!(gid.as_str().map(str::len), Some(32), "{g}");
            assert!(g["distance"].as_f64().unwrap() < 1e-9, "{g}");
            let q: f64 = ["qx", "qy", "qz", "qw"]
                .iter()
                .map(|c| g[c].as_f64().unwrap().powi(2))
                .sum();
            assert!((q - 1.0).abs() < 1e-9, "{g}");
        }
        let mut waypoints: Vec<u64> = goals
            .iter()
            .map(|g| g["waypoint"].as_u64().unwrap())
            .collect();
        waypoints.dedup();
        goal_waypoints.insert(r.clone(), waypoints);
    }
    eprintln!(
        "{} rounds, reported {reported} (target at {:?}); goals {goal_waypoints:?}",
        run.outcome.steps, planned.truth
    );
    // A robot's goals are the waypoints the policy sent it to, in order.
    for (r, start) in &starts {
        let mut sent = vec![*start as u64];
        let mut last = *start as u64;
        for row in run.rows.iter().filter(|row| &row.robot == r).skip(1) {
            if u64::from(row.at) != last {
                last = u64::from(row.at);
                sent.push(last);
            }
        }
        let got = &goal_waypoints[r];
        assert!(
            got.starts_with(&sent),
            "{r}: goals {got:?}, the policy's waypoints {sent:?}"
        );
    }

    // The peer's view of the ROS 2 graph: the bridge's node and its entities, with their types
    // and the hashes rosbags computes.
    let tokens: Vec<&str> = report["tokens"]
        .as_array()
        .expect("tokens")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let hash = |t: &str| report["hashes"][t].as_str().expect("a hash").to_owned();
    for (r, _) in &starts {
        let has = |kind: &str, topic: &str, dds: &str, ty: &str| {
            let tail = format!(
                "/{kind}/%/%{r}/sarp_bridge/%{r}%{topic}/{dds}/{}/",
                hash(ty)
            );
            assert!(
                tokens.iter().any(|t| t.contains(&tail)),
                "no {tail} among {tokens:#?}"
            );
        };
        assert!(
            tokens
                .iter()
                .any(|t| t.contains("/NN/") && t.ends_with(&format!("/%{r}/sarp_bridge"))),
            "no node token of {r}'s bridge among {tokens:#?}"
        );
        has(
            "MP",
            "goal_pose",
            "geometry_msgs::msg::dds_::PoseStamped_",
            "geometry_msgs/msg/PoseStamped",
        );
        match pose_source {
            PoseSource::AmclPose => has(
                "MS",
                "amcl_pose",
                "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
            ),
            PoseSource::Tf => has(
                "MS",
                "tf",
                "tf2_msgs::msg::dds_::TFMessage_",
                "tf2_msgs/msg/TFMessage",
            ),
        }
        has(
            "MS",
            "detections",
            "vision_msgs::msg::dds_::Detection3DArray_",
            "vision_msgs/msg/Detection3DArray",
        );
    }

    // What the bridges refused: only the unknown class, once per box of it in a look's
    // window; nothing the peer sent failed to decode.
    for (r, counters, _) in &bridges {
        let status = counters.status("ros2-bridge", r, 0.0);
        let count = |name: &str| sarp_tests::hostile::extra(&status, name);
        assert!(
            count("rejected.ros2_unknown_class") >= 1.0,
            "{r}: {status:?}"
        );
        for reason in ["ros2_no_attachment", "ros2_bad_attachment", "ros2_bad_cdr"] {
            assert_eq!(count(reason), 0.0, "{r}: {reason}: {status:?}");
        }
        assert!(status.published > 0, "{r}: {status:?}");
    }

    stop_all.trigger();
    for (r, _, handle) in bridges {
        let ended = tokio::time::timeout(WAIT, handle)
            .await
            .expect("the bridge stops in time")
            .expect("no panic");
        assert!(ended.is_ok(), "{r}: {ended:?}");
    }
    let ended = tokio::time::timeout(WAIT, base)
        .await
        .expect("the base station stops in time")
        .expect("no panic");
    assert!(ended.is_ok(), "{ended:?}");
    hub.close().await;
    net.router.close().await;
}
