//! A simulated robot in an AI2-THOR floor plan: the bus adapter of `sarp_sim::SimRobot`. To
//! the rest of the system it is a robot like any other: it holds a liveliness token, takes an
//! image where it starts when a task names it (step 0), and on each [`Command`] executes the
//! action, publishes what its detector sees as a bincode `RawPerception` on its raw perception
//! key, then its [`Observation`]. Between commands it stays where the last one took it (a
//! robot keeps its last command until a new one comes, also while its router is down); a
//! command of the step it last executed, sent again (the policy re-sends a command whose
//! observation does not come, e.g. lost in a router restart), is answered with the same
//! observation again, without moving (`observations_resent` in its status).
//!
//! The simulator owns its world: which floor plan and which ALFRED placement it stands in are
//! its settings, not part of the task (the policy must not know where the objects are). Its
//! seed streams are `sarp_sim`'s, so a search on the bus sees the images of the library run.
//!
//! On a building (`floor_plan` a bus name `building:<rooms>:<seed>`, see
//! `sarp_world::BuildingName`) it rebuilds the building with `Building::make`, stands every
//! room in its placement (`placements`, one per room), and is a `SimRobot::in_rooms`: it sees
//! the scene of the room it stands in, its poses are in the building frame, and the waypoints
//! of its commands and observations are building locations.

use sarp_agent::ModelConfig;
use sarp_bus::bus::bincode_encoding;
use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_sim::{robot_seed, Motion, SimRobot};
use sarp_wire::codec::encode;
use sarp_wire::perception::RawPerception;
use sarp_wire::{
    Action, Command, Observation, Rejection, TargetObservation, TaskEvent, TaskSpec, WireType,
};
use sarp_world::{BuildingName, DetectorModel, Scene, SearchMap, World};
use std::sync::Arc;

/// How many ended task ids a robot remembers (an assignment of one is ignored).
const ENDED_TASKS_KEPT: usize = 64;

/// Where the simulated robot is.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimRobotSettings {
    pub robot_id: String,
    /// A floor plan, or a building's bus name (`building:<rooms>:<seed>`).
    pub floor_plan: String,
    /// Index of the ALFRED placement among the floor plan's trials.
    pub placement: usize,
    /// On a building: the placement of every room, in building order.
    #[serde(default)]
    pub placements: Vec<usize>,
    /// How long a move takes (ms): the robot answers a command this long after it came, as a
    /// real robot does once it has driven there. 0 (the default): at once.
    #[serde(default)]
    pub move_ms: u64,
}

/// What simulated robots share: the world, the detector model, and the model parameters their
/// motion and costs follow (the POMDP's).
#[derive(Debug, Clone)]
pub struct SimWorld {
    pub world: Arc<World>,
    pub detector: DetectorModel,
    pub model: ModelConfig,
}

/// Why a simulated robot stopped.
#[derive(Debug, thiserror::Error)]
pub enum SimRobotError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error(transparent)]
    Sim(#[from] sarp_sim::SimError),
}

async fn publish_step<M: SearchMap>(
    ctx: &ServiceContext,
    robot: &mut SimRobot<'_, M>,
    task: &str,
    step: u32,
    action: Option<Action>,
    cost: f64,
) -> Result<Observation, BusError> {
    let keys = ctx.bus.keys();
    let g = robot.look();
    let seq = g.seq;
    let detected = robot.detected(&g);
    ctx.bus
        .put_raw(
            &keys.perception_raw(robot.id()),
            encode(&RawPerception::from_local(&g)),
            bincode_encoding(RawPerception::TYPE_NAME),
        )
        .await?;
    ctx.counters.published();
    let obs = Observation {
        task_id: task.to_owned(),
        robot_id: robot.id().to_owned(),
        step,
        action,
        observation: if detected {
            TargetObservation::Detected
        } else {
            TargetObservation::NotDetected
        },
        waypoint: robot.at() as u32,
        pose: g.pose,
        cost,
        local_graph_seq: Some(seq),
    };
    ctx.bus
        .put(&keys.observation(robot.id()), obs.clone())
        .await?;
    ctx.counters.published();
    Ok(obs)
}

/// Runs the robot until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    sim: SimWorld,
    settings: SimRobotSettings,
) -> Result<(), SimRobotError> {
    let world = sim.world.clone();
    if BuildingName::is_building(&settings.floor_plan) {
        let building = BuildingName::parse(&settings.floor_plan)?.make(&world)?;
        let map = building.map(&world)?;
        // The rooms' scenes (the truth `building_world` also gives is not the robot's).
        let scenes =
            sarp_sim::building_world(&world, &building, &map, &settings.placements, "")?.scenes;
        run_on(ctx, &sim, &settings, scenes, &map).await
    } else {
        let trial = world
            .trials(&settings.floor_plan)
            .nth(settings.placement)
            .ok_or_else(|| sarp_sim::SimError::NoPlacement {
                floor_plan: settings.floor_plan.clone(),
                placement: settings.placement,
            })?;
        let scene: Scene = world.scene_of(trial)?;
        let waypoints = world.waypoints(&settings.floor_plan)?;
        run_on(ctx, &sim, &settings, vec![scene], waypoints).await
    }
}

/// The robot on `map` (a floor plan's waypoints or a building's locations), seeing `scenes`
/// (one per room of the map).
async fn run_on<M: SearchMap>(
    ctx: ServiceContext,
    sim: &SimWorld,
    settings: &SimRobotSettings,
    scenes: Vec<Scene>,
    map: &M,
) -> Result<(), SimRobotError> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let id = settings.robot_id.clone();
    let scenes: Vec<&Scene> = scenes.iter().collect();
    // Motion and costs depend on the map only (not on the target's rates).
    let motion = Motion::of(&sim.model.params(map, (1, 1), 0));
    let tasks = bus.subscribe::<TaskEvent>(&keys.tasks()).await?;
    let commands = bus.subscribe::<Command>(&keys.command(&id)).await?;
    // The context comes from `ServiceContext::for_robot`: the token is `robot/<id>/alive`.
    let presence = ctx.announce().await?;
    tracing::info!(robot = id, floor_plan = settings.floor_plan, "sim robot up");
    let mut current: Option<(TaskSpec, SimRobot<M>)> = None;
    let mut last_step = 0u32;
    // What it last said, for a command that comes again (see below).
    let mut last_observation: Option<Observation> = None;
    // The tasks it saw end (bounded): an assignment of one that comes again (its sender missed
    // the end, which went while the router was down) is not a task to start again.
    let mut ended: std::collections::VecDeque<String> = Default::default();
    loop {
        tokio::select! {
            msg = tasks.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                match r.envelope.body {
                    TaskEvent::Assigned(spec) => {
                        let Some(index) = spec.robots.iter().position(|r| *r == id) else { continue };
                        if ended.contains(&spec.task_id) {
                            ctx.counters.add_extra("assignments_of_ended_tasks", 1.0);
                            continue;
                        }
                        if current.as_ref().is_some_and(|(s, _)| s.task_id == spec.task_id) {
                            // The assignment sent again: no policy decided on the task yet (it
                            // was down when the first one came). Before any command, say again
                            // what it saw where it stands; after one, nothing changes.
                            if last_step == 0 {
                                if let Some(o) = last_observation.clone() {
                                    ctx.bus.put(&keys.observation(&id), o).await?;
                                    ctx.counters.published();
                                    ctx.counters.add_extra("observations_resent", 1.0);
                                }
                            }
                            continue;
                        }
                        if spec.scene != settings.floor_plan {
                            tracing::warn!(task = spec.task_id, scene = spec.scene, "task is in another floor plan; ignored");
                            continue;
                        }
                        let start = spec.start_waypoints.get(index).copied().unwrap_or(0) as usize;
                        let mut robot = match SimRobot::in_rooms(&sim.detector, scenes.clone(), map, &id, &spec.target, start, robot_seed(spec.seed, index), motion) {
                            Ok(r) => r,
                            Err(e) => {
                                ctx.counters.reject(&r.key, &Rejection::invalid(format!("task {:?}", spec.task_id), e));
                                continue;
                            }
                        };
                        last_observation = Some(publish_step(&ctx, &mut robot, &spec.task_id, 0, None, 0.0).await?);
                        last_step = 0;
                        current = Some((spec, robot));
                    }
                    TaskEvent::Ended(outcome) => {
                        if !ended.contains(&outcome.task_id) {
                            ended.push_back(outcome.task_id.clone());
                            if ended.len() > ENDED_TASKS_KEPT {
                                ended.pop_front();
                            }
                        }
                        if current.as_ref().is_some_and(|(s, _)| s.task_id == outcome.task_id) {
                            current = None;
                            last_observation = None;
                        }
                    }
                    TaskEvent::RobotLost { .. } => {}
                }
            }
            msg = commands.recv() => {
                let Ok(msg) = msg else { break };
                // Decoding, content, another robot's command on its key, a stale seq: `admit`;
                // then what needs the robot's state: a command of another task (or of none),
                // of a step it has moved past, or to a waypoint outside its map.
                // A command of a task it saw end is no fault of anyone's: the end and the
                // task's last command travel on different keys, and the end may come first.
                let current_task = current.as_ref().map(|(s, _)| s.task_id.as_str());
                let Some(r) = ctx.counters.admit_with(msg, |r| {
                    let cmd = &r.envelope.body;
                    if current_task != Some(cmd.task_id.as_str()) {
                        if ended.contains(&cmd.task_id) {
                            return Ok(());
                        }
                        return Err(Rejection::UnknownTask(cmd.task_id.clone()));
                    }
                    if cmd.step < last_step {
                        return Err(Rejection::StaleStep { step: cmd.step, last: last_step });
                    }
                    match cmd.action {
                        Action::Go(j) | Action::Report(j) if j as usize >= map.len() => Err(Rejection::invalid("action", format!("waypoint {j} outside the map ({} waypoints)", map.len()))),
                        _ => Ok(()),
                    }
                }) else { continue };
                let cmd = r.envelope.body;
                if current_task != Some(cmd.task_id.as_str()) {
                    ctx.counters.add_extra("commands_of_ended_tasks", 1.0);
                    continue;
                }
                let Some((spec, robot)) = current.as_mut() else { continue };
                if cmd.step == last_step {
                    // The command it already executed, sent again: the policy did not get the
                    // observation (lost while a router was down). The robot stays where the
                    // command took it and says again what it saw there.
                    if let Some(o) = last_observation.as_ref().filter(|o| o.step == cmd.step) {
                        ctx.bus.put(&keys.observation(&id), o.clone()).await?;
                        ctx.counters.published();
                        ctx.counters.add_extra("observations_resent", 1.0);
                    } else {
                        ctx.counters.reject(&r.key, &Rejection::StaleStep { step: cmd.step, last: last_step });
                    }
                    continue;
                }
                last_step = cmd.step;
                if let Action::Go(j) = cmd.action {
                    if settings.move_ms > 0 {
                        tokio::select! {
                            _ = tokio::time::sleep(std::time::Duration::from_millis(settings.move_ms)) => {}
                            _ = ctx.shutdown.wait() => break,
                        }
                    }
                    let m = robot.go(j as usize);
                    let task = spec.task_id.clone();
                    last_observation = Some(publish_step(&ctx, robot, &task, cmd.step, Some(cmd.action), m.cost).await?);
                }
            }
            _ = ctx.shutdown.wait() => break,
        }
    }
    // The last status goes out before the token goes.
    presence.close().await;
    Ok(())
}
