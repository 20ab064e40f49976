//! `sarp task`: assign one search task to a running deployment and follow it to its end.
//!
//! The same task as `sarp search --seed S` (placement, target, start waypoints, seeds), but
//! nothing is embedded: the services and the robots (`sim-robot --seed S`) run as their own
//! processes behind a router. The command waits until the policy and every robot of the task
//! are up (their liveliness tokens), assigns the task, prints each decision and the outcome.

use crate::trial_args::TrialArgs;
use anyhow::Context;
use clap::Args;
use sarp_bus::{Bus, ZenohArgs};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct TaskArgs {
    #[command(flatten)]
    trial: TrialArgs,
    /// How long to wait for the policy and the robots to be up.
    #[arg(long, default_value_t = 30)]
    wait_s: u64,
    /// Give up on the task after this many seconds.
    #[arg(long, default_value_t = 120)]
    timeout_s: u64,
    /// Print one JSON object with the result instead of the table.
    #[arg(long)]
    json: bool,
    /// Data directory; default `SARP_DATA_DIR` or ../shared/data.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

pub fn run(args: &TaskArgs) -> anyhow::Result<()> {
    let setup = sarp_system::load_setup(args.data_dir.clone(), args.trial.site.as_deref())?;
    let scene = args.trial.scene(&setup.world)?;
    let planned = sarp_system::plan_task(
        &setup,
        &scene,
        args.trial.target.as_deref(),
        args.trial.robots,
        args.trial.seed,
    )?;
    drop(setup);
    crate::runtime()?.block_on(task(args, planned))
}

async fn task(args: &TaskArgs, planned: sarp_system::PlannedTask) -> anyhow::Result<()> {
    let hub = Bus::open(&args.zenoh, "sarp-task").await?;
    wait_for_fleet(&hub, &planned, Duration::from_secs(args.wait_s)).await?;
    let json = args.json;
    if !json {
        println!(
            "{:>4}  {:<6} {:>3}  {:<12} {:<6}  {:<8}  b'",
            "step", "robot", "at", "observation", "biased", "action"
        );
    }
    let run = sarp_system::drive_task(
        &hub,
        &planned.spec,
        Duration::from_secs(args.timeout_s),
        |row| {
            if !json {
                println!(
                    "{:>4}  {:<6} {:>3}  {:<12} {:<6}  {:<8}  {:.2?}",
                    row.step,
                    row.robot,
                    row.at,
                    row.observation,
                    if row.biased { "yes" } else { "no" },
                    row.action,
                    row.belief
                );
            }
        },
        || None,
    )
    .await
    .context("running the task")?;
    hub.close().await;
    print_outcome(&planned, &run, json);
    Ok(())
}

/// Waits for the task's robots and the base station's four services. Each declares its token
/// after its subscriptions, on the same link: the router (or a peer) that passed the token on
/// to us already routes to those subscriptions.
async fn wait_for_fleet(
    hub: &Bus,
    planned: &sarp_system::PlannedTask,
    wait: Duration,
) -> anyhow::Result<()> {
    let keys = hub.keys();
    let mut needed: Vec<String> = planned
        .spec
        .robots
        .iter()
        .map(|r| keys.robot_alive(r))
        .collect();
    for service in ["policy", "inference", "graph-fusion", "perception-relay"] {
        needed.push(keys.service_alive(service, "*"));
    }
    hub.wait_alive(&needed, wait).await?;
    Ok(())
}

/// The task's end: one JSON object, or a line.
fn print_outcome(planned: &sarp_system::PlannedTask, run: &sarp_system::TaskRun, json: bool) {
    let o = &run.outcome;
    let found = o
        .reported_location
        .is_some_and(|j| planned.truth.contains(&j));
    if json {
        println!(
            "{}",
            serde_json::json!({
                "task": planned.spec.task_id,
                "scene": planned.spec.scene,
                "placement": planned.placement,
                "target": planned.spec.target,
                "robots": planned.spec.robots,
                "found": found,
                "reported_location": o.reported_location,
                "true_location": planned.truth,
                "total_cost": o.total_cost,
                "steps": o.steps,
                "reason": o.reason,
                "lost": run.lost,
                "commands": run.rows.len(),
            })
        );
        return;
    }
    println!(
        "{} {} in {}: reported waypoint {}, target at waypoint(s) {:?}, cost {:.1}, {} rounds, robots {}{}",
        if found { "FOUND" } else { "NOT FOUND" },
        planned.spec.target,
        planned.spec.scene,
        o.reported_location
            .map_or_else(|| "none".to_owned(), |l| l.to_string()),
        planned.truth,
        o.total_cost,
        o.steps,
        planned.spec.robots.join(", "),
        if run.lost.is_empty() {
            String::new()
        } else {
            format!(", lost {}", run.lost.join(", "))
        },
    );
}
