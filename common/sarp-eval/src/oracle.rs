//! The best possible search, as the yardstick of every table: a robot that knows where the
//! target is drives the shortest path (moves between adjacent locations, as every robot does)
//! from its start to the nearest location holding the target, looks once and reports. Its
//! cost is under the trial's own cost model (`move_cost` per `unit_distance` driven, the look
//! at `stay_cost`, the report free); a team's oracle is its nearest robot's, the others
//! standing still.
//!
//! SPL (success weighted by path length; Anderson et al. 2018, "On Evaluation of Embodied
//! Navigation Agents") per trial is `S * l / max(p, l)`: `S` the trial's success, `l` the
//! oracle's path in metres, `p` the metres the method's robots drove (all of a team's). A trial
//! that starts on the target and succeeds without driving scores 1.

use sarp_agent::travel_m;
use sarp_sim::Motion;
use sarp_world::SearchMap;
use serde::Serialize;

/// What the oracle spends on a trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Oracle {
    /// Its cost under the trial's cost model.
    pub cost: f64,
    /// The metres it drives.
    pub distance_m: f64,
}

impl Oracle {
    /// The oracle of robots starting at `starts` with the target at the locations `truth`;
    /// `None` when no robot can reach any of them (or there is none).
    pub fn of<M: SearchMap>(
        map: &M,
        starts: &[usize],
        truth: &[usize],
        motion: &Motion,
    ) -> Option<Self> {
        let distance_m = starts
            .iter()
            .filter(|&&s| s < map.len())
            .flat_map(|&s| {
                let from = travel_m(map, s);
                truth.iter().filter_map(move |&t| from.get(t).copied())
            })
            .filter(|d| d.is_finite())
            .min_by(f64::total_cmp)?;
        Some(Self {
            cost: motion.move_cost * distance_m / motion.unit_distance + motion.stay_cost,
            distance_m,
        })
    }
}

/// SPL of one trial: `S * l / max(p, l)` (the module doc), 1 for a success with `l = p = 0`.
pub fn spl(success: bool, oracle_m: f64, driven_m: f64) -> f64 {
    if !success {
        return 0.0;
    }
    let longest = driven_m.max(oracle_m);
    if longest > 0.0 {
        oracle_m / longest
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use sarp_wire::LocalSceneGraph;

    /// `n` locations in a row, each adjacent to the next; any two are 1 m apart as the crow
    /// flies, so a path that follows the adjacency is longer than the direct distance.
    struct Row(usize);

    impl SearchMap for Row {
        fn len(&self) -> usize {
            self.0
        }
        fn position(&self, i: usize) -> Point3<f64> {
            Point3::new(i as f64, 0.0, 0.0)
        }
        fn neighbours(&self, i: usize) -> Vec<usize> {
            [i.checked_sub(1), (i + 1 < self.0).then_some(i + 1)]
                .into_iter()
                .flatten()
                .collect()
        }
        fn distance_m(&self, i: usize, j: usize) -> f64 {
            if i == j {
                0.0
            } else {
                1.0
            }
        }
        fn detected_at(&self, _: &LocalSceneGraph, _: &str, _: usize) -> bool {
            false
        }
    }

    fn motion() -> Motion {
        Motion {
            p_move: 0.95,
            stay_cost: 10.0,
            move_cost: 10.0,
            unit_distance: 2.0,
        }
    }

    /// The oracle drives along the adjacency to the nearest target, then looks once.
    #[test]
    fn the_oracle_drives_the_shortest_path_and_looks_once() {
        let o = Oracle::of(&Row(5), &[0], &[3, 4], &motion()).unwrap();
        assert_eq!(o.distance_m, 3.0);
        assert_eq!(o.cost, 10.0 * 3.0 / 2.0 + 10.0);
        // Starting on the target: only the look.
        let here = Oracle::of(&Row(5), &[3], &[3], &motion()).unwrap();
        assert_eq!((here.distance_m, here.cost), (0.0, 10.0));
    }

    /// A team's oracle is its nearest robot's; no target, or none in reach, has none.
    #[test]
    fn a_teams_oracle_is_its_nearest_robots() {
        let o = Oracle::of(&Row(6), &[0, 5], &[4], &motion()).unwrap();
        assert_eq!(o.distance_m, 1.0);
        assert_eq!(Oracle::of(&Row(6), &[0], &[], &motion()), None);
        assert_eq!(Oracle::of(&Row(6), &[9], &[1], &motion()), None);
    }

    #[test]
    fn spl_weighs_success_by_the_shortest_path_over_the_path_driven() {
        assert_eq!(spl(true, 2.0, 4.0), 0.5);
        assert_eq!(spl(true, 2.0, 2.0), 1.0);
        assert_eq!(spl(false, 2.0, 2.0), 0.0);
        assert_eq!(spl(true, 0.0, 0.0), 1.0);
        assert_eq!(spl(true, 0.0, 3.0), 0.0);
    }
}
