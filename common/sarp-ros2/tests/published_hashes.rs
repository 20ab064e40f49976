//! The RIHS01 hashes sarp-ros2 computes equal the published ones: the `type_hashes` that the
//! message packages' PyPI wheels ship in `share/<pkg>/msg/<Type>.json` (ros-std-msgs,
//! ros-geometry-msgs, ros-visualization-msgs 5.5.1, ros-builtin-interfaces 2.3.0: ROS 2 Kilted;
//! Jazzy's are the same). tf2_msgs and vision_msgs have no wheel: `tests/ros2_cdr.rs` checks
//! them, with every other type, against rosbags.

use sarp_ros2::msg::*;
use sarp_ros2::TypeDescription;

const PUBLISHED: [(&TypeDescription, &str); 12] = [
    (
        &std_msgs::STRING,
        "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    ),
    (
        &std_msgs::HEADER,
        "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    ),
    (
        &builtin_interfaces::TIME,
        "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    ),
    (
        &geometry_msgs::POINT,
        "6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
    ),
    (
        &geometry_msgs::QUATERNION,
        "8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684",
    ),
    (
        &geometry_msgs::POSE,
        "d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa",
    ),
    (
        &geometry_msgs::POSE_STAMPED,
        "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    ),
    (
        &geometry_msgs::POSE_WITH_COVARIANCE_STAMPED,
        "26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e",
    ),
    (
        &geometry_msgs::TRANSFORM_STAMPED,
        "0a241f87d04668d94099cbb5ba11691d5ad32c2f29682e4eb5653424bd275206",
    ),
    (
        &visualization_msgs::MARKER,
        "45b13ccf791f225962bf74e746f9644518855d783a6f42ba0cc14fde2b4f3ce0",
    ),
    (
        &visualization_msgs::MARKER_ARRAY,
        "86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
    ),
    (
        &std_msgs::COLOR_RGBA,
        "77a7a5b9ae477306097665106e0413ba74440245b1f3d0c6d6405fe5c7813fe8",
    ),
];

#[test]
fn computed_hashes_equal_the_published_ones() {
    for (d, hex) in PUBLISHED {
        assert_eq!(d.rihs01(), format!("RIHS01_{hex}"), "{}", d.name);
    }
}
