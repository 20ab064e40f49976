//! A site: the user's own building, written by hand as a JSON file. Rooms (a name and a room
//! type), waypoints (an id, its room, `x`, `y` and `yaw` in the site's `map` frame), edges
//! between waypoints of one room and doors between rooms (travel distances in metres; the
//! straight line when left out), optional receptacles. A site is searched like a made building
//! (hierarchical, one policy a room), over its waypoints room by room in file order.
//!
//! The site is named on the bus by a hash of its content ([`SiteName`], `site:<12 hex>`): a
//! task carries the name, and a service that holds another site refuses the task by name
//! (`TaskScene::resolve`). Reformatting the file keeps the name; moving a waypoint changes it.
//!
//! Frames: the site's `map` frame is ROS's (x, y on the floor, z up, yaw counter-clockwise from
//! x); sarp's world keeps AI2-THOR's (x, z on the floor, y up). A site point (x, y, z) is sarp's
//! (x, z, y) ([`to_world`], [`from_world`], through `sarp_ros2::frame`).

use crate::building::{Building, BuildingMap, BuildingName, Door};
use crate::error::WorldError;
use crate::layout::RoomType;
use crate::search_map::SearchMap;
use crate::waypoints::WaypointMap;
use crate::world::World;
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

/// The file format's version.
pub const SITE_FORMAT: u32 = 1;

/// The prefix of a site's name on the bus.
pub const SITE_NAME_PREFIX: &str = "site:";

/// A site as its file holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    pub format: u32,
    /// What people call it (not its bus name: that is the content hash).
    #[serde(default)]
    pub title: String,
    /// The frame of every coordinate (ROS's `map` by default).
    #[serde(default = "default_frame")]
    pub frame: String,
    pub rooms: Vec<SiteRoom>,
    pub waypoints: Vec<SiteWaypoint>,
    /// Paths between two waypoints of one room.
    #[serde(default)]
    pub edges: Vec<SiteEdge>,
    /// Paths between waypoints of two rooms.
    #[serde(default)]
    pub doors: Vec<SiteEdge>,
    #[serde(default)]
    pub receptacles: Vec<SiteReceptacle>,
    /// What a site made by `sarp site from` was made from: simulated robots can search it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<SiteSource>,
}

fn default_frame() -> String {
    "map".into()
}

/// A room: its name (unique in the site) and type (`kitchen`, `living_room`, `bedroom`,
/// `bathroom`: the types the context model was trained on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteRoom {
    pub name: String,
    #[serde(rename = "type")]
    pub room_type: String,
}

/// A waypoint: where a robot stands to look.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteWaypoint {
    pub id: String,
    pub room: String,
    pub x: f64,
    pub y: f64,
    /// Heading in radians, counter-clockwise from the frame's x axis.
    #[serde(default)]
    pub yaw: f64,
}

/// A path between two waypoints (an edge in a room or a door between rooms).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteEdge {
    pub a: String,
    pub b: String,
    /// Travel distance; the straight line between the two when left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distance_m: Option<f64>,
}

/// A receptacle (a counter, a shelf): what the waypoints' views cover.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteReceptacle {
    pub id: String,
    /// An AI2-THOR object type (`CounterTop`, `Shelf`).
    #[serde(rename = "type")]
    pub object_type: String,
    pub room: String,
    pub x: f64,
    pub y: f64,
    #[serde(default)]
    pub z: f64,
}

/// What a generated site stands for.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum SiteSource {
    /// An AI2-THOR floor plan (`FloorPlan1`).
    Scene(String),
    /// A made building's bus name (`building:4:7`).
    Building(String),
}

/// A site's name on the bus: `site:` and the first 12 hex digits of the SHA-256 of its
/// canonical JSON (the file as sarp writes it back, so layout and key order do not count).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SiteName(String);

impl SiteName {
    /// Whether a task's scene names a site.
    pub fn is_site(scene: &str) -> bool {
        scene.starts_with(SITE_NAME_PREFIX)
    }

    /// The name as tasks carry it.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for SiteName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// One thing wrong in a site file: where (the line, when the file's text is known, and the
/// field path) and what.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteProblem {
    pub line: Option<usize>,
    /// `waypoints[3].room`.
    pub field: String,
    pub message: String,
}

/// Everything wrong in a site file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.lines())]
pub struct SiteError {
    /// The file (or `site` for one given as text).
    pub source_name: String,
    pub problems: Vec<SiteProblem>,
}

impl SiteError {
    fn lines(&self) -> String {
        self.problems
            .iter()
            .map(|p| match p.line {
                Some(l) => format!("{}:{l}: {}: {}", self.source_name, p.field, p.message),
                None => format!("{}: {}: {}", self.source_name, p.field, p.message),
            })
            .collect::<Vec<_>>()
            .join("\n")
    }
}

/// A site point (x, y on the floor, z up) in sarp's world frame (x, z on the floor, y up):
/// `sarp_ros2::frame`, where the two frames are related.
pub fn to_world(x: f64, y: f64, z: f64) -> Point3<f64> {
    Point3::from(sarp_ros2::frame::point_from_ros([x, y, z]))
}

/// The inverse of [`to_world`]: (x, y, z) in the site's frame.
pub fn from_world(p: &Point3<f64>) -> [f64; 3] {
    sarp_ros2::frame::point_to_ros([p.x, p.y, p.z])
}

impl Site {
    /// Reads and validates a site file.
    pub fn load(path: &Path) -> Result<Site, WorldError> {
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Site::parse(&text, &path.display().to_string())?)
    }

    /// Parses and validates a site's JSON text; `source_name` names it in errors.
    pub fn parse(text: &str, source_name: &str) -> Result<Site, SiteError> {
        let site: Site = serde_json::from_str(text).map_err(|e| SiteError {
            source_name: source_name.into(),
            problems: vec![SiteProblem {
                line: Some(e.line()),
                field: "(syntax)".into(),
                message: e.to_string(),
            }],
        })?;
        let mut problems = site.problems();
        if problems.is_empty() {
            return Ok(site);
        }
        let lines = ElementLines::of(text);
        for p in &mut problems {
            p.line = lines.line_of(&p.field);
        }
        Err(SiteError {
            source_name: source_name.into(),
            problems,
        })
    }

    /// The site's JSON as sarp writes it (canonical: what its name hashes).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a site serialises") + "\n"
    }

    /// The site's name on the bus.
    pub fn name(&self) -> SiteName {
        let canonical = serde_json::to_string(self).expect("a site serialises");
        let digest = Sha256::digest(canonical.as_bytes());
        let hex: String = digest[..6].iter().map(|b| format!("{b:02x}")).collect();
        SiteName(format!("{SITE_NAME_PREFIX}{hex}"))
    }

    /// Everything wrong with the site, each naming its field (no lines: [`Site::parse`] adds
    /// them from the text).
    pub fn problems(&self) -> Vec<SiteProblem> {
        let mut out = Vec::new();
        let mut bad = |field: String, message: String| {
            out.push(SiteProblem {
                line: None,
                field,
                message,
            })
        };
        if self.format != SITE_FORMAT {
            bad(
                "format".into(),
                format!("is {}, this sarp reads {SITE_FORMAT}", self.format),
            );
        }
        if self.rooms.is_empty() {
            bad("rooms".into(), "a site needs at least one room".into());
        }
        let mut rooms = BTreeMap::new();
        for (i, r) in self.rooms.iter().enumerate() {
            if r.name.is_empty() {
                bad(format!("rooms[{i}].name"), "is empty".into());
            }
            if let Some(first) = rooms.insert(r.name.as_str(), i) {
                bad(
                    format!("rooms[{i}].name"),
                    format!("room {:?} is also rooms[{first}]", r.name),
                );
            }
            if RoomType::parse(&r.room_type).is_none() {
                bad(
                    format!("rooms[{i}].type"),
                    format!(
                        "unknown room type {:?}; known: {}",
                        r.room_type,
                        RoomType::ALL.map(|t| t.as_str()).join(", ")
                    ),
                );
            }
        }
        let mut waypoints: BTreeMap<&str, usize> = BTreeMap::new();
        let mut per_room = vec![0usize; self.rooms.len()];
        for (i, w) in self.waypoints.iter().enumerate() {
            if w.id.is_empty() {
                bad(format!("waypoints[{i}].id"), "is empty".into());
            }
            if let Some(first) = waypoints.insert(w.id.as_str(), i) {
                bad(
                    format!("waypoints[{i}].id"),
                    format!("waypoint {:?} is also waypoints[{first}]", w.id),
                );
            }
            match rooms.get(w.room.as_str()) {
                Some(&r) => per_room[r] += 1,
                None => bad(
                    format!("waypoints[{i}].room"),
                    format!("{:?} is not a room of the site", w.room),
                ),
            }
            for (f, v) in [("x", w.x), ("y", w.y), ("yaw", w.yaw)] {
                if !v.is_finite() {
                    bad(format!("waypoints[{i}].{f}"), format!("is {v}"));
                }
            }
        }
        for (r, n) in per_room.iter().enumerate() {
            if *n == 0 {
                bad(
                    format!("rooms[{r}]"),
                    format!("room {:?} has no waypoint", self.rooms[r].name),
                );
            }
        }
        let room_of = |id: &str| waypoints.get(id).map(|&i| self.waypoints[i].room.as_str());
        for (kind, list, across) in [("edges", &self.edges, false), ("doors", &self.doors, true)] {
            for (i, e) in list.iter().enumerate() {
                let ends = [("a", &e.a), ("b", &e.b)];
                let mut known = true;
                for (end, id) in ends {
                    if room_of(id).is_none() {
                        bad(
                            format!("{kind}[{i}].{end}"),
                            format!("waypoint {id:?} is not in the site"),
                        );
                        known = false;
                    }
                }
                if e.a == e.b {
                    bad(
                        format!("{kind}[{i}]"),
                        format!("joins waypoint {:?} to itself", e.a),
                    );
                }
                if let Some(d) = e.distance_m {
                    if !(d.is_finite() && d > 0.0) {
                        bad(
                            format!("{kind}[{i}].distance_m"),
                            format!("is {d}; a distance is a positive number of metres"),
                        );
                    }
                }
                if known {
                    let same = room_of(&e.a) == room_of(&e.b);
                    if across && same {
                        bad(
                            format!("{kind}[{i}]"),
                            format!(
                                "joins two waypoints of room {:?}: a door joins two rooms (use edges)",
                                room_of(&e.a).unwrap_or_default()
                            ),
                        );
                    } else if !across && !same {
                        bad(
                            format!("{kind}[{i}]"),
                            format!(
                                "joins rooms {:?} and {:?}: an edge stays in one room (use doors)",
                                room_of(&e.a).unwrap_or_default(),
                                room_of(&e.b).unwrap_or_default()
                            ),
                        );
                    }
                }
            }
        }
        let mut receptacles = BTreeSet::new();
        for (i, r) in self.receptacles.iter().enumerate() {
            if !receptacles.insert(r.id.as_str()) {
                bad(
                    format!("receptacles[{i}].id"),
                    format!("receptacle {:?} appears twice", r.id),
                );
            }
            if r.object_type.is_empty() {
                bad(format!("receptacles[{i}].type"), "is empty".into());
            }
            if !rooms.contains_key(r.room.as_str()) {
                bad(
                    format!("receptacles[{i}].room"),
                    format!("{:?} is not a room of the site", r.room),
                );
            }
            for (f, v) in [("x", r.x), ("y", r.y), ("z", r.z)] {
                if !v.is_finite() {
                    bad(format!("receptacles[{i}].{f}"), format!("is {v}"));
                }
            }
        }
        if out.is_empty() {
            if let Some(p) = self.disconnected() {
                out.push(p);
            }
        }
        out
    }

    /// The first waypoint that cannot be reached from the first one, if any.
    fn disconnected(&self) -> Option<SiteProblem> {
        let index: BTreeMap<&str, usize> = self
            .waypoints
            .iter()
            .enumerate()
            .map(|(i, w)| (w.id.as_str(), i))
            .collect();
        let n = self.waypoints.len();
        let mut adjacent = vec![Vec::new(); n];
        for e in self.edges.iter().chain(&self.doors) {
            let (a, b) = (index[e.a.as_str()], index[e.b.as_str()]);
            adjacent[a].push(b);
            adjacent[b].push(a);
        }
        let mut seen = vec![false; n];
        let mut stack = vec![0];
        seen[0] = n > 0;
        while let Some(i) = stack.pop() {
            for &j in &adjacent[i] {
                if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        let lost = seen.iter().position(|s| !s)?;
        let count = seen.iter().filter(|s| !**s).count();
        Some(SiteProblem {
            line: None,
            field: format!("waypoints[{lost}]"),
            message: format!(
                "waypoint {:?} (room {:?}) cannot be reached from {:?}: the site is not connected ({count} waypoint(s) cut off; add edges or doors)",
                self.waypoints[lost].id, self.waypoints[lost].room, self.waypoints[0].id
            ),
        })
    }

    /// The site's rooms as a building's: each room's waypoints (in file order) as a
    /// [`WaypointMap`], the doors between them, and the map of all locations, room by room.
    pub fn map(&self) -> Result<SiteMap, WorldError> {
        let problems = self.problems();
        if !problems.is_empty() {
            return Err(SiteError {
                source_name: self.name().to_string(),
                problems,
            }
            .into());
        }
        let mut rooms = Vec::with_capacity(self.rooms.len());
        let mut place: BTreeMap<&str, (usize, usize)> = BTreeMap::new();
        let mut ids = Vec::new();
        let mut yaw = Vec::new();
        for (r, room) in self.rooms.iter().enumerate() {
            let members: Vec<&SiteWaypoint> = self
                .waypoints
                .iter()
                .filter(|w| w.room == room.name)
                .collect();
            for (k, w) in members.iter().enumerate() {
                place.insert(&w.id, (r, k));
                ids.push(w.id.clone());
                yaw.push(w.yaw);
            }
            let positions: Vec<Point3<f64>> =
                members.iter().map(|w| to_world(w.x, w.y, 0.0)).collect();
            let edges: Vec<(usize, usize, f64)> = self
                .edges
                .iter()
                .filter(|e| place.get(e.a.as_str()).is_some_and(|p| p.0 == r))
                .map(|e| {
                    let (a, b) = (place[e.a.as_str()].1, place[e.b.as_str()].1);
                    (a, b, self.length(e))
                })
                .collect();
            let receptacles: Vec<Point3<f64>> = self
                .receptacles
                .iter()
                .filter(|c| c.room == room.name)
                .map(|c| to_world(c.x, c.y, c.z))
                .collect();
            rooms.push(WaypointMap::from_graph(positions, &edges, &receptacles));
        }
        let doors: Vec<Door> = self
            .doors
            .iter()
            .map(|d| Door {
                a: place[d.a.as_str()],
                b: place[d.b.as_str()],
                distance_m: self.length(d),
            })
            .collect();
        let refs: Vec<&WaypointMap> = rooms.iter().collect();
        let map = BuildingMap::from_rooms(&refs, &vec![Vector3::zeros(); rooms.len()], &doors);
        let name = self.name();
        Ok(SiteMap {
            rooms: self
                .rooms
                .iter()
                .zip(rooms)
                .map(|(r, w)| (format!("{name}/{}", r.name), w))
                .collect(),
            map,
            ids,
            yaw,
        })
    }

    /// An edge's or door's travel distance: the one given, else the straight line.
    pub fn length(&self, e: &SiteEdge) -> f64 {
        e.distance_m.unwrap_or_else(|| {
            let at = |id: &str| {
                let w = self
                    .waypoints
                    .iter()
                    .find(|w| w.id == id)
                    .expect("validated");
                (w.x, w.y)
            };
            let (a, b) = (at(&e.a), at(&e.b));
            ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
        })
    }

    /// The site of one AI2-THOR floor plan: one room, its waypoints and their adjacency with
    /// grid distances, its receptacles; `source` names the floor plan.
    pub fn from_scene(world: &World, scene: &str) -> Result<Site, WorldError> {
        let plan = world.floor_plan(scene)?;
        let w = world.waypoints(scene)?;
        let mut site = Site {
            format: SITE_FORMAT,
            title: format!("AI2-THOR {scene}"),
            frame: default_frame(),
            rooms: Vec::new(),
            waypoints: Vec::new(),
            edges: Vec::new(),
            doors: Vec::new(),
            receptacles: Vec::new(),
            source: Some(SiteSource::Scene(plan.name.clone())),
        };
        site.add_room(
            &plan.name,
            plan.room_type,
            w,
            &plan.receptacles,
            Vector3::zeros(),
        );
        Ok(site)
    }

    /// The site of a made building: a room per floor plan (placed at its offset), the
    /// building's doors; `source` is the building's bus name (a hand-edited building has none,
    /// and its site cannot be searched by simulated robots).
    pub fn from_building(world: &World, b: &Building) -> Result<Site, WorldError> {
        b.validate()?;
        let mut site = Site {
            format: SITE_FORMAT,
            title: format!("building of {} rooms, seed {}", b.rooms.len(), b.seed),
            frame: default_frame(),
            rooms: Vec::new(),
            waypoints: Vec::new(),
            edges: Vec::new(),
            doors: Vec::new(),
            receptacles: Vec::new(),
            source: b
                .bus_name(world)
                .ok()
                .map(|n| SiteSource::Building(n.to_string())),
        };
        for r in &b.rooms {
            let plan = world.floor_plan(&r.floor_plan)?;
            let room_type = RoomType::parse(&r.room_type).unwrap_or(plan.room_type);
            let offset = Vector3::new(r.offset_xz[0], 0.0, r.offset_xz[1]);
            site.add_room(
                &r.floor_plan,
                room_type,
                world.waypoints(&r.floor_plan)?,
                &plan.receptacles,
                offset,
            );
        }
        for d in &b.doors {
            site.doors.push(SiteEdge {
                a: waypoint_id(&b.rooms[d.a.0].floor_plan, d.a.1),
                b: waypoint_id(&b.rooms[d.b.0].floor_plan, d.b.1),
                distance_m: Some(d.distance_m),
            });
        }
        Ok(site)
    }

    fn add_room(
        &mut self,
        name: &str,
        room_type: RoomType,
        w: &WaypointMap,
        receptacles: &[crate::layout::Receptacle],
        offset: Vector3<f64>,
    ) {
        self.rooms.push(SiteRoom {
            name: name.into(),
            room_type: room_type.as_str().into(),
        });
        for i in 0..w.len() {
            let [x, y, _] = from_world(&(w.positions[i] + offset));
            self.waypoints.push(SiteWaypoint {
                id: waypoint_id(name, i),
                room: name.into(),
                x,
                y,
                yaw: 0.0,
            });
            for &j in w.neighbours(i) {
                if j > i {
                    self.edges.push(SiteEdge {
                        a: waypoint_id(name, i),
                        b: waypoint_id(name, j),
                        distance_m: Some(w.distance_m(i, j)),
                    });
                }
            }
        }
        for rec in receptacles {
            let [x, y, z] = from_world(&(rec.position + offset));
            self.receptacles.push(SiteReceptacle {
                id: rec.object_id.clone(),
                object_type: rec.object_type.clone(),
                room: name.into(),
                x,
                y,
                z,
            });
        }
    }

    /// The made building a generated site stands for, if it is one.
    pub fn source_building(&self) -> Option<Result<BuildingName, WorldError>> {
        match &self.source {
            Some(SiteSource::Building(n)) => Some(BuildingName::parse(n)),
            _ => None,
        }
    }
}

/// The id `sarp site from` gives waypoint `i` of a room: `FloorPlan1.3`.
fn waypoint_id(room: &str, i: usize) -> String {
    format!("{room}.{i}")
}

/// A site ready to plan on: what a building's plan needs (its map and every room's waypoints,
/// the rooms keyed `site:<hash>/<room>` for the policy cache), and each location's waypoint id
/// and yaw (location order: rooms in file order, each room's waypoints in file order).
#[derive(Debug, Clone)]
pub struct SiteMap {
    pub map: BuildingMap,
    pub rooms: Vec<(String, WaypointMap)>,
    pub ids: Vec<String>,
    pub yaw: Vec<f64>,
}

impl SiteMap {
    /// The pose a robot goes to at location `l`: (x, y, yaw) in the site's frame.
    pub fn goal(&self, l: usize) -> Option<(f64, f64, f64)> {
        let p = self.map.positions().get(l).copied()?;
        let [x, y, _] = from_world(&p);
        Some((x, y, *self.yaw.get(l)?))
    }
}

/// The line each array element of a top-level key starts on, read off the JSON text (serde
/// keeps no positions): `waypoints[3].room` is reported at the line of `waypoints`' fourth
/// element.
struct ElementLines {
    starts: BTreeMap<String, Vec<usize>>,
    keys: BTreeMap<String, usize>,
}

impl ElementLines {
    fn of(text: &str) -> ElementLines {
        let mut starts: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        let mut keys = BTreeMap::new();
        let (mut depth, mut line) = (0usize, 1usize);
        let mut key: Option<String> = None;
        let mut last_string = String::new();
        let mut chars = text.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '\n' => line += 1,
                '"' => {
                    let mut s = String::new();
                    while let Some(c) = chars.next() {
                        match c {
                            '\\' => {
                                chars.next();
                            }
                            '"' => break,
                            '\n' => line += 1,
                            c => s.push(c),
                        }
                    }
                    last_string = s;
                }
                ':' if depth == 1 => {
                    keys.insert(last_string.clone(), line);
                    key = Some(last_string.clone());
                }
                '{' | '[' => {
                    depth += 1;
                    if depth == 3 {
                        if let Some(k) = &key {
                            starts.entry(k.clone()).or_default().push(line);
                        }
                    }
                }
                '}' | ']' => depth = depth.saturating_sub(1),
                _ => {}
            }
        }
        ElementLines { starts, keys }
    }

    fn line_of(&self, field: &str) -> Option<usize> {
        let head = field.split('.').next().unwrap_or(field);
        match head.split_once('[') {
            Some((key, rest)) => {
                let i: usize = rest.trim_end_matches(']').parse().ok()?;
                self.starts.get(key)?.get(i).copied()
            }
            None => self.keys.get(head).copied(),
        }
    }
}

/// An SVG plan of a site: waypoints (labelled with their ids), edges, doors (red), receptacles
/// (squares), each room's name at its first waypoint.
pub fn svg(site: &Site, map: &SiteMap) -> String {
    let scale = 40.0;
    let pts: Vec<[f64; 2]> = site
        .waypoints
        .iter()
        .map(|w| [w.x, w.y])
        .chain(site.receptacles.iter().map(|r| [r.x, r.y]))
        .collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &pts {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let pad = 1.0;
    // The site's y points up the page.
    let x = |v: f64| (v - lo[0] + pad) * scale;
    let y = |v: f64| (hi[1] - v + pad) * scale;
    let (w, h) = (
        (hi[0] - lo[0] + 2.0 * pad) * scale,
        (hi[1] - lo[1] + 2.0 * pad) * scale,
    );
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    let at: BTreeMap<&str, (f64, f64)> = site
        .waypoints
        .iter()
        .map(|w| (w.id.as_str(), (w.x, w.y)))
        .collect();
    for (list, colour, width) in [(&site.edges, "#999", 1), (&site.doors, "#c0392b", 3)] {
        for e in list {
            let (a, b) = (at[e.a.as_str()], at[e.b.as_str()]);
            s += &format!(
                "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-width=\"{width}\"/>\n",
                x(a.0), y(a.1), x(b.0), y(b.1)
            );
        }
    }
    for r in &site.receptacles {
        s += &format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"6\" height=\"6\" fill=\"#e6a23c\"><title>{} ({})</title></rect>\n",
            x(r.x) - 3.0,
            y(r.y) - 3.0,
            xml(&r.id),
            xml(&r.object_type)
        );
    }
    for (l, id) in map.ids.iter().enumerate() {
        let (px, py) = at[id.as_str()];
        s += &format!(
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"#2c7fb8\"><title>{} (location {l})</title></circle>\n",
            x(px),
            y(py),
            xml(id)
        );
    }
    for room in &site.rooms {
        if let Some(w) = site.waypoints.iter().find(|w| w.room == room.name) {
            s += &format!(
                "<text x=\"{:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"12\">{} ({})</text>\n",
                x(w.x) + 6.0,
                y(w.y) - 6.0,
                xml(&room.name),
                xml(&room.room_type)
            );
        }
    }
    s += "</svg>\n";
    s
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_ROOMS: &str = r#"{
  "format": 1,
  "title": "test flat",
  "rooms": [
    {"name": "kitchen", "type": "kitchen"},
    {"name": "lounge", "type": "living_room"}
  ],
  "waypoints": [
    {"id": "k1", "room": "kitchen", "x": 0.0, "y": 0.0},
    {"id": "k2", "room": "kitchen", "x": 2.0, "y": 0.0, "yaw": 1.57},
    {"id": "l1", "room": "lounge", "x": 4.0, "y": 0.0}
  ],
  "edges": [
    {"a": "k1", "b": "k2"}
  ],
  "doors": [
    {"a": "k2", "b": "l1", "distance_m": 2.5}
  ],
  "receptacles": [
    {"id": "counter", "type": "CounterTop", "room": "kitchen", "x": 0.5, "y": 0.5, "z": 0.9}
  ]
}"#;

    fn problems(text: &str) -> Vec<String> {
        match Site::parse(text, "s.json") {
            Ok(_) => vec![],
            Err(e) => e.to_string().lines().map(String::from).collect(),
        }
    }

    #[test]
    fn a_valid_site_maps_room_by_room_with_distances_and_goals() {
        let site = Site::parse(TWO_ROOMS, "s.json").unwrap();
        let m = site.map().unwrap();
        assert_eq!(m.ids, ["k1", "k2", "l1"]);
        assert_eq!(m.rooms.len(), 2);
        assert!(m.rooms[0].0.starts_with("site:") && m.rooms[0].0.ends_with("/kitchen"));
        // The edge's straight line, then the door's given distance.
        assert!((m.map.distance_m(0, 1) - 2.0).abs() < 1e-12);
        assert!((m.map.distance_m(0, 2) - 4.5).abs() < 1e-12);
        assert_eq!(m.map.locations, [(0, 0), (0, 1), (1, 0)]);
        assert_eq!(m.goal(1), Some((2.0, 0.0, 1.57)));
        // A site point (x, y) is sarp's floor (x, z).
        assert_eq!(m.map.position(2), Point3::new(4.0, 0.0, 0.0));
        assert_eq!(m.rooms[0].1.sees[0], [0]);
    }

    #[test]
    fn the_name_hashes_content_not_layout() {
        let a = Site::parse(TWO_ROOMS, "s").unwrap();
        let squeezed: String = TWO_ROOMS.split_whitespace().collect::<Vec<_>>().join(" ");
        let b = Site::parse(&squeezed, "s").unwrap();
        assert_eq!(a.name(), b.name());
        assert!(a.name().as_str().starts_with("site:") && a.name().as_str().len() == 17);
        let moved = Site::parse(&TWO_ROOMS.replace("\"x\": 4.0", "\"x\": 4.5"), "s").unwrap();
        assert_ne!(a.name(), moved.name());
        assert_eq!(Site::parse(&a.to_json(), "s").unwrap(), a);
    }

    #[test]
    fn errors_name_the_line_and_the_field() {
        let p = problems(&TWO_ROOMS.replace("\"living_room\"", "\"garage\""));
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(
            p[0].starts_with("s.json:6: rooms[1].type: unknown room type \"garage\""),
            "{p:?}"
        );

        let p = problems(&TWO_ROOMS.replace(
            "{\"a\": \"k1\", \"b\": \"k2\"}",
            "{\"a\": \"k1\", \"b\": \"k9\"}",
        ));
        assert!(
            p[0].starts_with("s.json:14: edges[0].b: waypoint \"k9\" is not in the site"),
            "{p:?}"
        );

        let p = problems(
            &TWO_ROOMS
                .replace("\"id\": \"l1\"", "\"id\": \"k1\"")
                .replace("\"l1\"}", "\"k1\"}"),
        );
        assert!(
            p.iter().any(|l| l
                .starts_with("s.json:11: waypoints[2].id: waypoint \"k1\" is also waypoints[0]")),
            "{p:?}"
        );

        let p =
            problems(&TWO_ROOMS.replace("{\"a\": \"k2\", \"b\": \"l1\", \"distance_m\": 2.5}", ""));
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(
            p[0].starts_with(
                "s.json:11: waypoints[2]: waypoint \"l1\" (room \"lounge\") cannot be reached"
            ),
            "{p:?}"
        );

        let p = problems(&TWO_ROOMS.replace("\"room\": \"lounge\"", "\"room\": \"attic\""));
        assert!(
            p.iter()
                .any(|l| l.contains("waypoints[2].room: \"attic\" is not a room")),
            "{p:?}"
        );
        assert!(
            p.iter()
                .any(|l| l.contains("room \"lounge\" has no waypoint")),
            "{p:?}"
        );
    }

    #[test]
    fn doors_and_edges_keep_to_their_kind() {
        let p = problems(&TWO_ROOMS.replace("\"b\": \"l1\", \"distance_m\": 2.5", "\"b\": \"k1\""));
        assert!(
            p.iter()
                .any(|l| l.contains("doors[0]: joins two waypoints of room \"kitchen\"")),
            "{p:?}"
        );
        let p = problems(&TWO_ROOMS.replace(
            "{\"a\": \"k1\", \"b\": \"k2\"}",
            "{\"a\": \"k1\", \"b\": \"l1\"}",
        ));
        assert!(
            p.iter().any(|l| l.contains("edges[0]: joins rooms")),
            "{p:?}"
        );
        let p = problems(&TWO_ROOMS.replace("\"distance_m\": 2.5", "\"distance_m\": -1"));
        assert!(
            p.iter().any(|l| l.contains("doors[0].distance_m: is -1")),
            "{p:?}"
        );
    }

    #[test]
    fn syntax_errors_and_unknown_fields_name_their_line() {
        let p = problems(&TWO_ROOMS.replace("\"yaw\": 1.57", "\"yaw\": 1.57, \"height\": 2"));
        assert!(
            p[0].starts_with("s.json:10: (syntax): unknown field `height`"),
            "{p:?}"
        );
        let p = problems("{\"format\": 1,\n \"rooms\": [");
        assert!(p[0].starts_with("s.json:2: (syntax)"), "{p:?}");
        let p = problems(&TWO_ROOMS.replace("\"format\": 1", "\"format\": 2"));
        assert!(p[0].starts_with("s.json:2: format: is 2"), "{p:?}");
    }
}
