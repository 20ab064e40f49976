//! Search locations `L` (`docs/design.md` §1): waypoints on the reachable grid that together
//! see every receptacle, their adjacency and travel distances.
//!
//! * Visibility: the robot's 360-degree camera sees everything within [`VISIBILITY_M`] (1.5 m)
//!   in the floor plane (x, z). Height is ignored: receptacles run from floor drawers to wall
//!   cabinets, and the paper's camera sees both from where a robot stands.
//! * Selection: greedy set cover of points to see by the reachable points. The points are the
//!   floor plan's receptacles ([`WaypointMap::select`]) and, in the mode the [`crate::World`]
//!   uses by default, also every object position of every trial of the floor plan
//!   ([`WaypointMap::select_covering`], positions deduplicated to 1 cm; see
//!   [`crate::world::WaypointMode`]). Either way the waypoints are a property of the floor plan
//!   (given the placements file), so one solved POMDP policy serves all its trials. Covering
//!   receptacles alone leaves 12.3% of ALFRED's placed objects unseen by any waypoint (median 3
//!   waypoints); covering the objects too leaves 0.3% (min 1, median 5, max 10 waypoints;
//!   bathrooms median 3).
//!   Each round picks the point that sees the most points not yet seen; ties go to the smaller
//!   summed distance to those points (in whole millimetres, so the comparison is exact), then to
//!   the point first in (x, z) order. The cover is then pruned: a waypoint all of whose points
//!   other waypoints see is dropped (latest picked first). An object that no waypoint sees is
//!   not a valid target for its trial (see [`WaypointMap::assign`]).
//! * Adjacency: waypoints i and j are adjacent when some shortest path between them on the
//!   4-connected reachable grid (see [`crate::grid`] for the bridging of disconnected parts)
//!   passes no other waypoint's cell. Computed with a shortest-path search from i in which other
//!   waypoint cells are reached but not expanded: j is adjacent iff that search reaches j as early
//!   as the unrestricted one.
//! * Distance: the shortest grid path length in metres, for every pair (adjacent or not).

use crate::grid::{Grid, UNREACHABLE};
use crate::layout::FloorPlan;
use nalgebra::Point3;

/// The camera's visibility radius in the floor plane (the paper's default 1.5 m).
pub const VISIBILITY_M: f64 = 1.5;

/// Floor-plane distance between two world points (x, z), the metric of visibility.
pub fn floor_distance(a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    (a.x - b.x).hypot(a.z - b.z)
}

/// The waypoints of one floor plan.
#[derive(Debug, Clone, PartialEq)]
pub struct WaypointMap {
    /// Waypoint positions on the floor (y = 0), in selection order.
    pub positions: Vec<Point3<f64>>,
    /// For each waypoint, the receptacle indices (into `FloorPlan::receptacles`) it sees.
    pub sees: Vec<Vec<usize>>,
    /// Receptacles no reachable point sees (empty for all 120 iTHOR floor plans).
    pub unseen_receptacles: Vec<usize>,
    /// Grid bridges added to connect the reachable set.
    pub bridges: usize,
    adjacent: Vec<Vec<usize>>,
    distance_m: Vec<Vec<f64>>,
}

impl WaypointMap {
    /// Chooses the waypoints of a floor plan covering its receptacles; deterministic.
    pub fn select(plan: &FloorPlan) -> Self {
        Self::select_covering(plan, &[])
    }

    /// Chooses waypoints covering the receptacles and also the `extra` points (e.g. the object
    /// positions of every trial of the floor plan); points no reachable point sees are skipped.
    pub fn select_covering(plan: &FloorPlan, extra: &[Point3<f64>]) -> Self {
        let pts: Vec<Point3<f64>> = plan
            .reachable_xz
            .iter()
            .map(|p| Point3::new(p[0], 0.0, p[1]))
            .collect();
        // Extra points repeat across trials (objects at their default spots): keep one per cm.
        let mut extra_cm: Vec<[i64; 3]> = extra
            .iter()
            .map(|p| [p.x, p.y, p.z].map(|v| (v * 100.0).round() as i64))
            .collect();
        extra_cm.sort_unstable();
        extra_cm.dedup();
        let recs: Vec<Point3<f64>> = plan
            .receptacles
            .iter()
            .map(|r| r.position)
            .chain(extra_cm.iter().map(|c| {
                Point3::new(
                    c[0] as f64 / 100.0,
                    c[1] as f64 / 100.0,
                    c[2] as f64 / 100.0,
                )
            }))
            .collect();
        let coverage: Vec<Vec<usize>> = pts
            .iter()
            .map(|p| {
                (0..recs.len())
                    .filter(|&r| floor_distance(p, &recs[r]) <= VISIBILITY_M)
                    .collect()
            })
            .collect();
        let mut covered_by: Vec<Vec<usize>> = vec![Vec::new(); recs.len()];
        for (i, cov) in coverage.iter().enumerate() {
            for &r in cov {
                covered_by[r].push(i);
            }
        }
        let n_rec = plan.receptacles.len();
        let unseen_receptacles: Vec<usize> =
            (0..n_rec).filter(|&r| covered_by[r].is_empty()).collect();
        // Greedy, with each candidate's gain (unseen points it sees) and spread (summed
        // distance to them) kept up to date as points get seen. Spreads are in integer
        // millimetres so that the tie-break is exact.
        let mm = |i: usize, r: usize| (floor_distance(&pts[i], &recs[r]) * 1000.0).round() as i64;
        let mut gain: Vec<usize> = coverage.iter().map(Vec::len).collect();
        let mut spread: Vec<i64> = coverage
            .iter()
            .enumerate()
            .map(|(i, cov)| cov.iter().map(|&r| mm(i, r)).sum())
            .collect();
        let mut seen: Vec<bool> = covered_by.iter().map(Vec::is_empty).collect();
        let mut chosen: Vec<usize> = Vec::new();
        loop {
            let mut best: Option<usize> = None;
            for i in 0..pts.len() {
                if gain[i] == 0 {
                    continue;
                }
                if best.is_none_or(|b| {
                    gain[i] > gain[b] || (gain[i] == gain[b] && spread[i] < spread[b])
                }) {
                    best = Some(i);
                }
            }
            let Some(i) = best else { break };
            for &r in &coverage[i] {
                if !seen[r] {
                    seen[r] = true;
                    for &j in &covered_by[r] {
                        gain[j] -= 1;
                        spread[j] -= mm(j, r);
                    }
                }
            }
            chosen.push(i);
        }
        // Prune redundant waypoints, latest first.
        let mut times_seen = vec![0u32; recs.len()];
        for &c in &chosen {
            for &r in &coverage[c] {
                times_seen[r] += 1;
            }
        }
        let mut k = chosen.len();
        while k > 0 {
            k -= 1;
            if chosen.len() > 1 && coverage[chosen[k]].iter().all(|&r| times_seen[r] >= 2) {
                for &r in &coverage[chosen[k]] {
                    times_seen[r] -= 1;
                }
                chosen.remove(k);
            }
        }
        // A floor plan without receptacles still needs one location to stand on.
        if chosen.is_empty() && !pts.is_empty() {
            chosen.push(0);
        }
        Self::from_cells(plan, &chosen, unseen_receptacles)
    }

    fn from_cells(plan: &FloorPlan, chosen: &[usize], unseen_receptacles: Vec<usize>) -> Self {
        let grid = Grid::new(&plan.reachable_xz, plan.grid_size_m);
        let n = chosen.len();
        let mut sinks = vec![false; grid.cells.len()];
        for &c in chosen {
            sinks[c] = true;
        }
        let mut adjacent = vec![Vec::new(); n];
        let mut distance_m = vec![vec![f64::INFINITY; n]; n];
        for (i, &ci) in chosen.iter().enumerate() {
            let full = grid.distances(ci, None);
            let first = grid.distances(ci, Some(&sinks));
            for (j, &cj) in chosen.iter().enumerate() {
                if full[cj] != UNREACHABLE {
                    distance_m[i][j] = f64::from(full[cj]) * plan.grid_size_m;
                }
                if i != j && full[cj] != UNREACHABLE && first[cj] == full[cj] {
                    adjacent[i].push(j);
                }
            }
        }
        let positions: Vec<Point3<f64>> = chosen
            .iter()
            .map(|&c| Point3::new(plan.reachable_xz[c][0], 0.0, plan.reachable_xz[c][1]))
            .collect();
        let sees = positions
            .iter()
            .map(|p| {
                (0..plan.receptacles.len())
                    .filter(|&r| floor_distance(p, &plan.receptacles[r].position) <= VISIBILITY_M)
                    .collect()
            })
            .collect();
        Self {
            positions,
            sees,
            unseen_receptacles,
            bridges: grid.bridges,
            adjacent,
            distance_m,
        }
    }

    /// Waypoints given as a graph rather than chosen on a floor plan's grid (a site's room):
    /// `edges` (i, j, metres) both ways, distances the shortest paths over them, and `sees` the
    /// receptacles (by index into `receptacles`) within [`VISIBILITY_M`] of each waypoint.
    pub fn from_graph(
        positions: Vec<Point3<f64>>,
        edges: &[(usize, usize, f64)],
        receptacles: &[Point3<f64>],
    ) -> Self {
        let n = positions.len();
        let mut adjacent = vec![Vec::new(); n];
        let mut distance_m = vec![vec![f64::INFINITY; n]; n];
        for (i, row) in distance_m.iter_mut().enumerate() {
            row[i] = 0.0;
        }
        for &(i, j, d) in edges {
            if i >= n || j >= n || i == j {
                continue;
            }
            adjacent[i].push(j);
            adjacent[j].push(i);
            distance_m[i][j] = distance_m[i][j].min(d);
            distance_m[j][i] = distance_m[j][i].min(d);
        }
        for a in &mut adjacent {
            a.sort_unstable();
            a.dedup();
        }
        for k in 0..n {
            let through = distance_m[k].clone();
            for row in distance_m.iter_mut() {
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
        let sees = positions
            .iter()
            .map(|p| {
                (0..receptacles.len())
                    .filter(|&r| floor_distance(p, &receptacles[r]) <= VISIBILITY_M)
                    .collect()
            })
            .collect();
        let seen: Vec<bool> = (0..receptacles.len())
            .map(|r| {
                positions
                    .iter()
                    .any(|p| floor_distance(p, &receptacles[r]) <= VISIBILITY_M)
            })
            .collect();
        Self {
            positions,
            sees,
            unseen_receptacles: (0..receptacles.len()).filter(|&r| !seen[r]).collect(),
            bridges: 0,
            adjacent,
            distance_m,
        }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The waypoints adjacent to `i`, ascending.
    pub fn neighbours(&self, i: usize) -> &[usize] {
        self.adjacent.get(i).map_or(&[], Vec::as_slice)
    }

    pub fn is_adjacent(&self, i: usize, j: usize) -> bool {
        self.neighbours(i).contains(&j)
    }

    /// Shortest grid path length between two waypoints, in metres (infinite for a bad index).
    pub fn distance_m(&self, i: usize, j: usize) -> f64 {
        self.distance_m
            .get(i)
            .and_then(|row| row.get(j))
            .copied()
            .unwrap_or(f64::INFINITY)
    }

    /// The waypoint an object at `p` belongs to: the nearest one (floor distance, ties to the
    /// lower index) within [`VISIBILITY_M`]; `None` when no waypoint sees it.
    pub fn assign(&self, p: &Point3<f64>) -> Option<usize> {
        let mut best: Option<(f64, usize)> = None;
        for (i, w) in self.positions.iter().enumerate() {
            let d = floor_distance(w, p);
            if d <= VISIBILITY_M && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, i));
            }
        }
        best.map(|(_, i)| i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{Receptacle, RoomType};

    fn plan(points: &[[f64; 2]], recs: &[(f64, f64)]) -> FloorPlan {
        FloorPlan {
            name: "FloorPlan1".into(),
            number: 1,
            room_type: RoomType::Kitchen,
            grid_size_m: 0.25,
            reachable_xz: points.to_vec(),
            object_types: vec![],
            receptacles: recs
                .iter()
                .map(|&(x, z)| Receptacle {
                    object_id: format!("Shelf|{x}|0|{z}"),
                    object_type: "Shelf".into(),
                    position: Point3::new(x, 0.5, z),
                })
                .collect(),
        }
    }

    /// A corridor of 41 cells along x (0 .. 10 m) with receptacles at 0, 5 and 10 m.
    fn corridor() -> FloorPlan {
        let pts: Vec<[f64; 2]> = (0..=40).map(|i| [f64::from(i) * 0.25, 0.0]).collect();
        plan(&pts, &[(0.0, 0.5), (5.0, 0.5), (10.0, 0.5)])
    }

    #[test]
    fn a_corridor_gets_a_chain_of_waypoints() {
        let w = WaypointMap::select(&corridor());
        assert_eq!(w.len(), 3);
        let mut xs: Vec<f64> = w.positions.iter().map(|p| p.x).collect();
        xs.sort_by(f64::total_cmp);
        // Each waypoint stands right under its receptacle (smallest summed distance).
        assert_eq!(xs, vec![0.0, 5.0, 10.0]);
        let idx = |x: f64| w.positions.iter().position(|p| p.x == x).unwrap();
        let (a, b, c) = (idx(0.0), idx(5.0), idx(10.0));
        assert!(w.is_adjacent(a, b) && w.is_adjacent(b, c) && w.is_adjacent(b, a));
        assert!(
            !w.is_adjacent(a, c),
            "the path from 0 to 10 passes the 5 m waypoint"
        );
        assert_eq!(w.distance_m(a, c), 10.0);
        assert_eq!(w.distance_m(a, b), 5.0);
        assert_eq!(w.assign(&Point3::new(4.0, 1.0, 0.3)), Some(b));
        assert_eq!(w.assign(&Point3::new(2.5, 1.0, 2.0)), None);
    }

    #[test]
    fn selection_is_deterministic_and_covers() {
        let p = corridor();
        let a = WaypointMap::select(&p);
        assert_eq!(a, WaypointMap::select(&p));
        for r in 0..p.receptacles.len() {
            assert!(a.sees.iter().any(|s| s.contains(&r)));
        }
    }

    #[test]
    fn an_unseeable_receptacle_is_reported_not_looped_on() {
        let p = plan(&[[0.0, 0.0], [0.25, 0.0]], &[(0.0, 0.5), (9.0, 9.0)]);
        let w = WaypointMap::select(&p);
        assert_eq!(w.unseen_receptacles, vec![1]);
        assert_eq!(w.len(), 1);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// On random (possibly disconnected) floors: every seeable receptacle is seen, the
        /// waypoint graph is symmetric and connected, and distances are a metric.
        #[test]
        fn random_floors_give_consistent_maps(
            cells in proptest::collection::btree_set((0i32..14, 0i32..14), 1..120),
            recs in proptest::collection::vec((-0.5f64..4.0, -0.5f64..4.0), 0..12),
        ) {
            let pts: Vec<[f64; 2]> = cells.iter().map(|&(x, z)| [f64::from(x) * 0.25, f64::from(z) * 0.25]).collect();
            let p = plan(&pts, &recs);
            let w = WaypointMap::select(&p);
            proptest::prop_assert!(!w.is_empty());
            for r in 0..recs.len() {
                let seen = w.sees.iter().any(|s| s.contains(&r));
                proptest::prop_assert_eq!(seen, !w.unseen_receptacles.contains(&r));
            }
            let n = w.len();
            let mut reached = vec![false; n];
            let mut stack = vec![0];
            reached[0] = true;
            while let Some(i) = stack.pop() {
                for &j in w.neighbours(i) {
                    proptest::prop_assert!(w.is_adjacent(j, i));
                    if !reached[j] { reached[j] = true; stack.push(j); }
                }
            }
            proptest::prop_assert!(reached.iter().all(|&r| r));
            for i in 0..n {
                for j in 0..n {
                    proptest::prop_assert_eq!(w.distance_m(i, j), w.distance_m(j, i));
                    for k in 0..n {
                        proptest::prop_assert!(w.distance_m(i, k) <= w.distance_m(i, j) + w.distance_m(j, k) + 1e-9);
                    }
                }
            }
        }
    }
}
