//! `ros2-bridge`: stands in on the sarp side for each ROS 2 robot, as `sim-robot` does for a
//! simulated one. Toward the robot (rmw_zenoh, no ROS install): goals on `/<ns>/goal_pose`
//! (Nav2's bt_navigator takes them), poses from `/<ns>/amcl_pose` or the transforms on `/tf`,
//! 3-D boxes from
//! `/<ns>/detections`, with the bridge's node and entities declared as liveliness tokens (so
//! `ros2 node list` and `ros2 topic list -t` show them). Toward sarp: the robot's perception,
//! observations and liveliness, exactly as a sarp robot publishes them.
//!
//! [`views`] publishes the fleet for RViz while it runs (`/sarp/scene_graph`, `/sarp/belief`,
//! `/sarp/waypoints`, `/sarp/events`).
//!
//! The decisions are in [`core::BridgeCore`]; this adapter connects it to the bus, and publishes
//! the bridge's status (its counts) on the robot's status key as a sarp robot does. Every sample
//! that is refused (no attachment, a bad one, CDR that does not decode, a NaN pose, a box in an
//! unknown frame or of an unknown class) is counted and logged, and the bridge keeps running.

pub mod core;
pub mod settings;
pub mod views;

use crate::core::{BridgeCore, Output, Vocabulary};
use sarp_bus::bus::bincode_encoding;
use sarp_bus::core::Clock;
use sarp_bus::ros2::{Ros2Node, Ros2Refusal, Ros2Subscription};
use sarp_bus::service::ServiceContext;
use sarp_bus::{BusError, LivelinessToken, Received};
use sarp_ros2::keys::Qos;
use sarp_ros2::msg::geometry_msgs::{PoseStamped, PoseWithCovarianceStamped};
use sarp_ros2::msg::tf2_msgs::TFMessage;
use sarp_ros2::msg::vision_msgs::Detection3DArray;
use sarp_wire::codec::encode;
use sarp_wire::perception::{LabelSet, RawPerception};
use sarp_wire::{Command, TaskEvent, WireType};
use sarp_world::{SearchMap, TaskScene, World};
pub use settings::{BridgeSettings, PoseSource};
use std::collections::BTreeSet;
use std::sync::Arc;

/// A ROS 2 robot the bridge stands in for: its sarp id and its ROS namespace.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotBinding {
    pub id: String,
    /// `/robot1`: its topics are `/robot1/goal_pose`, `/robot1/amcl_pose`, `/robot1/detections`.
    pub namespace: String,
}

/// What the bridge needs of the world: the maps and the words boxes may be labelled with.
pub struct BridgeWorld {
    pub world: Arc<World>,
    pub labels: LabelSet,
    pub receptacles: BTreeSet<String>,
    pub model: sarp_agent::ModelConfig,
}

impl BridgeWorld {
    /// The world's labels (what the perception relay accepts) and receptacle types.
    pub fn of(world: Arc<World>) -> Self {
        let receptacles = world
            .layouts()
            .iter()
            .flat_map(|plan| plan.receptacles.iter().map(|r| r.object_type.clone()))
            .collect();
        Self {
            labels: world.layouts().labels(),
            world,
            receptacles,
            model: sarp_agent::ModelConfig::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
}

/// Runs the bridge for one robot in `scene` until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    world: &BridgeWorld,
    scene: &str,
    robot: RobotBinding,
    settings: BridgeSettings,
) -> Result<(), BridgeError> {
    let resolved = TaskScene::resolve(&world.world, scene)?;
    let name = resolved.name();
    match &resolved {
        TaskScene::FloorPlan { waypoints, .. } => {
            run_on(ctx, world, &name, robot, settings, *waypoints).await
        }
        TaskScene::Building { map, .. } => run_on(ctx, world, &name, robot, settings, map).await,
        TaskScene::Site { map, .. } => run_on(ctx, world, &name, robot, settings, &map.map).await,
    }
}

/// The bridge's ROS 2 node in the robot's namespace: the goal it publishes, the pose (from one
/// source: the localisation's `amcl_pose`, or the transforms) and the boxes it takes.
struct RobotTopics {
    _node: Ros2Node,
    goals: sarp_bus::ros2::Ros2Publisher<PoseStamped>,
    poses: Option<Ros2Subscription<PoseWithCovarianceStamped>>,
    transforms: Option<Ros2Subscription<TFMessage>>,
    boxes: Ros2Subscription<Detection3DArray>,
}

impl RobotTopics {
    async fn declare(
        bus: &sarp_bus::Bus,
        namespace: &str,
        settings: &BridgeSettings,
    ) -> Result<Self, BusError> {
        let node = Ros2Node::declare(bus, settings.domain, namespace, "sarp_bridge").await?;
        let goals = node.publisher("goal_pose", Qos::DEFAULT).await?;
        let (poses, transforms) = match settings.pose_source {
            PoseSource::AmclPose => (
                Some(node.subscription("amcl_pose", Qos::DEFAULT).await?),
                None,
            ),
            PoseSource::Tf => (
                None,
                Some(node.subscription(&settings.tf_topic, Qos::DEFAULT).await?),
            ),
        };
        let boxes = node.subscription("detections", Qos::SENSOR_DATA).await?;
        Ok(Self {
            _node: node,
            goals,
            poses,
            transforms,
            boxes,
        })
    }
}

async fn run_on<M: SearchMap>(
    ctx: ServiceContext,
    world: &BridgeWorld,
    scene: &str,
    robot: RobotBinding,
    settings: BridgeSettings,
    map: &M,
) -> Result<(), BridgeError> {
    let bus = ctx.bus.clone();
    let keys = bus.keys().clone();
    let id = robot.id.clone();
    let tasks = bus.subscribe::<TaskEvent>(&keys.tasks()).await?;
    let commands = bus.subscribe::<Command>(&keys.command(&id)).await?;
    let ros = RobotTopics::declare(&bus, &robot.namespace, &settings).await?;
    tracing::info!(
        robot = id,
        namespace = robot.namespace,
        scene,
        "ros2 bridge up"
    );
    let motion = sarp_sim::Motion::of(&world.model.params(map, (1, 1), 0));
    let words = Vocabulary {
        labels: &world.labels,
        receptacles: &world.receptacles,
    };
    let mut core = BridgeCore::new(&id, &robot.namespace, scene, settings, map, words, motion);
    let mut token: Option<LivelinessToken> = None;
    // Its status on the robot's status key, as a sarp robot's; the robot's token is its own.
    let presence = ctx.report_status();
    let clock = Clock::start();
    loop {
        // Task events, commands and the timer first: they are on a round's decision path; the
        // robot's pose and boxes stream in at the robot's rate.
        let out = tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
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
            s = recv_some(&ros.poses) => match s? {
                Ok((pose, _)) => core.on_pose(clock.now(), &pose),
                Err(why) => refused(&why),
            },
            s = recv_some(&ros.transforms) => match s? {
                Ok((tf, _)) => core.on_transforms(clock.now(), &tf),
                Err(why) => refused(&why),
            },
            s = ros.boxes.recv() => match s? {
                Ok((array, _)) => core.on_detections(clock.now(), &array),
                Err(why) => refused(&why),
            },
        };
        emit(&ctx, &id, &ros.goals, &mut token, out).await?;
    }
    // The last status goes out before the token goes.
    presence.close().await;
    drop(token);
    Ok(())
}

/// Carries out the core's outputs in order: the goal to the robot, perception and observation
/// on the robot's sarp keys (each counted as published), its sarp token, the notes.
async fn emit(
    ctx: &ServiceContext,
    id: &str,
    goals: &sarp_bus::ros2::Ros2Publisher<PoseStamped>,
    token: &mut Option<LivelinessToken>,
    out: Vec<Output>,
) -> Result<(), BusError> {
    let (bus, keys) = (&ctx.bus, ctx.bus.keys());
    for o in out {
        match o {
            Output::Goal(g) => {
                goals.put(&g).await?;
                ctx.counters.published();
            }
            Output::Perception(p) => {
                let encoding = bincode_encoding(RawPerception::TYPE_NAME);
                bus.put_raw(&keys.perception_raw(id), encode(&p), encoding)
                    .await?;
                ctx.counters.published();
            }
            Output::Observation(obs) => {
                bus.put(&keys.observation(id), obs).await?;
                ctx.counters.published();
            }
            Output::Alive(true) => {
                if token.is_none() {
                    *token = Some(bus.declare_token(&keys.robot_alive(id)).await?);
                }
            }
            Output::Alive(false) => drop(token.take()),
            Output::Note(n) => n.record(&ctx.counters),
        }
    }
    Ok(())
}

/// The next sample of a subscription the settings chose; never, for one they did not.
async fn recv_some<M: sarp_ros2::Message>(
    sub: &Option<Ros2Subscription<M>>,
) -> Result<Result<(M, sarp_ros2::Attachment), Ros2Refusal>, BusError> {
    match sub {
        Some(s) => s.recv().await,
        None => std::future::pending().await,
    }
}

/// A refused ROS 2 sample: counted under its reason and logged.
fn refused(why: &Ros2Refusal) -> Vec<Output> {
    vec![
        Output::Note(sarp_bus::core::Note::count(why.reason())),
        Output::Note(sarp_bus::core::Note::warn(why.to_string())),
    ]
}
