//! A simulated robot in an AI2-THOR floor plan, on the bus. To the rest of the system it is a
//! robot like any other: it holds a liveliness token, takes an image where it starts when a
//! task names it (step 0), and on each [`Command`] executes the action, publishes what its
//! detector sees as a bincode `RawPerception` on its raw perception key, then its
//! [`Observation`](sarp_wire::Observation). Between commands it stays where the last one took
//! it (a robot keeps its last command until a new one comes, also while its router is down); a
//! command of the step it last executed, sent again (the policy re-sends a command whose
//! observation does not come, e.g. lost in a router restart), is answered with the same
//! observation again, without moving (`observations_resent` in its status).
//!
//! What it decides is in [`core`]: [`RobotCore`], a `sarp_sim::SimRobot` with the
//! robot's protocol state, takes the time and one event and returns what to publish and what
//! to count, with no I/O and no clock (so a move's `move_ms` is a deadline the core names, not
//! a sleep). This file is its adapter: it loads the robot's floor plan or building, subscribes
//! to the task events and its commands, passes each through the bus's gate
//! (`Counters::admit_with`, with the core's check of a command), hands it to the core with the
//! time, calls the core's timer at its deadline, and publishes the core's outputs (counting
//! each as published) and records its notes.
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

pub mod core;
pub mod ros2;

use crate::core::{Output, RobotCore};
use sarp_agent::ModelConfig;
use sarp_bus::bus::{bincode_encoding, Received};
use sarp_bus::core::Clock;
use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_wire::codec::encode;
use sarp_wire::perception::RawPerception;
use sarp_wire::{Command, TaskEvent, WireType};
use sarp_world::{DetectorModel, Scene, SearchMap, TaskScene, World};
use std::sync::Arc;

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

impl SimRobotSettings {
    /// The placement of every room: `placements`, or on a floor plan that gives none,
    /// `placement`.
    pub fn room_placements(&self) -> &[usize] {
        if self.placements.is_empty() {
            std::slice::from_ref(&self.placement)
        } else {
            &self.placements
        }
    }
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

/// Runs the robot until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    sim: SimWorld,
    settings: SimRobotSettings,
) -> Result<(), SimRobotError> {
    let world = sim.world.clone();
    // On a site made from a floor plan or building, the robot moves in what it was made from:
    // the same locations in the same order.
    let task_scene = TaskScene::resolve(&world, &settings.floor_plan)?.simulated(&world)?;
    let scenes = sarp_sim::scenes_seen(&world, &task_scene, settings.room_placements())?;
    match &task_scene {
        TaskScene::Building { map, .. } => run_on(ctx, &sim, &settings, scenes, map).await,
        TaskScene::FloorPlan { waypoints, .. } => {
            run_on(ctx, &sim, &settings, scenes, *waypoints).await
        }
        TaskScene::Site { name, .. } => Err(sarp_world::WorldError::SiteScene(format!(
            "site {name}: a simulated robot needs a site made from a floor plan or building"
        ))
        .into()),
    }
}

/// Runs robot `index` of task `spec` as a ROS 2 robot ([`ros2`]) on `bus` until `shutdown`
/// fires: the scene and placements of `settings`, as [`run`] resolves them.
pub async fn run_ros2(
    bus: &sarp_bus::Bus,
    sim: SimWorld,
    settings: SimRobotSettings,
    ros: ros2::Ros2SimSettings,
    spec: sarp_wire::TaskSpec,
    shutdown: sarp_bus::service::Shutdown,
) -> Result<(), SimRobotError> {
    let world = sim.world.clone();
    let task_scene = TaskScene::resolve(&world, &settings.floor_plan)?.simulated(&world)?;
    let scenes = sarp_sim::scenes_seen(&world, &task_scene, settings.room_placements())?;
    let index = spec
        .robots
        .iter()
        .position(|r| *r == settings.robot_id)
        .unwrap_or(0);
    match &task_scene {
        TaskScene::Building { map, .. } => {
            ros2::run(bus, &sim, &scenes, map, &spec, index, &ros, shutdown).await
        }
        TaskScene::FloorPlan { waypoints, .. } => {
            ros2::run(bus, &sim, &scenes, *waypoints, &spec, index, &ros, shutdown).await
        }
        TaskScene::Site { name, .. } => Err(sarp_world::WorldError::SiteScene(format!(
            "site {name}: a simulated robot needs a site made from a floor plan or building"
        ))
        .into()),
    }
}

/// The robot on `map` (a floor plan's waypoints or a building's locations), seeing `scenes`
/// (one per room of the map): every event to the core, every output of it to the bus.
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
    let tasks = bus.subscribe::<TaskEvent>(&keys.tasks()).await?;
    let commands = bus.subscribe::<Command>(&keys.command(&id)).await?;
    // The context comes from `ServiceContext::for_robot`: the token is `robot/<id>/alive`.
    let presence = ctx.announce().await?;
    tracing::info!(robot = id, floor_plan = settings.floor_plan, "sim robot up");
    let mut core = RobotCore::new(sim, settings, scenes.iter().collect(), map);
    let clock = Clock::start();
    loop {
        let out = tokio::select! {
            msg = tasks.recv() => {
                let Ok(msg) = msg else { break };
                let Some(r) = ctx.counters.admit(msg) else { continue };
                core.on_task_event(clock.now(), &r.key, &r.envelope.body)
            }
            msg = commands.recv() => {
                let Ok(msg) = msg else { break };
                let check = |r: &Received<Command>| core.check_command(&r.envelope.body);
                let Some(r) = ctx.counters.admit_with(msg, check) else { continue };
                core.on_command(clock.now(), &r.key, &r.envelope.body)
            }
            _ = clock.sleep_until(core.next_deadline()) => core.on_timer(clock.now()),
            // A move under way when the shutdown comes is not finished.
            _ = ctx.shutdown.wait() => break,
        };
        emit(&ctx, &id, out).await?;
    }
    // The last status goes out before the token goes.
    presence.close().await;
    Ok(())
}

/// Publishes the core's messages in its order (each counted as published) and records its
/// notes.
async fn emit(ctx: &ServiceContext, id: &str, out: Vec<Output>) -> Result<(), BusError> {
    let keys = ctx.bus.keys();
    for o in out {
        match o {
            Output::Perception(p) => {
                let encoding = bincode_encoding(RawPerception::TYPE_NAME);
                ctx.bus
                    .put_raw(&keys.perception_raw(id), encode(&p), encoding)
                    .await?;
                ctx.counters.published();
            }
            Output::Observation(obs) => {
                ctx.bus.put(&keys.observation(id), obs).await?;
                ctx.counters.published();
            }
            Output::Note(note) => note.record(&ctx.counters),
        }
    }
    Ok(())
}
