//! Bench: observation-to-command latency through the embedded services next to the same
//! decisions made by direct library calls, and the perception relay's throughput next to raw
//! Zenoh pub/sub of the same payloads.
//!
//! `cargo bench -p sarp-system --bench latency` (needs the data directory).

use sarp_agent::{build_agent, AgentSpec, RobotObservation, Task};
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{bus::bincode_encoding, free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_system::{run_search, SearchConfig};
use sarp_wire::perception::RawPerception;
use sarp_wire::{LocalSceneGraph, WireType};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[(((v.len() - 1) as f64) * p).round() as usize]
}

fn fleet(name: &str) -> String {
    format!("bench-{name}-{}", std::process::id())
}

async fn latency(setup: Arc<sarp_system::SystemSetup>) -> anyhow::Result<()> {
    let mut cfg = SearchConfig {
        robots: 1,
        seed: 1,
        ..Default::default()
    };
    cfg.zenoh.fleet = fleet("warm");
    // Warm-up: solves and caches the policy, so the measured runs see decisions only.
    let warm = run_search(&cfg, setup.clone(), |_| {}).await?;
    let mut bus_ms = Vec::new();
    let mut runs = Vec::new();
    for i in 0..3 {
        cfg.zenoh.fleet = fleet(&format!("run{i}"));
        let r = run_search(&cfg, setup.clone(), |_| {}).await?;
        bus_ms.extend(r.latencies_ms.iter().copied());
        runs.push(r);
    }
    // The same decisions by direct calls: Bayes update (+ lambda on a detection) + pi(b').
    let r = &runs[0];
    let planned = sarp_system::plan_task(&setup, &r.scene, None, 1, 1)?;
    let start = planned.spec.start_waypoints[0] as usize;
    let waypoints = setup.world.waypoints(&r.scene)?;
    let q = setup.planner.quantised_rates(&r.target);
    let solved = setup.planner.policy(&r.scene, waypoints, q, start)?;
    let graph = sarp_fusion::GlobalGraph::from_snapshot(
        r.graph
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("no graph"))?,
        Default::default(),
    )?;
    let req = sarp_wire::LikelihoodRequest {
        kind: sarp_wire::LikelihoodKind::Bias,
        task_id: "bench".into(),
        request_id: 0,
        target: r.target.clone(),
        min_graph_version: 0,
        waypoints: waypoints.positions.clone(),
        radius_m: sarp_world::VISIBILITY_M,
    };
    let context = sarp_context::ContextOptions::default();
    let mut direct_ms = Vec::new();
    for _ in 0..20 {
        let agent = build_agent(AgentSpec::Sarp { carry_bias: false }, waypoints.len())?;
        let mut task = Task::new(agent, solved.clone(), &[start], None)?;
        for (k, row) in r.rows.iter().enumerate() {
            let t0 = Instant::now();
            let action = (k > 0).then(|| {
                r.rows[k - 1]
                    .action
                    .trim_start_matches("go_")
                    .parse()
                    .unwrap_or(row.at as usize)
            });
            let obs = [RobotObservation {
                robot: 0,
                action,
                waypoint: row.at as usize,
                detected: row.observation == "Detected",
                cost: 0.0,
            }];
            let lambda = if task.needs_lambda(&obs) {
                Some(inference::answer(&graph, &setup.dataset, &req, &context)?.lambda)
            } else {
                None
            };
            std::hint::black_box(task.step(&obs, lambda.as_deref())?);
            direct_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    let (b50, b99) = (pct(&mut bus_ms, 0.5), pct(&mut bus_ms, 0.99));
    let (d50, d99) = (pct(&mut direct_ms, 0.5), pct(&mut direct_ms, 0.99));
    println!("observation -> command latency ({} in {} steps of {} on the bus, {} direct; warm-up run took {} steps)", r.target, bus_ms.len(), r.scene, direct_ms.len(), warm.steps);
    println!("  embedded services: p50 {b50:8.3} ms  p99 {b99:8.3} ms");
    println!("  direct library   : p50 {d50:8.3} ms  p99 {d99:8.3} ms");
    println!(
        "  ratio (bus / direct): p50 {:.1}x  p99 {:.1}x",
        b50 / d50,
        b99 / d99
    );
    Ok(())
}

async fn throughput(setup: Arc<sarp_system::SystemSetup>) -> anyhow::Result<()> {
    const N: usize = 2000;
    let fleet = fleet("relay");
    let ep = loopback_endpoint(free_port()?);
    let args = |l: Vec<String>, c: Vec<String>| ZenohArgs::loopback_peer(&fleet, l, c);
    let (trigger, shutdown) = Shutdown::new();
    let sink = Bus::open(&args(vec![ep.clone()], vec![]), "sink").await?;
    let relay_ctx = ServiceContext::new(
        Bus::open(&args(vec![], vec![ep.clone()]), "relay").await?,
        "perception-relay",
        "0",
        shutdown.clone(),
    );
    let robot = Bus::open(&args(vec![], vec![ep.clone()]), "robot").await?;
    let relay = tokio::spawn(perception_relay::run(
        relay_ctx,
        setup.world.layouts().labels(),
    ));
    let keys = sink.keys().clone();
    let locals = sink
        .subscribe::<LocalSceneGraph>(&keys.local_graph_any())
        .await?;
    robot.wait_for_link(Duration::from_secs(5)).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    // A real image: the detector at the first waypoint of FloorPlan1's first placement.
    let trial = setup
        .world
        .trials("FloorPlan1")
        .next()
        .ok_or_else(|| anyhow::anyhow!("no trial"))?;
    let scene = setup.world.scene_of(trial)?;
    let wps = setup.world.waypoints("FloorPlan1")?;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let g = setup.detector.observe(
        &scene,
        &sarp_world::camera_pose(&wps.positions[0], 0.0),
        "r1",
        0,
        &mut rng,
    );
    let payload = sarp_wire::codec::encode(&RawPerception::from_local(&g));
    let enc = bincode_encoding(RawPerception::TYPE_NAME);
    let key = keys.perception_raw("r1");
    let t0 = Instant::now();
    for _ in 0..N {
        robot.put_raw(&key, payload.clone(), enc.clone()).await?;
    }
    for _ in 0..N {
        tokio::time::timeout(Duration::from_secs(10), locals.recv())
            .await??
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let relay_s = t0.elapsed().as_secs_f64();
    // Raw Zenoh: the same payload, the same number of messages, robot -> sink directly.
    let raw_key = format!("{}/bench/raw", keys.root());
    let raw_sub = sink
        .session()
        .declare_subscriber(raw_key.clone())
        .with(zenoh::handlers::FifoChannel::new(8192))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t0 = Instant::now();
    for _ in 0..N {
        robot
            .put_raw(&raw_key, payload.clone(), enc.clone())
            .await?;
    }
    for _ in 0..N {
        tokio::time::timeout(Duration::from_secs(10), raw_sub.recv_async())
            .await?
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let raw_s = t0.elapsed().as_secs_f64();
    println!(
        "perception relay throughput ({N} images of {} bytes, {} detections):",
        payload.len(),
        g.detections.len()
    );
    println!(
        "  relay (decode, validate, re-publish): {:10.0} local scene graphs/s",
        N as f64 / relay_s
    );
    println!(
        "  raw Zenoh pub/sub, same payloads    : {:10.0} messages/s",
        N as f64 / raw_s
    );
    println!("  ratio (relay / raw): {:.2}", raw_s / relay_s);
    trigger.trigger();
    let _ = tokio::time::timeout(Duration::from_secs(5), relay).await;
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let t0 = Instant::now();
    let setup = Arc::new(sarp_system::load_setup(None)?);
    println!("setup loaded in {:.1} s", t0.elapsed().as_secs_f64());
    rt.block_on(latency(setup.clone()))?;
    rt.block_on(throughput(setup))?;
    Ok(())
}
