//! sarp-ros2 against an independent implementation, `rosbags` (PyPI): for every message type,
//! rosbags' CDR bytes of random values (`tests/scripts/ros2_cdr.py`, seeded) equal sarp's
//! encoding of the same values and decode back to them; rosbags' RIHS01 hash and rosbag2 schema
//! text equal those sarp computes from its own type descriptions. `vision_msgs`, which rosbags
//! lacks, comes from the package's own .msg files (tests/scripts/ros2_msgs).

use sarp_ros2::msg::*;
use sarp_ros2::{decode, encode, Message};
use sarp_tests::{python_with, repo_root, skip_outside_ci};
use std::collections::BTreeSet;
use std::process::Command;

fn check<M: Message + PartialEq + std::fmt::Debug>(value: &serde_json::Value, cdr: &[u8]) {
    let name = M::description().name;
    let m: M = serde_json::from_value(value.clone()).unwrap_or_else(|e| {
        panic!("{name}: rosbags' value {value} does not fit sarp's struct: {e}")
    });
    assert_eq!(
        encode(&m),
        cdr,
        "{name}: sarp's bytes differ from rosbags' for {value}"
    );
    let back: M = decode(cdr).unwrap_or_else(|e| panic!("{name}: rosbags' bytes: {e}"));
    assert_eq!(back, m, "{name}: decoding rosbags' bytes");
}

macro_rules! dispatch {
    ($name:expr, $value:expr, $cdr:expr, [$($t:ty),* $(,)?]) => {
        match $name {
            $(n if n == <$t as Message>::description().name => check::<$t>($value, $cdr),)*
            other => panic!("rosbags sent a type sarp-ros2 does not dispatch: {other}"),
        }
    };
}

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

#[test]
fn every_message_type_matches_rosbags_bytes_hashes_and_schemas() {
    let Some(py) = python_with(&["rosbags", "numpy"]) else {
        skip_outside_ci("no Python with rosbags");
        return;
    };
    let out = Command::new(py)
        .arg(repo_root().join("tests/scripts/ros2_cdr.py"))
        .args(["--cases", "40", "--seed", "2022"])
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "ros2_cdr.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours: Vec<_> = all();
    let mut hashed = BTreeSet::new();
    let mut cases = 0;
    for line in String::from_utf8(out.stdout).expect("utf-8").lines() {
        let j: serde_json::Value = serde_json::from_str(line).expect("a JSON line");
        let name = j["type"].as_str().expect("type");
        if let Some(hash) = j["hash"].as_str() {
            let d = ours
                .iter()
                .find(|d| d.name == name)
                .unwrap_or_else(|| panic!("sarp-ros2 has no description of {name}"));
            assert_eq!(d.rihs01(), hash, "{name}: RIHS01");
            assert_eq!(
                d.ros2msg_schema(),
                j["msgdef"].as_str().expect("msgdef"),
                "{name}: ros2msg schema"
            );
            hashed.insert(name.to_string());
            continue;
        }
        let cdr = hex(j["cdr"].as_str().expect("cdr"));
        use builtin_interfaces::*;
        use geometry_msgs::*;
        use sensor_msgs::*;
        use tf2_msgs::*;
        use vision_msgs::*;
        use visualization_msgs::*;
        dispatch!(
            name,
            &j["value"],
            &cdr,
            [
                Time,
                Duration,
                std_msgs::Header,
                std_msgs::String,
                std_msgs::ColorRGBA,
                Point,
                Vector3,
                Quaternion,
                Pose,
                PoseStamped,
                PoseWithCovariance,
                PoseWithCovarianceStamped,
                Transform,
                TransformStamped,
                TFMessage,
                ObjectHypothesis,
                ObjectHypothesisWithPose,
                BoundingBox3D,
                Detection3D,
                Detection3DArray,
                CompressedImage,
                UVCoordinate,
                MeshFile,
                Marker,
                MarkerArray,
            ]
        );
        cases += 1;
    }
    let all_names: BTreeSet<String> = ours.iter().map(|d| d.name.to_string()).collect();
    assert_eq!(
        hashed, all_names,
        "rosbags checked every type sarp-ros2 has"
    );
    assert_eq!(cases, 40 * all_names.len());
}
