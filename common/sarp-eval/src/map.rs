//! The search locations a trial runs on: a floor plan's waypoints, or H-2's three-waypoint
//! sub-map of them. Agents only use this interface, so the same loop serves both.

use nalgebra::Point3;
use sarp_wire::LocalSceneGraph;
pub use sarp_world::SearchMap;
use sarp_world::{target_detected_at, WaypointMap};

/// Some waypoints of a floor plan, with the adjacency among them (kept from the full map,
/// plus an edge between two chosen waypoints that are otherwise unconnected within the
/// sub-map, so that every location stays reachable) and the full map's distances. A detection
/// belongs to sub-map location `i` when the full map assigns it to the waypoint `i` stands for.
#[derive(Debug, Clone)]
pub struct SubMap<'a> {
    pub full: &'a WaypointMap,
    /// `members[i]`: the full map's index of location `i`.
    pub members: Vec<usize>,
    adjacent: Vec<Vec<usize>>,
}

impl<'a> SubMap<'a> {
    pub fn new(full: &'a WaypointMap, members: Vec<usize>) -> Self {
        let n = members.len();
        let mut adjacent = vec![Vec::new(); n];
        for i in 0..n {
            for j in 0..n {
                if i != j && full.is_adjacent(members[i], members[j]) {
                    adjacent[i].push(j);
                }
            }
        }
        // Connect components by their closest pair until connected.
        loop {
            let mut comp = vec![usize::MAX; n];
            let mut c = 0;
            for s in 0..n {
                if comp[s] != usize::MAX {
                    continue;
                }
                let mut stack = vec![s];
                comp[s] = c;
                while let Some(u) = stack.pop() {
                    for &v in &adjacent[u] {
                        if comp[v] == usize::MAX {
                            comp[v] = c;
                            stack.push(v);
                        }
                    }
                }
                c += 1;
            }
            if c <= 1 {
                break;
            }
            let mut best: Option<(f64, usize, usize)> = None;
            for i in 0..n {
                for j in 0..n {
                    if comp[i] == 0 && comp[j] != 0 {
                        let d = full.distance_m(members[i], members[j]);
                        if best.is_none_or(|b| d < b.0) {
                            best = Some((d, i, j));
                        }
                    }
                }
            }
            let Some((_, i, j)) = best else { break };
            adjacent[i].push(j);
            adjacent[j].push(i);
        }
        for a in &mut adjacent {
            a.sort_unstable();
        }
        Self {
            full,
            members,
            adjacent,
        }
    }
}

impl SearchMap for SubMap<'_> {
    fn len(&self) -> usize {
        self.members.len()
    }
    fn position(&self, i: usize) -> Point3<f64> {
        self.full.positions[self.members[i]]
    }
    fn neighbours(&self, i: usize) -> Vec<usize> {
        self.adjacent.get(i).cloned().unwrap_or_default()
    }
    fn distance_m(&self, i: usize, j: usize) -> f64 {
        match (self.members.get(i), self.members.get(j)) {
            (Some(&a), Some(&b)) => self.full.distance_m(a, b),
            _ => f64::INFINITY,
        }
    }
    fn detected_at(&self, g: &LocalSceneGraph, label: &str, i: usize) -> bool {
        self.members
            .get(i)
            .is_some_and(|&w| target_detected_at(g, label, w, self.full))
    }
}
