//! `decision`: observation to command (a robot's observation of step k to its command of
//! step k + 1, by envelope stamps), through the embedded services and through a router,
//! against the direct library call making the same decisions and the raw Zenoh round trip.

use super::net::Net;
use super::{quantile, BenchName, Ctx, Figure};
use anyhow::Context;
use sarp_agent::{build_agent, AgentSpec, RobotObservation, Task};
use sarp_bus::ZenohArgs;
use sarp_system::{run_search, SearchConfig, SearchReport, SystemSetup};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The latencies of a task's decisions: its commands of step 2 on, each decided on the
/// robot's observation of the step before. The first command is the task's start (decided on
/// the robot's position; the policy solves the POMDP there unless its cache holds it), which
/// [`start_latencies`] reports on its own.
pub fn decision_latencies(rows: &[sarp_system::StepRow]) -> impl Iterator<Item = f64> + '_ {
    rows.iter()
        .filter(|r| r.step >= 2)
        .filter_map(|r| r.latency_ms)
}

/// The latencies of a task's decisions (as [`decision_latencies`]) counted from the round's
/// last observation: a team's round waits for every robot, so a robot that observed early
/// waits for its teammates; this is what the base station took once it could decide.
pub fn round_latencies(rows: &[sarp_system::StepRow]) -> Vec<f64> {
    let decided = || rows.iter().filter(|r| r.step >= 2);
    let mut last = std::collections::BTreeMap::<u32, u64>::new();
    for r in decided() {
        if let Some(t) = r.observed_ns {
            let e = last.entry(r.step).or_insert(t);
            *e = (*e).max(t);
        }
    }
    decided()
        .filter(|r| r.observed_ns.is_some())
        .map(|r| r.commanded_ns.saturating_sub(last[&r.step]) as f64 / 1e6)
        .collect()
}

/// The latencies of a task's first commands (one per robot).
pub fn start_latencies(rows: &[sarp_system::StepRow]) -> impl Iterator<Item = f64> + '_ {
    rows.iter()
        .filter(|r| r.step < 2)
        .filter_map(|r| r.latency_ms)
}

/// `runs` searches (1 robot, FloorPlan1, seeds 1, 2, ..., `runs`) after a warm-up; the
/// decision latencies of them, and the latencies of their first commands. Distinct seeds: a
/// p99 needs hundreds of decisions of different rounds (ten searches of three seeds gave 74,
/// whose p99 was their second largest).
async fn searches(
    setup: &Arc<SystemSetup>,
    zenoh: ZenohArgs,
    runs: u64,
) -> anyhow::Result<(Vec<f64>, Vec<f64>, SearchReport)> {
    let mut cfg = SearchConfig {
        robots: 1,
        seed: 1,
        zenoh,
        ..Default::default()
    };
    let fleet = cfg.zenoh.fleet.clone();
    cfg.zenoh.fleet = format!("{fleet}-warm");
    let mut last = run_search(&cfg, setup.clone(), |_| {}).await?;
    let (mut ms, mut starts) = (Vec::new(), Vec::new());
    for i in 0..runs {
        cfg.zenoh.fleet = format!("{fleet}-{i}");
        cfg.seed = 1 + i;
        last = run_search(&cfg, setup.clone(), |_| {}).await?;
        ms.extend(decision_latencies(&last.rows));
        starts.extend(start_latencies(&last.rows));
    }
    anyhow::ensure!(!ms.is_empty(), "the searches made no decisions");
    Ok((ms, starts, last))
}

/// The same kind of decisions by direct calls: the Bayes update (plus `lambda` on a detection)
/// and `pi(b')`, replaying the rows of a search.
fn direct(setup: &SystemSetup, r: &SearchReport, repeats: usize) -> anyhow::Result<Vec<f64>> {
    let planned = sarp_system::plan_task(setup, &r.scene, Some(&r.target), 1, 1)?;
    let start = planned.spec.start_waypoints[0] as usize;
    let waypoints = setup.world.waypoints(&r.scene)?;
    let q = setup.planner.quantised_rates(&r.target);
    let solved = setup.planner.policy(&r.scene, waypoints, q, start)?;
    let graph = sarp_fusion::GlobalGraph::from_snapshot(
        r.graph.as_ref().context("the search left no graph")?,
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
        images: vec![],
        images_wait_ms: 0,
    };
    // What the inference service runs with its default settings.
    let context = inference::InferenceSettings::default()
        .context()
        .map_err(anyhow::Error::msg)?;
    let mut ms = Vec::new();
    for _ in 0..repeats {
        let agent = build_agent(AgentSpec::Sarp { carry_bias: false }, waypoints.len())?;
        let mut task = Task::new(agent, solved.clone(), &[start], None)?;
        // The service's cache of what it read off the graph, new for each replay.
        let mut cache = sarp_context::ContextCache::new();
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
                let mut replies = inference::answer_all(
                    &graph,
                    &setup.datasets,
                    std::slice::from_ref(&req),
                    &context,
                    &mut cache,
                );
                Some(replies.pop().context("no reply")??.lambda)
            } else {
                None
            };
            std::hint::black_box(task.step(&obs, lambda.as_deref())?);
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(ms)
}

/// Raw Zenoh round trips between two clients of a hub, in ms.
async fn raw_round_trips(n: u64) -> anyhow::Result<Vec<f64>> {
    let net = Net::new("rtt").await?;
    let (a, b) = (net.client("ping").await?, net.client("echo").await?);
    let ms = super::net::round_trips(&a, &b, n).await?;
    a.close().await;
    b.close().await;
    net.close().await;
    Ok(ms)
}

fn latency_figures(
    ctx: &mut Ctx,
    case: &str,
    ms: &mut [f64],
    reference: &mut [f64],
    reference_what: &str,
    p99_max_ms: Option<f64>,
) {
    let n = ms.len() as u64;
    for (what, p) in [("p50", 0.5), ("p99", 0.99), ("max", 1.0)] {
        let mut f = Figure::new(
            BenchName::Decision,
            format!("{case} {what}"),
            quantile(ms, p),
            "ms",
        )
        .ceiling(quantile(reference, p), reference_what)
        .samples(n);
        if let (Some(max), "p99") = (p99_max_ms, what) {
            let met = f.value <= max;
            f = f.target(format!("p99 <= {max} ms"), met);
        }
        ctx.push(f);
    }
}

/// The same searches through a router in this process, every session its client (a
/// deployment's topology): their decision latencies.
pub(super) async fn routed_searches(
    setup: &Arc<sarp_system::SystemSetup>,
    fleet: &str,
    runs: u64,
) -> anyhow::Result<Vec<f64>> {
    let (router, client) = super::net::loopback_router(fleet).await?;
    let routed_fleet = format!("{fleet}-routed");
    let (routed, _, _) = searches(
        setup,
        ZenohArgs {
            fleet: routed_fleet,
            ..client
        },
        runs,
    )
    .await?;
    let _ = tokio::time::timeout(Duration::from_secs(5), router.close()).await;
    Ok(routed)
}

pub async fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let runs: u64 = ctx.pick(2, 30);
    let fleet = super::net::fleet("decision");

    let (mut embedded, mut embedded_starts, report) = searches(
        &setup,
        ZenohArgs {
            fleet: format!("{fleet}-embedded"),
            ..Default::default()
        },
        runs,
    )
    .await?;

    let mut routed = routed_searches(&setup, &fleet, runs).await?;
    let mut direct_ms = direct(&setup, &report, ctx.pick(5, 50))?;
    let mut rtt = raw_round_trips(ctx.pick(500, 5_000)).await?;

    latency_figures(
        ctx,
        "embedded",
        &mut embedded,
        &mut direct_ms,
        "direct library call",
        Some(2.0),
    );
    latency_figures(
        ctx,
        "embedded",
        &mut embedded,
        &mut rtt,
        "raw Zenoh round trip",
        None,
    );
    let n = embedded_starts.len() as u64;
    ctx.push(
        Figure::new(
            BenchName::Decision,
            "embedded, task start (first command) max",
            quantile(&mut embedded_starts, 1.0),
            "ms",
        )
        .samples(n),
    );
    latency_figures(
        ctx,
        "through a router",
        &mut routed,
        &mut direct_ms,
        "direct library call",
        Some(5.0),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(
        step: u32,
        robot: &str,
        observed_ms: Option<u64>,
        commanded_ms: u64,
    ) -> sarp_system::StepRow {
        sarp_system::StepRow {
            step,
            robot: robot.into(),
            at: 0,
            observation: "-".into(),
            biased: false,
            belief: vec![],
            action: "go 1".into(),
            latency_ms: observed_ms.map(|o| (commanded_ms - o) as f64),
            observed_ns: observed_ms.map(|o| o * 1_000_000),
            commanded_ns: commanded_ms * 1_000_000,
        }
    }

    #[test]
    fn a_round_counts_from_its_last_observation_and_starts_are_left_out() {
        let rows = [
            row(1, "a", Some(0), 100),
            row(2, "a", Some(110), 120),
            row(2, "b", Some(114), 121),
            row(3, "a", Some(130), 131),
            row(3, "b", None, 132),
        ];
        let per_robot: Vec<f64> = decision_latencies(&rows).collect();
        assert_eq!(per_robot, vec![10.0, 7.0, 1.0]);
        // Step 2 waited for b's observation at 114; step 3's unknown observation is no row.
        assert_eq!(round_latencies(&rows), vec![6.0, 7.0, 1.0]);
        assert_eq!(start_latencies(&rows).collect::<Vec<_>>(), vec![100.0]);
    }
}
