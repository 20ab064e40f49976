//! Message bodies. Each is sent inside an [`Envelope`](crate::Envelope).
//!
//! Rules for this file (bincode is positional and not self-describing): no `#[serde(flatten)]`,
//! `skip`, `skip_serializing_if`, `tag` or `untagged`; enums are externally tagged (the default);
//! any layout change bumps [`SCHEMA_VERSION`](crate::SCHEMA_VERSION).

use crate::WireType;
use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

/// One detected object in an image, in the camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// AI2-THOR object type, e.g. `Banana`.
    pub label: String,
    /// Detector confidence in [0, 1].
    pub score: f32,
    /// Pixel box `[x_min, y_min, x_max, y_max]`; all zero when the source has no image (simulation).
    pub bbox_xyxy: [f32; 4],
    /// 3-D centroid in the camera frame (metres). Fusion moves it to the world with the pose.
    pub centroid_camera: Point3<f64>,
}

/// A relation `subject predicate object` between two detections of the same image, by index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Relation {
    pub subject: u32,
    pub predicate: String,
    pub object: u32,
    pub score: f32,
}

/// One image's scene graph, with the pose it was taken from: the unit of perception.
///
/// It holds everything a Neural-Motifs-style network outputs (boxes, labels, scores, relation
/// pairs and scores) plus the robot pose and 3-D centroids, so conversion loses nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalSceneGraph {
    pub robot_id: String,
    /// The robot's own image counter (the foreign input's `seq`).
    pub seq: u64,
    pub stamp_ns: u64,
    /// Camera pose in the world frame (AI2-THOR: x, z on the floor, y up).
    pub pose: Isometry3<f64>,
    pub detections: Vec<Detection>,
    pub relations: Vec<Relation>,
}

/// One object instance of the global scene graph, told apart from others of its label by its
/// position (instance hashing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    /// Stable for the life of the graph; never reused.
    pub id: u64,
    pub label: String,
    /// Running mean of the world positions of the detections merged into it.
    pub position: Point3<f64>,
    pub observations: u32,
    /// Robots that have seen it, sorted.
    pub seen_by: Vec<String>,
}

/// A relation between two instances, with how often it was observed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceRelation {
    pub subject: u64,
    pub predicate: String,
    pub object: u64,
    pub observations: u32,
}

/// What one fused local graph changed: instances created or updated (their new state),
/// relations created or updated, and instances forgotten. Applying deltas
/// `base_version+1..=version` in order to a snapshot at `base_version` gives the snapshot at
/// `version`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphDelta {
    pub base_version: u64,
    pub version: u64,
    /// The local graph that caused it: (robot, robot's image seq).
    pub source_robot: String,
    pub source_seq: u64,
    pub instances: Vec<Instance>,
    pub relations: Vec<InstanceRelation>,
    /// Instances removed by forgetting (seen once, then not again within fusion's window),
    /// sorted; their relations go with them. Applied after `instances` and `relations`.
    /// Schema version 3 added it.
    pub removed: Vec<u64>,
}

/// [`GraphDelta`] as wire schema version 2 laid it out (no `removed`): the reader of the
/// recordings and state directories written before version 3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphDeltaV2 {
    pub base_version: u64,
    pub version: u64,
    pub source_robot: String,
    pub source_seq: u64,
    pub instances: Vec<Instance>,
    pub relations: Vec<InstanceRelation>,
}

impl From<GraphDeltaV2> for GraphDelta {
    fn from(d: GraphDeltaV2) -> Self {
        Self {
            base_version: d.base_version,
            version: d.version,
            source_robot: d.source_robot,
            source_seq: d.source_seq,
            instances: d.instances,
            relations: d.relations,
            removed: Vec::new(),
        }
    }
}

impl GraphDelta {
    /// What graph fusion publishes once at start when it has a state directory: "I hold the
    /// graph at `version`". It changes nothing (`base_version == version`, no robot, nothing
    /// in it); a follower at another version re-syncs by snapshot, also to an older version
    /// (the leader is the truth: it lost a state it never persisted, or its state was reset).
    pub fn announcement(version: u64) -> Self {
        Self {
            base_version: version,
            version,
            source_robot: String::new(),
            source_seq: 0,
            instances: Vec::new(),
            relations: Vec::new(),
            removed: Vec::new(),
        }
    }

    /// Whether this is an [`announcement`](Self::announcement) (no layout of its own: a delta
    /// that names no robot and changes nothing).
    pub fn is_announcement(&self) -> bool {
        self.source_robot.is_empty()
            && self.base_version == self.version
            && self.instances.is_empty()
            && self.relations.is_empty()
            && self.removed.is_empty()
    }
}

/// The whole global scene graph at one version, for late joiners and restarted services.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphSnapshot {
    pub version: u64,
    pub instances: Vec<Instance>,
    pub relations: Vec<InstanceRelation>,
}

/// A request for `lambda(l) = pr(Q = 1 | evidence at l)` for every waypoint of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LikelihoodRequest {
    pub task_id: String,
    /// The context bias on a detection, or the context prior at a task's start.
    pub kind: LikelihoodKind,
    /// Unique per requester; the reply echoes it.
    pub request_id: u64,
    /// Target object type, e.g. `Banana`.
    pub target: String,
    /// Answer on a graph at least this new (the version the requester has seen).
    pub min_graph_version: u64,
    /// Waypoint positions (world frame, metres) in the task's waypoint order.
    pub waypoints: Vec<Point3<f64>>,
    /// An instance is evidence at a waypoint when within this distance (metres).
    pub radius_m: f64,
    /// Images the answer must include: inference answers once the deltas it applied name each
    /// one (or a later image of its robot), or after `images_wait_ms` on the graph it has. A
    /// policy sends its request as soon as a round's observations are in, with the round's
    /// images here, instead of waiting for fusion's delta itself and asking after it: the
    /// delta then reaches inference and the policy at once, a hop less on every detection.
    /// Empty: only `min_graph_version` counts. Schema version 4 added it.
    pub images: Vec<ImageRef>,
    /// How long inference waits for `images` (ms), from when the request arrives.
    pub images_wait_ms: u32,
}

/// One robot's image: its local graph's `seq`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageRef {
    pub robot_id: String,
    pub seq: u64,
}

/// [`LikelihoodRequest`] as wire schema versions 2 and 3 laid it out (no `images`): the reader
/// of the recordings written before version 4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LikelihoodRequestV3 {
    pub task_id: String,
    pub kind: LikelihoodKind,
    pub request_id: u64,
    pub target: String,
    pub min_graph_version: u64,
    pub waypoints: Vec<Point3<f64>>,
    pub radius_m: f64,
}

impl From<LikelihoodRequestV3> for LikelihoodRequest {
    fn from(r: LikelihoodRequestV3) -> Self {
        Self {
            task_id: r.task_id,
            kind: r.kind,
            request_id: r.request_id,
            target: r.target,
            min_graph_version: r.min_graph_version,
            waypoints: r.waypoints,
            radius_m: r.radius_m,
            images: Vec::new(),
            images_wait_ms: 0,
        }
    }
}

/// What a [`LikelihoodRequest`] asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum LikelihoodKind {
    /// `lambda(l) = pr(Q = 1 | evidence at l)` on the Markov network of the graph's labels and
    /// relations (Algorithm 1's bias on Detected).
    #[default]
    Bias,
    /// `lambda0(l)`: `Q`'s posterior from the labels the graph already holds at each waypoint
    /// (the context prior a task in a known building starts from; `docs/design.md` §5).
    Prior,
}

/// The answer to a [`LikelihoodRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LikelihoodReply {
    pub task_id: String,
    pub request_id: u64,
    /// The graph version the answer was computed on.
    pub graph_version: u64,
    /// One value per waypoint, in request order.
    pub lambda: Vec<f64>,
    pub converged: bool,
    pub iterations: u32,
}

/// A robot action of the target-search POMDP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Action {
    /// Move to waypoint j.
    Go(u32),
    /// Claim the target is at waypoint j; ends the task.
    Report(u32),
}

/// The POMDP observation of the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum TargetObservation {
    Detected,
    NotDetected,
    NotApplicable,
}

/// What a robot reports after executing a command: the action, where it is now, what it saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    pub task_id: String,
    pub robot_id: String,
    /// The command step this answers (0 for the initial observation before any command).
    pub step: u32,
    pub action: Option<Action>,
    pub observation: TargetObservation,
    /// Waypoint index the robot is at after the action.
    pub waypoint: u32,
    pub pose: Isometry3<f64>,
    /// Cost charged for the action (positive number; the POMDP reward is its negative).
    pub cost: f64,
    /// Seq of the local scene graph taken at this step, if any, so the policy can wait until
    /// fusion has seen it.
    pub local_graph_seq: Option<u64>,
}

/// The policy's decision for one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Command {
    pub task_id: String,
    pub robot_id: String,
    pub step: u32,
    pub action: Action,
    /// The belief over target locations the decision was made on (the paper's `b'`).
    pub belief: Vec<f64>,
    /// Whether `b'` was biased by context at this step.
    pub biased: bool,
}

/// A search task: find `target` in `scene` with these robots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    pub task_id: String,
    pub scene: String,
    pub target: String,
    pub robots: Vec<String>,
    /// Each robot's start waypoint, in `robots` order.
    pub start_waypoints: Vec<u32>,
    pub seed: u64,
}

/// How a task ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskOutcome {
    pub task_id: String,
    pub reported_location: Option<u32>,
    pub total_cost: f64,
    pub steps: u32,
    /// Why it ended, e.g. `reported`, `step limit`, `no robots left`.
    pub reason: String,
}

/// Task lifecycle messages on `sarp/<fleet>/tasks`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TaskEvent {
    Assigned(TaskSpec),
    /// A robot left (liveliness lost); the task goes on with the others.
    RobotLost {
        task_id: String,
        robot_id: String,
    },
    Ended(TaskOutcome),
}

/// A service's periodic counters, for the fleet monitor and for humans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub service: String,
    pub instance: String,
    pub uptime_s: f64,
    pub received: u64,
    pub rejected: u64,
    pub published: u64,
    /// Per sender: (sender, last seq seen).
    pub last_seq: Vec<(String, u64)>,
    pub gaps: u64,
    pub duplicates: u64,
    /// Free-form extra counters, sorted by name.
    pub extra: Vec<(String, f64)>,
}

impl Status {
    /// The status of `service`/`instance` with every counter at zero and nothing in it.
    pub fn new(service: impl Into<String>, instance: impl Into<String>) -> Self {
        Self {
            service: service.into(),
            instance: instance.into(),
            uptime_s: 0.0,
            received: 0,
            rejected: 0,
            published: 0,
            last_seq: Vec::new(),
            gaps: 0,
            duplicates: 0,
            extra: Vec::new(),
        }
    }
}

/// A short message of the bus self-test (`sarp selftest`), used before a real job exists and by
/// the recorder tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ping {
    pub index: u64,
    pub payload: Vec<u8>,
}

macro_rules! wire_type {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl WireType for $t { const TYPE_NAME: &'static str = $name; })*
    };
}

/// Version 2's graph delta had no `removed`: read it with its own layout.
impl WireType for crate::Envelope<GraphDelta> {
    const TYPE_NAME: &'static str = "sarp.GraphDelta";

    fn decode_older(
        version: u16,
        key: &str,
        bytes: &[u8],
    ) -> Option<Result<Self, crate::DecodeError>> {
        (version == 2)
            .then(|| crate::codec::decode_older_as::<GraphDeltaV2, _>(key, Self::TYPE_NAME, bytes))
    }
}

/// Versions 2 and 3 of the request had no `images`: read them with their own layout.
impl WireType for crate::Envelope<LikelihoodRequest> {
    const TYPE_NAME: &'static str = "sarp.LikelihoodRequest";

    fn decode_older(
        version: u16,
        key: &str,
        bytes: &[u8],
    ) -> Option<Result<Self, crate::DecodeError>> {
        (version <= 3).then(|| {
            crate::codec::decode_older_as::<LikelihoodRequestV3, _>(key, Self::TYPE_NAME, bytes)
        })
    }
}

wire_type! {
    crate::Envelope<LocalSceneGraph> => "sarp.LocalSceneGraph",
    crate::Envelope<GraphSnapshot> => "sarp.GraphSnapshot",
    crate::Envelope<LikelihoodReply> => "sarp.LikelihoodReply",
    crate::Envelope<Observation> => "sarp.Observation",
    crate::Envelope<Command> => "sarp.Command",
    crate::Envelope<TaskEvent> => "sarp.TaskEvent",
    crate::Envelope<Status> => "sarp.Status",
    crate::Envelope<Ping> => "sarp.Ping",
    crate::perception::RawPerception => "sarp.RawPerception",
}
