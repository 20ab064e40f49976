//! A simulated robot in an AI2-THOR floor plan: to the rest of the system it is a robot like
//! any other. It holds a liveliness token, takes an image where it starts when a task names it
//! (step 0), and on each [`Command`] executes the action, publishes what its detector sees as a
//! bincode `RawPerception` on its raw perception key, then its [`Observation`].
//!
//! The simulator owns its world: which floor plan and which ALFRED placement it stands in are
//! its settings, not part of the task (the policy must not know where the objects are).
//! Everything random is seeded exactly as the evaluation's simulated robot
//! (`sarp_eval::trial`): the `k`-th image at waypoint `w` uses the stream `(seed, 3, w, k)`, the
//! `i`-th move `(seed, 4, i)`. The first robot of a task uses the task seed as is, so a one-robot
//! search on the bus sees the same images as the library trial with that seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarp_bus::bus::bincode_encoding;
use sarp_bus::service::ServiceContext;
use sarp_bus::BusError;
use sarp_eval::trial::mix_seed;
use sarp_eval::Setup;
use sarp_wire::codec::encode;
use sarp_wire::perception::RawPerception;
use sarp_wire::{
    Action, Command, LocalSceneGraph, Observation, TargetObservation, TaskEvent, TaskSpec, WireType,
};
use sarp_world::{camera_pose, target_detected_at, Scene, WaypointMap};
use std::sync::Arc;

const STREAM_IMAGE: u64 = 3;
const STREAM_MOVE: u64 = 4;
const STREAM_ROBOT: u64 = 0x0052_4F42_4F54;

/// Where the simulated robot is.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimRobotSettings {
    pub robot_id: String,
    pub floor_plan: String,
    /// Index of the ALFRED placement among the floor plan's trials.
    pub placement: usize,
}

/// The robot's seed in a task: the task seed for the first robot, a derived one for the others.
pub fn robot_seed(task_seed: u64, index: usize) -> u64 {
    if index == 0 {
        task_seed
    } else {
        mix_seed(task_seed, &[STREAM_ROBOT, index as u64])
    }
}

/// A task the simulated robot cannot carry out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("start waypoint {start} out of range ({waypoints} waypoints)")]
    Start { start: usize, waypoints: usize },
}

/// One simulated robot in one task: pure and deterministic, no I/O.
pub struct SimRobot<'a> {
    setup: &'a Setup,
    scene: &'a Scene,
    waypoints: &'a WaypointMap,
    id: String,
    target: String,
    pub at: usize,
    visits: Vec<u64>,
    moves: u64,
    images: u64,
    seed: u64,
    params: sarp_pomdp::target_search::TargetSearchParams,
}

impl<'a> SimRobot<'a> {
    pub fn new(
        setup: &'a Setup,
        scene: &'a Scene,
        waypoints: &'a WaypointMap,
        id: &str,
        target: &str,
        start: usize,
        seed: u64,
    ) -> Result<Self, SimError> {
        if start >= waypoints.len() {
            return Err(SimError::Start {
                start,
                waypoints: waypoints.len(),
            });
        }
        let params = setup.params(waypoints, setup.quantised_rates(target), start);
        Ok(Self {
            setup,
            scene,
            waypoints,
            id: id.to_owned(),
            target: target.to_owned(),
            at: start,
            visits: vec![0; waypoints.len()],
            moves: 0,
            images: 0,
            seed,
            params,
        })
    }

    /// An image where the robot stands.
    pub fn look(&mut self) -> LocalSceneGraph {
        let w = self.at;
        let k = self.visits[w];
        self.visits[w] += 1;
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(self.seed, &[STREAM_IMAGE, w as u64, k]));
        let g = self.setup.detector.observe(
            self.scene,
            &camera_pose(&self.waypoints.positions[w], 0.0),
            &self.id,
            self.images,
            &mut rng,
        );
        self.images += 1;
        g
    }

    /// Executes `go_j` (arrives with `p_move` if j is a neighbour); returns its cost.
    pub fn go(&mut self, j: usize) -> f64 {
        let r = self.at;
        let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(self.seed, &[STREAM_MOVE, self.moves]));
        self.moves += 1;
        let u: f64 = rng.gen();
        if j < self.waypoints.len()
            && j != r
            && self.waypoints.is_adjacent(r, j)
            && u < self.params.p_move
        {
            self.at = j;
        }
        if j == r {
            self.params.stay_cost
        } else if j < self.waypoints.len() {
            self.params.move_cost * self.waypoints.distance_m(r, j) / self.params.unit_distance
        } else {
            0.0
        }
    }

    /// Whether an image shows the target in the robot's current waypoint's region.
    pub fn detected(&self, g: &LocalSceneGraph) -> bool {
        target_detected_at(g, &self.target, self.at, self.waypoints)
    }
}

async fn publish_step(
    ctx: &ServiceContext,
    robot: &mut SimRobot<'_>,
    task: &str,
    step: u32,
    action: Option<Action>,
    cost: f64,
) -> Result<(), BusError> {
    let keys = ctx.bus.keys();
    let g = robot.look();
    let seq = g.seq;
    let detected = robot.detected(&g);
    ctx.bus
        .put_raw(
            &keys.perception_raw(&robot.id),
            encode(&RawPerception::from_local(&g)),
            bincode_encoding(RawPerception::TYPE_NAME),
        )
        .await?;
    ctx.counters.published();
    let obs = Observation {
        task_id: task.to_owned(),
        robot_id: robot.id.clone(),
        step,
        action,
        observation: if detected {
            TargetObservation::Detected
        } else {
            TargetObservation::NotDetected
        },
        waypoint: robot.at as u32,
        pose: g.pose,
        cost,
        local_graph_seq: Some(seq),
    };
    ctx.bus.put(&keys.observation(&robot.id), obs).await?;
    ctx.counters.published();
    Ok(())
}

/// Runs the robot until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    setup: Arc<Setup>,
    settings: SimRobotSettings,
) -> anyhow::Result<()> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let id = settings.robot_id.clone();
    let world = &setup.world;
    let trial = world
        .trials(&settings.floor_plan)
        .nth(settings.placement)
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{} has no placement {}",
                settings.floor_plan,
                settings.placement
            )
        })?;
    let scene = world.scene_of(trial)?;
    let waypoints = world.waypoints(&settings.floor_plan)?;
    let tasks = bus.subscribe::<TaskEvent>(&keys.tasks()).await?;
    let commands = bus.subscribe::<Command>(&keys.command(&id)).await?;
    // The context comes from `ServiceContext::for_robot`: the token is `robot/<id>/alive`.
    let _presence = ctx.announce().await?;
    tracing::info!(robot = id, floor_plan = settings.floor_plan, "sim robot up");
    let mut current: Option<(TaskSpec, SimRobot)> = None;
    let mut last_step = 0u32;
    loop {
        tokio::select! {
            msg = tasks.recv() => {
                let Ok(msg) = msg else { break };
                let Ok(r) = msg else { ctx.counters.rejected(); continue };
                ctx.counters.received_envelope(&r.envelope.sender, &r.key, r.envelope.seq);
                match r.envelope.body {
                    TaskEvent::Assigned(spec) => {
                        let Some(index) = spec.robots.iter().position(|r| *r == id) else { continue };
                        if spec.scene != settings.floor_plan {
                            tracing::warn!(task = spec.task_id, scene = spec.scene, "task is in another floor plan; ignored");
                            continue;
                        }
                        let start = spec.start_waypoints.get(index).copied().unwrap_or(0) as usize;
                        let mut robot = SimRobot::new(&setup, &scene, waypoints, &id, &spec.target, start, robot_seed(spec.seed, index))?;
                        publish_step(&ctx, &mut robot, &spec.task_id, 0, None, 0.0).await?;
                        last_step = 0;
                        current = Some((spec, robot));
                    }
                    TaskEvent::Ended(outcome) => {
                        if current.as_ref().is_some_and(|(s, _)| s.task_id == outcome.task_id) {
                            current = None;
                        }
                    }
                    TaskEvent::RobotLost { .. } => {}
                }
            }
            msg = commands.recv() => {
                let Ok(msg) = msg else { break };
                let Ok(r) = msg else { ctx.counters.rejected(); continue };
                ctx.counters.received_envelope(&r.envelope.sender, &r.key, r.envelope.seq);
                let cmd = r.envelope.body;
                let Some((spec, robot)) = current.as_mut() else { continue };
                if cmd.task_id != spec.task_id || cmd.step <= last_step {
                    ctx.counters.rejected();
                    continue;
                }
                last_step = cmd.step;
                if let Action::Go(j) = cmd.action {
                    let cost = robot.go(j as usize);
                    let task = spec.task_id.clone();
                    publish_step(&ctx, robot, &task, cmd.step, Some(cmd.action), cost).await?;
                }
            }
            _ = ctx.shutdown.wait() => break,
        }
    }
    Ok(())
}
