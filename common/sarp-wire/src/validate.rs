//! What a receiver refuses, and why: the one classification of hostile or broken input that
//! every service counts the same way (`rejected.<reason>` in its [`Status`] extras; the table
//! of reasons is in `docs/design.md` §10).
//!
//! The decoder ([`crate::codec`]) refuses bytes that are not a message; [`Validate`] refuses
//! messages that decode but cannot be true: non-finite numbers, sizes no real sender produces,
//! ids longer than any key allows, a body that names another robot (or service) than the key
//! it came on. Both are pure functions of the message and its key, so every service, the
//! recorder's tools and the tests agree on them. What depends on a service's state (a robot
//! that is not in the task, a sequence number at or below the last accepted one) is decided
//! by the service, with the same [`Reason`]s.

use crate::codec::{DecodeError, DecodeErrorKind};
use crate::messages::*;
use crate::perception::QUATERNION_NORM_TOLERANCE;
use crate::Envelope;
use nalgebra::{Isometry3, Point3};

/// Longest id (robot, task, sender, service, label, predicate, scene) a message may carry, in
/// bytes. Key chunks and labels are short; a megabyte "robot id" is an attack on every table
/// keyed by it.
pub const MAX_ID_BYTES: usize = 256;
/// Longest free text (a task outcome's reason), in bytes.
pub const MAX_TEXT_BYTES: usize = 4096;
/// Most search locations a map may have: the length limit of a command's belief, a request's
/// waypoints and a reply's `lambda`. The largest building here has a few hundred.
pub const MAX_LOCATIONS: usize = 10_000;
/// Most robots in one task.
pub const MAX_TASK_ROBOTS: usize = 1_024;
/// Most instances, relations or removals in one graph delta (one fused image touches at most
/// `sarp_fusion::MAX_DETECTIONS_PER_IMAGE` = 1,024 instances; a restored graph may forget
/// many at once).
pub const MAX_DELTA_ITEMS: usize = 1_000_000;
/// Most `last_seq` or `extra` entries in one status.
pub const MAX_STATUS_ENTRIES: usize = 10_000;
/// Farthest coordinate (metres) a pose or position may have: buildings are tens of metres.
pub const MAX_COORDINATE_M: f64 = 1.0e5;
/// Largest evidence radius (metres) of a likelihood request.
pub const MAX_RADIUS_M: f64 = 1.0e3;
/// Slack on "a probability is at most 1" for rounding.
const PROBABILITY_SLACK: f64 = 1e-6;

/// Why a message was refused: the `<reason>` of the status extra `rejected.<reason>`. Short,
/// snake_case, stable (dashboards and tests read them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Reason {
    /// Not a message of the key's type: random bytes, a truncation, invalid JSON.
    Undecodable,
    /// A valid message followed by more bytes.
    TrailingBytes,
    /// An envelope of a schema version this build does not read.
    SchemaVersion,
    /// Over [`crate::codec::MAX_MESSAGE_BYTES`].
    TooLarge,
    /// Decodes, but cannot be true ([`Validate`]; or fusion's own checks, or a waypoint outside
    /// the task's map).
    InvalidContent,
    /// The body names another robot than the key's `robot/<id>` (or `graph/local/<id>`).
    RobotMismatch,
    /// The body names another service or instance than the key's `status/<service>/<instance>`.
    KeyMismatch,
    /// A robot the receiver knows is not part of it (a robot not in the task).
    UnknownRobot,
    /// A task the receiver does not take part in (a command of another task).
    UnknownTask,
    /// Sent before a message of the same sender and key that was already accepted
    /// ([`crate::SeqTracker`]: a duplicate or a late arrival).
    StaleSeq,
    /// A step the receiver has already moved past (a command of an earlier step).
    StaleStep,
    /// A bounded queue of the receiver is full (more pending requests or buffered
    /// observations than any real sender makes).
    Overloaded,
}

impl Reason {
    /// Whether a message refused for this reason still counts as received in its sender's
    /// sequence: it decoded, its content is sound and it names its key's robot, only the
    /// receiver's state refuses it (a command of a task that just ended, a full queue). Its
    /// number must move the sequence record, or the next accepted message would look like a
    /// gap (a message lost on the way) when none was lost.
    pub fn counts_in_sequence(self) -> bool {
        matches!(
            self,
            Reason::UnknownRobot | Reason::UnknownTask | Reason::StaleStep | Reason::Overloaded
        )
    }

    /// Every reason, in the order of the documentation's table.
    pub const ALL: [Reason; 12] = [
        Reason::Undecodable,
        Reason::TrailingBytes,
        Reason::SchemaVersion,
        Reason::TooLarge,
        Reason::InvalidContent,
        Reason::RobotMismatch,
        Reason::KeyMismatch,
        Reason::UnknownRobot,
        Reason::UnknownTask,
        Reason::StaleSeq,
        Reason::StaleStep,
        Reason::Overloaded,
    ];

    /// The name in `rejected.<reason>`.
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::Undecodable => "undecodable",
            Reason::TrailingBytes => "trailing_bytes",
            Reason::SchemaVersion => "schema_version",
            Reason::TooLarge => "too_large",
            Reason::InvalidContent => "invalid_content",
            Reason::RobotMismatch => "robot_mismatch",
            Reason::KeyMismatch => "key_mismatch",
            Reason::UnknownRobot => "unknown_robot",
            Reason::UnknownTask => "unknown_task",
            Reason::StaleSeq => "stale_seq",
            Reason::StaleStep => "stale_step",
            Reason::Overloaded => "overloaded",
        }
    }

    /// The reason of a payload that did not decode.
    pub fn of_decode(kind: &DecodeErrorKind) -> Reason {
        match kind {
            DecodeErrorKind::SchemaVersion { .. } => Reason::SchemaVersion,
            DecodeErrorKind::TooLarge { .. } => Reason::TooLarge,
            DecodeErrorKind::TrailingBytes { .. } => Reason::TrailingBytes,
            DecodeErrorKind::Bincode(_)
            | DecodeErrorKind::Json { .. }
            | DecodeErrorKind::UnknownType
            | DecodeErrorKind::Invalid(_) => Reason::Undecodable,
        }
    }
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A message that decodes but cannot be true: the field and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct InvalidContent {
    pub field: String,
    pub problem: String,
}

fn invalid(field: impl Into<String>, problem: impl Into<String>) -> InvalidContent {
    InvalidContent {
        field: field.into(),
        problem: problem.into(),
    }
}

/// Why one message was refused, with what a log line needs; [`Rejection::reason`] is what is
/// counted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error(transparent)]
    Decode(#[from] DecodeError),
    #[error("invalid content: {0}")]
    Invalid(#[from] InvalidContent),
    #[error("the body names robot {body:?} but came on the key of robot {key:?}")]
    RobotMismatch { key: String, body: String },
    #[error("the body names {body:?} but came on the key of {key:?}")]
    KeyMismatch { key: String, body: String },
    #[error("robot {0:?} is not part of it")]
    UnknownRobot(String),
    #[error("task {0:?} is not one it takes part in")]
    UnknownTask(String),
    #[error("seq {seq} was sent before seq {last}, already accepted")]
    StaleSeq { seq: u64, last: u64 },
    #[error("step {step} is behind step {last}")]
    StaleStep { step: u32, last: u32 },
    #[error("{0} is full")]
    Overloaded(&'static str),
}

impl Rejection {
    /// An [`InvalidContent`] rejection found by a receiver's own checks (fusion's, the map's).
    pub fn invalid(field: impl Into<String>, problem: impl ToString) -> Self {
        Rejection::Invalid(invalid(field, problem.to_string()))
    }

    /// The counted reason.
    pub fn reason(&self) -> Reason {
        match self {
            Rejection::Decode(e) => Reason::of_decode(&e.kind),
            Rejection::Invalid(_) => Reason::InvalidContent,
            Rejection::RobotMismatch { .. } => Reason::RobotMismatch,
            Rejection::KeyMismatch { .. } => Reason::KeyMismatch,
            Rejection::UnknownRobot(_) => Reason::UnknownRobot,
            Rejection::UnknownTask(_) => Reason::UnknownTask,
            Rejection::StaleSeq { .. } => Reason::StaleSeq,
            Rejection::StaleStep { .. } => Reason::StaleStep,
            Rejection::Overloaded(_) => Reason::Overloaded,
        }
    }
}

/// The robot a key belongs to: `sarp/<fleet>/robot/<id>/...` or `sarp/<fleet>/graph/local/<id>`.
pub fn key_robot(key: &str) -> Option<&str> {
    let chunks: Vec<&str> = key.split('/').collect();
    match chunks[..] {
        ["sarp", _, "robot", id, ..] if !id.is_empty() => Some(id),
        ["sarp", _, "graph", "local", id] if !id.is_empty() => Some(id),
        _ => None,
    }
}

/// The content checks of a message body. Pure: the same message on the same key gives the
/// same answer everywhere.
pub trait Validate {
    /// What no true sender sends: non-finite numbers, absurd sizes, over-long ids.
    fn validate(&self) -> Result<(), InvalidContent>;

    /// The robot the body speaks for, if it speaks for one (checked against the key's).
    fn robot(&self) -> Option<&str> {
        None
    }

    /// Whether the body belongs on `key`: by default, the robot it names is the key's robot.
    fn check_key(&self, key: &str) -> Result<(), Rejection> {
        match (key_robot(key), self.robot()) {
            (Some(k), Some(b)) if k != b => Err(Rejection::RobotMismatch {
                key: k.to_owned(),
                body: b.to_owned(),
            }),
            _ => Ok(()),
        }
    }
}

/// Every check of an envelope that arrived on `key`, but the sequence number: the sender's id,
/// the body's content, the key.
pub fn check_envelope<B: Validate>(key: &str, env: &Envelope<B>) -> Result<(), Rejection> {
    id("sender", &env.sender)?;
    env.body.validate()?;
    env.body.check_key(key)
}

fn id(field: &str, s: &str) -> Result<(), InvalidContent> {
    if s.len() > MAX_ID_BYTES {
        return Err(invalid(
            field,
            format!("{} bytes, over {MAX_ID_BYTES}", s.len()),
        ));
    }
    Ok(())
}

fn at_most(field: &str, n: usize, max: usize) -> Result<(), InvalidContent> {
    if n > max {
        return Err(invalid(field, format!("{n} entries, over {max}")));
    }
    Ok(())
}

fn finite(field: &str, v: f64) -> Result<(), InvalidContent> {
    if !v.is_finite() {
        return Err(invalid(field, format!("{v} is not finite")));
    }
    Ok(())
}

fn position(field: &str, p: &Point3<f64>) -> Result<(), InvalidContent> {
    if !p
        .iter()
        .all(|v| v.is_finite() && v.abs() <= MAX_COORDINATE_M)
    {
        return Err(invalid(
            field,
            format!(
                "({}, {}, {}) is not finite or beyond {MAX_COORDINATE_M} m",
                p.x, p.y, p.z
            ),
        ));
    }
    Ok(())
}

fn pose(field: &str, p: &Isometry3<f64>) -> Result<(), InvalidContent> {
    position(field, &Point3::from(p.translation.vector))?;
    let q = p.rotation.quaternion().coords;
    if !q.iter().all(|v| v.is_finite()) || (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(invalid(field, "rotation is not a finite unit quaternion"));
    }
    Ok(())
}

/// Every entry finite and in [0, 1].
fn probabilities(field: &str, values: &[f64]) -> Result<(), InvalidContent> {
    at_most(field, values.len(), MAX_LOCATIONS)?;
    if let Some((i, v)) = values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && (0.0..=1.0 + PROBABILITY_SLACK).contains(*v)))
    {
        return Err(invalid(
            format!("{field}[{i}]"),
            format!("{v} is not a probability"),
        ));
    }
    Ok(())
}

fn instance(field: &str, i: &Instance) -> Result<(), InvalidContent> {
    id(&format!("{field}.label"), &i.label)?;
    position(&format!("{field}.position"), &i.position)?;
    at_most(
        &format!("{field}.seen_by"),
        i.seen_by.len(),
        MAX_TASK_ROBOTS,
    )?;
    i.seen_by
        .iter()
        .try_for_each(|r| id(&format!("{field}.seen_by"), r))
}

fn graph(instances: &[Instance], relations: &[InstanceRelation]) -> Result<(), InvalidContent> {
    at_most("instances", instances.len(), MAX_DELTA_ITEMS)?;
    at_most("relations", relations.len(), MAX_DELTA_ITEMS)?;
    for (k, i) in instances.iter().enumerate() {
        instance(&format!("instances[{k}]"), i)?;
    }
    relations
        .iter()
        .try_for_each(|r| id("relations.predicate", &r.predicate))
}

/// Fusion checks a local graph's content itself (`sarp_fusion`: pose, detection count and
/// positions, scores, relation indices) and counts a failure as `invalid_content`; here only
/// what every table keyed by it needs, and the key.
impl Validate for LocalSceneGraph {
    fn validate(&self) -> Result<(), InvalidContent> {
        id("robot_id", &self.robot_id)
    }
    fn robot(&self) -> Option<&str> {
        Some(&self.robot_id)
    }
}

impl Validate for Observation {
    fn validate(&self) -> Result<(), InvalidContent> {
        id("task_id", &self.task_id)?;
        id("robot_id", &self.robot_id)?;
        pose("pose", &self.pose)?;
        finite("cost", self.cost)?;
        if self.cost < 0.0 {
            return Err(invalid("cost", format!("{} is negative", self.cost)));
        }
        Ok(())
    }
    fn robot(&self) -> Option<&str> {
        Some(&self.robot_id)
    }
}

impl Validate for Command {
    fn validate(&self) -> Result<(), InvalidContent> {
        id("task_id", &self.task_id)?;
        id("robot_id", &self.robot_id)?;
        probabilities("belief", &self.belief)
    }
    fn robot(&self) -> Option<&str> {
        Some(&self.robot_id)
    }
}

impl Validate for TaskEvent {
    fn validate(&self) -> Result<(), InvalidContent> {
        match self {
            TaskEvent::Assigned(s) => {
                id("task_id", &s.task_id)?;
                id("scene", &s.scene)?;
                id("target", &s.target)?;
                if s.robots.is_empty() {
                    return Err(invalid("robots", "a task needs a robot"));
                }
                at_most("robots", s.robots.len(), MAX_TASK_ROBOTS)?;
                if s.start_waypoints.len() != s.robots.len() {
                    return Err(invalid(
                        "start_waypoints",
                        format!("{} for {} robots", s.start_waypoints.len(), s.robots.len()),
                    ));
                }
                let mut seen = std::collections::BTreeSet::new();
                for r in &s.robots {
                    id("robots", r)?;
                    if !seen.insert(r.as_str()) {
                        return Err(invalid("robots", format!("{r:?} twice")));
                    }
                }
                Ok(())
            }
            TaskEvent::RobotLost { task_id, robot_id } => {
                id("task_id", task_id)?;
                id("robot_id", robot_id)
            }
            TaskEvent::Ended(o) => {
                id("task_id", &o.task_id)?;
                finite("total_cost", o.total_cost)?;
                if o.reason.len() > MAX_TEXT_BYTES {
                    return Err(invalid("reason", format!("over {MAX_TEXT_BYTES} bytes")));
                }
                Ok(())
            }
        }
    }
}

impl Validate for GraphDelta {
    fn validate(&self) -> Result<(), InvalidContent> {
        if self.version < self.base_version {
            return Err(invalid(
                "version",
                format!("{} before its base {}", self.version, self.base_version),
            ));
        }
        id("source_robot", &self.source_robot)?;
        at_most("removed", self.removed.len(), MAX_DELTA_ITEMS)?;
        graph(&self.instances, &self.relations)
    }
}

impl Validate for GraphSnapshot {
    fn validate(&self) -> Result<(), InvalidContent> {
        graph(&self.instances, &self.relations)
    }
}

impl Validate for LikelihoodRequest {
    fn validate(&self) -> Result<(), InvalidContent> {
        id("task_id", &self.task_id)?;
        id("target", &self.target)?;
        at_most("waypoints", self.waypoints.len(), MAX_LOCATIONS)?;
        for (i, p) in self.waypoints.iter().enumerate() {
            position(&format!("waypoints[{i}]"), p)?;
        }
        if !(self.radius_m.is_finite() && self.radius_m > 0.0 && self.radius_m <= MAX_RADIUS_M) {
            return Err(invalid(
                "radius_m",
                format!("{} is not in (0, {MAX_RADIUS_M}]", self.radius_m),
            ));
        }
        // A round has one image per robot of the task.
        at_most("images", self.images.len(), MAX_TASK_ROBOTS)?;
        for (i, image) in self.images.iter().enumerate() {
            id(&format!("images[{i}].robot_id"), &image.robot_id)?;
        }
        Ok(())
    }
}

impl Validate for LikelihoodReply {
    fn validate(&self) -> Result<(), InvalidContent> {
        id("task_id", &self.task_id)?;
        probabilities("lambda", &self.lambda)
    }
}

/// A status comes on `status/<service>/<instance>`, or a robot process's on `robot/<id>/status`
/// (instance = the robot): the body must name its key.
impl Validate for Status {
    fn validate(&self) -> Result<(), InvalidContent> {
        id("service", &self.service)?;
        id("instance", &self.instance)?;
        finite("uptime_s", self.uptime_s)?;
        at_most("last_seq", self.last_seq.len(), MAX_STATUS_ENTRIES)?;
        at_most("extra", self.extra.len(), MAX_STATUS_ENTRIES)?;
        for (name, _) in self.extra.iter() {
            id("extra", name)?;
        }
        self.last_seq
            .iter()
            .try_for_each(|(s, _)| id("last_seq", s))
    }
    fn check_key(&self, key: &str) -> Result<(), Rejection> {
        let chunks: Vec<&str> = key.split('/').collect();
        let expected = match chunks[..] {
            ["sarp", _, "status", service, instance] => (service, instance),
            ["sarp", _, "robot", robot, "status"] => (self.service.as_str(), robot),
            _ => return Ok(()),
        };
        if (self.service.as_str(), self.instance.as_str()) != expected {
            return Err(Rejection::KeyMismatch {
                key: format!("{}/{}", expected.0, expected.1),
                body: format!("{}/{}", self.service, self.instance),
            });
        }
        Ok(())
    }
}

impl Validate for Ping {
    fn validate(&self) -> Result<(), InvalidContent> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{decode, encode};

    fn obs() -> Observation {
        Observation {
            task_id: "t".into(),
            robot_id: "r1".into(),
            step: 1,
            action: Some(Action::Go(2)),
            observation: TargetObservation::NotDetected,
            waypoint: 2,
            pose: Isometry3::translation(1.0, 1.5, 2.0),
            cost: 3.0,
            local_graph_seq: Some(1),
        }
    }

    const OK: &str = "sarp/f/robot/r1/observation";

    #[test]
    fn reasons_have_distinct_snake_case_names() {
        let names: std::collections::BTreeSet<&str> =
            Reason::ALL.iter().map(|r| r.as_str()).collect();
        assert_eq!(names.len(), Reason::ALL.len());
        assert!(names
            .iter()
            .all(|n| n.chars().all(|c| c.is_ascii_lowercase() || c == '_')));
    }

    #[test]
    fn decode_errors_map_to_their_reasons() {
        let good = encode(&Envelope::new("s", 0, 0, obs()));
        let reason = |bytes: &[u8]| {
            Rejection::from(decode::<Envelope<Observation>>(OK, bytes).unwrap_err()).reason()
        };
        assert_eq!(reason(&[0xFF; 9]), Reason::Undecodable);
        assert_eq!(reason(&good[..good.len() - 1]), Reason::Undecodable);
        let mut trailing = good.clone();
        trailing.push(0);
        assert_eq!(reason(&trailing), Reason::TrailingBytes);
        assert_eq!(
            reason(&vec![0; crate::codec::MAX_MESSAGE_BYTES + 1]),
            Reason::TooLarge
        );
        let mut other = Envelope::new("s", 0, 0, obs());
        other.schema_version = 99;
        assert_eq!(reason(&encode(&other)), Reason::SchemaVersion);
    }

    #[test]
    fn observations_with_impossible_numbers_or_another_robot_are_refused() {
        let check = |o: Observation, key: &str| {
            check_envelope(key, &Envelope::new("s", 0, 0, o)).map_err(|e| e.reason())
        };
        assert_eq!(check(obs(), OK), Ok(()));
        let mut nan = obs();
        nan.pose.translation.vector.y = f64::NAN;
        assert_eq!(check(nan, OK), Err(Reason::InvalidContent));
        let mut far = obs();
        far.pose.translation.vector.x = 1e9;
        assert_eq!(check(far, OK), Err(Reason::InvalidContent));
        let mut skew = obs();
        skew.pose.rotation =
            nalgebra::Unit::new_unchecked(nalgebra::Quaternion::new(2.0, 0.0, 0.0, 0.0));
        assert_eq!(check(skew, OK), Err(Reason::InvalidContent));
        let mut cost = obs();
        cost.cost = f64::INFINITY;
        assert_eq!(check(cost.clone(), OK), Err(Reason::InvalidContent));
        cost.cost = -1.0;
        assert_eq!(check(cost, OK), Err(Reason::InvalidContent));
        let mut long = obs();
        long.task_id = "t".repeat(MAX_ID_BYTES + 1);
        assert_eq!(check(long, OK), Err(Reason::InvalidContent));
        assert_eq!(
            check(obs(), "sarp/f/robot/r2/observation"),
            Err(Reason::RobotMismatch)
        );
        let env = Envelope::new("x".repeat(MAX_ID_BYTES + 1), 0, 0, obs());
        assert_eq!(
            check_envelope(OK, &env).map_err(|e| e.reason()),
            Err(Reason::InvalidContent)
        );
    }

    #[test]
    fn commands_replies_and_requests_need_bounded_finite_probabilities() {
        let cmd = |belief: Vec<f64>| Command {
            task_id: "t".into(),
            robot_id: "r1".into(),
            step: 1,
            action: Action::Go(1),
            belief,
            biased: false,
        };
        assert!(cmd(vec![0.5, 0.5]).validate().is_ok());
        assert!(cmd(vec![0.5, f64::NAN]).validate().is_err());
        assert!(cmd(vec![1.5]).validate().is_err());
        assert!(cmd(vec![-0.1]).validate().is_err());
        assert!(cmd(vec![0.0; MAX_LOCATIONS + 1]).validate().is_err());
        assert_eq!(
            cmd(vec![])
                .check_key("sarp/f/robot/r2/command")
                .unwrap_err()
                .reason(),
            Reason::RobotMismatch
        );
        let reply = |lambda: Vec<f64>| LikelihoodReply {
            task_id: "t".into(),
            request_id: 1,
            graph_version: 1,
            lambda,
            converged: true,
            iterations: 3,
        };
        assert!(reply(vec![0.2, 1.0]).validate().is_ok());
        assert!(reply(vec![f64::INFINITY]).validate().is_err());
        assert!(reply(vec![0.1; 1_000_000]).validate().is_err());
        let req = |waypoints: Vec<Point3<f64>>, radius_m: f64| LikelihoodRequest {
            task_id: "t".into(),
            kind: LikelihoodKind::Bias,
            request_id: 1,
            target: "Apple".into(),
            min_graph_version: 0,
            waypoints,
            radius_m,
            images: vec![],
            images_wait_ms: 0,
        };
        assert!(req(vec![Point3::new(1.0, 0.0, 2.0)], 1.5)
            .validate()
            .is_ok());
        assert!(req(vec![Point3::new(f64::NAN, 0.0, 2.0)], 1.5)
            .validate()
            .is_err());
        assert!(req(vec![], f64::NAN).validate().is_err());
        assert!(req(vec![], 0.0).validate().is_err());
        assert!(req(vec![Point3::origin(); MAX_LOCATIONS + 1], 1.0)
            .validate()
            .is_err());
    }

    #[test]
    fn task_events_deltas_and_statuses() {
        let spec = |robots: Vec<&str>, starts: Vec<u32>| {
            TaskEvent::Assigned(TaskSpec {
                task_id: "t".into(),
                scene: "FloorPlan1".into(),
                target: "Apple".into(),
                robots: robots.into_iter().map(String::from).collect(),
                start_waypoints: starts,
                seed: 1,
            })
        };
        assert!(spec(vec!["r1", "r2"], vec![0, 1]).validate().is_ok());
        assert!(spec(vec![], vec![]).validate().is_err());
        assert!(spec(vec!["r1", "r1"], vec![0, 1]).validate().is_err());
        assert!(spec(vec!["r1"], vec![0, 1]).validate().is_err());
        let ended = |total_cost| {
            TaskEvent::Ended(TaskOutcome {
                task_id: "t".into(),
                reported_location: None,
                total_cost,
                steps: 1,
                reason: "reported".into(),
            })
        };
        assert!(ended(2.0).validate().is_ok());
        assert!(ended(f64::NAN).validate().is_err());

        let mut d = GraphDelta::announcement(3);
        assert!(d.validate().is_ok());
        d.base_version = 4;
        assert!(d.validate().is_err());
        let mut d = GraphDelta::announcement(3);
        d.version = 4;
        d.instances.push(Instance {
            id: 1,
            label: "Apple".into(),
            position: Point3::new(1.0, f64::INFINITY, 0.0),
            observations: 1,
            seen_by: vec!["r1".into()],
        });
        assert!(d.validate().is_err());

        let status = Status::new("policy", "0");
        assert!(status.check_key("sarp/f/status/policy/0").is_ok());
        assert_eq!(
            status
                .check_key("sarp/f/status/inference/0")
                .unwrap_err()
                .reason(),
            Reason::KeyMismatch
        );
        let robot = Status::new("sim-robot", "r1");
        assert!(robot.check_key("sarp/f/robot/r1/status").is_ok());
        assert!(robot.check_key("sarp/f/robot/r2/status").is_err());
        let mut nan = status;
        nan.uptime_s = f64::NAN;
        assert!(nan.validate().is_err());
    }

    #[test]
    fn key_robot_reads_robot_and_local_graph_keys() {
        assert_eq!(key_robot("sarp/f/robot/r1/command"), Some("r1"));
        assert_eq!(key_robot("sarp/f/graph/local/r2"), Some("r2"));
        assert_eq!(key_robot("sarp/f/graph/delta"), None);
        assert_eq!(key_robot("sarp/f/tasks"), None);
    }
}
