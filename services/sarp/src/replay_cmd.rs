//! `sarp replay FILE.mcap`: a recording published back onto the bus (see `recorder::replay`).

use anyhow::Context;
use clap::Args;
use recorder::replay::{Pace, ReplayOptions};
use sarp_bus::{Bus, ZenohArgs};
use sarp_mcap::Recording;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording to replay (a truncated one replays up to the cut).
    file: PathBuf,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Replay this many times faster than recorded (0.5: half speed).
    #[arg(long, default_value_t = 1.0, conflicts_with = "as_fast_as_possible")]
    speed: f64,
    /// Publish without waiting between messages (paced only by the bus's back-pressure).
    #[arg(long)]
    as_fast_as_possible: bool,
    /// Only topics matching this key expression (repeatable; `*` and `**`).
    #[arg(long, value_name = "KEYEXPR")]
    topic: Vec<String>,
    /// Do not re-declare the recorded liveliness tokens.
    #[arg(long)]
    no_liveliness: bool,
    /// Before publishing, wait until this many Zenoh peers or routers are connected, up to
    /// 10 s (so that the first messages are not published into the void).
    #[arg(long, default_value_t = 1)]
    wait_for_links: usize,
    /// Print the report as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    crate::runtime()?.block_on(replay(args))
}

async fn replay(args: &ReplayArgs) -> anyhow::Result<()> {
    let recording = Recording::open(&args.file)?;
    if let Some(why) = &recording.info.truncated {
        eprintln!(
            "note: {}: {why}; replaying up to the cut",
            args.file.display()
        );
    }
    let options = ReplayOptions {
        pace: if args.as_fast_as_possible {
            Pace::AsFastAsPossible
        } else {
            Pace::Speed(args.speed)
        },
        topics: args.topic.clone(),
        liveliness: !args.no_liveliness,
    };
    // Before the session opens: a bad factor is an argument error, not a bus one.
    options.pace.speed()?;
    let bus = Bus::open(&args.zenoh, "replay").await?;
    if args.wait_for_links > 0 {
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        loop {
            let links = bus.link_count().await;
            if links >= args.wait_for_links {
                break;
            }
            if tokio::time::Instant::now() > deadline {
                tracing::warn!(
                    links,
                    "fewer Zenoh links than --wait-for-links after 10 s; replaying anyway"
                );
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    let report = recorder::replay::replay(&bus, &recording, &options, |_| {})
        .await
        .with_context(|| format!("replaying {}", args.file.display()))?;
    // Let the last messages leave before the session closes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    bus.close().await;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "replayed {} messages on {} topics, {} liveliness tokens ({} filtered out) in {:.3} s (recorded span {:.3} s)",
            report.published,
            report.per_topic.len(),
            report.tokens_declared,
            report.filtered_out,
            report.wall_s,
            report.recorded_s
        );
        for (topic, n) in &report.per_topic {
            println!("  {n:>8}  {topic}");
        }
    }
    Ok(())
}
