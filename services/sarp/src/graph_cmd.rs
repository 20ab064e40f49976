//! `sarp graph show`: the global scene graph a deployment holds, from graph fusion's snapshot
//! queryable (the common Zenoh arguments), or read from a state directory without the bus.

use anyhow::Context;
use clap::{Args, Subcommand};
use sarp_bus::{Bus, ZenohArgs};
use sarp_wire::GraphSnapshot;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct GraphArgs {
    #[command(subcommand)]
    command: GraphCommand,
}

#[derive(Debug, Subcommand)]
enum GraphCommand {
    /// Print the graph's version, instance count and instances.
    Show(ShowArgs),
}

#[derive(Debug, Args)]
struct ShowArgs {
    /// Print one JSON object (version, instances, relations counts and the instances).
    #[arg(long)]
    json: bool,
    /// Read graph fusion's state directory instead of asking the bus (nothing is changed; a
    /// bad log tail is reported, not cut).
    #[arg(long, value_name = "DIR")]
    state_dir: Option<PathBuf>,
    /// How long to wait for a link and for the snapshot reply (seconds).
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

pub fn run(args: &GraphArgs) -> anyhow::Result<()> {
    match &args.command {
        GraphCommand::Show(a) => show(a),
    }
}

fn show(args: &ShowArgs) -> anyhow::Result<()> {
    let (snapshot, source) = match &args.state_dir {
        Some(dir) => {
            let (graph, recovery) =
                sarp_store::GraphStore::read(dir, sarp_fusion::FusionConfig::default())
                    .with_context(|| format!("reading the graph state in {}", dir.display()))?;
            if let Some(cut) = &recovery.cut {
                eprintln!("warning: {}: {cut}", dir.display());
            }
            (
                graph.snapshot(),
                format!("state directory {}", dir.display()),
            )
        }
        None => {
            let timeout = Duration::try_from_secs_f64(args.timeout_s)
                .ok()
                .filter(|t| !t.is_zero())
                .with_context(|| format!("--timeout-s {}: a positive number", args.timeout_s))?;
            let snapshot = crate::runtime()?.block_on(query(&args.zenoh, timeout))?;
            (snapshot, format!("fleet {}", args.zenoh.fleet))
        }
    };
    if args.json {
        let out = serde_json::json!({
            "version": snapshot.version,
            "instance_count": snapshot.instances.len(),
            "relation_count": snapshot.relations.len(),
            "instances": snapshot.instances,
            "relations": snapshot.relations,
        });
        println!("{out}");
        return Ok(());
    }
    println!(
        "graph of {source}: version {}, {} instances, {} relations",
        snapshot.version,
        snapshot.instances.len(),
        snapshot.relations.len()
    );
    println!(
        "{:>6}  {:<20} {:>24}  {:>5}  seen by",
        "id", "label", "position (x, y, z) m", "obs"
    );
    for i in &snapshot.instances {
        let p = i.position;
        println!(
            "{:>6}  {:<20} {:>24}  {:>5}  {}",
            i.id,
            i.label,
            format!("({:.2}, {:.2}, {:.2})", p.x, p.y, p.z),
            i.observations,
            i.seen_by.join(",")
        );
    }
    Ok(())
}

async fn query(zenoh: &ZenohArgs, timeout: Duration) -> anyhow::Result<GraphSnapshot> {
    let bus = Bus::open(zenoh, "graph-show")
        .await
        .context("opening the Zenoh session")?;
    let deadline = tokio::time::Instant::now() + timeout;
    let linked = bus.wait_for_link(timeout).await;
    // Right after the link the queryable may not be known yet (the query then ends at once
    // with no reply): ask again until the deadline.
    let mut reply = Ok(None);
    if linked {
        loop {
            let left = deadline.saturating_duration_since(tokio::time::Instant::now());
            reply = bus.query_snapshot(left).await;
            if !matches!(reply, Ok(None)) || tokio::time::Instant::now() >= deadline {
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    bus.close().await;
    let reply = reply.context("querying the graph snapshot")?;
    match reply {
        Some(env) => Ok(env.body),
        None if !linked => anyhow::bail!(
            "no Zenoh link within {timeout:?} (fleet {}): is a router or graph fusion reachable?",
            zenoh.fleet
        ),
        None => anyhow::bail!(
            "no snapshot reply on sarp/{}/graph/snapshot within {timeout:?}: is graph fusion running?",
            zenoh.fleet
        ),
    }
}
