//! Waiting for a round: every active robot's observation, then (when the agent asks for it)
//! fusion's progress and inference's `lambda`. Message plumbing only; no decision is made here.

use crate::PolicySettings;
use nalgebra::Point3;
use sarp_agent::{RobotObservation, Task};
use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_wire::{
    Action, Command, GraphDelta, LikelihoodKind, LikelihoodReply, LikelihoodRequest, Observation,
    Rejection, TargetObservation, TaskEvent, TaskSpec,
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

/// What the policy knows about fusion's progress: the graph version, and per robot the last
/// fused image's seq.
#[derive(Debug, Clone, Default)]
pub(crate) struct Fused {
    pub version: u64,
    pub per_robot: BTreeMap<String, u64>,
}

/// How many robots' last fused images [`Fused`] remembers; beyond it the robot of the smallest
/// id is forgotten (its round then waits `fusion_timeout_ms` at most): deltas naming made-up
/// robots cannot grow it.
pub(crate) const FUSED_ROBOTS_KEPT: usize = 4_096;

impl Fused {
    pub fn record(&mut self, d: &GraphDelta) {
        if d.is_announcement() {
            // Graph fusion restarted at this version (`GraphDelta::announcement`): it is the
            // truth, also when older than what we saw (it lost state it never stored).
            self.version = d.version;
            return;
        }
        self.version = self.version.max(d.version);
        if self.per_robot.len() >= FUSED_ROBOTS_KEPT
            && !self.per_robot.contains_key(&d.source_robot)
        {
            self.per_robot.pop_first();
        }
        let e = self
            .per_robot
            .entry(d.source_robot.clone())
            .or_insert(d.source_seq);
        *e = (*e).max(d.source_seq);
    }
}

/// One round's observations in the agent's form, plus the images fusion must have fused.
pub(crate) struct Round {
    pub observations: Vec<RobotObservation>,
    images: Vec<(String, u64)>,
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
        if let Some(s) = o.local_graph_seq {
            images.push((o.robot_id.clone(), s));
        }
    }
    Ok(Some(Round {
        observations,
        images,
    }))
}

/// Asks inference for `lambda` once fusion has the round's images. `Ok(None)`: shutdown;
/// `Ok(Some(None))`: no usable answer in time (the round goes on without bias).
#[allow(clippy::too_many_arguments)]
pub(crate) async fn fetch_lambda(
    ctx: &ServiceContext,
    settings: &PolicySettings,
    spec: &TaskSpec,
    task: &mut Task,
    round: &Round,
    inbox: &mut mpsc::UnboundedReceiver<TaskInput>,
    fused: &mut watch::Receiver<Fused>,
    buffered: &mut Vec<Observation>,
    waypoints: &[Point3<f64>],
) -> Result<Option<Option<Vec<f64>>>, BusError> {
    let step = task.round();
    let waited = tokio::time::timeout(
        Duration::from_millis(settings.fusion_timeout_ms),
        fused.wait_for(|f| {
            round
                .images
                .iter()
                .all(|(r, s)| f.per_robot.get(r).is_some_and(|x| x >= s))
        }),
    )
    .await
    .is_ok();
    if !waited {
        tracing::warn!(
            task = spec.task_id,
            step,
            "fusion did not report the round's images in time"
        );
    }
    let version = fused.borrow().version;
    let mut lost = Vec::new();
    let answer = ask_inference(
        ctx,
        settings,
        spec,
        (LikelihoodKind::Bias, u64::from(step)),
        version,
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

/// Asks inference for `lambda` (`kind` Bias, request id = the round) or the context prior
/// `lambda0` (`kind` Prior, request 0: before the task's first decision) on a graph at least at
/// `version`, and waits for the answer. `Ok(None)`: shutdown; `Ok(Some(None))`: no usable answer
/// in time (no bias this round; a uniform start). Observations that arrive meanwhile wait in
/// `buffered`, robots lost meanwhile in `lost`.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn ask_inference(
    ctx: &ServiceContext,
    settings: &PolicySettings,
    spec: &TaskSpec,
    (kind, request_id): (LikelihoodKind, u64),
    version: u64,
    inbox: &mut mpsc::UnboundedReceiver<TaskInput>,
    buffered: &mut Vec<Observation>,
    lost: &mut Vec<String>,
    waypoints: &[Point3<f64>],
) -> Result<Option<Option<Vec<f64>>>, BusError> {
    let (what, without) = match kind {
        LikelihoodKind::Bias => ("lambda", "no bias this round"),
        LikelihoodKind::Prior => ("context prior", "uniform start"),
    };
    let req = LikelihoodRequest {
        task_id: spec.task_id.clone(),
        kind,
        request_id,
        target: spec.target.clone(),
        min_graph_version: version,
        waypoints: waypoints.to_vec(),
        radius_m: sarp_world::VISIBILITY_M,
    };
    ctx.bus
        .put(&ctx.bus.keys().likelihood_requests(), req)
        .await?;
    ctx.counters.published();
    let deadline =
        tokio::time::Instant::now() + Duration::from_millis(settings.likelihood_timeout_ms);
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
        assert_eq!(f.per_robot["r1"], 1);
        // Fusion restarted with less than we saw: its version is the one to ask inference for.
        f.record(&GraphDelta::announcement(1));
        assert_eq!(f.version, 1);
        assert!(
            !f.per_robot.contains_key(""),
            "an announcement names no robot"
        );
        assert_eq!(f.per_robot["r1"], 1, "images fused before stay fused");
    }

    #[test]
    fn fused_remembers_a_bounded_number_of_robots() {
        let mut f = Fused::default();
        for i in 0..FUSED_ROBOTS_KEPT + 5 {
            f.record(&delta(i as u64, i as u64 + 1, &format!("r{i:05}"), 0));
        }
        assert_eq!(f.per_robot.len(), FUSED_ROBOTS_KEPT);
        assert!(f
            .per_robot
            .contains_key(&format!("r{:05}", FUSED_ROBOTS_KEPT + 4)));
    }
}
