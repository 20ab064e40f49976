//! One task on the bus: its policy, its agent, and the loop that feeds it rounds and publishes
//! its commands. Every decision is `sarp_agent::Task`'s.

use crate::journal::{Header, Journal, Looked, Resumed, RoundRecord};
use crate::round::{
    ask_inference, collect_round, fetch_lambda, Ask, Fused, TaskInput, PRIOR_REQUEST_ID,
};
use crate::{Maps, PolicyError, PolicySettings};
use nalgebra::Point3;
use sarp_agent::{build_agent, context_prior_belief, predefined_route, AgentSpec, Method, Task};
use sarp_agent::{HierarchicalPlan, Plan, Planner};
use sarp_agent::{RobotObservation, StepOutcome, TaskEnd};
use sarp_bus::service::ServiceContext;
use sarp_pomdp::target_search::SearchAction;
use sarp_wire::{Action, Command, LikelihoodKind, TaskEvent, TaskOutcome, TaskSpec};
use sarp_world::{BuildingName, SearchMap, World};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::sync::{mpsc, watch};

/// What a task plans on: the plan, the positions of its locations (where inference looks for
/// `lambda`), and the predefined tour from each start.
struct TaskMap {
    plan: Arc<dyn Plan>,
    positions: Vec<Point3<f64>>,
    routes: Box<dyn Fn(usize) -> Vec<usize> + Send>,
}

impl TaskMap {
    /// A floor plan's solved POMDP (for the first robot's start), or, on a building's bus name
    /// (`building:<rooms>:<seed>`), the building rebuilt by `Building::make` and its
    /// hierarchical plan with every room's policy solved now. Blocking: solves.
    fn plan(
        world: &World,
        planner: &Arc<Planner>,
        scene: &str,
        q: (u32, u32),
        start: usize,
    ) -> Result<Self, PolicyError> {
        if BuildingName::is_building(scene) {
            let building = BuildingName::parse(scene)?.make(world)?;
            let map = Arc::new(building.map(world)?);
            let rooms = building.room_waypoints(world)?;
            let plan = HierarchicalPlan::new(map.clone(), rooms, planner.clone(), q)?;
            plan.solve_all()?;
            let positions = (0..map.len()).map(|l| map.position(l)).collect();
            Ok(Self {
                plan: Arc::new(plan),
                positions,
                routes: Box::new(move |s| predefined_route(&*map, s)),
            })
        } else {
            let waypoints = world.waypoints(scene)?.clone();
            let solved = planner.policy(scene, &waypoints, q, start)?;
            Ok(Self {
                plan: solved,
                positions: waypoints.positions.clone(),
                routes: Box::new(move |s| predefined_route(&waypoints, s)),
            })
        }
    }
}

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
    fused: watch::Receiver<Fused>,
    known_version: u64,
    resume: Option<(PathBuf, Resumed)>,
) -> Result<Option<TaskOutcome>, PolicyError> {
    let starts: Vec<usize> = spec.start_waypoints.iter().map(|&s| s as usize).collect();
    if spec.robots.is_empty() || starts.len() != spec.robots.len() {
        return Err(sarp_agent::AgentError::Robots {
            robots: spec.robots.len(),
            starts: starts.len(),
        }
        .into());
    }
    let q = maps.planner.quantised_rates(&spec.target);
    let map = {
        let (world, planner, scene, start) = (
            maps.world.clone(),
            maps.planner.clone(),
            spec.scene.clone(),
            starts[0],
        );
        crate::solve::in_background(move || TaskMap::plan(&world, &planner, &scene, q, start))
            .await
            .map_err(|source| PolicyError::Solver {
                task: spec.task_id.clone(),
                source,
            })??
    };
    let TaskMap {
        plan: solved,
        positions,
        routes,
    } = map;
    let n = positions.len();
    ctx.counters.add_extra("policies_used", 1.0);
    let mut buffered = Vec::new();
    let mut lost = Vec::new();
    let mut prior_used: Option<Vec<f64>> = None;
    let agent = match method {
        Method::Sarp => AgentSpec::Sarp { carry_bias: false },
        Method::SarpCarryBias => AgentSpec::Sarp { carry_bias: true },
        Method::Uniform => AgentSpec::Uniform,
        Method::Predefined => AgentSpec::Predefined {
            routes: starts.iter().map(|&s| routes(s)).collect(),
        },
        Method::SarpPrior => {
            // The prior needs a graph the fleet already held when the task was assigned; on an
            // empty one the task starts from the uniform belief, as SARP does. Inference answers
            // on the graph it has when asked, which may hold the task's first images too. A
            // resumed task starts from the prior its journal holds.
            let version = known_version;
            let prior = if let Some((_, r)) = &resume {
                r.header.prior.clone()
            } else if version > 0 {
                match ask_inference(
                    ctx,
                    settings,
                    &spec,
                    Ask {
                        kind: LikelihoodKind::Prior,
                        // Apart from every round's bias request (its step, round 0 too).
                        request_id: PRIOR_REQUEST_ID,
                        min_graph_version: version,
                        images: Vec::new(),
                    },
                    &mut inbox,
                    &mut buffered,
                    &mut lost,
                    &positions,
                )
                .await?
                {
                    Some(p) => p,
                    None => return Ok(None),
                }
            } else {
                None
            };
            prior_used = prior.clone();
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
    // A resumed task is decided as its journal says it was; a new one as the settings say.
    let (coordination, first_look, turn_order) = match &resume {
        Some((_, r)) => (
            r.header.coordination,
            r.header.first_look,
            r.header.turn_order,
        ),
        None => (
            settings.coordination()?,
            settings.first_look()?,
            settings.turn_order()?,
        ),
    };
    let mut task = Task::new(build_agent(agent, n)?, solved, &starts, settings.max_rounds)?
        .with_coordination(coordination)
        .with_first_look(first_look)
        .with_turn_order(turn_order);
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
    // The last command sent to each robot (by index), sent again while its observation is late.
    let mut sent: BTreeMap<usize, Command> = BTreeMap::new();
    let mut journal = match (&settings.state_dir, resume) {
        (None, _) => None,
        (Some(_), Some((path, resumed))) => {
            // Where the policy before this one was: the journal's rounds stepped again.
            for r in &resumed.rounds {
                for &i in &r.inactive {
                    if task.is_active(i) {
                        task.lose(i);
                    }
                }
                let observations: Vec<RobotObservation> =
                    r.observations.iter().map(RobotObservation::from).collect();
                let out = task.step(&observations, r.lambda.as_deref())?;
                sent.extend(commands(&spec, &task, &out));
                if let Some(end) = out.end {
                    let _ = Journal::reopen(&path).and_then(Journal::finish);
                    return Ok(Some(outcome(&spec, &end)));
                }
            }
            ctx.counters
                .add_extra("rounds_replayed", resumed.rounds.len() as f64);
            tracing::info!(
                task = spec.task_id,
                round = task.round(),
                "task resumed; its last commands go out again"
            );
            for c in sent.values() {
                ctx.bus
                    .put(&ctx.bus.keys().command(&c.robot_id), c.clone())
                    .await?;
                ctx.counters.published();
                ctx.counters.add_extra("commands_resent", 1.0);
            }
            journaled(ctx, &spec, Journal::reopen(&path))
        }
        (Some(dir), None) => {
            let header = Header {
                spec: spec.clone(),
                prior: prior_used,
                coordination,
                first_look,
                turn_order,
            };
            journaled(ctx, &spec, Journal::create(dir, &header))
        }
    };
    tracing::info!(task = spec.task_id, scene = spec.scene, target = spec.target, robots = ?spec.robots, "task started");
    loop {
        let Some(round) = collect_round(
            ctx,
            settings,
            &spec,
            &mut task,
            &mut inbox,
            &mut buffered,
            &sent,
            n,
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
                &fused,
                &mut buffered,
                &positions,
            )
            .await?
            {
                Some(l) => l,
                None => return Ok(None),
            }
        } else {
            None
        };
        // Write-ahead: the round is in the journal before its commands go out.
        if let Some(j) = journal.as_mut() {
            let record = RoundRecord {
                inactive: (0..spec.robots.len())
                    .filter(|&i| !task.is_active(i))
                    .collect(),
                observations: round.observations.iter().map(Looked::from).collect(),
                lambda: lambda.clone(),
            };
            if let Err(e) = j.round(&record) {
                tracing::warn!(
                    task = spec.task_id,
                    "{e}; the task goes on without a journal"
                );
                ctx.counters.add_extra("journal_errors", 1.0);
                journal = None;
            }
        }
        let out = task.step(&round.observations, lambda.as_deref())?;
        for (r, cmd) in commands(&spec, &task, &out) {
            ctx.bus
                .put(&ctx.bus.keys().command(&cmd.robot_id.clone()), cmd.clone())
                .await?;
            ctx.counters.published();
            sent.insert(r, cmd);
        }
        if let Some(end) = out.end {
            if let Some(Err(e)) = journal.map(Journal::finish) {
                tracing::warn!(task = spec.task_id, "{e}");
                ctx.counters.add_extra("journal_errors", 1.0);
            }
            return Ok(Some(outcome(&spec, &end)));
        }
    }
}

/// The journal to write, or none (reported and counted) when it cannot be written.
fn journaled(
    ctx: &ServiceContext,
    spec: &TaskSpec,
    journal: Result<Journal, crate::journal::JournalError>,
) -> Option<Journal> {
    journal
        .map_err(|e| {
            tracing::warn!(
                task = spec.task_id,
                "{e}; the task goes on without a journal"
            );
            ctx.counters.add_extra("journal_errors", 1.0);
        })
        .ok()
}

/// The commands of a step, by robot index.
fn commands(spec: &TaskSpec, task: &Task, out: &StepOutcome) -> Vec<(usize, Command)> {
    out.commands
        .iter()
        .map(|(r, action)| {
            let cmd = Command {
                task_id: spec.task_id.clone(),
                robot_id: spec.robots[*r].clone(),
                step: task.round(),
                action: to_wire(*action),
                belief: task.belief().acting().to_vec(),
                biased: out.biased,
            };
            (*r, cmd)
        })
        .collect()
}

fn outcome(spec: &TaskSpec, end: &TaskEnd) -> TaskOutcome {
    TaskOutcome {
        task_id: spec.task_id.clone(),
        reported_location: end.reported.map(|j| j as u32),
        total_cost: end.cost,
        steps: end.rounds,
        reason: end.reason.as_str().to_owned(),
    }
}
