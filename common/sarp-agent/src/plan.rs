//! What a task plans with: the search locations' count, the detector's rates as the belief
//! update needs them, and `pi(b')`. A flat map plans with one solved POMDP ([`Solved`]); a
//! building past a flat solve's reach with the hierarchical plan
//! ([`crate::hierarchy::HierarchicalPlan`]). The task, the agents and the team coordination
//! are the same for both.

use crate::error::AgentError;
use crate::model::Solved;
use sarp_pomdp::target_search::{SearchAction, TargetSearchModel, TargetSearchParams};

/// A map's planning model: belief likelihoods and the policy's action on a belief.
pub trait Plan: Send + Sync + std::fmt::Debug {
    /// Search locations (the belief's length).
    fn len(&self) -> usize;

    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The model's parameters (rates, costs, termination) on the whole map.
    fn params(&self) -> &TargetSearchParams;

    /// `P(z | target at e)` for every location `e`, after `go_j` left the robot at `at` and
    /// its detector said `detected` (paper eq. 2's observation term).
    fn likelihood(&self, j: usize, at: usize, detected: bool) -> Result<Vec<f64>, AgentError>;

    /// `pi(b')` for a robot at `at` (Algorithm 1, line 11).
    fn act(&self, acting: &[f64], at: usize) -> Result<SearchAction, AgentError>;

    /// The locations one `go` reaches from `i`.
    fn neighbours(&self, i: usize) -> Vec<usize>;

    /// Path length from `i` to `j`, metres.
    fn distance_m(&self, i: usize, j: usize) -> f64;

    /// The first move of a shortest path from `at` to `goal` that avoids `taken` (`None`
    /// when every neighbour on the way is taken; `Some(at)` when `at == goal`).
    fn toward(&self, at: usize, goal: usize, taken: &[usize]) -> Option<usize> {
        if at == goal {
            return Some(at);
        }
        self.neighbours(at)
            .into_iter()
            .filter(|j| !taken.contains(j))
            .min_by(|&a, &b| {
                let da = self.distance_m(at, a) + self.distance_m(a, goal);
                let db = self.distance_m(at, b) + self.distance_m(b, goal);
                da.total_cmp(&db).then(a.cmp(&b))
            })
    }
}

impl Plan for Solved {
    fn len(&self) -> usize {
        self.model.num_waypoints()
    }

    fn params(&self) -> &TargetSearchParams {
        &self.params
    }

    /// Read off the model's observation matrix, entry for entry, so that a belief updated
    /// through a plan is the one updated through the model.
    fn likelihood(&self, j: usize, at: usize, detected: bool) -> Result<Vec<f64>, AgentError> {
        observation_likelihood(&self.model, j, at, detected)
    }

    fn neighbours(&self, i: usize) -> Vec<usize> {
        self.model
            .graph()
            .neighbours
            .get(i)
            .cloned()
            .unwrap_or_default()
    }

    fn distance_m(&self, i: usize, j: usize) -> f64 {
        self.model
            .graph()
            .distance
            .get(i)
            .and_then(|r| r.get(j))
            .copied()
            .unwrap_or(f64::INFINITY)
    }

    fn act(&self, acting: &[f64], at: usize) -> Result<SearchAction, AgentError> {
        let full = self
            .model
            .full_belief(acting, at)
            .map_err(|source| AgentError::Model {
                map: "the task's map".into(),
                source,
            })?;
        let a = self.policy.action(&full)?;
        self.model
            .decode_action_at(a, at)
            .ok_or(AgentError::UnknownAction { action: a })
    }
}

/// `pr(z | e)` for every target location `e` after robot action `go_j` left the robot at `at`
/// with detection `detected`, read off the model's observation matrix entry for entry: the one
/// reading that [`Plan::likelihood`] and [`crate::Belief::update`] share.
pub(crate) fn observation_likelihood(
    model: &TargetSearchModel,
    j: usize,
    at: usize,
    detected: bool,
) -> Result<Vec<f64>, AgentError> {
    let n = model.num_waypoints();
    if at >= n || j >= n {
        return Err(AgentError::Waypoint {
            waypoint: at.max(j),
            waypoints: n,
        });
    }
    let om = model.pomdp().observation(model.go(j));
    let z = model
        .observation(&[detected], at)
        .ok_or(AgentError::Waypoint {
            waypoint: at,
            waypoints: n,
        })?;
    (0..n)
        .map(|e| {
            model
                .state_index(e, &[], at)
                .map(|s| om.get(s, z))
                .ok_or(AgentError::Waypoint {
                    waypoint: e,
                    waypoints: n,
                })
        })
        .collect()
}
