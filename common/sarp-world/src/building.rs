//! Buildings (`docs/design.md` §8): several iTHOR rooms laid out on one plan and joined by
//! doors, so that a search spans rooms. Each room keeps its own waypoints (and so its own
//! offline policy), translated into the building frame; a door joins two adjacent rooms
//! through their nearest waypoints. Which held-out floor plans make a building, and where they
//! go, is deterministic per seed and saved as a small JSON file: a building is a reproducible
//! map that any command can load.
//!
//! [`BuildingMap`] is the building as one set of search locations (a [`SearchMap`]): room
//! waypoints in room order, adjacency inside rooms plus the doors, and shortest-path distances
//! over both.

use crate::error::WorldError;
use crate::layout::RoomType;
use crate::search_map::SearchMap;
use crate::split::{eval_floor_plans, floor_plans_of, Split};
use crate::waypoints::WaypointMap;
use crate::world::World;
use nalgebra::{Point3, Vector3};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file format's version.
pub const BUILDING_FORMAT: u32 = 1;

/// Space between two rooms on the plan (metres): the wall a door goes through.
pub const ROOM_GAP_M: f64 = 1.0;

/// One room of a building.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    pub floor_plan: String,
    pub room_type: String,
    /// Added to the floor plan's (x, z) coordinates to place it in the building frame.
    pub offset_xz: [f64; 2],
    /// Its waypoints (as `WaypointMap::select` chooses them), for a reader without the data.
    pub waypoints: usize,
}

/// A door: waypoint `a.1` of room `a.0` to waypoint `b.1` of room `b.0`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Door {
    pub a: (usize, usize),
    pub b: (usize, usize),
    /// Travel distance through the door (metres).
    pub distance_m: f64,
}

/// A building: rooms, their placement and the doors between them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Building {
    pub format: u32,
    pub seed: u64,
    pub rooms: Vec<Room>,
    pub doors: Vec<Door>,
}

fn bad(message: String) -> WorldError {
    WorldError::Building(message)
}

impl Building {
    /// `rooms` held-out floor plans, one of each room type in turn (kitchen, living room,
    /// bedroom, bathroom, then again), drawn from `seed`, laid out on a grid of
    /// `ceil(sqrt(rooms))` columns; adjacent rooms on the grid are joined by a door between
    /// their nearest waypoints.
    pub fn make(world: &World, rooms: usize, seed: u64) -> Result<Self, WorldError> {
        Self::make_from(world, rooms, seed, Split::Eval)
    }

    /// [`Building::make`] from the floor plans of `split`: the training plans' buildings are
    /// where a building method's choices may be tuned, the held-out ones where it is measured.
    pub fn make_from(
        world: &World,
        rooms: usize,
        seed: u64,
        split: Split,
    ) -> Result<Self, WorldError> {
        if rooms == 0 {
            return Err(bad("a building needs at least one room".into()));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4255_494C_4449_4E47);
        let names: Vec<String> = match split {
            Split::Eval => eval_floor_plans(),
            Split::Train => floor_plans_of(world.layouts(), Split::Train)
                .into_iter()
                .map(|p| p.name.clone())
                .collect(),
        };
        let mut pools: Vec<Vec<String>> = RoomType::ALL
            .iter()
            .map(|rt| {
                let mut v: Vec<String> = names
                    .iter()
                    .filter(|p| world.floor_plan(p).is_ok_and(|f| f.room_type == *rt))
                    .cloned()
                    .collect();
                v.shuffle(&mut rng);
                v
            })
            .collect();
        let cols = (rooms as f64).sqrt().ceil() as usize;
        let mut out = Vec::with_capacity(rooms);
        let mut maps = Vec::with_capacity(rooms);
        // Cell size: the largest room's extent, plus the gap.
        let mut chosen = Vec::with_capacity(rooms);
        for i in 0..rooms {
            let t = i % RoomType::ALL.len();
            let pool = &mut pools[t];
            if pool.is_empty() {
                return Err(bad(format!(
                    "not enough held-out {} floor plans for {rooms} rooms",
                    RoomType::ALL[t].as_str()
                )));
            }
            // Repeat types by reusing the pool in its shuffled order.
            let name = pool[(i / RoomType::ALL.len()) % pool.len()].clone();
            chosen.push(name);
        }
        let mut cell = [0.0f64; 2];
        let mut bounds = Vec::with_capacity(rooms);
        for name in &chosen {
            let plan = world.floor_plan(name)?;
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for p in &plan.reachable_xz {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            for k in 0..2 {
                cell[k] = cell[k].max(hi[k] - lo[k]);
            }
            bounds.push(lo);
        }
        for (i, name) in chosen.iter().enumerate() {
            let plan = world.floor_plan(name)?;
            let (r, c) = (i / cols, i % cols);
            let offset_xz = [
                c as f64 * (cell[0] + ROOM_GAP_M) - bounds[i][0],
                r as f64 * (cell[1] + ROOM_GAP_M) - bounds[i][1],
            ];
            let w = world.waypoints(name)?;
            maps.push(w);
            out.push(Room {
                floor_plan: name.clone(),
                room_type: plan.room_type.as_str().to_owned(),
                offset_xz,
                waypoints: w.len(),
            });
        }
        let mut doors = Vec::new();
        for i in 0..rooms {
            let c = i % cols;
            let right = (c + 1 < cols && i + 1 < rooms).then_some(i + 1);
            let below = (i + cols < rooms).then_some(i + cols);
            for j in [right, below].into_iter().flatten() {
                let mut best: Option<Door> = None;
                for (wa, pa) in maps[i].positions.iter().enumerate() {
                    for (wb, pb) in maps[j].positions.iter().enumerate() {
                        let d = (place(pa, &out[i]) - place(pb, &out[j])).norm();
                        if best.as_ref().is_none_or(|b| d < b.distance_m) {
                            best = Some(Door {
                                a: (i, wa),
                                b: (j, wb),
                                distance_m: d,
                            });
                        }
                    }
                }
                doors.extend(best);
            }
        }
        Ok(Self {
            format: BUILDING_FORMAT,
            seed,
            rooms: out,
            doors,
        })
    }

    /// Checks that the building is one connected map whose doors name existing waypoints.
    pub fn validate(&self) -> Result<(), WorldError> {
        if self.format != BUILDING_FORMAT {
            return Err(bad(format!(
                "format {} (this build reads format {BUILDING_FORMAT})",
                self.format
            )));
        }
        if self.rooms.is_empty() {
            return Err(bad("no rooms".into()));
        }
        for (k, d) in self.doors.iter().enumerate() {
            for (room, w) in [d.a, d.b] {
                let Some(r) = self.rooms.get(room) else {
                    return Err(bad(format!(
                        "doors[{k}] names room {room} of {}",
                        self.rooms.len()
                    )));
                };
                if w >= r.waypoints {
                    return Err(bad(format!(
                        "doors[{k}] names waypoint {w} of {} ({} waypoints)",
                        r.floor_plan, r.waypoints
                    )));
                }
            }
            if !(d.distance_m.is_finite() && d.distance_m >= 0.0) {
                return Err(bad(format!("doors[{k}].distance_m = {}", d.distance_m)));
            }
        }
        // Rooms joined by doors form one component.
        let n = self.rooms.len();
        let mut seen = vec![false; n];
        let mut stack = vec![0];
        seen[0] = true;
        while let Some(r) = stack.pop() {
            for d in &self.doors {
                for (x, y) in [(d.a.0, d.b.0), (d.b.0, d.a.0)] {
                    if x == r && !seen[y] {
                        seen[y] = true;
                        stack.push(y);
                    }
                }
            }
        }
        if let Some(r) = seen.iter().position(|s| !s) {
            return Err(bad(format!(
                "room {r} ({}) has no door to the others",
                self.rooms[r].floor_plan
            )));
        }
        Ok(())
    }

    /// Reads and validates a building file.
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        let b: Building =
            serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        b.validate()
            .map_err(|e| bad(format!("{}: {e}", path.display())))?;
        Ok(b)
    }

    /// Writes the building as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<(), WorldError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| bad(e.to_string()))?;
        std::fs::write(path, text + "\n").map_err(|e| bad(format!("{}: {e}", path.display())))
    }

    /// Every room's (floor plan, waypoints), in building order: what a hierarchical plan
    /// needs besides the map.
    pub fn room_waypoints(&self, world: &World) -> Result<Vec<(String, WaypointMap)>, WorldError> {
        self.rooms
            .iter()
            .map(|r| {
                Ok((
                    r.floor_plan.clone(),
                    world.waypoints(&r.floor_plan)?.clone(),
                ))
            })
            .collect()
    }

    /// The building's search locations, with every room's waypoints from the world.
    pub fn map(&self, world: &World) -> Result<BuildingMap, WorldError> {
        self.validate()?;
        let mut rooms = Vec::with_capacity(self.rooms.len());
        for r in &self.rooms {
            let w: &WaypointMap = world.waypoints(&r.floor_plan)?;
            if w.len() != r.waypoints {
                return Err(bad(format!(
                    "{} has {} waypoints here, the file says {}",
                    r.floor_plan,
                    w.len(),
                    r.waypoints
                )));
            }
            rooms.push(w);
        }
        Ok(BuildingMap::new(self, &rooms))
    }
}

/// The prefix of a building's name on the bus.
pub const BUS_NAME_PREFIX: &str = "building:";

/// A building as the bus names it: a task's `scene` string `building:<rooms>:<seed>`, which
/// every service that has the world turns back into the building with
/// [`Building::make`]`(world, rooms, seed)`. Only made buildings have a name: a hand-edited
/// file is not what `make` gives and cannot be sent on the bus ([`Building::bus_name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BuildingName {
    pub rooms: usize,
    pub seed: u64,
}

impl BuildingName {
    /// Whether a task's scene names a building (rather than a floor plan); a scene that does
    /// may still be malformed ([`BuildingName::parse`] says why).
    pub fn is_building(scene: &str) -> bool {
        scene.starts_with(BUS_NAME_PREFIX)
    }

    /// Parses `building:<rooms>:<seed>` (rooms at least 1, both decimal).
    pub fn parse(scene: &str) -> Result<Self, WorldError> {
        let err = |why: &str| {
            bad(format!(
                "scene {scene:?} is not a building name ({why}); expected building:<rooms>:<seed>, e.g. building:4:7"
            ))
        };
        let rest = scene
            .strip_prefix(BUS_NAME_PREFIX)
            .ok_or_else(|| err("it does not start with \"building:\""))?;
        let (rooms, seed) = rest
            .split_once(':')
            .ok_or_else(|| err("no seed after the room count"))?;
        let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
        if !digits(rooms) {
            return Err(err("the room count is not a number"));
        }
        if !digits(seed) {
            return Err(err("the seed is not a number"));
        }
        let rooms: usize = rooms
            .parse()
            .map_err(|_| err("the room count is too large"))?;
        let seed: u64 = seed.parse().map_err(|_| err("the seed is too large"))?;
        if rooms == 0 {
            return Err(err("a building needs at least one room"));
        }
        Ok(Self { rooms, seed })
    }

    /// The building this name stands for.
    pub fn make(&self, world: &World) -> Result<Building, WorldError> {
        Building::make(world, self.rooms, self.seed)
    }
}

impl std::fmt::Display for BuildingName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{BUS_NAME_PREFIX}{}:{}", self.rooms, self.seed)
    }
}

impl std::str::FromStr for BuildingName {
    type Err = WorldError;
    fn from_str(s: &str) -> Result<Self, WorldError> {
        Self::parse(s)
    }
}

impl Building {
    /// The building's name on the bus, once checked that [`Building::make`] with its room
    /// count and seed gives exactly this building (every service rebuilds it from the name).
    pub fn bus_name(&self, world: &World) -> Result<BuildingName, WorldError> {
        let name = BuildingName {
            rooms: self.rooms.len(),
            seed: self.seed,
        };
        let made = name.make(world)?;
        if made != *self {
            return Err(bad(format!(
                "this building is not the one `sarp building make --rooms {} --seed {}` makes (edited by hand?); a hand-edited building cannot be sent on the bus yet: the services rebuild a building from its room count and seed",
                name.rooms, name.seed
            )));
        }
        Ok(name)
    }
}

#[cfg(test)]
mod name_tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        let n = BuildingName { rooms: 4, seed: 7 };
        assert_eq!(n.to_string(), "building:4:7");
        assert_eq!(BuildingName::parse("building:4:7").unwrap(), n);
        assert_eq!("building:16:0".parse::<BuildingName>().unwrap().rooms, 16);
        let big = format!("building:1:{}", u64::MAX);
        assert_eq!(BuildingName::parse(&big).unwrap().seed, u64::MAX);
        assert!(BuildingName::is_building("building:4:7"));
        assert!(!BuildingName::is_building("FloorPlan1"));
    }

    #[test]
    fn malformed_names_say_why() {
        for (name, why) in [
            ("FloorPlan1", "does not start"),
            ("building:", "no seed"),
            ("building:4", "no seed"),
            ("building::7", "room count is not a number"),
            ("building:four:7", "room count is not a number"),
            ("building:-4:7", "room count is not a number"),
            ("building:4:", "seed is not a number"),
            ("building:4:7:1", "seed is not a number"),
            ("building:4: 7", "seed is not a number"),
            ("building:4:+7", "seed is not a number"),
            ("building:0:7", "at least one room"),
            ("building:4:99999999999999999999999", "seed is too large"),
            (
                "building:99999999999999999999999:1",
                "room count is too large",
            ),
        ] {
            let e = BuildingName::parse(name).unwrap_err().to_string();
            assert!(e.contains(why), "{name}: {e}");
            assert!(e.contains("building:<rooms>:<seed>"), "{name}: {e}");
        }
    }
}

fn place(p: &Point3<f64>, room: &Room) -> Point3<f64> {
    p + Vector3::new(room.offset_xz[0], 0.0, room.offset_xz[1])
}

/// A building as one set of search locations: every room's waypoints (room by room), their
/// adjacency plus the doors, and shortest-path distances.
#[derive(Debug, Clone)]
pub struct BuildingMap {
    /// For each location, (room, waypoint in that room).
    pub locations: Vec<(usize, usize)>,
    positions: Vec<Point3<f64>>,
    adjacent: Vec<Vec<usize>>,
    distance: Vec<Vec<f64>>,
    offsets: Vec<Vector3<f64>>,
}

impl BuildingMap {
    fn new(b: &Building, rooms: &[&WaypointMap]) -> Self {
        let offsets: Vec<Vector3<f64>> = b
            .rooms
            .iter()
            .map(|r| Vector3::new(r.offset_xz[0], 0.0, r.offset_xz[1]))
            .collect();
        Self::from_rooms(rooms, &offsets, &b.doors)
    }

    /// The map of rooms (each its waypoints, in the room's own frame, placed at its offset)
    /// joined by doors: a made building's, or a site's (every offset zero: a site's waypoints
    /// are in its own frame already).
    pub fn from_rooms(rooms: &[&WaypointMap], offsets: &[Vector3<f64>], doors: &[Door]) -> Self {
        let mut locations = Vec::new();
        let mut first = Vec::with_capacity(rooms.len());
        let mut positions = Vec::new();
        for (r, w) in rooms.iter().enumerate() {
            first.push(locations.len());
            for i in 0..w.len() {
                locations.push((r, i));
                positions.push(w.positions[i] + offsets[r]);
            }
        }
        let n = locations.len();
        let mut adjacent = vec![Vec::new(); n];
        let mut edge = vec![vec![f64::INFINITY; n]; n];
        for (r, w) in rooms.iter().enumerate() {
            for i in 0..w.len() {
                for &j in w.neighbours(i) {
                    let (a, c) = (first[r] + i, first[r] + j);
                    adjacent[a].push(c);
                    edge[a][c] = w.distance_m(i, j);
                }
            }
        }
        for d in doors {
            let (a, c) = (first[d.a.0] + d.a.1, first[d.b.0] + d.b.1);
            adjacent[a].push(c);
            adjacent[c].push(a);
            edge[a][c] = edge[a][c].min(d.distance_m);
            edge[c][a] = edge[c][a].min(d.distance_m);
        }
        for a in &mut adjacent {
            a.sort_unstable();
            a.dedup();
        }
        // All-pairs shortest paths (Floyd-Warshall; buildings have at most a few hundred
        // locations).
        let mut distance = edge;
        for (i, row) in distance.iter_mut().enumerate() {
            row[i] = 0.0;
        }
        for k in 0..n {
            let through = distance[k].clone();
            for row in distance.iter_mut() {
                let dik = row[k];
                if !dik.is_finite() {
                    continue;
                }
                for (d, via) in row.iter_mut().zip(&through) {
                    if dik + via < *d {
                        *d = dik + via;
                    }
                }
            }
        }
        Self {
            locations,
            positions,
            adjacent,
            distance,
            offsets: offsets.to_vec(),
        }
    }

    /// The location an object at `p` (building frame) belongs to: the nearest one (floor
    /// distance, ties to the lower index) within `VISIBILITY_M`, as in a room
    /// (`WaypointMap::assign`); `None` when no location sees it.
    pub fn assign(&self, p: &Point3<f64>) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (i, w) in self.positions.iter().enumerate() {
            let d = crate::waypoints::floor_distance(w, p);
            if d <= crate::waypoints::VISIBILITY_M && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i));
            }
        }
        best.map(|(_, i)| i)
    }

    /// [`BuildingMap::assign`] among the locations of one room.
    pub fn assign_in_room(&self, p: &Point3<f64>, room: usize) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (i, w) in self.positions.iter().enumerate() {
            if self.locations[i].0 != room {
                continue;
            }
            let d = crate::waypoints::floor_distance(w, p);
            if d <= crate::waypoints::VISIBILITY_M && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i));
            }
        }
        best.map(|(_, i)| i)
    }

    /// The location of waypoint `w` of room `room`.
    pub fn location(&self, room: usize, w: usize) -> Option<usize> {
        self.locations.iter().position(|&l| l == (room, w))
    }

    /// Whether every location can reach every other.
    pub fn is_connected(&self) -> bool {
        self.distance
            .iter()
            .all(|row| row.iter().all(|d| d.is_finite()))
    }
}

impl SearchMap for BuildingMap {
    fn len(&self) -> usize {
        self.locations.len()
    }
    fn position(&self, i: usize) -> Point3<f64> {
        self.positions[i]
    }
    fn neighbours(&self, i: usize) -> Vec<usize> {
        self.adjacent.get(i).cloned().unwrap_or_default()
    }
    fn distance_m(&self, i: usize, j: usize) -> f64 {
        self.distance
            .get(i)
            .and_then(|r| r.get(j))
            .copied()
            .unwrap_or(f64::INFINITY)
    }
    /// Within location `i`'s own room, as the room's truth is assigned (walls stop a view).
    fn detected_at(&self, g: &sarp_wire::LocalSceneGraph, label: &str, i: usize) -> bool {
        let Some(&(room, _)) = self.locations.get(i) else {
            return false;
        };
        g.detections.iter().any(|d| {
            d.label == label && self.assign_in_room(&(g.pose * d.centroid_camera), room) == Some(i)
        })
    }
    fn frame(&self, i: usize) -> (usize, Vector3<f64>) {
        match self.locations.get(i) {
            Some(&(room, _)) => (room, self.offsets[room]),
            None => (0, Vector3::zeros()),
        }
    }
}

/// An SVG plan of a building: rooms (their reachable cells' bounding boxes), waypoints,
/// edges inside rooms and doors.
pub fn svg(b: &Building, world: &World, map: &BuildingMap) -> Result<String, WorldError> {
    let scale = 40.0;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut boxes = Vec::new();
    for r in &b.rooms {
        let plan = world.floor_plan(&r.floor_plan)?;
        let (mut a, mut c) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &plan.reachable_xz {
            for k in 0..2 {
                a[k] = a[k].min(p[k] + r.offset_xz[k]);
                c[k] = c[k].max(p[k] + r.offset_xz[k]);
            }
        }
        for k in 0..2 {
            lo[k] = lo[k].min(a[k]);
            hi[k] = hi[k].max(c[k]);
        }
        boxes.push((a, c, r));
    }
    let pad = 1.0;
    let x = |v: f64| (v - lo[0] + pad) * scale;
    let y = |v: f64| (v - lo[1] + pad) * scale;
    let (w, h) = (x(hi[0] + pad), y(hi[1] + pad));
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.0}\" height=\"{h:.0}\" viewBox=\"0 0 {w:.0} {h:.0}\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    for (a, c, r) in &boxes {
        s += &format!(
            "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"#f3f3f3\" stroke=\"#777\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" font-family=\"sans-serif\" font-size=\"12\">{} ({})</text>\n",
            x(a[0]), y(a[1]), (c[0] - a[0]) * scale, (c[1] - a[1]) * scale,
            x(a[0]) + 4.0, y(a[1]) + 14.0, r.floor_plan, r.room_type
        );
    }
    let door_pairs: Vec<(usize, usize)> = {
        let mut first = Vec::new();
        let mut k = 0;
        for r in &b.rooms {
            first.push(k);
            k += r.waypoints;
        }
        b.doors
            .iter()
            .map(|d| (first[d.a.0] + d.a.1, first[d.b.0] + d.b.1))
            .collect()
    };
    for i in 0..map.len() {
        for j in map.neighbours(i) {
            if j > i {
                let door = door_pairs.contains(&(i, j)) || door_pairs.contains(&(j, i));
                let (p, q) = (map.position(i), map.position(j));
                s += &format!(
                    "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{}\" stroke-width=\"{}\"/>\n",
                    x(p.x), y(p.z), x(q.x), y(q.z),
                    if door { "#c0392b" } else { "#999" },
                    if door { 3 } else { 1 }
                );
            }
        }
    }
    for i in 0..map.len() {
        let p = map.position(i);
        s += &format!(
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"4\" fill=\"#2c7fb8\"/>\n",
            x(p.x),
            y(p.z)
        );
    }
    s += "</svg>\n";
    Ok(s)
}
