//! `soak`: the 20-robot soak (`deployments/soak.deploy.json5`: a router, every service its own
//! process, 20 simulated robots), 5 concurrent tasks of 4 robots per round (`--soak-tasks`); the
//! observation-to-command latency of every decision, against the raw Zenoh round trip through
//! the same router, and the CPU time each process spent per decision.
//!
//! The processes are the binaries beside this one (`cargo build --release` builds them all).

use super::{quantile, BenchName, Ctx, Figure};
use anyhow::Context;
use std::time::{Duration, Instant};

const ROBOTS_PER_TASK: usize = 4;
/// The most concurrent tasks the soak's 20 robots hold, and the load its p99 target is set at.
pub const MAX_TASKS: u8 = 5;

/// Raw round trips through the router: two client sessions, one echoing.
async fn routed_round_trips(router: &str, n: u64) -> anyhow::Result<Vec<f64>> {
    let args = sarp_bus::ZenohArgs {
        mode: Some(sarp_bus::Mode::Client),
        connect: vec![router.to_owned()],
        no_multicast_scouting: true,
        fleet: "soak".into(),
        ..Default::default()
    };
    let a = sarp_bus::Bus::open(&args, "bench-ping").await?;
    let b = sarp_bus::Bus::open(&args, "bench-echo").await?;
    let ms = super::net::round_trips(&a, &b, n).await?;
    a.close().await;
    b.close().await;
    Ok(ms)
}

/// What the soak measured.
struct Soaked {
    /// Observation to command of every decision (ms).
    ms: Vec<f64>,
    /// The same from the round's last observation (ms).
    from_round: Vec<f64>,
    /// Raw round trips through the router (ms).
    rtt: Vec<f64>,
    tasks: usize,
    seconds: f64,
    /// CPU time each process of the deployment spent over the rounds.
    cpu: Vec<(String, Duration)>,
}

pub async fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let rounds = ctx.pick(2, 10);
    let tasks_per_round = ctx.soak_tasks;
    let description = ctx.soak_deployment.clone();
    anyhow::ensure!(
        description.is_file(),
        "{}: no such deployment (run `sarp bench` from the repository root, or give --soak-deployment)",
        description.display()
    );
    let router = sarp_bus::loopback_endpoint(sarp_bus::free_port()?);
    let logs = std::env::temp_dir().join(format!("sarp-bench-soak-{}", std::process::id()));
    let mut deployed =
        crate::launch::up(&description, &[format!("router={router}")], &logs).await?;
    tracing::info!(processes = ?deployed.pids(), "soak deployment up");
    let setup = ctx.setup()?;
    let result = soak(ctx, &setup, &mut deployed, &router, rounds).await;
    let clean = deployed.down().await;
    let mut soaked = result?;
    if !clean {
        tracing::warn!(
            "some soak processes did not stop cleanly (logs in {})",
            logs.display()
        );
    }
    anyhow::ensure!(!soaked.ms.is_empty(), "the soak made no decisions");
    let case = format!(
        "{rounds} rounds x {tasks_per_round} tasks x {ROBOTS_PER_TASK} robots ({} tasks in {:.0} s)",
        soaked.tasks, soaked.seconds
    );
    push_figures(ctx, &case, &mut soaked);
    let _ = std::fs::remove_dir_all(&logs);
    Ok(())
}

/// `rounds` rounds of concurrent tasks on the deployment, then the raw round trips.
async fn soak(
    ctx: &Ctx,
    setup: &sarp_system::SystemSetup,
    deployed: &mut crate::launch::Deployed,
    router: &str,
    rounds: usize,
) -> anyhow::Result<Soaked> {
    let hub = std::sync::Arc::new(
        sarp_bus::Bus::open(
            &sarp_bus::ZenohArgs {
                mode: Some(sarp_bus::Mode::Client),
                connect: vec![router.to_owned()],
                no_multicast_scouting: true,
                fleet: "soak".into(),
                ..Default::default()
            },
            "bench-soak",
        )
        .await?,
    );
    let mut soaked = Soaked {
        ms: Vec::new(),
        from_round: Vec::new(),
        rtt: Vec::new(),
        tasks: 0,
        seconds: 0.0,
        cpu: Vec::new(),
    };
    let meter = super::cpu::CpuMeter::start(&deployed.pids());
    let t0 = Instant::now();
    for round in 0..rounds {
        let mut set = tokio::task::JoinSet::new();
        for spec in sarp_system::soak_tasks(setup, round, ctx.soak_tasks, ROBOTS_PER_TASK)? {
            let hub = hub.clone();
            set.spawn(async move {
                sarp_system::drive_task(&hub, &spec, Duration::from_secs(90), |_| {}, || None)
                    .await
                    .with_context(|| spec.task_id.clone())
            });
        }
        while let Some(done) = set.join_next().await {
            let run = done.context("a task driver panicked")??;
            anyhow::ensure!(
                run.lost.is_empty(),
                "{}: robots lost {:?}",
                run.outcome.task_id,
                run.lost
            );
            soaked
                .ms
                .extend(super::decision::decision_latencies(&run.rows));
            soaked
                .from_round
                .extend(super::decision::round_latencies(&run.rows));
            soaked.tasks += 1;
        }
        let exited = deployed.exited();
        anyhow::ensure!(exited.is_empty(), "processes exited: {exited:?}");
    }
    soaked.seconds = t0.elapsed().as_secs_f64();
    soaked.cpu = meter.finish();
    soaked.rtt = routed_round_trips(router, ctx.pick(500, 5_000)).await?;
    if let Ok(hub) = std::sync::Arc::try_unwrap(hub) {
        hub.close().await;
    }
    Ok(soaked)
}

/// The process of the deployment that plays the robots: not the base station's CPU.
const ROBOTS_PROCESS: &str = "sim-robots";

fn push_figures(ctx: &mut Ctx, case: &str, s: &mut Soaked) {
    let n = s.ms.len() as u64;
    for (what, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        let mut f = Figure::new(
            BenchName::Soak,
            format!("{case} {what}"),
            quantile(&mut s.ms, p),
            "ms",
        )
        .ceiling(
            quantile(&mut s.rtt, p),
            "raw Zenoh round trip via the router",
        )
        .samples(n);
        // At fewer tasks the figure is a point on the load curve, not the target.
        if what == "p99" && ctx.soak_tasks == usize::from(MAX_TASKS) {
            let met = f.value <= 10.0;
            f = f.target("p99 <= 10 ms", met);
        }
        ctx.push(f);
    }
    // The same decisions from their round's last observation: what of the figure above is the
    // wait for a robot's teammates, and what the base station's.
    let m = s.from_round.len() as u64;
    for (what, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        ctx.push(
            Figure::new(
                BenchName::Soak,
                format!("the same from the round's last observation, {what}"),
                quantile(&mut s.from_round, p),
                "ms",
            )
            .ceiling(
                quantile(&mut s.rtt, p),
                "raw Zenoh round trip via the router",
            )
            .samples(m),
        );
    }
    push_cpu_figures(ctx, s);
}

/// CPU per decision: the base station's (every process but the robots) and each process's,
/// over the rounds (the tasks' starts, where the policy solves, included). The kernel counts
/// CPU in ticks of 10 ms, so each process's total is within a tick.
fn push_cpu_figures(ctx: &mut Ctx, s: &Soaked) {
    let n = s.ms.len() as u64;
    let per_decision = |d: Duration| d.as_secs_f64() * 1e3 / n.max(1) as f64;
    let base: Duration = s
        .cpu
        .iter()
        .filter(|(name, _)| name != ROBOTS_PROCESS)
        .map(|(_, d)| *d)
        .sum();
    ctx.push(
        Figure::new(
            BenchName::Soak,
            "CPU per decision (task starts included), base station: every process but the robots",
            per_decision(base),
            "ms",
        )
        .samples(n),
    );
    for (name, d) in &s.cpu {
        ctx.push(
            Figure::new(
                BenchName::Soak,
                format!("CPU per decision (task starts included), {name}"),
                per_decision(*d),
                "ms",
            )
            .samples(n),
        );
    }
}
