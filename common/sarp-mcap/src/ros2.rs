//! A recording as a ROS 2 bag: the rosbag2 profile of MCAP (profile `ros2`, schemas in
//! `ros2msg` text, messages in CDR), which `ros2 bag play`, RViz through it, Foxglove and
//! `rosbags` read. Everything is in ROS's `map` frame (`sarp_ros2::frame`).
//!
//! Topics:
//! * `/tf` (`tf2_msgs/TFMessage`): `map` -> `<robot>/base_link` at each of a robot's
//!   observations (its pose where it looked);
//! * `/<robot>/goal_pose` (`geometry_msgs/PoseStamped`): each `Go` command, at the waypoint's
//!   position (with a map of the task's scene);
//! * `/sarp/scene_graph` (`visualization_msgs/MarkerArray`): the fused graph after each delta or
//!   snapshot: a cube and a label per instance, a line list of the relations;
//! * `/sarp/belief` (MarkerArray): a sphere per waypoint sized by `b'`, at each command;
//! * `/sarp/waypoints` (MarkerArray): the task's waypoints and their adjacency, once a task
//!   names its scene;
//! * `/sarp/events` (`std_msgs/String`): each task event as JSON.

use crate::foxglove::{MapGeometry, MapSource};
use crate::McapError;
use sarp_ros2::msg::builtin_interfaces::{Duration, Time};
use sarp_ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3,
};
use sarp_ros2::msg::std_msgs::{ColorRGBA, Header, String as RosString};
use sarp_ros2::msg::tf2_msgs::TFMessage;
use sarp_ros2::msg::visualization_msgs::{Marker, MarkerArray};
use sarp_ros2::{frame, Message, TypeDescription};
use sarp_wire::codec::decode;
use sarp_wire::{
    Action, Command, Envelope, GraphDelta, GraphSnapshot, Instance, Observation, TaskEvent,
};
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};

/// The frame every topic is in.
pub const MAP_FRAME: &str = "map";

/// One ROS 2 message: its topic, type and CDR bytes.
#[derive(Debug, Clone)]
pub struct Ros2Message {
    pub topic: String,
    pub ty: &'static TypeDescription,
    pub log_time_ns: u64,
    pub cdr: Vec<u8>,
}

/// What [`to_bag`] did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct BagReport {
    /// Raw messages read.
    pub input: u64,
    /// ROS 2 messages written, per topic.
    pub output: BTreeMap<String, u64>,
    /// Messages of a known type that did not decode.
    pub undecodable: u64,
    /// Why reading stopped before the end of the input, for a file cut short.
    pub truncated: Option<String>,
}

/// Bus messages in, ROS 2 messages out (see the module doc).
pub struct Ros2Converter {
    maps: Option<MapSource>,
    scene: Option<String>,
    map: Option<MapGeometry>,
    instances: BTreeMap<u64, Instance>,
    relations: BTreeMap<(u64, String, u64), u32>,
    /// Graph changes wait for [`Ros2Converter::graph_view`] instead of giving a view each.
    graph_on_demand: bool,
    /// The graph changed since its last view.
    graph_changed: bool,
}

fn stamp(t: u64) -> Header {
    Header {
        stamp: Time::from_nanos(t as i64),
        frame_id: MAP_FRAME.into(),
    }
}

fn color(r: f32, g: f32, b: f32, a: f32) -> ColorRGBA {
    ColorRGBA { r, g, b, a }
}

fn marker(t: u64, ns: &str, id: i32, kind: i32) -> Marker {
    Marker {
        header: stamp(t),
        ns: ns.into(),
        id,
        r#type: kind,
        action: Marker::ADD,
        lifetime: Duration::default(),
        ..Marker::default()
    }
}

fn at(p: Point) -> Pose {
    Pose {
        position: p,
        orientation: Quaternion::default(),
    }
}

fn cube(size: f64) -> Vector3 {
    Vector3 {
        x: size,
        y: size,
        z: size,
    }
}

impl Ros2Converter {
    /// A converter that places goals and belief spheres on the map `maps` gives a task's scene.
    pub fn new(maps: Option<MapSource>) -> Self {
        Self {
            maps,
            scene: None,
            map: None,
            instances: BTreeMap::new(),
            relations: BTreeMap::new(),
            graph_on_demand: false,
            graph_changed: false,
        }
    }

    /// Graph deltas and snapshots update the graph without giving its view; the view comes
    /// from [`Ros2Converter::graph_view`]. A bag wants every change; live views want the
    /// latest graph at a bounded rate (a view is the whole graph: a burst of deltas is one).
    pub fn graph_on_demand(mut self) -> Self {
        self.graph_on_demand = true;
        self
    }

    /// The `/sarp/scene_graph` view of the graph, if it changed since the last one.
    pub fn graph_view(&mut self, t: u64) -> Option<Ros2Message> {
        if !std::mem::take(&mut self.graph_changed) {
            return None;
        }
        let mut out = Vec::new();
        push(&mut out, "/sarp/scene_graph", t, &self.graph_markers(t));
        out.pop()
    }

    fn graph_updated(&mut self, t: u64, out: &mut Vec<Ros2Message>) {
        self.graph_changed = true;
        if !self.graph_on_demand {
            out.extend(self.graph_view(t));
        }
    }

    /// One message as it came off the bus (its key, Zenoh encoding string and bytes): what
    /// the live `recorder --ros2` feeds in.
    pub fn on_sample(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<Vec<Ros2Message>, sarp_wire::DecodeError> {
        let (encoding, sarp_type) = crate::writer::classify(key, zenoh_encoding);
        self.on_message(key, sarp_type.as_deref(), encoding, payload, log_time_ns)
    }

    /// One raw message of a recording: its key expression, sarp type, encoding and bytes.
    /// Messages that are not sarp's bincode, or of types without a ROS 2 view, give nothing.
    pub fn on_message(
        &mut self,
        topic: &str,
        sarp_type: Option<&str>,
        message_encoding: &str,
        data: &[u8],
        t: u64,
    ) -> Result<Vec<Ros2Message>, sarp_wire::DecodeError> {
        let mut out = Vec::new();
        if message_encoding != "bincode" {
            return Ok(out);
        }
        match sarp_type.or_else(|| sarp_wire::keys::type_of_key(topic)) {
            Some("sarp.TaskEvent") => {
                self.on_task_event(decode::<Envelope<TaskEvent>>(topic, data)?, t, &mut out)
            }
            Some("sarp.Observation") => {
                let o = decode::<Envelope<Observation>>(topic, data)?.body;
                push(&mut out, "/tf", t, &tf_of(&o, t));
            }
            Some("sarp.Command") => {
                let c = decode::<Envelope<Command>>(topic, data)?.body;
                self.on_command(&c, t, &mut out);
            }
            Some("sarp.GraphDelta") => {
                let d = decode::<Envelope<GraphDelta>>(topic, data)?.body;
                for i in d.instances {
                    self.instances.insert(i.id, i);
                }
                for r in d.relations {
                    self.relations
                        .insert((r.subject, r.predicate, r.object), r.observations);
                }
                for id in &d.removed {
                    self.instances.remove(id);
                }
                let instances = &self.instances;
                self.relations
                    .retain(|(s, _, o), _| instances.contains_key(s) && instances.contains_key(o));
                self.graph_updated(t, &mut out);
            }
            Some("sarp.GraphSnapshot") => {
                let s = decode::<Envelope<GraphSnapshot>>(topic, data)?.body;
                self.instances = s.instances.into_iter().map(|i| (i.id, i)).collect();
                self.relations = s
                    .relations
                    .into_iter()
                    .map(|r| ((r.subject, r.predicate, r.object), r.observations))
                    .collect();
                self.graph_updated(t, &mut out);
            }
            _ => {}
        }
        Ok(out)
    }

    fn on_task_event(&mut self, e: Envelope<TaskEvent>, t: u64, out: &mut Vec<Ros2Message>) {
        if let TaskEvent::Assigned(spec) = &e.body {
            if self.scene.as_deref() != Some(spec.scene.as_str()) {
                self.scene = Some(spec.scene.clone());
                self.map = self.maps.as_mut().and_then(|m| m(&spec.scene).ok());
                if let Some(m) = &self.map {
                    push(out, "/sarp/waypoints", t, &waypoint_markers(m, t));
                }
            }
        }
        let json = serde_json::to_string(&e.body).unwrap_or_default();
        push(out, "/sarp/events", t, &RosString { data: json });
    }

    fn on_command(&mut self, c: &Command, t: u64, out: &mut Vec<Ros2Message>) {
        let waypoints = self
            .map
            .as_ref()
            .map(|m| &m.waypoints)
            .filter(|w| w.len() == c.belief.len());
        if let (Action::Go(l), Some(w)) = (&c.action, waypoints) {
            if let Some(p) = w.get(*l as usize) {
                let goal = PoseStamped {
                    header: stamp(t),
                    pose: at(Point::from_sarp(*p)),
                };
                push(out, &format!("/{}/goal_pose", c.robot_id), t, &goal);
            }
        }
        let mut markers = MarkerArray::default();
        for (i, p) in c.belief.iter().enumerate() {
            let position = match waypoints {
                Some(w) => Point::from_sarp(w[i]),
                None => Point::from_sarp([0.5 * i as f64, 0.0, -1.0]),
            };
            let d = 0.08 + 0.6 * p.clamp(0.0, 1.0).sqrt();
            let mut m = marker(t, "belief", i as i32, Marker::SPHERE);
            m.pose = at(Point {
                z: position.z + 0.1,
                ..position
            });
            m.scale = cube(d);
            let v = p.clamp(0.0, 1.0).sqrt() as f32;
            m.color = color(0.15 + 0.85 * v, 0.2 + 0.7 * v, 0.55 - 0.45 * v, 0.85);
            m.text = format!("{i}: {p:.2}");
            markers.markers.push(m);
        }
        push(out, "/sarp/belief", t, &markers);
    }

    fn graph_markers(&self, t: u64) -> MarkerArray {
        let mut markers = vec![Marker {
            action: Marker::DELETEALL,
            ..marker(t, "graph", 0, Marker::CUBE)
        }];
        for i in self.instances.values() {
            let p = Point::from_sarp([i.position.x, i.position.y, i.position.z]);
            let id = (i.id % i32::MAX as u64) as i32;
            let mut c = marker(t, "instances", id, Marker::CUBE);
            c.pose = at(p);
            c.scale = cube(0.12);
            c.color = color(0.2, 0.6, 1.0, 0.9);
            markers.push(c);
            let mut l = marker(t, "labels", id, Marker::TEXT_VIEW_FACING);
            l.pose = at(Point { z: p.z + 0.15, ..p });
            l.scale = cube(0.1);
            l.color = color(1.0, 1.0, 1.0, 1.0);
            l.text = format!("{} #{}", i.label, i.id);
            markers.push(l);
        }
        let mut lines = marker(t, "relations", 0, Marker::LINE_LIST);
        lines.scale = Vector3 {
            x: 0.02,
            ..Vector3::default()
        };
        lines.color = color(0.9, 0.9, 0.3, 0.8);
        lines.pose = at(Point::default());
        for (s, _, o) in self.relations.keys() {
            if let (Some(a), Some(b)) = (self.instances.get(s), self.instances.get(o)) {
                lines
                    .points
                    .push(Point::from_sarp([a.position.x, a.position.y, a.position.z]));
                lines
                    .points
                    .push(Point::from_sarp([b.position.x, b.position.y, b.position.z]));
            }
        }
        markers.push(lines);
        MarkerArray { markers }
    }
}

fn push<M: Message>(out: &mut Vec<Ros2Message>, topic: &str, t: u64, m: &M) {
    out.push(Ros2Message {
        topic: topic.into(),
        ty: M::description(),
        log_time_ns: t,
        cdr: sarp_ros2::encode(m),
    });
}

fn tf_of(o: &Observation, t: u64) -> TFMessage {
    let tr = o.pose.translation.vector;
    let q = o.pose.rotation.coords;
    let [x, y, z] = frame::point_to_ros([tr.x, tr.y, tr.z]);
    let [qx, qy, qz, qw] = frame::quaternion_to_ros([q.x, q.y, q.z, q.w]);
    TFMessage {
        transforms: vec![TransformStamped {
            header: stamp(t),
            child_frame_id: format!("{}/base_link", o.robot_id),
            transform: Transform {
                translation: Vector3 { x, y, z },
                rotation: Quaternion {
                    x: qx,
                    y: qy,
                    z: qz,
                    w: qw,
                },
            },
        }],
    }
}

fn waypoint_markers(m: &MapGeometry, t: u64) -> MarkerArray {
    let mut markers = Vec::new();
    for (i, w) in m.waypoints.iter().enumerate() {
        let mut s = marker(t, "waypoints", i as i32, Marker::CYLINDER);
        s.pose = at(Point::from_sarp(*w));
        s.scale = Vector3 {
            x: 0.2,
            y: 0.2,
            z: 0.02,
        };
        s.color = color(0.17, 0.5, 0.72, 1.0);
        s.text = i.to_string();
        markers.push(s);
    }
    let mut edges = marker(t, "edges", 0, Marker::LINE_LIST);
    edges.pose = at(Point::default());
    edges.scale = Vector3 {
        x: 0.02,
        ..Vector3::default()
    };
    edges.color = color(0.6, 0.6, 0.6, 1.0);
    for (a, b) in &m.edges {
        if let (Some(p), Some(q)) = (m.waypoints.get(*a), m.waypoints.get(*b)) {
            edges.points.push(Point::from_sarp(*p));
            edges.points.push(Point::from_sarp(*q));
        }
    }
    markers.push(edges);
    MarkerArray { markers }
}

/// The ROS 2 channels of one MCAP writer (a `ros2msg` schema per type, a `cdr` channel per
/// topic), registered on first use: the bag of [`to_bag`] and the live `recorder --ros2`.
#[derive(Default)]
pub struct Ros2Channels {
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, (u16, u32)>,
    written: u64,
}

impl Ros2Channels {
    /// Writes one ROS 2 message on its topic's channel.
    pub fn write<W: Write + Seek>(
        &mut self,
        writer: &mut mcap::Writer<W>,
        r: &Ros2Message,
    ) -> Result<(), McapError> {
        let (channel_id, sequence) = match self.channels.get_mut(&r.topic) {
            Some((c, seq)) => {
                *seq += 1;
                (*c, *seq)
            }
            None => {
                let schema_id = match self.schemas.get(r.ty.name) {
                    Some(id) => *id,
                    None => {
                        let text = r.ty.ros2msg_schema();
                        let id = writer.add_schema(r.ty.name, "ros2msg", text.as_bytes())?;
                        self.schemas.insert(r.ty.name, id);
                        id
                    }
                };
                let c = writer.add_channel(schema_id, &r.topic, "cdr", &BTreeMap::new())?;
                self.channels.insert(r.topic.clone(), (c, 1));
                (c, 1)
            }
        };
        writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time: r.log_time_ns,
                publish_time: r.log_time_ns,
            },
            &r.cdr,
        )?;
        self.written += 1;
        Ok(())
    }

    /// ROS 2 messages written.
    pub fn written(&self) -> u64 {
        self.written
    }
}

/// Writes the ROS 2 view of a recording (`input`, an MCAP of bus traffic) as a rosbag2 MCAP
/// to `out`. A file that is not MCAP is an error; one cut short is converted up to its last
/// complete record (`truncated` says why it stopped); a message that does not decode is
/// counted and passed over.
pub fn to_bag<W: Write + Seek>(
    input: &[u8],
    out: W,
    maps: Option<MapSource>,
) -> Result<(W, BagReport), McapError> {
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
        .profile("ros2")
        .library(concat!("sarp-mcap ", env!("CARGO_PKG_VERSION"), " ros2"))
        .create(out)?;
    let mut converter = Ros2Converter::new(maps);
    let mut channels = Ros2Channels::default();
    let mut report = BagReport::default();
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) if report.input == 0 => {
                return Err(McapError::Format {
                    path: String::new(),
                    message: format!("no readable message: {e}"),
                })
            }
            Err(e) => {
                report.truncated = Some(e.to_string());
                break;
            }
        };
        report.input += 1;
        let sarp_type = m.channel.metadata.get("sarp_type").map(String::as_str);
        let produced = match converter.on_message(
            &m.channel.topic,
            sarp_type,
            &m.channel.message_encoding,
            &m.data,
            m.log_time,
        ) {
            Ok(p) => p,
            Err(_) => {
                report.undecodable += 1;
                continue;
            }
        };
        for r in produced {
            channels.write(&mut writer, &r)?;
            *report.output.entry(r.topic).or_default() += 1;
        }
    }
    writer.finish()?;
    Ok((writer.into_inner(), report))
}
