//! Hostile input on every key a service reads: random bytes, truncated,
//! trailing and oversized bincode, another schema version, valid envelopes with absurd
//! contents (NaN poses and numbers, too many entries, another robot's message on a robot's
//! key, a robot not in the task, a task the robot is not in), and sequence numbers going
//! backwards. Each service counts each input under its reason in its status
//! (`rejected.<reason>`, exactly as often as sent), nothing of them takes effect, and a valid
//! message after them still does. The recorder, which reads everything, records the garbage
//! byte for byte.

use nalgebra::{Isometry3, Point3};
use sarp_bus::bus::ZEncoding;
use sarp_tests::hostile::{
    before, byte_classes, counted, envelope, extra, next, noise, within, Bench, Hostile,
};
use sarp_wire::codec::{encode, encode_json};
use sarp_wire::perception::{LabelSet, RawPerception};
use sarp_wire::{
    Action, Command, Detection, GraphDelta, Instance, LikelihoodKind, LikelihoodReply,
    LikelihoodRequest, LocalSceneGraph, Observation, Status, TargetObservation, TaskEvent,
    TaskSpec,
};
use std::sync::Arc;
use std::time::Duration;

/// How long to listen for what must not come.
const QUIET: Duration = Duration::from_millis(500);

fn image(robot: &str, seq: u64, detections: usize) -> LocalSceneGraph {
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: 0,
        pose: Isometry3::translation(1.0, 1.5, 0.0),
        detections: (0..detections)
            .map(|k| Detection {
                label: "Apple".into(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(0.7 * k as f64, -1.0, 0.2),
            })
            .collect(),
        relations: vec![],
    }
}

fn observation(task: &str, robot: &str, waypoint: u32) -> Observation {
    Observation {
        task_id: task.into(),
        robot_id: robot.into(),
        step: 0,
        action: None,
        observation: TargetObservation::NotDetected,
        waypoint,
        pose: Isometry3::translation(1.0, 1.5, 2.0),
        cost: 0.0,
        local_graph_seq: None,
    }
}

fn command(task: &str, robot: &str, step: u32, to: u32) -> Command {
    Command {
        task_id: task.into(),
        robot_id: robot.into(),
        step,
        action: Action::Go(to),
        belief: vec![0.5, 0.5],
        biased: false,
    }
}

/// A task assignment naming a robot twice: no task can be planned from it.
fn twice(spec: &TaskSpec, task: &str) -> TaskEvent {
    let mut bad = spec.clone();
    bad.task_id = task.into();
    bad.robots = vec![spec.robots[0].clone(); 2];
    bad.start_waypoints = vec![0; 2];
    TaskEvent::Assigned(bad)
}

/// Sends on `tasks` garbage and a task naming its robot twice, then the valid assignment of
/// `spec`, then another assignment sent before it (`stale_seq`); returns the hostile ones.
async fn hostile_tasks(b: &Bench, spec: &TaskSpec) -> Vec<Hostile> {
    let sarp = |seq, body| envelope("sarp-task.0", seq, body);
    let key = b.keys.tasks();
    let mut tasks = byte_classes(&sarp(10, TaskEvent::Assigned(spec.clone())));
    tasks.push(("invalid_content", encode(&sarp(11, twice(spec, "bad")))));
    b.send(&key, &tasks).await;
    let valid = sarp(20, TaskEvent::Assigned(spec.clone()));
    b.put(&key, &valid).await;
    let mut stale = spec.clone();
    stale.task_id = "stale".into();
    tasks.push((
        "stale_seq",
        encode(&before(&valid, TaskEvent::Assigned(stale))),
    ));
    b.send(&key, &tasks[tasks.len() - 1..]).await;
    tasks
}

/// The one-robot task of FloorPlan1 that `sarp task --seed 1` assigns.
fn planned() -> sarp_sim::PlannedTask {
    let setup = sarp_tests::system_setup();
    let mut p = sarp_system::plan_task(&setup, "FloorPlan1", None, 1, 1).expect("the task plans");
    p.spec.task_id = "t".into();
    p
}

fn tiny_dataset() -> Arc<sarp_context::ContextData> {
    let mut d = sarp_context::SceneGraphDataset::new();
    for i in 0..20 {
        let labels: &[&str] = if i % 2 == 0 {
            &["Apple", "CounterTop"]
        } else {
            &["Fridge", "Sink"]
        };
        let labels: Vec<String> = labels.iter().map(|l| l.to_string()).collect();
        d.push_image(&labels, &[]).unwrap();
    }
    Arc::new(sarp_context::ContextData::Views(d))
}

type Fusion =
    tokio::task::JoinHandle<Result<sarp_fusion::GlobalGraph, graph_fusion::FusionServiceError>>;

/// Graph fusion running on `b` with `settings`, once it is up, with subscriptions to its
/// deltas and its status.
async fn start_fusion(
    b: &Bench,
    settings: graph_fusion::FusionSettings,
) -> (
    Fusion,
    sarp_bus::TypedSubscriber<GraphDelta>,
    sarp_bus::TypedSubscriber<Status>,
) {
    let ctx = b.service("graph-fusion", "0").await;
    let fusion = tokio::spawn(graph_fusion::run(ctx, settings));
    let deltas = b.subscribe::<GraphDelta>(&b.keys.graph_delta()).await;
    let status = b
        .subscribe::<Status>(&b.keys.status("graph-fusion", "0"))
        .await;
    b.wait_alive(&b.keys.service_alive("graph-fusion", "0"))
        .await;
    (fusion, deltas, status)
}

#[tokio::test(flavor = "multi_thread")]
async fn graph_fusion_rejects_each_hostile_input_with_a_counted_reason() {
    let b = Bench::new("hostile-fusion").await;
    let (fusion, deltas, status) = start_fusion(&b, Default::default()).await;
    let key = b.keys.local_graph("r1");
    let relay = |seq, body| envelope("relay.0", seq, body);
    let mut nan = image("r1", 2, 2);
    nan.pose.translation.vector.x = f64::NAN;
    let mut far = image("r1", 3, 2);
    far.detections[1].centroid_camera.z = 1e300;
    let mut hostile = byte_classes(&relay(100, image("r1", 1, 2)));
    hostile.extend([
        // A million detections are over the size limit; two thousand over fusion's bound.
        ("too_large", encode(&relay(102, image("r1", 4, 1_000_000)))),
        ("invalid_content", encode(&relay(103, image("r1", 5, 2000)))),
        ("invalid_content", encode(&relay(104, nan))),
        ("invalid_content", encode(&relay(105, far))),
        ("robot_mismatch", encode(&relay(106, image("r9", 6, 2)))),
    ]);
    b.send(&key, &hostile).await;
    // Then a valid image: fusion is still running, and it is the first thing in the graph.
    let valid = relay(0, image("r1", 7, 2));
    b.put(&key, &valid).await;
    let d = next(&deltas).await.body;
    assert_eq!((d.source_seq, d.base_version, d.version), (7, 0, 1));
    assert_eq!(
        d.instances.len(),
        2,
        "nothing of the hostile inputs is in the graph"
    );
    // Sent before it (seq and stamp behind): refused, and no delta.
    hostile.push(("stale_seq", encode(&before(&valid, image("r1", 8, 3)))));
    b.send(&key, &hostile[hostile.len() - 1..]).await;
    let s = counted(&status, &hostile).await;
    assert_eq!(extra(&s, "instances"), 2.0);
    assert!(
        within(&deltas, QUIET).await.is_none(),
        "the stale image was not fused"
    );
    let graph = b.stop(fusion).await;
    assert_eq!(graph.len(), 2);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_flood_of_snapshot_queries_is_answered_within_its_budget_and_fusion_goes_on() {
    let b = Bench::new("hostile-snapshots").await;
    let rate = 5.0;
    let settings = graph_fusion::FusionSettings {
        snapshot_queries_per_s: rate,
        ..Default::default()
    };
    let (fusion, deltas, status) = start_fusion(&b, settings).await;
    let asker = b.bus("asker").await;
    // The first answer, once the asker's session knows the queryable (until then a query
    // ends with no reply, as a refused one does).
    let started = std::time::Instant::now();
    while asker
        .query_snapshot(Duration::from_secs(5))
        .await
        .unwrap()
        .is_none()
    {
        assert!(started.elapsed() < Duration::from_secs(10), "no answer");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let started = std::time::Instant::now();
    let (mut answered, mut refused) = (1u64, 0u64);
    for _ in 0..60 {
        // A refused query ends at once with no reply, not at its timeout.
        let t = std::time::Instant::now();
        match asker.query_snapshot(Duration::from_secs(5)).await.unwrap() {
            Some(_) => answered += 1,
            None => {
                refused += 1;
                assert!(t.elapsed() < Duration::from_secs(4), "{:?}", t.elapsed());
            }
        }
    }
    let most = rate + rate * started.elapsed().as_secs_f64() + 1.0;
    assert!(
        answered >= rate as u64 && answered as f64 <= most,
        "{answered} answered in {:?} (at most {most})",
        started.elapsed()
    );
    // Fusion still fuses, and its status counts what it refused.
    b.put(
        &b.keys.local_graph("r1"),
        &envelope("relay.0", 0, image("r1", 1, 2)),
    )
    .await;
    let d = next(&deltas).await.body;
    assert_eq!((d.base_version, d.version), (0, 1));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let s = next(&status).await.body;
        if extra(&s, "rejected.overloaded") == refused as f64 {
            assert_eq!(extra(&s, "snapshots_served"), answered as f64);
            break;
        }
        assert!(std::time::Instant::now() < deadline, "{s:#?}");
    }
    b.stop(fusion).await;
    asker.close().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn the_perception_relay_rejects_each_hostile_input_with_a_counted_reason() {
    let b = Bench::new("hostile-relay").await;
    let ctx = b.service("perception-relay", "0").await;
    let relay = tokio::spawn(perception_relay::run(ctx, LabelSet::new(["Apple"])));
    let forwarded = b
        .subscribe::<LocalSceneGraph>(&b.keys.local_graph_any())
        .await;
    let status = b
        .subscribe::<Status>(&b.keys.status("perception-relay", "0"))
        .await;
    b.wait_alive(&b.keys.service_alive("perception-relay", "0"))
        .await;
    let key = b.keys.perception_raw("r1");
    let raw = |g: &LocalSceneGraph| RawPerception::from_local(g);
    let good = encode(&raw(&image("r1", 1, 2)));
    let mut trailing = good.clone();
    trailing.push(0);
    let mut nan = raw(&image("r1", 2, 2));
    nan.pose.position[1] = f64::NAN;
    let mut pear = raw(&image("r1", 3, 2));
    pear.objects[0].label = "Pear".into();
    // The foreign input has no envelope: no schema version, no sender to number.
    let bincode: Vec<Hostile> = vec![
        ("undecodable", noise(37)),
        ("undecodable", good[..good.len() / 2].to_vec()),
        ("trailing_bytes", trailing),
        (
            "too_large",
            vec![0; sarp_wire::codec::MAX_MESSAGE_BYTES + 1],
        ),
        ("invalid_content", encode(&nan)),
        ("invalid_content", encode(&raw(&image("r1", 4, 2000)))),
        ("invalid_content", encode(&pear)),
        ("robot_mismatch", encode(&raw(&image("r9", 5, 2)))),
    ];
    let json: Vec<Hostile> = vec![
        ("undecodable", b"{\"robot_id\": \"r1\", \"seq\":".to_vec()),
        (
            "too_large",
            vec![b' '; sarp_wire::codec::MAX_MESSAGE_BYTES + 1],
        ),
        ("robot_mismatch", encode_json(&raw(&image("r9", 6, 2)))),
    ];
    b.send(&key, &bincode).await;
    b.send_as(&key, &json, ZEncoding::APPLICATION_JSON).await;
    let valid = encode_json(&raw(&image("r1", 7, 2)));
    b.send_as(&key, &[("", valid)], ZEncoding::APPLICATION_JSON)
        .await;
    let g = next(&forwarded).await.body;
    assert_eq!(
        (g.robot_id.as_str(), g.seq),
        ("r1", 7),
        "only the valid image"
    );
    let all: Vec<Hostile> = bincode.into_iter().chain(json).collect();
    counted(&status, &all).await;
    assert!(within(&forwarded, QUIET).await.is_none());
    b.stop(relay).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn inference_rejects_hostile_deltas_and_requests_with_counted_reasons() {
    let b = Bench::new("hostile-inference").await;
    let ctx = b.service("inference", "0").await;
    let settings = inference::InferenceSettings {
        // Long enough that the valid request waits for the valid delta, whichever comes first.
        request_timeout_ms: 5_000,
        snapshot_timeout_ms: 200,
        ..Default::default()
    };
    let service = tokio::spawn(inference::run(ctx, tiny_dataset(), settings));
    let replies = b
        .subscribe::<LikelihoodReply>(&b.keys.likelihood_replies())
        .await;
    let status = b
        .subscribe::<Status>(&b.keys.status("inference", "0"))
        .await;
    b.wait_alive(&b.keys.service_alive("inference", "0")).await;

    let delta = |base, version, x: f64| GraphDelta {
        base_version: base,
        version,
        source_robot: "r1".into(),
        source_seq: version,
        instances: vec![Instance {
            id: version,
            label: "Apple".into(),
            position: Point3::new(x, 0.5, 1.0),
            observations: 1,
            seen_by: vec!["r1".into()],
        }],
        relations: vec![],
        removed: vec![],
    };
    let gf = |seq, body| envelope("graph-fusion.0", seq, body);
    // Each hostile delta would move the graph to version 7 if it were followed.
    let mut deltas = byte_classes(&gf(10, delta(0, 7, 1.0)));
    deltas.extend([
        ("invalid_content", encode(&gf(11, delta(0, 7, f64::NAN)))),
        ("invalid_content", encode(&gf(12, delta(0, 7, 1e12)))),
        ("invalid_content", encode(&gf(13, delta(9, 7, 1.0)))),
    ]);
    let dkey = b.keys.graph_delta();
    b.send(&dkey, &deltas).await;
    let valid = gf(20, delta(0, 1, 1.0));
    b.put(&dkey, &valid).await;
    deltas.push(("stale_seq", encode(&before(&valid, delta(1, 7, 2.0)))));
    b.send(&dkey, &deltas[deltas.len() - 1..]).await;

    let request = |id, waypoints: Vec<Point3<f64>>, radius_m| LikelihoodRequest {
        task_id: "t".into(),
        kind: LikelihoodKind::Bias,
        request_id: id,
        target: "Apple".into(),
        min_graph_version: 1,
        waypoints,
        radius_m,
        images: vec![],
        images_wait_ms: 0,
    };
    let at = vec![Point3::new(1.0, 0.5, 1.0)];
    let policy = |seq, body| envelope("policy.0", seq, body);
    let mut requests = byte_classes(&policy(10, request(90, at.clone(), 1.5)));
    requests.extend([
        (
            "invalid_content",
            encode(&policy(
                11,
                request(91, vec![Point3::new(f64::NAN, 0.0, 0.0)], 1.5),
            )),
        ),
        (
            "invalid_content",
            encode(&policy(
                12,
                request(92, vec![Point3::origin(); 20_000], 1.5),
            )),
        ),
        (
            "invalid_content",
            encode(&policy(13, request(93, at.clone(), f64::NAN))),
        ),
    ]);
    let rkey = b.keys.likelihood_requests();
    b.send(&rkey, &requests).await;
    let valid = policy(20, request(1, at.clone(), 1.5));
    b.put(&rkey, &valid).await;
    let reply = next(&replies).await.body;
    assert_eq!(reply.request_id, 1, "only the valid request is answered");
    assert_eq!(reply.graph_version, 1, "on the valid delta's graph");
    assert_eq!(reply.lambda.len(), 1);
    requests.push(("stale_seq", encode(&before(&valid, request(94, at, 1.5)))));
    b.send(&rkey, &requests[requests.len() - 1..]).await;

    let all: Vec<Hostile> = deltas.into_iter().chain(requests).collect();
    let s = counted(&status, &all).await;
    assert_eq!(
        extra(&s, "graph_version"),
        1.0,
        "no hostile delta was followed"
    );
    assert!(
        within(&replies, QUIET).await.is_none(),
        "the stale request is not answered"
    );
    b.stop(service).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn the_policy_rejects_hostile_input_on_each_of_its_keys_with_counted_reasons() {
    let setup = sarp_tests::system_setup();
    let p = planned();
    let robot = p.spec.robots[0].clone();
    let b = Bench::new("hostile-policy").await;
    let ctx = b.service("policy", "0").await;
    let maps = policy::Maps {
        world: setup.world.clone(),
        planner: setup.planner.clone(),
    };
    let settings = policy::PolicySettings {
        command_resend_ms: 0,
        ..Default::default()
    };
    let service = tokio::spawn(policy::run(ctx, maps, settings));
    let commands = b.subscribe::<Command>(&b.keys.command_any()).await;
    let status = b.subscribe::<Status>(&b.keys.status("policy", "0")).await;
    b.wait_alive(&b.keys.service_alive("policy", "0")).await;
    let tasks = hostile_tasks(&b, &p.spec).await;
    // Every task event counted: the valid task runs (a robot is "not in the task" only then).
    counted(&status, &tasks).await;

    // graph/delta and inference/reply: garbage and impossible numbers.
    let mut nan_delta = GraphDelta::announcement(4);
    nan_delta.version = 5;
    nan_delta.instances.push(Instance {
        id: 1,
        label: "Apple".into(),
        position: Point3::new(f64::NAN, 0.0, 0.0),
        observations: 1,
        seen_by: vec![robot.clone()],
    });
    let gf = |seq, body| envelope("graph-fusion.0", seq, body);
    let mut deltas = byte_classes(&gf(10, GraphDelta::announcement(3)));
    deltas.push(("invalid_content", encode(&gf(11, nan_delta))));
    b.send(&b.keys.graph_delta(), &deltas).await;
    let reply = |lambda: Vec<f64>| LikelihoodReply {
        task_id: "t".into(),
        request_id: 1,
        graph_version: 1,
        lambda,
        converged: true,
        iterations: 1,
    };
    let inf = |seq, body| envelope("inference.0", seq, body);
    let mut replies = byte_classes(&inf(10, reply(vec![0.5])));
    replies.extend([
        ("invalid_content", encode(&inf(11, reply(vec![f64::NAN])))),
        (
            "invalid_content",
            encode(&inf(12, reply(vec![0.5; 20_000]))),
        ),
    ]);
    b.send(&b.keys.likelihood_replies(), &replies).await;

    // observations: garbage, a NaN pose, another robot's on this robot's key, one from a
    // robot not in the task (on its own key); then the valid one, then one sent before it.
    let start = p.spec.start_waypoints[0];
    let okey = b.keys.observation(&robot);
    let r = |seq, body| envelope(&format!("sim-robot.{robot}"), seq, body);
    let mut nan = observation("t", &robot, start);
    nan.pose.translation.vector.z = f64::NAN;
    let mut observations = byte_classes(&r(10, observation("t", &robot, start)));
    observations.extend([
        ("invalid_content", encode(&r(11, nan))),
        (
            "robot_mismatch",
            encode(&r(12, observation("t", "r9", start))),
        ),
    ]);
    b.send(&okey, &observations).await;
    let stranger: Hostile = (
        "unknown_robot",
        encode(&envelope("sim-robot.r9", 0, observation("t", "r9", start))),
    );
    b.send(&b.keys.observation("r9"), std::slice::from_ref(&stranger))
        .await;
    let valid = r(20, observation("t", &robot, start));
    b.put(&okey, &valid).await;
    let c = next(&commands).await.body;
    assert_eq!(
        (c.task_id.as_str(), c.robot_id.as_str(), c.step),
        ("t", robot.as_str(), 1),
        "the valid task's first command, on the valid observation"
    );
    observations.push((
        "stale_seq",
        encode(&before(&valid, observation("t", &robot, start))),
    ));
    b.send(&okey, &observations[observations.len() - 1..]).await;

    let all: Vec<Hostile> = [tasks, deltas, replies, observations, vec![stranger]].concat();
    counted(&status, &all).await;
    assert!(
        within(&commands, QUIET).await.is_none(),
        "no command for a hostile task or observation"
    );
    b.stop(service).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_simulated_robot_rejects_hostile_tasks_and_commands_with_counted_reasons() {
    let setup = sarp_tests::system_setup();
    let p = planned();
    let robot = p.spec.robots[0].clone();
    let b = Bench::new("hostile-robot").await;
    let ctx = b.robot_service("sim-robot", &robot).await;
    let sim = sim_robot::SimWorld {
        world: setup.world.clone(),
        detector: setup.detector.clone(),
        model: setup.model,
    };
    let settings = sim_robot::SimRobotSettings {
        robot_id: robot.clone(),
        floor_plan: p.spec.scene.clone(),
        placement: p.placement,
        placements: p.placements.clone(),
        move_ms: 0,
    };
    let service = tokio::spawn(sim_robot::run(ctx, sim, settings));
    let observations = b
        .subscribe::<Observation>(&b.keys.observation(&robot))
        .await;
    let status = b.subscribe::<Status>(&b.keys.robot_status(&robot)).await;
    b.wait_alive(&b.keys.robot_alive(&robot)).await;
    let tasks = hostile_tasks(&b, &p.spec).await;
    let o = next(&observations).await.body;
    assert_eq!(
        (o.task_id.as_str(), o.step),
        ("t", 0),
        "the valid task's start"
    );

    let start = p.spec.start_waypoints[0];
    let ckey = b.keys.command(&robot);
    let policy = |seq, body| envelope("policy.0", seq, body);
    let mut nan = command("t", &robot, 1, start);
    nan.belief[0] = f64::NAN;
    let mut huge = command("t", &robot, 1, start);
    huge.belief = vec![0.0; 20_000];
    let mut commands = byte_classes(&policy(10, command("t", &robot, 1, start)));
    commands.extend([
        ("invalid_content", encode(&policy(11, nan))),
        ("invalid_content", encode(&policy(12, huge))),
        (
            "invalid_content",
            encode(&policy(13, command("t", &robot, 1, 100_000))),
        ),
        (
            "robot_mismatch",
            encode(&policy(14, command("t", "r9", 1, start))),
        ),
        (
            "unknown_task",
            encode(&policy(15, command("other", &robot, 1, start))),
        ),
    ]);
    b.send(&ckey, &commands).await;
    let valid = policy(20, command("t", &robot, 1, start));
    b.put(&ckey, &valid).await;
    let o = next(&observations).await.body;
    assert_eq!(
        (o.task_id.as_str(), o.step),
        ("t", 1),
        "the valid command's"
    );
    commands.extend([
        (
            "stale_seq",
            encode(&before(&valid, command("t", &robot, 2, start))),
        ),
        (
            "stale_step",
            encode(&policy(21, command("t", &robot, 0, start))),
        ),
    ]);
    b.send(&ckey, &commands[commands.len() - 2..]).await;

    let all: Vec<Hostile> = [tasks, commands].concat();
    counted(&status, &all).await;
    assert!(
        within(&observations, QUIET).await.is_none(),
        "nothing hostile moved the robot or started a task"
    );
    b.stop(service).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn the_fleet_monitor_rejects_hostile_input_on_the_keys_it_reads_with_counted_reasons() {
    let b = Bench::new("hostile-monitor").await;
    let ctx = b.service("fleet-monitor", "0").await;
    let settings = fleet_monitor::MonitorSettings {
        summary_period_ms: 100,
        print: false,
        json: false,
    };
    let service = tokio::spawn(fleet_monitor::run(ctx, settings));
    let status = b
        .subscribe::<Status>(&b.keys.status("fleet-monitor", "0"))
        .await;
    b.wait_alive(&b.keys.service_alive("fleet-monitor", "0"))
        .await;
    fn e<B>(seq: u64, body: B) -> sarp_wire::Envelope<B> {
        envelope("x.0", seq, body)
    }
    let mut all: Vec<Hostile> = Vec::new();

    let okey = b.keys.observation("r1");
    let mut nan = observation("t", "r1", 7);
    nan.pose.translation.vector.x = f64::INFINITY;
    let mut hostile = byte_classes(&e(10, observation("t", "r1", 7)));
    hostile.extend([
        ("invalid_content", encode(&e(11, nan))),
        ("robot_mismatch", encode(&e(12, observation("t", "r2", 7)))),
    ]);
    b.send(&okey, &hostile).await;
    let valid = e(20, observation("t", "r1", 3));
    b.put(&okey, &valid).await;
    hostile.push((
        "stale_seq",
        encode(&before(&valid, observation("t", "r1", 9))),
    ));
    b.send(&okey, &hostile[hostile.len() - 1..]).await;
    all.extend(hostile);

    let ckey = b.keys.command("r1");
    let mut nan = command("t", "r1", 1, 2);
    nan.belief[1] = f64::NAN;
    let mut hostile = byte_classes(&e(10, command("t", "r1", 1, 2)));
    hostile.extend([
        ("invalid_content", encode(&e(11, nan))),
        ("robot_mismatch", encode(&e(12, command("t", "r2", 1, 2)))),
    ]);
    b.send(&ckey, &hostile).await;
    all.extend(hostile);

    for (key, service, instance) in [
        (b.keys.status("x", "0"), "x", "0"),
        (b.keys.robot_status("r1"), "sim-robot", "r1"),
    ] {
        let mut nan = Status::new(service, instance);
        nan.uptime_s = f64::NAN;
        let mut hostile = byte_classes(&e(10, Status::new(service, instance)));
        hostile.extend([
            ("invalid_content", encode(&e(11, nan))),
            ("key_mismatch", encode(&e(12, Status::new("y", "1")))),
        ]);
        b.send(&key, &hostile).await;
        b.put(&key, &e(20, Status::new(service, instance))).await;
        all.extend(hostile);
    }

    let p = TaskSpec {
        task_id: "t".into(),
        scene: "FloorPlan1".into(),
        target: "Apple".into(),
        robots: vec!["r1".into()],
        start_waypoints: vec![0],
        seed: 1,
    };
    let mut hostile = byte_classes(&e(10, TaskEvent::Assigned(p.clone())));
    hostile.push(("invalid_content", encode(&e(11, twice(&p, "bad")))));
    b.send(&b.keys.tasks(), &hostile).await;
    b.put(&b.keys.tasks(), &e(20, TaskEvent::Assigned(p))).await;
    all.extend(hostile);

    counted(&status, &all).await;
    let summary = b.stop(service).await;
    let robots = summary["robots"].as_object().unwrap();
    assert_eq!(robots.keys().collect::<Vec<_>>(), ["r1"], "{summary:#}");
    assert_eq!(robots["r1"]["waypoint"], 3, "the valid observation's");
    assert_eq!(robots["r1"]["last_command"], serde_json::Value::Null);
    let services = summary["services"].as_object().unwrap();
    assert!(services.contains_key("x/0") && services.contains_key("sim-robot/r1"));
    assert!(!services.contains_key("y/1"), "{summary:#}");
    let tasks = summary["tasks"].as_object().unwrap();
    assert_eq!(tasks.keys().collect::<Vec<_>>(), ["t"], "{summary:#}");
}

#[tokio::test(flavor = "multi_thread")]
async fn the_recorder_records_hostile_input_byte_for_byte() {
    let b = Bench::new("hostile-recorder").await;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hostile.mcap");
    let mut options = recorder::RecorderOptions::new(&out);
    options.keys = vec![format!("{}/**", b.keys.root())];
    options.foxglove = Some(recorder::FoxgloveOptions::default());
    let bus = b.bus("recorder.0").await;
    let rec = recorder::Recorder::start(&bus, &options).await.unwrap();
    let key = b.keys.command("r1");
    b.client
        .wait_for_subscribers(&key, sarp_tests::hostile::WAIT)
        .await
        .unwrap();
    let valid = envelope("policy.0", 0, command("t", "r1", 1, 2));
    let mut sent = byte_classes(&valid);
    sent.push(("", encode(&valid)));
    b.send(&key, &sent).await;
    let deadline = std::time::Instant::now() + sarp_tests::hostile::WAIT;
    while rec.received() < sent.len() as u64 {
        assert!(
            std::time::Instant::now() < deadline,
            "the recorder got {}",
            rec.received()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stats = rec.finish().await.unwrap();
    assert_eq!((stats.received, stats.written), (6, 6), "{stats:?}");
    let recording = sarp_mcap::Recording::open(&out).unwrap();
    let raw: Vec<&Vec<u8>> = recording
        .messages
        .iter()
        .filter(|m| m.topic == key)
        .map(|m| &m.data)
        .collect();
    let want: Vec<&Vec<u8>> = sent.iter().map(|(_, bytes)| bytes).collect();
    assert_eq!(raw, want, "every payload as it came, in order");
    let undecodable = recording
        .messages
        .iter()
        .filter(|m| m.topic == "/events")
        .filter(|m| String::from_utf8_lossy(&m.data).contains("undecodable"))
        .count();
    assert_eq!(
        undecodable, 5,
        "each garbage payload is a warning on /events"
    );
    bus.close().await;
}
