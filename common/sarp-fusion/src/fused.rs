//! Which robots' images a follower's graph holds, read off the deltas it applied: every delta
//! names the image that caused it (`source_robot`, `source_seq`), and a robot's images are
//! fused in its own order, so the last seq per robot says which of its images are in.

use sarp_wire::GraphDelta;
use std::collections::BTreeMap;

/// How many robots [`FusedImages`] remembers; beyond it the robot of the smallest id is
/// forgotten (a wait for its image then runs to its timeout): deltas naming made-up robots
/// cannot grow it.
pub const FUSED_ROBOTS_KEPT: usize = 4_096;

/// Per robot, the seq of its last image in the graph.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FusedImages {
    per_robot: BTreeMap<String, u64>,
}

impl FusedImages {
    /// Notes that `robot`'s image `seq` is in the graph.
    pub fn record(&mut self, robot: &str, seq: u64) {
        if let Some(last) = self.per_robot.get_mut(robot) {
            *last = (*last).max(seq);
            return;
        }
        if self.per_robot.len() >= FUSED_ROBOTS_KEPT {
            self.per_robot.pop_first();
        }
        self.per_robot.insert(robot.to_owned(), seq);
    }

    /// Notes the image of a delta the graph now holds (an announcement names none).
    pub fn record_delta(&mut self, d: &GraphDelta) {
        if !d.is_announcement() {
            self.record(&d.source_robot, d.source_seq);
        }
    }

    /// Whether `robot`'s image `seq` is in the graph.
    pub fn holds(&self, robot: &str, seq: u64) -> bool {
        self.per_robot.get(robot).is_some_and(|&last| last >= seq)
    }

    /// Robots with an image in the graph.
    pub fn robots(&self) -> usize {
        self.per_robot.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_s_later_image_holds_its_earlier_ones_and_the_table_is_bounded() {
        let mut f = FusedImages::default();
        f.record("r1", 3);
        f.record("r1", 1);
        assert!(f.holds("r1", 3) && f.holds("r1", 0) && !f.holds("r1", 4));
        assert!(!f.holds("r2", 0));
        f.record_delta(&GraphDelta::announcement(7));
        assert_eq!(f.robots(), 1, "an announcement names no robot");
        for i in 0..FUSED_ROBOTS_KEPT + 5 {
            f.record(&format!("x{i:05}"), 0);
        }
        assert_eq!(f.robots(), FUSED_ROBOTS_KEPT);
        assert!(f.holds(&format!("x{:05}", FUSED_ROBOTS_KEPT + 4), 0));
    }
}
