//! sarp's world frame and ROS's `map` frame, related in this one place. sarp keeps AI2-THOR's
//! frame (x and z on the floor, y up); ROS's (REP 103) has x and y on the floor, z up. A point
//! (x, y, z) of sarp is (x, z, y) in ROS: the floor coordinates keep their values, so a site's
//! `x`, `y` are sarp's `x`, `z`. Swapping two axes is a reflection, so a rotation `q` of sarp is
//! `(-qx, -qz, -qy, qw)` in ROS (a turn to the left about sarp's up is a turn to the right
//! about ROS's).

/// A sarp point in ROS's frame.
pub fn point_to_ros(p: [f64; 3]) -> [f64; 3] {
    [p[0], p[2], p[1]]
}

/// A ROS point in sarp's frame (the same swap).
pub fn point_from_ros(p: [f64; 3]) -> [f64; 3] {
    [p[0], p[2], p[1]]
}

/// A sarp rotation (quaternion x, y, z, w) in ROS's frame.
pub fn quaternion_to_ros(q: [f64; 4]) -> [f64; 4] {
    [-q[0], -q[2], -q[1], q[3]]
}

/// A ROS rotation in sarp's frame (the same map: it is its own inverse).
pub fn quaternion_from_ros(q: [f64; 4]) -> [f64; 4] {
    [-q[0], -q[2], -q[1], q[3]]
}

/// The ROS quaternion of a heading `yaw` (radians, counter-clockwise about z).
pub fn yaw_to_ros_quaternion(yaw: f64) -> [f64; 4] {
    [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotates `v` by unit quaternion `q` (x, y, z, w).
    fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
        let m = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        [0, 1, 2].map(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
    }

    #[test]
    fn rotating_then_mapping_is_mapping_then_rotating() {
        let n = (0.3f64 * 0.3 + 0.5 * 0.5 + 0.1 * 0.1 + 0.8 * 0.8).sqrt();
        let q = [0.3 / n, -0.5 / n, 0.1 / n, 0.8 / n];
        for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, -0.7, 1.5]] {
            let a = point_to_ros(rotate(q, v));
            let b = rotate(quaternion_to_ros(q), point_to_ros(v));
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-12, "{a:?} vs {b:?}");
            }
        }
        assert_eq!(
            point_from_ros(point_to_ros([1.0, 2.0, 3.0])),
            [1.0, 2.0, 3.0]
        );
        assert_eq!(quaternion_from_ros(quaternion_to_ros(q)), q);
    }

    #[test]
    fn a_yaw_turns_x_toward_y() {
        let v = rotate(
            yaw_to_ros_quaternion(std::f64::consts::FRAC_PI_2),
            [1.0, 0.0, 0.0],
        );
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12);
    }
}
