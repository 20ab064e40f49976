//! A round's pieces that need no state of the task's: a wire observation in the agent's form,
//! the round's images, and inference's request.

use crate::PolicySettings;
use nalgebra::Point3;
use sarp_agent::RobotObservation;
use sarp_wire::{
    Action, ImageRef, LikelihoodKind, LikelihoodRequest, Observation, TargetObservation, TaskSpec,
};

/// The request id of a task's context prior: apart from the bias requests, whose id is their
/// round's step (round 0's too, when the first look is used), so that a late prior reply is
/// never taken for a round's `lambda`.
pub(crate) const PRIOR_REQUEST_ID: u64 = u64::MAX;

/// One round's observations in the agent's form, plus the images fusion must have fused.
#[derive(Debug, Clone, Default)]
pub(crate) struct Round {
    pub observations: Vec<RobotObservation>,
    pub images: Vec<ImageRef>,
}

/// The agent's form of a wire observation, or why it is unusable.
pub(crate) fn convert(o: &Observation, robot: usize, n: usize) -> Result<RobotObservation, String> {
    let waypoint = o.waypoint as usize;
    if waypoint >= n {
        return Err(format!(
            "waypoint {waypoint} outside the map ({n} waypoints)"
        ));
    }
    let action = match o.action {
        None => None,
        Some(Action::Go(j)) if (j as usize) < n => Some(j as usize),
        Some(a) => return Err(format!("action {a:?} is not a go within the map")),
    };
    if !(o.cost.is_finite() && o.cost >= 0.0) {
        return Err(format!("cost {} is not a non-negative number", o.cost));
    }
    Ok(RobotObservation {
        robot,
        action,
        waypoint,
        detected: o.observation == TargetObservation::Detected,
        cost: o.cost,
    })
}

/// What a task asks inference: `kind` Bias with request id = the round and the round's images,
/// or the context prior `lambda0` (`kind` Prior, request [`PRIOR_REQUEST_ID`], no images:
/// before the task's first decision), on a graph at least at `min_graph_version`.
pub(crate) struct Ask {
    pub kind: LikelihoodKind,
    pub request_id: u64,
    pub min_graph_version: u64,
    pub images: Vec<ImageRef>,
}

impl Ask {
    /// The request on the wire: inference waits up to `fusion_timeout_ms` for the images it
    /// names (so the delta reaches inference and the policy at the same time rather than one
    /// after the other), then answers on the graph it has.
    pub fn request(
        self,
        settings: &PolicySettings,
        spec: &TaskSpec,
        waypoints: &[Point3<f64>],
    ) -> LikelihoodRequest {
        LikelihoodRequest {
            task_id: spec.task_id.clone(),
            kind: self.kind,
            request_id: self.request_id,
            target: spec.target.clone(),
            min_graph_version: self.min_graph_version,
            waypoints: waypoints.to_vec(),
            radius_m: sarp_world::VISIBILITY_M,
            images_wait_ms: if self.images.is_empty() {
                0
            } else {
                u32::try_from(settings.fusion_timeout_ms).unwrap_or(u32::MAX)
            },
            images: self.images,
        }
    }
}

/// How long a task waits for inference's answer to `req`: `likelihood_timeout_ms`, plus the
/// time inference may wait for the images.
pub(crate) fn answer_wait_ms(settings: &PolicySettings, req: &LikelihoodRequest) -> u64 {
    settings.likelihood_timeout_ms + u64::from(req.images_wait_ms)
}

/// What the answer of a likelihood request says, checked against the task's map.
pub(crate) fn checked_answer(lambda: Vec<f64>, n: usize) -> Result<Vec<f64>, String> {
    if lambda.len() == n {
        Ok(lambda)
    } else {
        Err(format!("{} entries for {n} waypoints", lambda.len()))
    }
}
