//! Waiting for a round: every active robot's observation, then (when the agent asks for it)
//! fusion's progress and inference's `lambda`. Message plumbing only; no decision is made here.

use crate::PolicySettings;
use nalgebra::Point3;
use sarp_agent::{RobotObservation, Task};
use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_wire::{
    Action, Command, GraphDelta, ImageRef, LikelihoodKind, LikelihoodReply, LikelihoodRequest,
    Observation, Rejection, TargetObservation, TaskEvent, TaskSpec,
};
use std::collections::BTreeMap;
use std::time::Duration;
use tokio::sync::{mpsc, watch};

/// What a task's loop receives from the service's subscriptions.
pub(crate) enum TaskInput {
    Observation(Observation),
    Reply(LikelihoodReply),
    Lost(String),
}

/// What the policy knows about fusion's progress: the graph version (which images it holds is
/// inference's to know: a request names them).
#[derive(Debug, Clone, Default)]
pub(crate) struct Fused {
    pub version: u64,
}

impl Fused {
    pub fn record(&mut self, d: &GraphDelta) {
        if d.is_announcement() {
            // Graph fusion restarted at this version (`GraphDelta::announcement`): it is the
            // truth, also when older than what we saw (it lost state it never stored).
            self.version = d.version;
            return;
        }
        self.version = self.version.max(d.version);
    }
}

/// One round's observations in the agent's form, plus the images fusion must have fused.
pub(crate) struct Round {
    pub observations: Vec<RobotObservation>,
    images: Vec<ImageRef>,
}

async fn lose(
    ctx: &ServiceContext,
    spec: &TaskSpec,
    task: &mut Task,
    robot: usize,
) -> Result<(), BusError> {
    if !task.is_active(robot) {
        return Ok(());
    }
    task.lose(robot);
    let event = TaskEvent::RobotLost {
        task_id: spec.task_id.clone(),
        robot_id: spec.robots[robot].clone(),
    };
    ctx.bus.put(&ctx.bus.keys().tasks(), event).await?;
    Ok(())
}

/// The agent's form of a wire observation, or why it is unusable.
fn convert(o: &Observation, robot: usize, n: usize) -> Result<RobotObservation, String> {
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

/// Waits for every active robot's observation of the task's current round (robots that go
/// silent past the timeout are lost); `None` when the service shuts down. Every
/// `command_resend_ms` it sends again the command (`sent`: the last one per robot) of each
/// robot whose observation is still missing.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn collect_round(
    ctx: &ServiceContext,
    settings: &PolicySettings,
    spec: &TaskSpec,
    task: &mut Task,
    inbox: &mut mpsc::UnboundedReceiver<TaskInput>,
    buffered: &mut Vec<Observation>,
    sent: &BTreeMap<usize, Command>,
    n: usize,
) -> Result<Option<Round>, BusError> {
    let step = task.round();
    let mut round: BTreeMap<usize, Observation> = BTreeMap::new();
    let mut later = Vec::new();
    for o in buffered.drain(..) {
        match spec.robots.iter().position(|r| *r == o.robot_id) {
            Some(i) if o.step == step && task.is_active(i) => {
                round.insert(i, o);
            }
            _ if o.step > step => later.push(o),
            _ => {}
        }
    }
    *buffered = later;
    let deadline =
        tokio::time::Instant::now() + Duration::from_millis(settings.observation_timeout_ms);
    let period = Duration::from_millis(settings.command_resend_ms.max(1));
    let mut resend = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    while task.active_robots().iter().any(|r| !round.contains_key(r)) {
        let input = tokio::select! {
            i = inbox.recv() => i,
            _ = tokio::time::sleep_until(deadline) => None,
            _ = resend.tick(), if settings.command_resend_ms > 0 => {
                for i in task.active_robots() {
                    let Some(c) = sent.get(&i).filter(|c| c.step == step && !round.contains_key(&i)) else { continue };
                    tracing::info!(task = spec.task_id, robot = c.robot_id, step, "no observation yet: command sent again");
                    ctx.bus.put(&ctx.bus.keys().command(&c.robot_id), c.clone()).await?;
                    ctx.counters.published();
                    ctx.counters.add_extra("commands_resent", 1.0);
                }
                continue;
            }
            _ = ctx.shutdown.wait() => return Ok(None),
        };
        match input {
            Some(TaskInput::Observation(o)) => {
                match spec.robots.iter().position(|r| *r == o.robot_id) {
                    // The service refuses these already (`unknown_robot`); a task's inbox
                    // gets only its own robots'.
                    None => {}
                    Some(i) if o.step == step && task.is_active(i) => {
                        round.insert(i, o);
                    }
                    Some(_) if o.step > step => buffered.push(o),
                    Some(_) => {}
                }
            }
            Some(TaskInput::Lost(r)) => {
                if let Some(i) = spec.robots.iter().position(|x| *x == r) {
                    round.remove(&i);
                    lose(ctx, spec, task, i).await?;
                }
            }
            Some(TaskInput::Reply(_)) => {}
            None => {
                for i in task.active_robots() {
                    if !round.contains_key(&i) {
                        tracing::warn!(
                            task = spec.task_id,
                            robot = spec.robots[i],
                            step,
                            "no observation in time: robot lost"
                        );
                        lose(ctx, spec, task, i).await?;
                    }
                }
            }
        }
    }
    let mut observations = Vec::with_capacity(round.len());
    let mut images = Vec::new();
    for (i, o) in &round {
        match convert(o, *i, n) {
            Ok(ro) => observations.push(ro),
            Err(why) => {
                // A robot that reports the impossible cannot be planned for: it leaves the task.
                ctx.counters.reject(
                    &ctx.bus.keys().observation(&o.robot_id),
                    &Rejection::invalid(format!("observation of task {:?}", spec.task_id), why),
                );
                lose(ctx, spec, task, *i).await?;
                continue;
            }
        }
        if let Some(seq) = o.local_graph_seq {
            images.push(ImageRef {
                robot_id: o.robot_id.clone(),
                seq,
            });
        }
    }
    Ok(Some(Round {
        observations,
        images,
    }))
}

/// Asks inference for `lambda` on a graph that holds the round's images. The request goes at
/// once, naming the images: inference waits for fusion's delta of each (at most
/// `fusion_timeout_ms`, then it answers on the graph it has), so the delta reaches inference
/// and this service at the same time rather than one after the other. `Ok(None)`: shutdown;
/// `Ok(Some(None))`: no usable answer in time (the round goes on without bias).
#[allow(clippy::too_many_arguments)]
pub(crate) async fn fetch_lambda(
    ctx: &ServiceContext,
    settings: &PolicySettings,
    spec: &TaskSpec,
    task: &mut Task,
    round: &Round,
    inbox: &mut mpsc::UnboundedReceiver<TaskInput>,
    fused: &watch::Receiver<Fused>,
    buffered: &mut Vec<Observation>,
    waypoints: &[Point3<f64>],
) -> Result<Option<Option<Vec<f64>>>, BusError> {
    let step = task.round();
    let version = fused.borrow().version;
    let mut lost = Vec::new();
    let answer = ask_inference(
        ctx,
        settings,
        spec,
        Ask {
            kind: LikelihoodKind::Bias,
            request_id: u64::from(step),
            min_graph_version: version,
            images: round.images.clone(),
        },
        inbox,
        buffered,
        &mut lost,
        waypoints,
    )
    .await?;
    for r in lost {
        if let Some(i) = spec.robots.iter().position(|x| *x == r) {
            lose(ctx, spec, task, i).await?;
        }
    }
    Ok(answer)
}

/// The request id of a task's context prior: apart from the bias requests, whose id is their
/// round's step (round 0's too, when the first look is used), so that a late prior reply is
/// never taken for a round's `lambda`.
pub(crate) const PRIOR_REQUEST_ID: u64 = u64::MAX;

/// What a task asks inference: `kind` Bias with request id = the round and the round's images,
/// or the context prior `lambda0` (`kind` Prior, request [`PRIOR_REQUEST_ID`], no images:
/// before the task's first decision), on a graph at least at `min_graph_version`.
pub(crate) struct Ask {
    pub kind: LikelihoodKind,
    pub request_id: u64,
    pub min_graph_version: u64,
    pub images: Vec<ImageRef>,
}

/// Asks inference ([`Ask`]) and waits for the answer: `likelihood_timeout_ms`, plus
/// `fusion_timeout_ms` when inference is to wait for images. `Ok(None)`: shutdown;
/// `Ok(Some(None))`: no usable answer in time (no bias this round; a uniform start).
/// Observations that arrive meanwhile wait in `buffered`, robots lost meanwhile in `lost`.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn ask_inference(
    ctx: &ServiceContext,
    settings: &PolicySettings,
    spec: &TaskSpec,
    ask: Ask,
    inbox: &mut mpsc::UnboundedReceiver<TaskInput>,
    buffered: &mut Vec<Observation>,
    lost: &mut Vec<String>,
    waypoints: &[Point3<f64>],
) -> Result<Option<Option<Vec<f64>>>, BusError> {
    let Ask {
        kind,
        request_id,
        min_graph_version,
        images,
    } = ask;
    let (what, without) = match kind {
        LikelihoodKind::Bias => ("lambda", "no bias this round"),
        LikelihoodKind::Prior => ("context prior", "uniform start"),
    };
    let req = LikelihoodRequest {
        task_id: spec.task_id.clone(),
        kind,
        request_id,
        target: spec.target.clone(),
        min_graph_version,
        waypoints: waypoints.to_vec(),
        radius_m: sarp_world::VISIBILITY_M,
        images_wait_ms: if images.is_empty() {
            0
        } else {
            u32::try_from(settings.fusion_timeout_ms).unwrap_or(u32::MAX)
        },
        images,
    };
    let wait_ms = settings.likelihood_timeout_ms + u64::from(req.images_wait_ms);
    ctx.bus
        .put(&ctx.bus.keys().likelihood_requests(), req)
        .await?;
    ctx.counters.published();
    let deadline = tokio::time::Instant::now() + Duration::from_millis(wait_ms);
    loop {
        let input = tokio::select! {
            i = inbox.recv() => i,
            _ = tokio::time::sleep_until(deadline) => None,
            _ = ctx.shutdown.wait() => return Ok(None),
        };
        match input {
            Some(TaskInput::Reply(r)) if r.request_id == request_id => {
                if r.lambda.len() == waypoints.len() {
                    return Ok(Some(Some(r.lambda)));
                }
                ctx.counters.reject(
                    &ctx.bus.keys().likelihood_replies(),
                    &Rejection::invalid(
                        "lambda",
                        format!(
                            "{what} of {} entries for {} waypoints; {without}",
                            r.lambda.len(),
                            waypoints.len()
                        ),
                    ),
                );
                return Ok(Some(None));
            }
            Some(TaskInput::Reply(_)) => {}
            Some(TaskInput::Observation(o)) => buffered.push(o),
            Some(TaskInput::Lost(r)) => lost.push(r),
            None => {
                tracing::warn!(
                    task = spec.task_id,
                    request_id,
                    "no {what} from inference in time: {without}"
                );
                ctx.counters.add_extra("likelihood_timeouts", 1.0);
                return Ok(Some(None));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn delta(base: u64, version: u64, robot: &str, seq: u64) -> GraphDelta {
        GraphDelta {
            base_version: base,
            version,
            source_robot: robot.into(),
            source_seq: seq,
            instances: vec![],
            relations: vec![],
            removed: vec![],
        }
    }

    #[test]
    fn fused_follows_the_versions_and_a_restarted_fusion_announcement() {
        let mut f = Fused::default();
        f.record(&delta(0, 1, "r1", 0));
        f.record(&delta(1, 2, "r2", 0));
        f.record(&delta(2, 2, "r1", 1));
        assert_eq!(f.version, 2);
        // Fusion restarted with less than we saw: its version is the one to ask inference for.
        f.record(&GraphDelta::announcement(1));
        assert_eq!(f.version, 1);
    }
}
