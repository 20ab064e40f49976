//! The search locations an agent and a simulated robot work on: a floor plan's waypoints, or
//! any other set of locations with adjacency and travel distances (H-2's sub-map, a building).

use crate::{target_detected_at, WaypointMap};
use nalgebra::{Point3, Vector3};
use sarp_wire::LocalSceneGraph;

/// What agents and simulated robots need to know about the search locations.
pub trait SearchMap {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn position(&self, i: usize) -> Point3<f64>;
    /// Every location's position, in order (what the context model reads a graph at).
    fn positions(&self) -> Vec<Point3<f64>> {
        (0..self.len()).map(|i| self.position(i)).collect()
    }
    fn neighbours(&self, i: usize) -> Vec<usize>;
    fn is_adjacent(&self, i: usize, j: usize) -> bool {
        self.neighbours(i).contains(&j)
    }
    /// Path length in metres.
    fn distance_m(&self, i: usize, j: usize) -> f64;
    /// The POMDP observation: a detection of `label` lying in location `i`'s region.
    fn detected_at(&self, g: &LocalSceneGraph, label: &str, i: usize) -> bool;
    /// The room location `i` lies in and that room's offset in the map's frame (a building
    /// places its rooms' floor plans side by side): a simulated camera at `i` sees that room's
    /// scene. One room at offset 0 by default.
    fn frame(&self, i: usize) -> (usize, Vector3<f64>) {
        let _ = i;
        (0, Vector3::zeros())
    }
}

impl SearchMap for WaypointMap {
    fn len(&self) -> usize {
        WaypointMap::len(self)
    }
    fn position(&self, i: usize) -> Point3<f64> {
        self.positions[i]
    }
    fn neighbours(&self, i: usize) -> Vec<usize> {
        WaypointMap::neighbours(self, i).to_vec()
    }
    fn is_adjacent(&self, i: usize, j: usize) -> bool {
        WaypointMap::is_adjacent(self, i, j)
    }
    fn distance_m(&self, i: usize, j: usize) -> f64 {
        WaypointMap::distance_m(self, i, j)
    }
    fn detected_at(&self, g: &LocalSceneGraph, label: &str, i: usize) -> bool {
        target_detected_at(g, label, i, self)
    }
}
