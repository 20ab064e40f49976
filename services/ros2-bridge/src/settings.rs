//! What the bridge is told (a JSON5 file, `--settings F`): how near is arrived, how long a goal
//! may take, how long it looks after arriving, the score a detection of the target needs, when
//! a silent robot is gone, where its pose comes from, its frames, the detector's class ids, and
//! where the site's frame is in the robot's map frame. Every field has a default; an unknown
//! field is an error.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Where the robot's pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// `/<ns>/amcl_pose` (PoseWithCovarianceStamped in the map frame): Nav2's localisation.
    AmclPose,
    /// The transforms on `tf_topic`: `map -> odom` (the localisation's) composed with
    /// `odom -> base_link` (odometry's), or `map -> base_link` directly.
    Tf,
}

/// The bridge's settings for its robots.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BridgeSettings {
    /// The robot has arrived when its pose is this near the goal (metres, on the floor).
    pub arrive_m: f64,
    /// A robot that has not arrived this long after its goal is stuck: reported lost, and the
    /// task goes on without it.
    pub goal_timeout_s: f64,
    /// After arriving, the detections of this long are the robot's look (the last array in it).
    pub dwell_s: f64,
    /// A box of the target's type counts as a detection with at least this score.
    pub detect_score: f64,
    /// No pose for this long: the robot is gone (its sarp liveliness token goes).
    pub robot_lost_s: f64,
    /// Where the robot's pose comes from: `amcl_pose` or `tf`.
    pub pose_source: PoseSource,
    /// The transforms' topic when `pose_source` is `tf`: `/tf` (one for all robots, their
    /// frames prefixed `robot1/odom`) or, relative, `tf` (`/robot1/tf`, a namespaced robot's).
    pub tf_topic: String,
    /// The robot's map frame (goals are sent in it, poses and detections read in it).
    pub map_frame: String,
    /// The robot's odometry frame (relative to its namespace, as `base_frame`).
    pub odom_frame: String,
    /// The robot's body frame, relative to its namespace (`base_link` is `robot1/base_link`):
    /// detections in it are placed with the robot's pose.
    pub base_frame: String,
    /// The detector's class ids to AI2-THOR types (`"cup": "Mug"`); ids not listed must be
    /// types already. Unknown ones are counted and dropped.
    pub classes: BTreeMap<String, String>,
    /// Where the site's frame is in the robot's map frame: `[x, y, yaw]` (identity by default).
    pub site_in_map: [f64; 3],
    /// ROS 2 domain id.
    pub domain: u32,
}

impl Default for BridgeSettings {
    fn default() -> Self {
        Self {
            arrive_m: 0.25,
            goal_timeout_s: 120.0,
            dwell_s: 0.5,
            detect_score: 0.5,
            robot_lost_s: 5.0,
            pose_source: PoseSource::AmclPose,
            tf_topic: "/tf".into(),
            map_frame: "map".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            classes: BTreeMap::new(),
            site_in_map: [0.0, 0.0, 0.0],
            domain: 0,
        }
    }
}

/// Why settings are refused.
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: {field} is {value}: {why}")]
    Invalid {
        path: String,
        field: &'static str,
        value: f64,
        why: &'static str,
    },
}

impl BridgeSettings {
    /// Reads and checks a settings file.
    pub fn load(path: &Path) -> Result<Self, SettingsError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| SettingsError::Read {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text, &p)
    }

    /// Parses and checks settings text; `path` names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Self, SettingsError> {
        let s: BridgeSettings = json5::from_str(text).map_err(|e| SettingsError::Parse {
            path: path.into(),
            message: e.to_string(),
        })?;
        s.check(path)?;
        Ok(s)
    }

    fn check(&self, path: &str) -> Result<(), SettingsError> {
        for (field, value) in [
            ("arrive_m", self.arrive_m),
            ("goal_timeout_s", self.goal_timeout_s),
            ("dwell_s", self.dwell_s),
            ("robot_lost_s", self.robot_lost_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(SettingsError::Invalid {
                    path: path.into(),
                    field,
                    value,
                    why: "expected a positive number",
                });
            }
        }
        if !(0.0..=1.0).contains(&self.detect_score) {
            return Err(SettingsError::Invalid {
                path: path.into(),
                field: "detect_score",
                value: self.detect_score,
                why: "expected a score in [0, 1]",
            });
        }
        for (k, v) in self.site_in_map.iter().enumerate() {
            if !v.is_finite() {
                return Err(SettingsError::Invalid {
                    path: path.into(),
                    field: ["site_in_map[0]", "site_in_map[1]", "site_in_map[2]"][k],
                    value: *v,
                    why: "expected a finite number",
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_fill_what_a_file_leaves_out_and_mistakes_are_named() {
        let s =
            BridgeSettings::parse("{ arrive_m: 0.4, classes: { cup: 'Mug' } }", "b.json5").unwrap();
        assert_eq!(s.arrive_m, 0.4);
        assert_eq!(s.classes["cup"], "Mug");
        assert_eq!(s.dwell_s, BridgeSettings::default().dwell_s);
        let e = BridgeSettings::parse("{ arive_m: 0.4 }", "b.json5").unwrap_err();
        assert!(e.to_string().contains("arive_m"), "{e}");
        let e = BridgeSettings::parse("{ dwell_s: -1 }", "b.json5").unwrap_err();
        assert!(e.to_string().contains("dwell_s is -1"), "{e}");
        let e = BridgeSettings::parse("{ detect_score: 2 }", "b.json5").unwrap_err();
        assert!(e.to_string().contains("detect_score"), "{e}");
        let s = BridgeSettings::parse("{ pose_source: 'tf', tf_topic: 'tf' }", "b.json5").unwrap();
        assert_eq!((s.pose_source, s.tf_topic.as_str()), (PoseSource::Tf, "tf"));
        let e = BridgeSettings::parse("{ pose_source: 'odom' }", "b.json5").unwrap_err();
        assert!(e.to_string().contains("odom"), "{e}");
    }
}
