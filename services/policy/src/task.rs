//! One task on the bus: its policy, its agent, and the loop that feeds it rounds and publishes
//! its commands. Every decision is `sarp_agent::Task`'s.

use crate::round::{ask_inference, collect_round, fetch_lambda, Fused, TaskInput};
use crate::{Maps, PolicyError, PolicySettings};
use sarp_agent::{build_agent, context_prior_belief, predefined_route, AgentSpec, Method, Task};
use sarp_bus::service::ServiceContext;
use sarp_pomdp::target_search::SearchAction;
use sarp_wire::{Action, Command, LikelihoodKind, TaskEvent, TaskOutcome, TaskSpec};
use tokio::sync::{mpsc, watch};

fn to_wire(a: SearchAction) -> Action {
    match a {
        SearchAction::Go(j) => Action::Go(j as u32),
        SearchAction::Report(j) => Action::Report(j as u32),
    }
}

/// Drives one task to its end; `None` when the service shuts down first.
#[allow(clippy::too_many_arguments)]
pub(crate) async fn run_task(
    ctx: &ServiceContext,
    maps: &Maps,
    settings: &PolicySettings,
    method: Method,
    spec: TaskSpec,
    mut inbox: mpsc::UnboundedReceiver<TaskInput>,
    mut fused: watch::Receiver<Fused>,
    known_version: u64,
) -> Result<Option<TaskOutcome>, PolicyError> {
    let waypoints = maps.world.waypoints(&spec.scene)?;
    let starts: Vec<usize> = spec.start_waypoints.iter().map(|&s| s as usize).collect();
    if spec.robots.is_empty() || starts.len() != spec.robots.len() {
        return Err(sarp_agent::AgentError::Robots {
            robots: spec.robots.len(),
            starts: starts.len(),
        }
        .into());
    }
    let q = maps.planner.quantised_rates(&spec.target);
    let solved = {
        let (world, planner, scene, start) = (
            maps.world.clone(),
            maps.planner.clone(),
            spec.scene.clone(),
            starts[0],
        );
        tokio::task::spawn_blocking(move || {
            planner
                .policy(&scene, world.waypoints(&scene)?, q, start)
                .map_err(PolicyError::from)
        })
        .await
        .map_err(|source| PolicyError::Solver {
            task: spec.task_id.clone(),
            source,
        })??
    };
    ctx.counters.add_extra("policies_used", 1.0);
    let mut buffered = Vec::new();
    let mut lost = Vec::new();
    let agent = match method {
        Method::Sarp => AgentSpec::Sarp { carry_bias: false },
        Method::SarpCarryBias => AgentSpec::Sarp { carry_bias: true },
        Method::Uniform => AgentSpec::Uniform,
        Method::Predefined => AgentSpec::Predefined {
            routes: starts
                .iter()
                .map(|&s| predefined_route(waypoints, s))
                .collect(),
        },
        Method::SarpPrior => {
            // The prior needs a graph the fleet already held when the task was assigned; on an
            // empty one the task starts from the uniform belief, as SARP does. Inference answers
            // on the graph it has when asked, which may hold the task's first images too.
            let version = known_version;
            let prior = if version > 0 {
                match ask_inference(
                    ctx,
                    settings,
                    &spec,
                    (LikelihoodKind::Prior, 0),
                    version,
                    &mut inbox,
                    &mut buffered,
                    &mut lost,
                    &waypoints.positions,
                )
                .await?
                {
                    Some(p) => p,
                    None => return Ok(None),
                }
            } else {
                None
            };
            match prior {
                Some(lambda0) => {
                    ctx.counters.add_extra("context_priors", 1.0);
                    AgentSpec::SarpWithPrior {
                        prior: context_prior_belief(&lambda0, settings.prior_mix),
                    }
                }
                None => AgentSpec::Sarp { carry_bias: false },
            }
        }
        Method::Corpp | Method::RoomType => {
            return Err(PolicyError::Method(method.as_str().into()))
        }
    };
    let mut task = Task::new(
        build_agent(agent, waypoints.len())?,
        solved,
        &starts,
        settings.max_rounds,
    )?
    .with_coordination(settings.coordination()?);
    for r in lost {
        if let Some(i) = spec.robots.iter().position(|x| *x == r) {
            task.lose(i);
            let event = TaskEvent::RobotLost {
                task_id: spec.task_id.clone(),
                robot_id: r,
            };
            ctx.bus.put(&ctx.bus.keys().tasks(), event).await?;
        }
    }
    tracing::info!(task = spec.task_id, scene = spec.scene, target = spec.target, robots = ?spec.robots, "task started");
    loop {
        let Some(round) = collect_round(
            ctx,
            settings,
            &spec,
            &mut task,
            &mut inbox,
            &mut buffered,
            waypoints.len(),
        )
        .await?
        else {
            return Ok(None);
        };
        let lambda = if task.needs_lambda(&round.observations) {
            match fetch_lambda(
                ctx,
                settings,
                &spec,
                &mut task,
                &round,
                &mut inbox,
                &mut fused,
                &mut buffered,
                &waypoints.positions,
            )
            .await?
            {
                Some(l) => l,
                None => return Ok(None),
            }
        } else {
            None
        };
        let out = task.step(&round.observations, lambda.as_deref())?;
        for (r, action) in &out.commands {
            let cmd = Command {
                task_id: spec.task_id.clone(),
                robot_id: spec.robots[*r].clone(),
                step: task.round(),
                action: to_wire(*action),
                belief: task.belief().acting().to_vec(),
                biased: out.biased,
            };
            ctx.bus
                .put(&ctx.bus.keys().command(&cmd.robot_id.clone()), cmd)
                .await?;
            ctx.counters.published();
        }
        if let Some(end) = out.end {
            return Ok(Some(TaskOutcome {
                task_id: spec.task_id.clone(),
                reported_location: end.reported.map(|j| j as u32),
                total_cost: end.cost,
                steps: end.rounds,
                reason: end.reason.as_str().to_owned(),
            }));
        }
    }
}
