//! `sarp search`: the whole system in this process (the base station's services on the hub's
//! Zenoh session, the simulated robots, the monitor and the recorder each on a session of its
//! own connected to it over loopback: `sarp_system`), one search task, printed step by step
//! like the paper's Table II.

use crate::trial_args::TrialArgs;
use anyhow::Context;
use clap::Args;
use sarp_bus::ZenohArgs;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct SearchArgs {
    #[command(flatten)]
    trial: TrialArgs,
    /// Record every message to this MCAP file.
    #[arg(long, value_name = "FILE", default_missing_value = "recordings/search.mcap", num_args = 0..=1)]
    record: Option<PathBuf>,
    /// With --record: also write the Foxglove topics (`/map`, `/graph`, `/robots`, `/tf`,
    /// `/belief`, `/belief/plot`, `/events`) next to the raw channels.
    #[arg(long, requires = "record")]
    foxglove: bool,
    /// Every robot on the ROS 2 side: a simulated ROS 2 robot (goal_pose in, amcl_pose and
    /// Detection3DArray boxes out, over rmw_zenoh's keys) with a ros2-bridge standing in for
    /// it, instead of a sarp sim-robot.
    #[arg(long)]
    ros2: bool,
    /// With --ros2: the bridge's settings (JSON5, as `ros2-bridge --settings`).
    #[arg(long, value_name = "FILE", requires = "ros2")]
    bridge_settings: Option<PathBuf>,
    /// Serve the live view over the Foxglove WebSocket protocol while the search runs
    /// (Foxglove: Open connection, `ws://ADDR`): the topics of `--foxglove`. Alone it is
    /// 127.0.0.1:8765, a bare port is on 127.0.0.1; any other address is served as given.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    foxglove_ws: Option<String>,
    /// The agent the policy service runs: sarp (Algorithm 1), sarp_carry_bias, sarp_prior (from
    /// the context prior of the graph the fleet holds, if any), uniform (the context-free
    /// POMDP) or predefined (a fixed tour).
    #[arg(long, default_value = "sarp", value_parser = parse_method)]
    method: sarp_agent::Method,
    /// How the robots share the decision: sequential (each on the belief after the earlier
    /// robots' looks, so they spread out) or none (all on the same belief).
    #[arg(long, default_value = "sequential")]
    coordination: sarp_agent::Coordination,
    /// Whether each robot's first image, where it starts, updates the belief (use), or only
    /// the images after the first action do (skip: the paper's loop, as Table I runs it).
    #[arg(long, default_value = "use")]
    first_look: sarp_agent::FirstLook,
    /// Under sequential coordination, who of a round's robots chooses first: mass (the one
    /// whose look holds the most belief; a report first) or task (robot 0 first, the
    /// earlier rule, kept for comparison).
    #[arg(long, default_value = "mass")]
    turn_order: sarp_agent::TurnOrder,
    /// Carry the context bias into later Bayes updates (off: Algorithm 1 as written); the same
    /// as `--method sarp_carry_bias`.
    #[arg(long)]
    carry_bias: bool,
    /// Fault injection: stop robot ROBOT after its command of step STEP (`r2:3`); the policy
    /// announces it lost and the others carry on.
    #[arg(long, value_name = "ROBOT:STEP")]
    drop_robot: Option<String>,
    /// Fault injection: before the task, publish malformed perception input (bad JSON, a score
    /// out of range, a spoofed robot id, a dangling relation, truncated bincode) on r1's raw
    /// key; the relay rejects and counts each, and the search is unaffected.
    #[arg(long)]
    inject_malformed: bool,
    /// Give up after this many seconds.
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

fn parse_method(s: &str) -> Result<sarp_agent::Method, String> {
    match s.parse::<sarp_agent::Method>()? {
        sarp_agent::Method::Corpp => Err(format!(
            "{s} needs CORPP's rules table and runs only in `sarp eval`; the search runs sarp, sarp_carry_bias, sarp_prior, uniform and predefined"
        )),
        m => Ok(m),
    }
}

fn belief_str(b: &[f64]) -> String {
    let parts: Vec<String> = b.iter().map(|v| format!("{v:.2}")).collect();
    format!("[{}]", parts.join(" "))
}

/// `8765` -> 127.0.0.1:8765 (loopback unless the user names another address).
fn listen_addr(flag: &str, a: &str) -> anyhow::Result<std::net::SocketAddr> {
    if let Ok(port) = a.parse::<u16>() {
        return Ok(std::net::SocketAddr::from(([127, 0, 0, 1], port)));
    }
    a.parse().with_context(|| {
        format!("{flag} {a}: expected ADDRESS:PORT (e.g. 127.0.0.1:8765) or a port")
    })
}

pub fn run(args: &SearchArgs) -> anyhow::Result<()> {
    // Listening before the set-up: a client may connect at once (it is served once the
    // monitor starts).
    let foxglove_ws = match &args.foxglove_ws {
        None => None,
        Some(a) => Some(Arc::new(foxglove_listener(a)?)),
    };
    let setup = Arc::new(sarp_system::load_setup(
        args.data_dir.clone(),
        args.trial.site.as_deref(),
    )?);
    let config = search_config(args, &setup, foxglove_ws)?;
    let json = args.json;
    if !json {
        println!(
            "{:>4}  {:<6} {:>3}  {:<12} {:<6}  {:<8}  b'",
            "step", "robot", "at", "observation", "biased", "action"
        );
    }
    let report = crate::runtime()?
        .block_on(sarp_system::run_search(&config, setup, |row| {
            if !json {
                println!(
                    "{:>4}  {:<6} {:>3}  {:<12} {:<6}  {:<8}  {}",
                    row.step,
                    row.robot,
                    row.at,
                    row.observation,
                    if row.biased { "yes" } else { "no" },
                    row.action,
                    belief_str(&row.belief)
                );
            }
        }))
        .context("running the search")?;
    if json {
        println!(
            "{}",
            serde_json::json!({
                "found": report.found,
                "reported_location": report.reported_location,
                "true_location": report.true_location,
                "total_cost": report.total_cost,
                "steps": report.steps,
                "robots": report.robots,
                "messages_recorded": report.messages_recorded,
            })
        );
    } else {
        println!("{}", outcome_line(&report, config.record.as_deref()));
    }
    Ok(())
}

/// The Foxglove live view's listener (`--foxglove-ws`), bound now.
fn foxglove_listener(a: &str) -> anyhow::Result<std::net::TcpListener> {
    let addr = listen_addr("--foxglove-ws", a)?;
    let l = std::net::TcpListener::bind(addr)
        .with_context(|| format!("--foxglove-ws {a}: cannot listen on {addr}"))?;
    eprintln!(
        "sarp search: Foxglove live view on ws://{}/",
        l.local_addr()?
    );
    Ok(l)
}

/// The search the arguments ask for.
fn search_config(
    args: &SearchArgs,
    setup: &sarp_system::SystemSetup,
    foxglove_ws: Option<Arc<std::net::TcpListener>>,
) -> anyhow::Result<sarp_system::SearchConfig> {
    let scene = args.trial.scene(&setup.world)?;
    let mut config = sarp_system::SearchConfig {
        scene,
        target: args.trial.target.clone(),
        robots: args.trial.robots,
        seed: args.trial.seed,
        record: args.record.clone(),
        foxglove: args.foxglove,
        data_dir: args.data_dir.clone(),
        zenoh: args.zenoh.clone(),
        timeout: Duration::from_secs(args.timeout_s),
        inject_malformed: args.inject_malformed,
        foxglove_ws,
        ..Default::default()
    };
    if args.ros2 {
        config.ros2 = Some(match &args.bridge_settings {
            Some(p) => ros2_bridge::BridgeSettings::load(p)?,
            None => ros2_bridge::BridgeSettings::default(),
        });
    }
    config.policy.method = args.method.as_str().to_owned();
    config.policy.carry_bias = args.carry_bias;
    config.policy.coordination = args.coordination.as_str().to_owned();
    config.policy.first_look = args.first_look.as_str().to_owned();
    config.policy.turn_order = args.turn_order.as_str().to_owned();
    if let Some(d) = &args.drop_robot {
        let (robot, step) = d
            .split_once(':')
            .and_then(|(r, s)| Some((r.to_owned(), s.parse::<u32>().ok()?)))
            .with_context(|| format!("--drop-robot {d:?}: expected ROBOT:STEP, e.g. r2:3"))?;
        config.drop_robot = Some((robot, step));
    }
    Ok(config)
}

/// The search's end in one line.
fn outcome_line(report: &sarp_system::SearchReport, record: Option<&std::path::Path>) -> String {
    let where_ = if sarp_world::BuildingName::is_building(&report.scene) {
        "location"
    } else {
        "waypoint"
    };
    let truth: Vec<String> = report.true_location.iter().map(|l| l.to_string()).collect();
    format!(
        "{} {} in {}: reported {} {}, target at {}(s) {}, cost {:.1}, {} rounds, {} robot(s){}{}",
        if report.found { "FOUND" } else { "NOT FOUND" },
        report.target,
        report.scene,
        where_,
        report
            .reported_location
            .map_or_else(|| "none".to_owned(), |l| l.to_string()),
        where_,
        truth.join(", "),
        report.total_cost,
        report.steps,
        report.robots,
        if report.lost.is_empty() {
            String::new()
        } else {
            format!(", lost {}", report.lost.join(", "))
        },
        match record {
            Some(p) => format!(
                ", {} messages recorded to {}",
                report.messages_recorded,
                p.display()
            ),
            None => String::new(),
        }
    )
}
