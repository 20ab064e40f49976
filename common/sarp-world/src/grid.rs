//! The reachable floor grid as a graph, for waypoint travel distances.
//!
//! Cells are the floor plan's reachable points; two cells are linked when they are 4-neighbours
//! on the grid (AI2-THOR moves the agent in orthogonal steps of one grid size). ALFRED's reachable
//! set is disconnected in 10 of the 120 floor plans (FloorPlan29: two parts of 35 and 30 cells,
//! three cells apart), although a robot can cross those gaps. So components are joined: the
//! component nearest to the already joined set (smallest Manhattan gap, ties by lowest cell index)
//! gets one "bridge" edge between its nearest cell pair, as long as the gap in steps. Edge weights
//! are integer steps; a path length in metres is steps times the grid size.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

#[derive(Debug, Clone)]
pub(crate) struct Grid {
    pub cells: Vec<(i64, i64)>,
    /// Adjacency: (neighbour, steps).
    pub edges: Vec<Vec<(usize, u32)>>,
    /// How many bridges were added (0 for a connected floor plan).
    pub bridges: usize,
}

pub(crate) const UNREACHABLE: u32 = u32::MAX;

impl Grid {
    pub fn new(points_xz: &[[f64; 2]], grid: f64) -> Self {
        let cells: Vec<(i64, i64)> = points_xz
            .iter()
            .map(|p| ((p[0] / grid).round() as i64, (p[1] / grid).round() as i64))
            .collect();
        let index: HashMap<(i64, i64), usize> =
            cells.iter().enumerate().map(|(i, &c)| (c, i)).collect();
        let mut edges = vec![Vec::new(); cells.len()];
        for (i, &(x, z)) in cells.iter().enumerate() {
            for (dx, dz) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                if let Some(&j) = index.get(&(x + dx, z + dz)) {
                    if j != i {
                        edges[i].push((j, 1));
                    }
                }
            }
        }
        let mut g = Grid {
            cells,
            edges,
            bridges: 0,
        };
        g.join_components();
        g
    }

    fn components(&self) -> Vec<usize> {
        let mut comp = vec![usize::MAX; self.cells.len()];
        let mut next = 0;
        for s in 0..self.cells.len() {
            if comp[s] != usize::MAX {
                continue;
            }
            comp[s] = next;
            let mut stack = vec![s];
            while let Some(u) = stack.pop() {
                for &(v, _) in &self.edges[u] {
                    if comp[v] == usize::MAX {
                        comp[v] = next;
                        stack.push(v);
                    }
                }
            }
            next += 1;
        }
        comp
    }

    fn join_components(&mut self) {
        let comp = self.components();
        let n_comp = comp.iter().max().map_or(0, |m| m + 1);
        if n_comp <= 1 {
            return;
        }
        // Start from the largest component (ties: the one holding the lowest cell index).
        let mut sizes = vec![0usize; n_comp];
        for &c in &comp {
            sizes[c] += 1;
        }
        let first = (0..n_comp)
            .max_by_key(|&c| (sizes[c], Reverse(c)))
            .unwrap_or(0);
        let mut joined = vec![false; n_comp];
        joined[first] = true;
        for _ in 1..n_comp {
            let mut best: Option<(i64, usize, usize)> = None;
            for (i, &ci) in comp.iter().enumerate() {
                if !joined[ci] {
                    continue;
                }
                for (j, &cj) in comp.iter().enumerate() {
                    if joined[cj] {
                        continue;
                    }
                    let (a, b) = (self.cells[i], self.cells[j]);
                    let gap = (a.0 - b.0).abs() + (a.1 - b.1).abs();
                    if best.is_none_or(|(g, bi, bj)| (gap, i, j) < (g, bi, bj)) {
                        best = Some((gap, i, j));
                    }
                }
            }
            let Some((gap, i, j)) = best else { break };
            let w = u32::try_from(gap).unwrap_or(u32::MAX - 1);
            self.edges[i].push((j, w));
            self.edges[j].push((i, w));
            joined[comp[j]] = true;
            self.bridges += 1;
        }
    }

    /// Steps from `source` to every cell. Cells flagged in `sinks` (other than the source) are
    /// reached but not expanded: the distances are then those of paths that pass no sink before
    /// their end.
    pub fn distances(&self, source: usize, sinks: Option<&[bool]>) -> Vec<u32> {
        let mut dist = vec![UNREACHABLE; self.cells.len()];
        let mut heap = BinaryHeap::new();
        dist[source] = 0;
        heap.push(Reverse((0u32, source)));
        while let Some(Reverse((d, u))) = heap.pop() {
            if d > dist[u] {
                continue;
            }
            if u != source && sinks.is_some_and(|s| s[u]) {
                continue;
            }
            for &(v, w) in &self.edges[u] {
                let nd = d.saturating_add(w);
                if nd < dist[v] {
                    dist[v] = nd;
                    heap.push(Reverse((nd, v)));
                }
            }
        }
        dist
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn components_are_bridged_by_their_gap() {
        // Two cells in a row, then a gap of two missing cells.
        let pts = [[0.0, 0.0], [0.25, 0.0], [1.0, 0.0]];
        let g = Grid::new(&pts, 0.25);
        assert_eq!(g.bridges, 1);
        assert_eq!(g.distances(0, None), vec![0, 1, 4]);
    }

    #[test]
    fn sinks_stop_paths() {
        let pts = [[0.0, 0.0], [0.25, 0.0], [0.5, 0.0]];
        let g = Grid::new(&pts, 0.25);
        let sinks = [false, true, false];
        assert_eq!(g.distances(0, Some(&sinks)), vec![0, 1, UNREACHABLE]);
    }
}
