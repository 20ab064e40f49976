//! `bridge`: what `ros2-bridge` adds to a round's decision path, with its default settings.
//!
//! A round with a sarp robot is observation to command to the robot. With a ROS 2 robot the
//! bridge adds two legs: the command becomes a goal on the robot's `goal_pose` key (one more
//! hop, through the bridge), and the boxes of the look become the robot's perception and
//! observation (CDR decoded, placed, labelled, related, encoded). Both are measured where the
//! services run them:
//! - the bridge's leg: `sarp search --ros2` (1 robot, FloorPlan1) through a router in this
//!   process; per Go command, its arrival where a sarp robot would take it (a subscriber on the
//!   robot's command key, a client of the router) to its goal's arrival on the robot's
//!   `goal_pose` key (both in Zenoh's callbacks, in this process: one clock); ceiling: a raw Zenoh
//!   round trip between two clients of a router (the same link crossings: to the bridge and on
//!   to the robot). Reported too: the policy's stamp to each of the two arrivals;
//! - the look: `BridgeCore` on the boxes of every entity of a real trial's scene seen from
//!   each waypoint (FloorPlan1, 201, 301, 401). On the path: the dwell's end (the relations,
//!   the local graph, the observation) to the encoded perception and observation; ceiling: the
//!   encoding alone. Off the path, reported too: the boxes' arrival during the dwell (CDR
//!   decode, placing and labelling), against the decode alone.
//!
//! The target bounds their sum: the leg's p99 plus the look's p99 at most 1 ms. The same
//! searches' decisions (observation to command) are reported against searches with sarp's own
//! robots through a router: the bridge must not slow the base station.

use super::net::WAIT;
use super::{quantile, BenchName, Ctx, Figure};
use anyhow::Context;
use nalgebra::Point3;
use ros2_bridge::core::{BridgeCore, Output, Vocabulary};
use ros2_bridge::{BridgeSettings, BridgeWorld};
use sarp_bus::core::Now;
use sarp_bus::{Bus, ZenohArgs};
use sarp_ros2::msg::builtin_interfaces::Time;
use sarp_ros2::msg::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, PoseWithCovarianceStamped, Quaternion,
};
use sarp_ros2::msg::std_msgs::Header;
use sarp_ros2::msg::vision_msgs::{Detection3D, Detection3DArray};
use sarp_ros2::Message;
use sarp_system::{run_search, SearchConfig, SystemSetup};
use sarp_wire::{TaskEvent, TaskSpec};
use sarp_world::SearchMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const TARGET_MS: f64 = 1.0;

/// Arrivals (ns since the epoch) and, for goals, their sequence numbers, as they came.
type Arrivals = Arc<Mutex<Vec<(u64, i64)>>>;

fn take(a: &Arrivals) -> Vec<(u64, i64)> {
    std::mem::take(&mut *a.lock().expect("not poisoned"))
}

/// What the ROS 2 searches showed, per Go command (ms): its stamp to its goal's arrival at
/// the robot; its stamp to its arrival where a sarp robot takes commands (a subscriber on
/// the robot's command key, a client of the same router); the difference of the two, the
/// bridge's leg. And the searches' decision latencies.
#[derive(Default)]
struct Legs {
    goal: Vec<f64>,
    command: Vec<f64>,
    bridge: Vec<f64>,
    decisions: Vec<f64>,
}

/// `runs` ROS 2 searches (1 robot, FloorPlan1, seeds 1, 2, ...) through a router, after a
/// warm-up search that is not counted (the policy's first solve, the first links).
async fn ros2_searches(setup: &Arc<SystemSetup>, fleet: &str, runs: u64) -> anyhow::Result<Legs> {
    let (router, client) = super::net::loopback_router(fleet).await?;
    let robot = Bus::open(&client, "bench-robot").await?;
    // The goals taken in Zenoh's callback, as the commands are (below): both arrivals stamped
    // without a task's wake-up in between.
    let goals: Arrivals = Arc::default();
    let key = sarp_ros2::keys::data_key(0, "/r1/goal_pose", PoseStamped::description());
    let _goal_sub = robot
        .session()
        .declare_subscriber(key.clone())
        .callback({
            let goals = goals.clone();
            move |sample| {
                let at = sarp_bus::now_ns();
                let seq = sample
                    .attachment()
                    .and_then(|a| sarp_ros2::Attachment::decode(&a.to_bytes()).ok())
                    .map_or(-1, |a| a.sequence);
                goals.lock().expect("not poisoned").push((at, seq));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {key}: {e}"))?;
    let mut legs = Legs::default();
    for i in 0..=runs {
        let zenoh = ZenohArgs {
            fleet: format!("{fleet}-{i}"),
            ..client.clone()
        };
        let watcher = Bus::open(&zenoh, "bench-commands").await?;
        let commands: Arrivals = Arc::default();
        let _sub = watcher
            .subscribe_raw_with(&watcher.keys().command("r1"), {
                let commands = commands.clone();
                move |_| {
                    let at = sarp_bus::now_ns();
                    commands.lock().expect("not poisoned").push((at, 0));
                }
            })
            .await?;
        let cfg = SearchConfig {
            robots: 1,
            seed: i.max(1),
            zenoh,
            ros2: Some(BridgeSettings::default()),
            ..Default::default()
        };
        let report = run_search(&cfg, setup.clone(), |_| {}).await?;
        // The goal of the last command can still be on its way.
        tokio::time::sleep(Duration::from_millis(200)).await;
        let (got, heard) = (take(&goals), take(&commands));
        drop(_sub);
        watcher.close().await;
        if i == 0 {
            continue;
        }
        let gos = report
            .rows
            .iter()
            .filter(|r| r.robot == "r1" && r.action.starts_with("go"));
        // Goal 1 is the start (on the assignment); goal k + 1 is the k-th Go.
        for (row, &(at, _)) in gos.zip(got.iter().filter(|(_, s)| *s >= 2)) {
            let Some(&(cmd_at, _)) = heard.iter().find(|(t, _)| *t >= row.commanded_ns) else {
                continue;
            };
            let ms = |a: u64, b: u64| a.saturating_sub(b) as f64 / 1e6;
            legs.goal.push(ms(at, row.commanded_ns));
            legs.command.push(ms(cmd_at, row.commanded_ns));
            legs.bridge.push(ms(at, cmd_at));
        }
        legs.decisions
            .extend(super::decision::decision_latencies(&report.rows));
    }
    robot.close().await;
    let _ = tokio::time::timeout(Duration::from_secs(5), router.close()).await;
    anyhow::ensure!(!legs.goal.is_empty(), "no goal followed a command");
    Ok(legs)
}

/// Raw Zenoh round trips between two clients of a router (ms).
async fn routed_round_trips(fleet: &str, n: u64) -> anyhow::Result<Vec<f64>> {
    let (router, client) = super::net::loopback_router(fleet).await?;
    let (a, b) = (
        Bus::open(&client, "ping").await?,
        Bus::open(&client, "echo").await?,
    );
    anyhow::ensure!(a.wait_for_link(WAIT).await && b.wait_for_link(WAIT).await);
    let ms = super::net::round_trips(&a, &b, n).await?;
    a.close().await;
    b.close().await;
    let _ = tokio::time::timeout(Duration::from_secs(5), router.close()).await;
    Ok(ms)
}

fn header() -> Header {
    Header {
        stamp: Time::default(),
        frame_id: "map".into(),
    }
}

fn ros_point(p: &Point3<f64>) -> Point {
    Point::from_sarp(p.coords.into())
}

/// The boxes of every entity of `scene` as a detector sends them (CDR, in the `map` frame).
fn boxes_of(scene: &sarp_world::Scene) -> Vec<u8> {
    let detections = scene
        .entities
        .iter()
        .map(|e| {
            let at = ros_point(&e.position);
            Detection3D::single(header(), &e.label, 0.9, at, 0.2, e.key.clone())
        })
        .collect();
    sarp_ros2::encode(&Detection3DArray {
        header: header(),
        detections,
    })
}

/// The times of a look (ms), per look.
#[derive(Default)]
struct Looks {
    /// The boxes' arrival during the dwell: CDR decode and `on_detections` (placed,
    /// labelled). Off the decision path: the dwell waits for its window anyway.
    arrival: Vec<f64>,
    /// The CDR decode alone.
    decode: Vec<f64>,
    /// The dwell's end: `on_timer` (relations, the local graph, the observation) and the
    /// encoded perception and observation, what goes on the bus.
    end: Vec<f64>,
    /// The encoding of that perception and observation alone.
    encode: Vec<f64>,
}

/// Every waypoint of four floor plans' first trials, `repeats` times: the bridge on the boxes
/// of every entity of the scene.
fn looks(setup: &SystemSetup, repeats: usize) -> anyhow::Result<Looks> {
    let world = BridgeWorld::of(setup.world.clone());
    let settings = BridgeSettings::default();
    let dwell = Duration::from_secs_f64(settings.dwell_s);
    let mut looks = Looks::default();
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    for plan in ["FloorPlan1", "FloorPlan201", "FloorPlan301", "FloorPlan401"] {
        let trial = setup.world.trials(plan).next().context("a trial")?;
        let scene = setup.world.scene_of(trial)?;
        let map = setup.world.waypoints(plan)?;
        let cdr = boxes_of(&scene);
        let words = Vocabulary {
            labels: &world.labels,
            receptacles: &world.receptacles,
        };
        let motion = sarp_sim::Motion::of(&world.model.params(map, (1, 1), 0));
        for _ in 0..repeats {
            for i in 0..map.len() {
                let mut core =
                    BridgeCore::new("r1", "/r1", plan, settings.clone(), map, words, motion);
                let at: Now = Duration::ZERO;
                let pose = PoseWithCovarianceStamped {
                    header: header(),
                    pose: PoseWithCovariance {
                        pose: Pose {
                            position: ros_point(&map.position(i)),
                            orientation: Quaternion::default(),
                        },
                        covariance: [0.0; 36],
                    },
                };
                core.on_pose(at, &pose);
                let spec = TaskSpec {
                    task_id: "bench".into(),
                    scene: plan.into(),
                    target: "Mug".into(),
                    robots: vec!["r1".into()],
                    start_waypoints: vec![i as u32],
                    seed: 1,
                };
                core.on_task_event(at, "bench", &TaskEvent::Assigned(spec));
                let t0 = Instant::now();
                let array: Detection3DArray = sarp_ros2::decode(&cdr)?;
                looks.decode.push(ms(t0));
                core.on_detections(at, &array);
                looks.arrival.push(ms(t0));
                let t1 = Instant::now();
                let out = core.on_timer(at + dwell);
                let encoded = encode_outputs(&out);
                looks.end.push(ms(t1));
                let t2 = Instant::now();
                std::hint::black_box(encode_outputs(&out));
                looks.encode.push(ms(t2));
                anyhow::ensure!(encoded > 0, "{plan}: the look at {i} gave nothing");
            }
        }
    }
    Ok(looks)
}

/// The bytes of the perception and observation among `out`, encoded as the adapter sends them.
fn encode_outputs(out: &[Output]) -> usize {
    out.iter()
        .map(|o| match o {
            Output::Perception(p) => sarp_wire::codec::encode(p).len(),
            Output::Observation(obs) => sarp_wire::codec::encode(obs).len(),
            _ => 0,
        })
        .sum()
}

fn three(
    ctx: &mut Ctx,
    case: &str,
    ms: &mut [f64],
    reference: &mut [f64],
    reference_what: &str,
) -> f64 {
    let n = ms.len() as u64;
    for (what, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        ctx.push(
            Figure::new(
                BenchName::Bridge,
                format!("{case} {what}"),
                quantile(ms, p),
                "ms",
            )
            .ceiling(quantile(reference, p), reference_what)
            .samples(n),
        );
    }
    quantile(ms, 0.99)
}

pub async fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let runs: u64 = ctx.pick(3, 30);
    let fleet = super::net::fleet("bridge");
    let mut legs = ros2_searches(&setup, &fleet, runs).await?;
    let mut native =
        super::decision::routed_searches(&setup, &format!("{fleet}-sarp"), runs).await?;
    let mut rtt = routed_round_trips(&format!("{fleet}-rtt"), ctx.pick(500, 5_000)).await?;
    let mut looks = looks(&setup, ctx.pick(1, 20))?;

    three(
        ctx,
        "command -> goal at the robot",
        &mut legs.goal,
        &mut legs.command,
        "command at a sarp robot",
    );
    let leg_p99 = three(
        ctx,
        "bridge's leg: command in -> goal in",
        &mut legs.bridge,
        &mut rtt,
        "raw Zenoh round trip via a router",
    );
    three(
        ctx,
        "boxes in the dwell (off the path)",
        &mut looks.arrival,
        &mut looks.decode,
        "CDR decode of the boxes",
    );
    let look_p99 = three(
        ctx,
        "dwell's end -> observation encoded",
        &mut looks.end,
        &mut looks.encode,
        "encoding the perception, observation",
    );
    let added = leg_p99 + look_p99;
    ctx.push(
        Figure::new(
            BenchName::Bridge,
            "added per round (leg p99 + dwell's end p99)",
            added,
            "ms",
        )
        .samples((legs.bridge.len() + looks.end.len()) as u64)
        .target(format!("<= {TARGET_MS} ms"), added <= TARGET_MS),
    );
    let n = legs.decisions.len() as u64;
    for (what, p) in [("p50", 0.5), ("p99", 0.99)] {
        ctx.push(
            Figure::new(
                BenchName::Bridge,
                format!("decision with ROS 2 robots {what}"),
                quantile(&mut legs.decisions, p),
                "ms",
            )
            .ceiling(quantile(&mut native, p), "the same with sarp robots")
            .samples(n),
        );
    }
    Ok(())
}
