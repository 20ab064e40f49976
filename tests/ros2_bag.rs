//! `sarp mcap ros2` end to end: a committed recording converted by the command line into a
//! rosbag2 MCAP, read back by the independent `rosbags` reader (`tests/scripts/read_ros2_bag.py`)
//! from the bag's own embedded schemas: every message decodes, every topic has its ROS 2 type,
//! the counts are the converter's, goal poses lie on the task's waypoints in the `map` frame
//! (the site coordinates of the floor plan), `/tf` names each robot's frame; a file that is not
//! MCAP is refused and leaves no output.

use sarp_tests::{bin, data_dir, python_with, repo_root, skip_outside_ci};
use sarp_world::{DataDir, Site, World};
use std::process::Command;

fn convert(input: &std::path::Path, output: &std::path::Path) -> std::process::Output {
    Command::new(bin("sarp", "sarp"))
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", data_dir())
        .args(["mcap", "ros2"])
        .arg(input)
        .arg(output)
        .arg("--json")
        .output()
        .expect("sarp runs")
}

#[test]
fn a_recordings_bag_reads_with_rosbags() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag.mcap");
    let out = convert(&repo_root().join("recordings/search-2robots.mcap"), &bag);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("a JSON report");
    let Some(py) = python_with(&["rosbags"]) else {
        skip_outside_ci("no Python with rosbags");
        return;
    };
    let read = Command::new(py)
        .arg(repo_root().join("tests/scripts/read_ros2_bag.py"))
        .arg(&bag)
        .output()
        .expect("python runs");
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let bag: serde_json::Value = serde_json::from_slice(&read.stdout).expect("JSON");
    let types = [
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/sarp/scene_graph", "visualization_msgs/msg/MarkerArray"),
        ("/sarp/belief", "visualization_msgs/msg/MarkerArray"),
        ("/sarp/waypoints", "visualization_msgs/msg/MarkerArray"),
        ("/sarp/events", "std_msgs/msg/String"),
        ("/r1/goal_pose", "geometry_msgs/msg/PoseStamped"),
        ("/r2/goal_pose", "geometry_msgs/msg/PoseStamped"),
    ];
    let topics = bag["topics"].as_object().expect("topics");
    assert_eq!(topics.len(), types.len(), "{topics:?}");
    for (topic, ty) in types {
        assert_eq!(topics[topic]["type"], ty, "{topic}");
        assert_eq!(topics[topic]["count"], report["output"][topic], "{topic}");
    }
    assert_eq!(
        bag["tf_children"],
        serde_json::json!(["r1/base_link", "r2/base_link"])
    );
    // Goals lie on the task's waypoints, in the site coordinates of its floor plan.
    let assigned = &bag["events"][0]["Assigned"];
    let scene = assigned["scene"]
        .as_str()
        .expect("the first event assigns the task");
    let world = World::load(&DataDir::resolve(Some(data_dir())).unwrap()).unwrap();
    let site = Site::from_scene(&world, scene).unwrap();
    let goals = bag["goals"].as_array().expect("goals");
    assert!(!goals.is_empty());
    for g in goals {
        let (x, y) = (g[1].as_f64().unwrap(), g[2].as_f64().unwrap());
        assert!(
            site.waypoints
                .iter()
                .any(|w| (w.x - x).abs() < 1e-9 && (w.y - y).abs() < 1e-9),
            "goal {g} is not a waypoint of {scene}"
        );
    }
}

#[test]
fn a_file_that_is_not_mcap_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("not.mcap");
    std::fs::write(&input, b"hello").unwrap();
    let output = dir.path().join("out.mcap");
    let out = convert(&input, &output);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not.mcap") && err.contains("not an MCAP file"),
        "{err}"
    );
    assert!(!output.exists(), "a failed conversion leaves no output");
}

/// The recorder's live ROS 2 topics (`RecordingWriter::with_ros2`, what `recorder --ros2`
/// runs) are the offline bag's, message for message, beside the raw channels; and rosbags
/// decodes every message of that mixed file's ROS 2 channels from their embedded schemas
/// (read with the `mcap` package: the file's profile is sarp's, which rosbags' bag reader
/// does not open).
#[test]
fn live_ros2_topics_are_the_offline_bags() {
    let dir = tempfile::tempdir().unwrap();
    let input_path = repo_root().join("recordings/search-2robots.mcap");
    let input_bytes = std::fs::read(&input_path).unwrap();
    let input = sarp_mcap::Recording::from_bytes(&input_bytes).unwrap();
    let world =
        std::sync::Arc::new(World::load(&DataDir::resolve(Some(data_dir())).unwrap()).unwrap());
    let live_path = dir.path().join("live.mcap");
    let file = std::fs::File::create(&live_path).unwrap();
    let mut writer = sarp_mcap::RecordingWriter::new(std::io::BufWriter::new(file))
        .unwrap()
        .with_ros2(sarp_mcap::ros2::Ros2Converter::new(Some(
            recorder::foxglove::map_source(world.clone()),
        )));
    for m in input.messages.iter().filter(|m| !m.is_liveliness()) {
        let encoding = m.zenoh_encoding.clone().unwrap_or_default();
        writer
            .write_parts(&m.topic, &encoding, &m.data, m.log_time_ns)
            .unwrap();
    }
    assert!(writer.ros2_written() > 0);
    writer.finish().unwrap();

    let (bag, _) = sarp_mcap::ros2::to_bag(
        &input_bytes,
        std::io::Cursor::new(Vec::new()),
        Some(recorder::foxglove::map_source(world)),
    )
    .unwrap();
    let ros2_of = |bytes: &[u8]| {
        let rec = sarp_mcap::Recording::from_bytes(bytes).unwrap();
        let mut by: std::collections::BTreeMap<String, Vec<Vec<u8>>> = Default::default();
        for m in rec.messages.iter().filter(|m| m.message_encoding == "cdr") {
            by.entry(m.topic.clone()).or_default().push(m.data.clone());
        }
        by
    };
    let live = ros2_of(&std::fs::read(&live_path).unwrap());
    assert_eq!(live, ros2_of(&bag.into_inner()));
    assert!(live.contains_key("/sarp/scene_graph") && live.contains_key("/tf"));

    let Some(py) = python_with(&["rosbags"]) else {
        skip_outside_ci("no Python with rosbags");
        return;
    };
    let read = Command::new(py)
        .arg(repo_root().join("tests/scripts/read_ros2_bag.py"))
        .arg(&live_path)
        .arg("--mixed")
        .output()
        .expect("python runs");
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let read: serde_json::Value = serde_json::from_slice(&read.stdout).expect("JSON");
    for (topic, msgs) in &live {
        assert_eq!(read["topics"][topic]["count"], msgs.len(), "{topic}");
    }
}
