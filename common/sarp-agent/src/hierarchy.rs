//! The hierarchical plan of a building (`docs/design.md` §8): past a flat POMDP's reach (a
//! building has tens to hundreds of waypoints), a room-level choice, then the room's own
//! waypoint POMDP.
//!
//! # The room-level choice
//!
//! For a robot at location `l`, every room `R` gets the index
//! `m_R / (travel(l, R) + sweep(R))`: `m_R` is `b'`'s mass on `R`'s waypoints,
//! `travel(l, R)` the cost of the shortest path from `l` to `R`'s nearest waypoint (0 in the
//! robot's own room) and `sweep(R)` the cost of looking once at each of `R`'s waypoints, each a
//! move away (`n_R * (look + move)`). The room with the largest index is chosen (ties: the
//! robot's own room, then the lower index): the classic "probability found per unit cost" rule
//! of search theory, at the level of rooms. A robot outside the chosen room takes the next hop
//! of the shortest path to it; it looks on the way, like every `go`.
//!
//! # The room's policy
//!
//! Inside the chosen room the robot acts by the room's own POMDP (the one-room model of Table
//! I), solved offline once per (floor plan, target rates) and cached by the [`Planner`], on
//! `b'` restricted to the room and renormalised. The room's policy knows only the room, so a
//! report it asks for is made only where the building's belief supports it
//! ([`HierarchicalPlan::report_mass`]: more than half the mass, where the paper's +100/-100
//! make a report worth more than nothing); otherwise the robot looks there again. Solving is
//! deterministic (a backup budget, not a clock), so the plan is too.

use crate::cache::Planner;
use crate::error::AgentError;
use crate::plan::Plan;
use sarp_pomdp::target_search::{SearchAction, TargetSearchParams};
use sarp_world::{BuildingMap, SearchMap, WaypointMap};
use std::sync::Arc;

/// The waypoint a room's policy is solved from: one policy per (room, target rates), used
/// wherever the robot stands in the room (the belief tree of a localised robot covers the
/// room's waypoints).
pub const ROOM_POLICY_START: usize = 0;

/// One room as the plan sees it.
#[derive(Debug, Clone)]
struct RoomPart {
    floor_plan: String,
    /// Index of its first location in the building.
    first: usize,
    waypoints: WaypointMap,
}

/// A building's plan for one target class: the room-level choice and the rooms' policies.
#[derive(Debug)]
pub struct HierarchicalPlan {
    map: Arc<BuildingMap>,
    rooms: Vec<RoomPart>,
    room_of: Vec<usize>,
    planner: Arc<Planner>,
    q: (u32, u32),
    params: TargetSearchParams,
}

impl HierarchicalPlan {
    /// The plan of `map` (whose rooms are `rooms`: (floor plan, its waypoints), in building
    /// order) for a target class with quantised rates `q`.
    pub fn new(
        map: Arc<BuildingMap>,
        rooms: Vec<(String, WaypointMap)>,
        planner: Arc<Planner>,
        q: (u32, u32),
    ) -> Result<Self, AgentError> {
        let n = map.len();
        let mut parts = Vec::with_capacity(rooms.len());
        let mut first = 0;
        for (floor_plan, waypoints) in rooms {
            let len = waypoints.len();
            parts.push(RoomPart {
                floor_plan,
                first,
                waypoints,
            });
            first += len;
        }
        if first != n || map.locations.len() != n {
            return Err(AgentError::Building(format!(
                "the rooms have {first} waypoints, the building map {n} locations"
            )));
        }
        // Locations are room by room, in the rooms' order (as `BuildingMap` lays them out).
        let mut room_of = Vec::with_capacity(n);
        for (r, part) in parts.iter().enumerate() {
            for w in 0..part.waypoints.len() {
                if map.locations[part.first + w] != (r, w) {
                    return Err(AgentError::Building(format!(
                        "location {} is {:?}, not waypoint {w} of room {r}",
                        part.first + w,
                        map.locations[part.first + w]
                    )));
                }
                room_of.push(r);
            }
        }
        let params = planner.params(&*map, q, 0);
        Ok(Self {
            map,
            rooms: parts,
            room_of,
            planner,
            q,
            params,
        })
    }

    /// The building the plan is for.
    pub fn map(&self) -> &BuildingMap {
        &self.map
    }

    /// Rooms of the building.
    pub fn rooms(&self) -> usize {
        self.rooms.len()
    }

    /// The room of location `l`.
    pub fn room_of(&self, l: usize) -> Option<usize> {
        self.room_of.get(l).copied()
    }

    /// Solves every room's policy now (they are otherwise solved on first use), so that a
    /// caller can time the offline part and the search runs on cached policies only.
    pub fn solve_all(&self) -> Result<(), AgentError> {
        for room in &self.rooms {
            self.planner
                .policy(&room.floor_plan, &room.waypoints, self.q, ROOM_POLICY_START)?;
        }
        Ok(())
    }

    /// The least mass a location must hold for a report of it: where the paper's rewards
    /// (+100 right, -100 wrong) make a report worth more than nothing,
    /// `p * correct + (1 - p) * wrong > 0`.
    pub fn report_mass(&self) -> f64 {
        let (c, w) = (self.params.correct_report, self.params.wrong_report);
        if c > w {
            (-w / (c - w)).clamp(0.0, 1.0)
        } else {
            0.5
        }
    }

    fn move_cost(&self, d: f64) -> f64 {
        self.params.move_cost * d / self.params.unit_distance
    }

    /// The room-level choice (see the module doc) for a robot at `at` on `acting`.
    pub fn choose_room(&self, acting: &[f64], at: usize) -> usize {
        let here = self.room_of[at];
        let mut mass = vec![0.0; self.rooms.len()];
        for (l, &p) in acting.iter().enumerate() {
            if let Some(&r) = self.room_of.get(l) {
                mass[r] += p;
            }
        }
        let index = |r: usize| {
            let room = &self.rooms[r];
            let n = room.waypoints.len();
            let travel = if r == here {
                0.0
            } else {
                (room.first..room.first + n)
                    .map(|l| self.map.distance_m(at, l))
                    .fold(f64::INFINITY, f64::min)
            };
            let sweep = n as f64 * (self.params.stay_cost + self.params.move_cost);
            mass[r] / (self.move_cost(travel) + sweep)
        };
        let mut best = here;
        let mut best_index = index(here);
        for r in 0..self.rooms.len() {
            let i = index(r);
            if i > best_index {
                best = r;
                best_index = i;
            }
        }
        best
    }

    /// The neighbour of `at` on a shortest path to room `r`'s nearest waypoint.
    fn next_hop(&self, at: usize, r: usize) -> usize {
        let room = &self.rooms[r];
        let goal = (room.first..room.first + room.waypoints.len())
            .min_by(|&a, &b| {
                self.map
                    .distance_m(at, a)
                    .total_cmp(&self.map.distance_m(at, b))
            })
            .unwrap_or(at);
        self.map
            .neighbours(at)
            .into_iter()
            .min_by(|&a, &b| {
                let da = self.map.distance_m(at, a) + self.map.distance_m(a, goal);
                let db = self.map.distance_m(at, b) + self.map.distance_m(b, goal);
                da.total_cmp(&db)
            })
            .unwrap_or(at)
    }
}

impl Plan for HierarchicalPlan {
    fn len(&self) -> usize {
        self.map.len()
    }

    fn params(&self) -> &TargetSearchParams {
        &self.params
    }

    fn likelihood(&self, j: usize, at: usize, detected: bool) -> Result<Vec<f64>, AgentError> {
        let n = self.map.len();
        if at >= n || j >= n {
            return Err(AgentError::Waypoint {
                waypoint: at.max(j),
                waypoints: n,
            });
        }
        let (tpr, fpr) = (self.params.tpr, self.params.fpr);
        Ok((0..n)
            .map(|e| match (e == at, detected) {
                (true, true) => tpr,
                (true, false) => 1.0 - tpr,
                (false, true) => fpr,
                (false, false) => 1.0 - fpr,
            })
            .collect())
    }

    fn neighbours(&self, i: usize) -> Vec<usize> {
        self.map.neighbours(i)
    }

    fn distance_m(&self, i: usize, j: usize) -> f64 {
        self.map.distance_m(i, j)
    }

    fn act(&self, acting: &[f64], at: usize) -> Result<SearchAction, AgentError> {
        let n = self.map.len();
        if at >= n {
            return Err(AgentError::Waypoint {
                waypoint: at,
                waypoints: n,
            });
        }
        if acting.len() != n {
            return Err(AgentError::BeliefLength {
                entries: acting.len(),
                locations: n,
            });
        }
        let r = self.choose_room(acting, at);
        if r != self.room_of[at] {
            return Ok(SearchAction::Go(self.next_hop(at, r)));
        }
        let room = &self.rooms[r];
        let len = room.waypoints.len();
        let local = at - room.first;
        let solved =
            self.planner
                .policy(&room.floor_plan, &room.waypoints, self.q, ROOM_POLICY_START)?;
        let mut b: Vec<f64> = acting[room.first..room.first + len].to_vec();
        let inside: f64 = b.iter().sum();
        if inside > 0.0 {
            for x in &mut b {
                *x /= inside;
            }
        } else {
            b = vec![1.0 / len as f64; len];
        }
        Ok(match solved.act(&b, local)? {
            SearchAction::Go(j) => SearchAction::Go(room.first + j.min(len - 1)),
            SearchAction::Report(j) => {
                let l = room.first + j.min(len - 1);
                if acting[l] >= self.report_mass() {
                    SearchAction::Report(l)
                } else {
                    // The room is sure, the building is not: look (or go) there again.
                    SearchAction::Go(self.toward(at, l, &[]).unwrap_or(at))
                }
            }
        })
    }
}
