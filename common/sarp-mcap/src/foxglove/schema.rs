//! Foxglove's message types as serde structs, field for field after the published JSON schemas
//! in `schemas/` (copied from foxglove/foxglove-sdk). Every field the schemas list as required
//! is always written, so no `skip_serializing_if` here: an empty list is `[]`, not absent.

use serde::Serialize;

/// The JSON schema text of each type, written into a converted recording's `Schema` records.
pub const SCENE_UPDATE_SCHEMA: &str = include_str!("schemas/foxglove.SceneUpdate.json");
pub const FRAME_TRANSFORM_SCHEMA: &str = include_str!("schemas/foxglove.FrameTransform.json");
pub const LOG_SCHEMA: &str = include_str!("schemas/foxglove.Log.json");
pub const BELIEF_PLOT_SCHEMA: &str = include_str!("schemas/sarp.BeliefPlot.json");

/// `time`: seconds and nanoseconds since the epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `duration`; zero = the entity stays until replaced or deleted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct Duration {
    pub sec: i64,
    pub nsec: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// Also `foxglove.Point3`: the same three fields.
pub type Point3 = Vector3;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    pub const IDENTITY: Self = Self {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    pub fn at(x: f64, y: f64, z: f64) -> Self {
        Self {
            position: Vector3 { x, y, z },
            orientation: Quaternion::IDENTITY,
        }
    }
}

/// RGBA in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct KeyValuePair {
    pub key: String,
    pub value: String,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArrowPrimitive {
    pub pose: Pose,
    pub shaft_length: f64,
    pub shaft_diameter: f64,
    pub head_length: f64,
    pub head_diameter: f64,
    pub color: Color,
}

/// `foxglove.CubePrimitive` and `foxglove.SpherePrimitive` have the same fields.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CubePrimitive {
    pub pose: Pose,
    pub size: Vector3,
    pub color: Color,
}

pub type SpherePrimitive = CubePrimitive;

/// `foxglove.LineType`: 0 strip, 1 loop, 2 list.
pub const LINE_LIST: u8 = 2;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LinePrimitive {
    #[serde(rename = "type")]
    pub kind: u8,
    pub pose: Pose,
    pub thickness: f64,
    pub scale_invariant: bool,
    pub points: Vec<Point3>,
    pub color: Color,
    pub colors: Vec<Color>,
    pub indices: Vec<u32>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TextPrimitive {
    pub pose: Pose,
    pub billboard: bool,
    pub font_size: f64,
    pub scale_invariant: bool,
    pub color: Color,
    pub text: String,
}

/// `foxglove.SceneEntity`. The primitive kinds we never draw (cylinders, triangles, models)
/// are required by the schema and always empty.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub metadata: Vec<KeyValuePair>,
    pub arrows: Vec<ArrowPrimitive>,
    pub cubes: Vec<CubePrimitive>,
    pub spheres: Vec<SpherePrimitive>,
    pub cylinders: Vec<serde_json::Value>,
    pub lines: Vec<LinePrimitive>,
    pub triangles: Vec<serde_json::Value>,
    pub texts: Vec<TextPrimitive>,
    pub models: Vec<serde_json::Value>,
}

impl SceneEntity {
    pub fn new(timestamp: Time, frame_id: &str, id: String) -> Self {
        Self {
            timestamp,
            frame_id: frame_id.to_owned(),
            id,
            lifetime: Duration::default(),
            frame_locked: false,
            metadata: Vec::new(),
            arrows: Vec::new(),
            cubes: Vec::new(),
            spheres: Vec::new(),
            cylinders: Vec::new(),
            lines: Vec::new(),
            triangles: Vec::new(),
            texts: Vec::new(),
            models: Vec::new(),
        }
    }
}

/// `foxglove.SceneEntityDeletionType`: 0 matching id, 1 all.
pub const DELETE_MATCHING_ID: u8 = 0;
pub const DELETE_ALL: u8 = 1;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneEntityDeletion {
    pub timestamp: Time,
    #[serde(rename = "type")]
    pub kind: u8,
    pub id: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct SceneUpdate {
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `foxglove.LogLevel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogLevel {
    Info = 2,
    Warning = 3,
    Error = 4,
}

impl Serialize for LogLevel {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(*self as u8)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Log {
    pub timestamp: Time,
    pub level: LogLevel,
    pub message: String,
    /// The sender (service or robot).
    pub name: String,
    pub file: String,
    pub line: u32,
}

/// `sarp.BeliefPlot` (ours, `schemas/sarp.BeliefPlot.json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BeliefPlot {
    pub timestamp: Time,
    pub task_id: String,
    pub robot_id: String,
    pub step: u32,
    pub biased: bool,
    pub belief: Vec<f64>,
    pub max: f64,
    pub argmax: u32,
    pub entropy_bits: f64,
}
