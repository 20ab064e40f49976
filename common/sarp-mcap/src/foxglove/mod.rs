//! Foxglove topics made from bus traffic, so a recording opens in Foxglove's 3D, Log and Plot
//! panels instead of showing schema-less bincode as bytes.
//!
//! [`Converter`] is the whole translation: it is fed the raw messages of a recording (or of
//! the bus, live) one by one and returns the Foxglove messages they cause. It keeps the state
//! a picture needs (the global graph so far, the map of the task's scene) and is deterministic:
//! its output depends on the input messages only. [`convert`] copies a recording's channels
//! byte for byte and writes the Foxglove topics beside them; [`FoxgloveChannels`] registers
//! those topics in any MCAP writer (the live recorder uses it too).
//!
//! Messages are JSON (`message_encoding = json`) with Foxglove's published JSON schemas
//! (`schema_encoding = jsonschema`, copied in `schemas/`): no SDK, no protobuf, no code
//! generation, and every message is readable by any MCAP tool.
//!
//! Frames: the bus's world frame (AI2-THOR's: x and z on the floor, y up) is `sarp_world`;
//! Foxglove's 3D panel is z-up, so `/tf` places `sarp_world` in the root frame `map` rotated by
//! +90° about x, and every entity is drawn in `sarp_world` with the coordinates of the bus.
//! Each robot's pose is the frame `robot/<id>` (child of `sarp_world`).

pub mod schema;
pub mod ws;

use crate::{McapError, LIVELINESS_PREFIX};
use schema::*;
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

use sarp_wire::codec::decode;
use sarp_wire::{
    Command, Envelope, GraphDelta, GraphSnapshot, Instance, Observation, Status, TaskEvent,
};

/// The root frame (z up) of the 3D panel.
pub const ROOT_FRAME: &str = "map";
/// The bus's world frame (y up).
pub const WORLD_FRAME: &str = "sarp_world";

/// Channel metadata key marking a Foxglove channel (value `1`), so that a converted file is
/// told from its raw channels.
pub const FOXGLOVE_METADATA: &str = "sarp_foxglove";

/// One Foxglove topic of a converted recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FoxgloveTopic {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub schema: &'static str,
    pub what: &'static str,
}

pub const MAP: FoxgloveTopic = FoxgloveTopic {
    topic: "/map",
    schema_name: "foxglove.SceneUpdate",
    schema: SCENE_UPDATE_SCHEMA,
    what: "the task's floor plan or building: reachable cells, receptacles, waypoints, edges",
};
pub const GRAPH: FoxgloveTopic = FoxgloveTopic {
    topic: "/graph",
    schema_name: "foxglove.SceneUpdate",
    schema: SCENE_UPDATE_SCHEMA,
    what: "the global scene graph: a cube and a label per instance, coloured by sightings; relations as lines",
};
pub const ROBOTS: FoxgloveTopic = FoxgloveTopic {
    topic: "/robots",
    schema_name: "foxglove.SceneUpdate",
    schema: SCENE_UPDATE_SCHEMA,
    what: "each robot as an arrow at its pose (in its frame robot/<id>) with its id and waypoint",
};
pub const TF: FoxgloveTopic = FoxgloveTopic {
    topic: "/tf",
    schema_name: "foxglove.FrameTransform",
    schema: FRAME_TRANSFORM_SCHEMA,
    what: "map -> sarp_world (y up to z up) and sarp_world -> robot/<id> per observation",
};
pub const BELIEF: FoxgloveTopic = FoxgloveTopic {
    topic: "/belief",
    schema_name: "foxglove.SceneUpdate",
    schema: SCENE_UPDATE_SCHEMA,
    what: "b' of the last command: a sphere per waypoint, size and colour by probability",
};
pub const BELIEF_PLOT: FoxgloveTopic = FoxgloveTopic {
    topic: "/belief/plot",
    schema_name: "sarp.BeliefPlot",
    schema: BELIEF_PLOT_SCHEMA,
    what:
        "b' as plain numbers for the Plot panel (`/belief/plot.belief[3]`, `.max`, `.entropy_bits`)",
};
pub const EVENTS: FoxgloveTopic = FoxgloveTopic {
    topic: "/events",
    schema_name: "foxglove.Log",
    schema: LOG_SCHEMA,
    what: "task events, rejections counted by services, robots leaving, undecodable messages",
};

/// Every topic the converter writes.
pub const TOPICS: [FoxgloveTopic; 7] = [MAP, GRAPH, ROBOTS, TF, BELIEF, BELIEF_PLOT, EVENTS];

/// What `/map` draws, in the bus's world frame (metres). Plain data, so that this crate needs
/// no world: the caller builds it from the task's scene (`recorder::map_geometry`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapGeometry {
    /// Reachable grid cells (floor positions).
    pub cells: Vec<[f64; 3]>,
    pub cell_size_m: f64,
    /// Receptacles: type and position.
    pub receptacles: Vec<(String, [f64; 3])>,
    /// Search locations, in the task's waypoint order (a building's: room by room).
    pub waypoints: Vec<[f64; 3]>,
    /// Adjacent waypoints (and doors), by index.
    pub edges: Vec<(usize, usize)>,
}

/// Finds the map of a task's scene (`FloorPlan1`, `building:4:7`); an error is reported on
/// `/events` and the task is drawn without a map.
pub type MapSource = Box<dyn FnMut(&str) -> Result<MapGeometry, String> + Send>;

/// One message on a Foxglove topic.
#[derive(Debug, Clone, PartialEq)]
pub struct FoxgloveMessage {
    pub topic: FoxgloveTopic,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    /// JSON.
    pub data: Vec<u8>,
}

/// What the converter saw.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ConverterStats {
    /// Raw messages fed in.
    pub input: u64,
    /// Foxglove messages out, per topic.
    pub output: BTreeMap<String, u64>,
    /// Messages of a known type that did not decode (each also a `/events` warning).
    pub undecodable: u64,
}

/// Bus messages in, Foxglove messages out (see the module doc).
pub struct Converter {
    maps: Option<MapSource>,
    scene: Option<String>,
    map: Option<MapGeometry>,
    instances: BTreeMap<u64, Instance>,
    relations: BTreeMap<(u64, String, u64), u32>,
    /// Last `rejected` counter per service instance.
    rejected: HashMap<String, u64>,
    root_sent: bool,
    stats: ConverterStats,
}

fn v3(p: &[f64; 3]) -> Vector3 {
    Vector3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// Blue for one sighting to red for ten or more.
pub fn sighting_color(observations: u32) -> Color {
    let t = (observations.saturating_sub(1).min(9)) as f64 / 9.0;
    rgba(0.2 + 0.8 * t, 0.4 - 0.2 * t, 1.0 - 0.8 * t, 0.9)
}

/// Dark blue (0) to yellow (1).
fn probability_color(p: f64) -> Color {
    let t = p.clamp(0.0, 1.0).sqrt();
    rgba(0.15 + 0.85 * t, 0.2 + 0.7 * t, 0.55 - 0.45 * t, 0.85)
}

fn entropy_bits(b: &[f64]) -> f64 {
    b.iter()
        .filter(|p| **p > 0.0)
        .map(|p| -p * p.log2())
        .sum::<f64>()
        .max(0.0)
}

fn label(text: String, pos: Vector3, size: f64) -> TextPrimitive {
    TextPrimitive {
        pose: Pose::at(pos.x, pos.y, pos.z),
        billboard: true,
        font_size: size,
        scale_invariant: false,
        color: rgba(1.0, 1.0, 1.0, 1.0),
        text,
    }
}

/// Rotation taking an arrow's +x (Foxglove's arrow axis) to the camera's forward +z.
const ARROW_ALONG_Z: Quaternion = Quaternion {
    x: 0.0,
    y: -std::f64::consts::FRAC_1_SQRT_2,
    z: 0.0,
    w: std::f64::consts::FRAC_1_SQRT_2,
};

impl Converter {
    /// A converter that draws `/map` with `maps`, or no map with `None`.
    pub fn new(maps: Option<MapSource>) -> Self {
        Self {
            maps,
            scene: None,
            map: None,
            instances: BTreeMap::new(),
            relations: BTreeMap::new(),
            rejected: HashMap::new(),
            root_sent: false,
            stats: ConverterStats::default(),
        }
    }

    pub fn stats(&self) -> &ConverterStats {
        &self.stats
    }

    /// One raw message: its topic (key expression, or `@liveliness/<key>`), `sarp_type`, MCAP
    /// message encoding and bytes. Unknown types give nothing; bad bytes give a warning.
    pub fn on_message(
        &mut self,
        topic: &str,
        sarp_type: Option<&str>,
        message_encoding: &str,
        data: &[u8],
        log_time_ns: u64,
    ) -> Vec<FoxgloveMessage> {
        self.stats.input += 1;
        let mut out = Out {
            log_time_ns,
            messages: Vec::new(),
        };
        if !self.root_sent {
            self.root_sent = true;
            out.push(TF, log_time_ns, &root_transform(log_time_ns));
        }
        if let Some(key) = topic.strip_prefix(LIVELINESS_PREFIX) {
            self.on_liveliness(key, data, &mut out);
        } else if message_encoding == "bincode" {
            let kind = sarp_type.or_else(|| sarp_wire::keys::type_of_key(topic));
            let result =
                match kind {
                    Some("sarp.TaskEvent") => decode::<Envelope<TaskEvent>>(topic, data)
                        .map(|e| self.on_task_event(e, &mut out)),
                    Some("sarp.Observation") => decode::<Envelope<Observation>>(topic, data)
                        .map(|e| self.on_observation(e, &mut out)),
                    Some("sarp.Command") => decode::<Envelope<Command>>(topic, data)
                        .map(|e| self.on_command(e, &mut out)),
                    Some("sarp.GraphDelta") => decode::<Envelope<GraphDelta>>(topic, data)
                        .map(|e| self.on_delta(e, &mut out)),
                    Some("sarp.GraphSnapshot") => decode::<Envelope<GraphSnapshot>>(topic, data)
                        .map(|e| self.on_snapshot(e, &mut out)),
                    Some("sarp.Status") => {
                        decode::<Envelope<Status>>(topic, data).map(|e| self.on_status(e, &mut out))
                    }
                    _ => Ok(()),
                };
            if let Err(e) = result {
                self.stats.undecodable += 1;
                out.log(
                    log_time_ns,
                    LogLevel::Warning,
                    "sarp-mcap",
                    format!("undecodable message: {e}"),
                );
            }
        }
        for m in &out.messages {
            *self
                .stats
                .output
                .entry(m.topic.topic.to_owned())
                .or_insert(0) += 1;
        }
        out.messages
    }

    fn on_liveliness(&mut self, key: &str, data: &[u8], out: &mut Out) {
        let deleted = serde_json::from_slice::<serde_json::Value>(data)
            .ok()
            .is_some_and(|v| v["kind"] == "delete");
        let chunks: Vec<&str> = key.split('/').collect();
        // sarp/<fleet>/robot/<id>/alive
        if let ["sarp", _, "robot", id, "alive"] = chunks[..] {
            let t = out.log_time_ns;
            if deleted {
                out.push(
                    ROBOTS,
                    t,
                    &SceneUpdate {
                        deletions: vec![SceneEntityDeletion {
                            timestamp: Time::from_ns(t),
                            kind: DELETE_MATCHING_ID,
                            id: format!("robot/{id}"),
                        }],
                        entities: vec![],
                    },
                );
            }
            let what = if deleted { "left" } else { "joined" };
            out.log(t, LogLevel::Info, id, format!("robot {id} {what}"));
        }
    }

    fn on_task_event(&mut self, e: Envelope<TaskEvent>, out: &mut Out) {
        let t = e.stamp_ns;
        match e.body {
            TaskEvent::Assigned(spec) => {
                out.log(
                    t,
                    LogLevel::Info,
                    &e.sender,
                    format!(
                        "task {} assigned: find {} in {} with {} (start waypoints {:?})",
                        spec.task_id,
                        spec.target,
                        spec.scene,
                        spec.robots.join(", "),
                        spec.start_waypoints
                    ),
                );
                if self.scene.as_deref() != Some(spec.scene.as_str()) {
                    self.scene = Some(spec.scene.clone());
                    self.map = None;
                    if let Some(maps) = self.maps.as_mut() {
                        match maps(&spec.scene) {
                            Ok(m) => self.map = Some(m),
                            Err(why) => out.log(
                                t,
                                LogLevel::Warning,
                                "sarp-mcap",
                                format!("no map of {}: {why}", spec.scene),
                            ),
                        }
                    }
                    if let Some(m) = &self.map {
                        out.push(MAP, t, &map_update(m, t));
                    }
                }
            }
            TaskEvent::RobotLost { task_id, robot_id } => out.log(
                t,
                LogLevel::Warning,
                &e.sender,
                format!("task {task_id}: robot {robot_id} lost; the task goes on without it"),
            ),
            TaskEvent::Ended(o) => {
                let level = if o.reason == "reported" {
                    LogLevel::Info
                } else {
                    LogLevel::Warning
                };
                let at = o
                    .reported_location
                    .map(|l| format!("reported waypoint {l}"))
                    .unwrap_or_else(|| "nothing reported".into());
                out.log(
                    t,
                    level,
                    &e.sender,
                    format!(
                        "task {} ended ({}): {at}, cost {:.1}, {} rounds",
                        o.task_id, o.reason, o.total_cost, o.steps
                    ),
                );
            }
        }
    }

    fn on_observation(&mut self, e: Envelope<Observation>, out: &mut Out) {
        let o = e.body;
        let t = e.stamp_ns;
        let frame = format!("robot/{}", o.robot_id);
        let tr = o.pose.translation.vector;
        let q = o.pose.rotation.coords;
        out.push(
            TF,
            t,
            &FrameTransform {
                timestamp: Time::from_ns(t),
                parent_frame_id: WORLD_FRAME.into(),
                child_frame_id: frame.clone(),
                translation: Vector3 {
                    x: tr.x,
                    y: tr.y,
                    z: tr.z,
                },
                rotation: Quaternion {
                    x: q.x,
                    y: q.y,
                    z: q.z,
                    w: q.w,
                },
            },
        );
        let mut entity = SceneEntity::new(Time::from_ns(t), &frame, frame.clone());
        entity.frame_locked = true;
        entity.arrows.push(ArrowPrimitive {
            pose: Pose {
                position: Vector3::default(),
                orientation: ARROW_ALONG_Z,
            },
            shaft_length: 0.35,
            shaft_diameter: 0.08,
            head_length: 0.15,
            head_diameter: 0.18,
            color: rgba(1.0, 0.55, 0.0, 1.0),
        });
        let seen = match o.observation {
            sarp_wire::TargetObservation::Detected => " (detected)",
            _ => "",
        };
        entity.texts.push(label(
            format!("{} @ {}{seen}", o.robot_id, o.waypoint),
            Vector3 {
                x: 0.0,
                y: 0.35,
                z: 0.0,
            },
            0.15,
        ));
        entity.metadata = vec![
            kv("task", &o.task_id),
            kv("step", &o.step.to_string()),
            kv("waypoint", &o.waypoint.to_string()),
            kv("observation", &format!("{:?}", o.observation)),
        ];
        out.push(
            ROBOTS,
            t,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![entity],
            },
        );
    }

    fn on_command(&mut self, e: Envelope<Command>, out: &mut Out) {
        let c = e.body;
        let t = e.stamp_ns;
        let b = &c.belief;
        let (argmax, max) = b
            .iter()
            .enumerate()
            .fold((0, f64::NEG_INFINITY), |best, (i, p)| {
                if *p > best.1 {
                    (i, *p)
                } else {
                    best
                }
            });
        out.push(
            BELIEF_PLOT,
            t,
            &BeliefPlot {
                timestamp: Time::from_ns(t),
                task_id: c.task_id.clone(),
                robot_id: c.robot_id.clone(),
                step: c.step,
                biased: c.biased,
                belief: b.iter().map(|p| p.max(0.0)).collect(),
                max: if b.is_empty() { 0.0 } else { max },
                argmax: argmax as u32,
                entropy_bits: entropy_bits(b),
            },
        );
        // At the waypoints when the map is known, else in a row along x.
        let waypoints = self
            .map
            .as_ref()
            .map(|m| &m.waypoints)
            .filter(|w| w.len() == b.len());
        let mut entity = SceneEntity::new(Time::from_ns(t), WORLD_FRAME, "belief".into());
        for (i, p) in b.iter().enumerate() {
            let at = waypoints
                .map(|w| {
                    let mut v = v3(&w[i]);
                    v.y = 0.1;
                    v
                })
                .unwrap_or(Vector3 {
                    x: 0.5 * i as f64,
                    y: 0.1,
                    z: -1.0,
                });
            let d = 0.08 + 0.6 * p.clamp(0.0, 1.0).sqrt();
            entity.spheres.push(SpherePrimitive {
                pose: Pose::at(at.x, at.y, at.z),
                size: Vector3 { x: d, y: d, z: d },
                color: probability_color(*p),
            });
            entity.texts.push(label(
                format!("{i}: {p:.2}"),
                Vector3 {
                    y: at.y + d / 2.0 + 0.1,
                    ..at
                },
                0.12,
            ));
        }
        entity.metadata = vec![
            kv("task", &c.task_id),
            kv("robot", &c.robot_id),
            kv("step", &c.step.to_string()),
            kv("biased", &c.biased.to_string()),
            kv("action", &format!("{:?}", c.action)),
        ];
        out.push(
            BELIEF,
            t,
            &SceneUpdate {
                deletions: vec![],
                entities: vec![entity],
            },
        );
    }

    fn on_delta(&mut self, e: Envelope<GraphDelta>, out: &mut Out) {
        let t = e.stamp_ns;
        let changed: Vec<u64> = e.body.instances.iter().map(|i| i.id).collect();
        for i in e.body.instances {
            self.instances.insert(i.id, i);
        }
        for r in e.body.relations {
            self.relations
                .insert((r.subject, r.predicate, r.object), r.observations);
        }
        // Forgotten instances leave the scene with their relations.
        let deletions: Vec<SceneEntityDeletion> = e
            .body
            .removed
            .iter()
            .map(|id| {
                self.instances.remove(id);
                SceneEntityDeletion {
                    timestamp: Time::from_ns(t),
                    kind: DELETE_MATCHING_ID,
                    id: format!("instance/{id}"),
                }
            })
            .collect();
        if !e.body.removed.is_empty() {
            let gone: std::collections::BTreeSet<u64> = e.body.removed.iter().copied().collect();
            self.relations
                .retain(|(s, _, o), _| !gone.contains(s) && !gone.contains(o));
        }
        let mut entities: Vec<SceneEntity> = changed
            .iter()
            .filter_map(|id| self.instances.get(id))
            .map(|i| instance_entity(i, t))
            .collect();
        entities.push(self.relations_entity(t));
        out.push(
            GRAPH,
            t,
            &SceneUpdate {
                deletions,
                entities,
            },
        );
    }

    fn on_snapshot(&mut self, e: Envelope<GraphSnapshot>, out: &mut Out) {
        let t = e.stamp_ns;
        self.instances = e.body.instances.into_iter().map(|i| (i.id, i)).collect();
        self.relations = e
            .body
            .relations
            .into_iter()
            .map(|r| ((r.subject, r.predicate, r.object), r.observations))
            .collect();
        let mut entities: Vec<SceneEntity> = self
            .instances
            .values()
            .map(|i| instance_entity(i, t))
            .collect();
        entities.push(self.relations_entity(t));
        out.push(
            GRAPH,
            t,
            &SceneUpdate {
                deletions: vec![SceneEntityDeletion {
                    timestamp: Time::from_ns(t),
                    kind: DELETE_ALL,
                    id: String::new(),
                }],
                entities,
            },
        );
    }

    fn relations_entity(&self, t: u64) -> SceneEntity {
        let mut points = Vec::new();
        for (s, _, o) in self.relations.keys() {
            if let (Some(a), Some(b)) = (self.instances.get(s), self.instances.get(o)) {
                points.push(point(&a.position));
                points.push(point(&b.position));
            }
        }
        let mut e = SceneEntity::new(Time::from_ns(t), WORLD_FRAME, "relations".into());
        e.lines.push(LinePrimitive {
            kind: LINE_LIST,
            pose: Pose::at(0.0, 0.0, 0.0),
            thickness: 0.02,
            scale_invariant: false,
            points,
            color: rgba(0.9, 0.9, 0.3, 0.8),
            colors: vec![],
            indices: vec![],
        });
        e.texts = self
            .relations
            .keys()
            .filter_map(|(s, p, o)| {
                let (a, b) = (self.instances.get(s)?, self.instances.get(o)?);
                let mid = (a.position.coords + b.position.coords) / 2.0;
                Some(label(
                    p.clone(),
                    Vector3 {
                        x: mid.x,
                        y: mid.y + 0.05,
                        z: mid.z,
                    },
                    0.06,
                ))
            })
            .collect();
        e
    }

    fn on_status(&mut self, e: Envelope<Status>, out: &mut Out) {
        let s = e.body;
        let who = format!("{}/{}", s.service, s.instance);
        let before = self.rejected.insert(who.clone(), s.rejected).unwrap_or(0);
        if s.rejected > before {
            out.log(
                e.stamp_ns,
                LogLevel::Warning,
                &who,
                format!(
                    "{who} rejected {} message(s) (total {} of {} received)",
                    s.rejected - before,
                    s.rejected,
                    s.received
                ),
            );
        }
    }
}

fn kv(key: &str, value: &str) -> KeyValuePair {
    KeyValuePair {
        key: key.into(),
        value: value.into(),
    }
}

fn point(p: &nalgebra::Point3<f64>) -> Vector3 {
    Vector3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

fn instance_entity(i: &Instance, t: u64) -> SceneEntity {
    let mut e = SceneEntity::new(Time::from_ns(t), WORLD_FRAME, format!("instance/{}", i.id));
    let p = point(&i.position);
    e.cubes.push(CubePrimitive {
        pose: Pose::at(p.x, p.y, p.z),
        size: Vector3 {
            x: 0.15,
            y: 0.15,
            z: 0.15,
        },
        color: sighting_color(i.observations),
    });
    e.texts.push(label(
        format!("{} x{}", i.label, i.observations),
        Vector3 { y: p.y + 0.2, ..p },
        0.1,
    ));
    e.metadata = vec![
        kv("label", &i.label),
        kv("observations", &i.observations.to_string()),
        kv("seen_by", &i.seen_by.join(",")),
    ];
    e
}

/// `map` -> `sarp_world`: +90° about x takes the bus's y-up to Foxglove's z-up.
fn root_transform(t: u64) -> FrameTransform {
    FrameTransform {
        timestamp: Time::from_ns(t),
        parent_frame_id: ROOT_FRAME.into(),
        child_frame_id: WORLD_FRAME.into(),
        translation: Vector3::default(),
        rotation: Quaternion {
            x: std::f64::consts::FRAC_1_SQRT_2,
            y: 0.0,
            z: 0.0,
            w: std::f64::consts::FRAC_1_SQRT_2,
        },
    }
}

fn map_update(m: &MapGeometry, t: u64) -> SceneUpdate {
    let ts = Time::from_ns(t);
    let mut cells = SceneEntity::new(ts, WORLD_FRAME, "map/cells".into());
    let s = if m.cell_size_m > 0.0 {
        m.cell_size_m * 0.92
    } else {
        0.23
    };
    cells.cubes = m
        .cells
        .iter()
        .map(|c| CubePrimitive {
            pose: Pose::at(c[0], 0.0, c[2]),
            size: Vector3 {
                x: s,
                y: 0.01,
                z: s,
            },
            color: rgba(0.45, 0.45, 0.5, 0.6),
        })
        .collect();
    let mut receptacles = SceneEntity::new(ts, WORLD_FRAME, "map/receptacles".into());
    for (name, p) in &m.receptacles {
        receptacles.cubes.push(CubePrimitive {
            pose: Pose::at(p[0], p[1], p[2]),
            size: Vector3 {
                x: 0.3,
                y: 0.3,
                z: 0.3,
            },
            color: rgba(0.55, 0.35, 0.2, 0.5),
        });
        receptacles.texts.push(label(
            name.clone(),
            Vector3 {
                x: p[0],
                y: p[1] + 0.25,
                z: p[2],
            },
            0.1,
        ));
    }
    let mut waypoints = SceneEntity::new(ts, WORLD_FRAME, "map/waypoints".into());
    for (i, w) in m.waypoints.iter().enumerate() {
        waypoints.cubes.push(CubePrimitive {
            pose: Pose::at(w[0], 0.02, w[2]),
            size: Vector3 {
                x: 0.12,
                y: 0.04,
                z: 0.12,
            },
            color: rgba(0.2, 0.8, 0.3, 1.0),
        });
        waypoints.texts.push(label(
            format!("w{i}"),
            Vector3 {
                x: w[0],
                y: 0.05,
                z: w[2] + 0.15,
            },
            0.12,
        ));
    }
    let points = m
        .edges
        .iter()
        .filter(|(a, b)| *a < m.waypoints.len() && *b < m.waypoints.len())
        .flat_map(|(a, b)| {
            let (p, q) = (m.waypoints[*a], m.waypoints[*b]);
            [v3(&[p[0], 0.02, p[2]]), v3(&[q[0], 0.02, q[2]])]
        })
        .collect();
    waypoints.lines.push(LinePrimitive {
        kind: LINE_LIST,
        pose: Pose::at(0.0, 0.0, 0.0),
        thickness: 0.03,
        scale_invariant: false,
        points,
        color: rgba(0.2, 0.8, 0.3, 0.7),
        colors: vec![],
        indices: vec![],
    });
    SceneUpdate {
        deletions: vec![SceneEntityDeletion {
            timestamp: ts,
            kind: DELETE_ALL,
            id: String::new(),
        }],
        entities: vec![cells, receptacles, waypoints],
    }
}

/// The messages one input caused.
struct Out {
    log_time_ns: u64,
    messages: Vec<FoxgloveMessage>,
}

impl Out {
    fn push<T: serde::Serialize>(&mut self, topic: FoxgloveTopic, publish_ns: u64, value: &T) {
        // Serialising these plain structs cannot fail (string keys, finite or null numbers).
        let data = serde_json::to_vec(value).unwrap_or_default();
        self.messages.push(FoxgloveMessage {
            topic,
            log_time_ns: self.log_time_ns,
            publish_time_ns: publish_ns,
            data,
        });
    }

    fn log(&mut self, t: u64, level: LogLevel, name: &str, message: String) {
        self.push(
            EVENTS,
            t,
            &Log {
                timestamp: Time::from_ns(t),
                level,
                message,
                name: name.to_owned(),
                file: String::new(),
                line: 0,
            },
        );
    }
}

/// The Foxglove channels of one MCAP writer, registered on first use.
#[derive(Default)]
pub struct FoxgloveChannels {
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<&'static str, (u16, u32)>,
    written: u64,
}

impl FoxgloveChannels {
    pub fn write<W: Write + Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        m: &FoxgloveMessage,
    ) -> Result<(), McapError> {
        let (channel_id, sequence) = match self.channels.get_mut(m.topic.topic) {
            Some((c, seq)) => {
                *seq += 1;
                (*c, *seq)
            }
            None => {
                let schema_id = match self.schemas.get(m.topic.schema_name) {
                    Some(id) => *id,
                    None => {
                        let id = writer.add_schema(
                            m.topic.schema_name,
                            "jsonschema",
                            m.topic.schema.as_bytes(),
                        )?;
                        self.schemas.insert(m.topic.schema_name, id);
                        id
                    }
                };
                let metadata = BTreeMap::from([(FOXGLOVE_METADATA.to_owned(), "1".to_owned())]);
                let c = writer.add_channel(schema_id, m.topic.topic, "json", &metadata)?;
                self.channels.insert(m.topic.topic, (c, 0));
                (c, 0)
            }
        };
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: m.log_time_ns,
                publish_time: m.publish_time_ns,
            },
            &m.data,
        )?;
        self.written += 1;
        Ok(())
    }

    /// Foxglove messages written.
    pub fn written(&self) -> u64 {
        self.written
    }
}

/// What [`convert`] did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConvertReport {
    /// Raw messages copied (byte for byte, with their channels, sequences and times).
    pub copied: u64,
    /// Foxglove messages of the input (a converted file) left out: they are made anew.
    pub replaced: u64,
    pub converter: ConverterStats,
    /// Why reading stopped before the end of the input, for a file cut short.
    pub truncated: Option<String>,
}

/// Converts a recording: every raw message is copied to `out` on a channel like its own
/// (topic, encoding, metadata and schema), with its sequence, times and bytes, and the
/// Foxglove messages it causes follow it. A file that is not MCAP is an error; one cut short
/// is converted up to its last complete record (`truncated` says why it stopped).
pub fn convert<W: Write + Seek>(
    input: &[u8],
    out: W,
    maps: Option<MapSource>,
) -> Result<(W, ConvertReport), McapError> {
    if !input.starts_with(mcap::MAGIC) {
        return Err(McapError::Format {
            path: String::new(),
            message: "not an MCAP file (it does not start with the MCAP magic bytes)".into(),
        });
    }
    let stream =
        mcap::MessageStream::new_with_options(input, mcap::read::Options::IgnoreEndMagic.into())?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("sarp")
        .library(concat!(
            "sarp-mcap ",
            env!("CARGO_PKG_VERSION"),
            " foxglove"
        ))
        .create(out)?;
    let mut converter = Converter::new(maps);
    let mut foxglove = FoxgloveChannels::default();
    // Input channel id -> output channel id.
    let mut raw_channels: HashMap<u16, u16> = HashMap::new();
    let mut raw_schemas: HashMap<u16, u16> = HashMap::new();
    let mut copied = 0u64;
    let mut replaced = 0u64;
    let mut truncated = None;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) if copied == 0 && replaced == 0 => {
                return Err(McapError::Format {
                    path: String::new(),
                    message: format!("no readable message: {e}"),
                })
            }
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        };
        if m.channel
            .metadata
            .get(FOXGLOVE_METADATA)
            .map(String::as_str)
            == Some("1")
        {
            // A converted file (or a `recorder --foxglove` one): its Foxglove topics are made
            // anew from the raw channels, not copied beside the new ones.
            replaced += 1;
            continue;
        }
        let channel = match raw_channels.get(&m.channel.id) {
            Some(c) => *c,
            None => {
                let schema_id = match &m.channel.schema {
                    None => 0,
                    Some(s) => match raw_schemas.get(&s.id) {
                        Some(id) => *id,
                        None => {
                            let id = writer.add_schema(&s.name, &s.encoding, &s.data)?;
                            raw_schemas.insert(s.id, id);
                            id
                        }
                    },
                };
                let c = writer.add_channel(
                    schema_id,
                    &m.channel.topic,
                    &m.channel.message_encoding,
                    &m.channel.metadata,
                )?;
                raw_channels.insert(m.channel.id, c);
                c
            }
        };
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &m.data,
        )?;
        copied += 1;
        let sarp_type = m.channel.metadata.get("sarp_type").map(String::as_str);
        for f in converter.on_message(
            &m.channel.topic,
            sarp_type,
            &m.channel.message_encoding,
            &m.data,
            m.log_time,
        ) {
            foxglove.write(&mut writer, &f)?;
        }
    }
    writer.finish()?;
    let report = ConvertReport {
        copied,
        replaced,
        converter: converter.stats().clone(),
        truncated,
    };
    Ok((writer.into_inner(), report))
}
