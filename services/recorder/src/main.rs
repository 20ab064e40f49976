//! `recorder`: records every message on the SARP bus to an MCAP file until SIGINT or SIGTERM.

use anyhow::Context;
use clap::Parser;
use recorder::{IfExists, Recorder, RecorderOptions, RecorderStats};
use sarp_bus::{Bus, ZenohArgs};
use std::path::{Path, PathBuf};

/// Records every message on the SARP bus (and every liveliness change) to an MCAP file.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// The MCAP file to write.
    #[arg(short, long, value_name = "FILE.mcap")]
    out: PathBuf,
    /// When FILE.mcap exists: `number` keeps it and writes the first free FILE.<n>.mcap
    /// beside it (a recorder restarted after a crash destroys nothing), `overwrite` replaces
    /// it, `fail` refuses to start.
    #[arg(long, value_enum, default_value_t = IfExists::Number)]
    if_exists: IfExists,
    /// Key expressions to record (repeatable). Default: `sarp/**`.
    #[arg(short, long = "key", value_name = "KEYEXPR")]
    keys: Vec<String>,
    /// Uncompressed MCAP chunk size in bytes: smaller loses less if the recorder is killed.
    #[arg(long, default_value_t = sarp_mcap::writer::DEFAULT_CHUNK_SIZE)]
    chunk_size: u64,
    /// Close the open chunk at least every this many seconds (0: only when full), bounding
    /// what a killed recorder loses.
    #[arg(long, default_value_t = 1.0)]
    flush_interval: f64,
    /// Seconds between status messages (counters) on `sarp/<fleet>/status/recorder/<instance>`;
    /// 0 turns them off.
    #[arg(long, default_value_t = 1.0)]
    status_interval: f64,
    /// Also write Foxglove topics (`/map`, `/graph`, `/robots`, `/tf`, `/belief`,
    /// `/belief/plot`, `/events`) next to the raw channels, which stay as they are. `/map`
    /// needs the data directory; without it the other topics are still written.
    #[arg(long)]
    foxglove: bool,
    /// Also write ROS 2 topics (`/tf`, `/<robot>/goal_pose`, `/sarp/scene_graph`,
    /// `/sarp/belief`, `/sarp/waypoints`, `/sarp/events`: CDR, ros2msg schemas) beside the raw
    /// channels, as `sarp mcap ros2` makes them.
    #[arg(long)]
    ros2: bool,
    /// The data directory (`/map` of `--foxglove`); else `SARP_DATA_DIR`, else `../shared/data`.
    #[arg(long, value_name = "DIR")]
    data_dir: Option<PathBuf>,
    /// The site its tasks run in (`/map` of `--foxglove` draws the site's waypoints).
    #[arg(long, value_name = "FILE")]
    site: Option<PathBuf>,
    /// This recorder's instance name (liveliness and status keys).
    #[arg(long, default_value = "0")]
    instance: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main(flavor = "multi_thread")]
async fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let bus = std::sync::Arc::new(
        Bus::open(&cli.zenoh, &format!("recorder-{}", cli.instance))
            .await
            .context("opening the Zenoh session")?,
    );
    let out = recorder::recording_path(&cli.out, cli.if_exists)?;
    if out != cli.out {
        tracing::warn!(
            exists = %cli.out.display(),
            out = %out.display(),
            "the recording file exists; recording beside it (--if-exists)"
        );
    }
    let options = options(&cli, &out)?;
    let recorder = Recorder::start(&bus, &options).await?;
    // After the subscriptions: whoever sees the token also knows them.
    let token = bus
        .declare_token(&bus.keys().service_alive("recorder", &cli.instance))
        .await?;
    // Tests and launchers wait for this line (and for the liveliness token).
    tracing::info!("recorder ready");

    let status = (cli.status_interval > 0.0).then(|| {
        let period = std::time::Duration::from_secs_f64(cli.status_interval);
        tokio::spawn(publish_status(
            bus.clone(),
            cli.instance.clone(),
            period,
            recorder.counters(),
        ))
    });

    wait_for_shutdown().await?;
    if let Some(task) = status {
        task.abort();
    }
    tracing::info!("shutting down");
    drop(token);
    let stats = recorder.finish().await?;
    print_stats(&cli, &out, &stats);
    if let Ok(bus) = std::sync::Arc::try_unwrap(bus) {
        bus.close().await;
    }
    if stats.write_errors > 0 || stats.received != stats.written {
        anyhow::bail!(
            "{} messages were not written",
            stats.received - stats.written.min(stats.received)
        );
    }
    Ok(())
}

/// The recording's options from the command line, writing to `out`.
fn options(cli: &Cli, out: &Path) -> anyhow::Result<RecorderOptions> {
    let mut options = RecorderOptions::new(out);
    if !cli.keys.is_empty() {
        options.keys = cli.keys.clone();
    }
    options.chunk_size = cli.chunk_size;
    anyhow::ensure!(
        cli.flush_interval.is_finite() && cli.flush_interval >= 0.0,
        "--flush-interval {}: expected a non-negative number of seconds",
        cli.flush_interval
    );
    options.flush_interval = std::time::Duration::from_secs_f64(cli.flush_interval);
    if cli.foxglove || cli.ros2 {
        let views = recorder::FoxgloveOptions {
            world: load_world(cli.data_dir.clone(), cli.site.as_deref()),
        };
        options.foxglove = cli.foxglove.then(|| views.clone());
        options.ros2 = cli.ros2.then_some(views);
    }
    Ok(options)
}

/// What the recording holds, on stderr for the person who stopped it.
fn print_stats(cli: &Cli, out: &Path, stats: &RecorderStats) {
    eprintln!(
        "recorder: received {} messages, wrote {} to {} ({} write errors)",
        stats.received,
        stats.written,
        out.display(),
        stats.write_errors
    );
    if cli.foxglove {
        eprintln!("recorder: and {} Foxglove messages", stats.foxglove_written);
    }
    if cli.ros2 {
        eprintln!("recorder: and {} ROS 2 messages", stats.ros2_written);
    }
}

async fn publish_status(
    bus: std::sync::Arc<Bus>,
    instance: String,
    period: std::time::Duration,
    counters: recorder::Counters,
) {
    let started = std::time::Instant::now();
    let key = bus.keys().status("recorder", &instance);
    let mut tick = tokio::time::interval(period);
    loop {
        tick.tick().await;
        let status = sarp_wire::Status {
            uptime_s: started.elapsed().as_secs_f64(),
            received: counters.received(),
            extra: vec![("written".into(), counters.written() as f64)],
            ..sarp_wire::Status::new("recorder", instance.clone())
        };
        if let Err(e) = bus.put(&key, status).await {
            tracing::warn!(error = %e, "cannot publish status");
        }
    }
}

/// The world `/map` is drawn from; the recording goes on without `/map` when it is missing.
fn load_world(
    flag: Option<PathBuf>,
    site: Option<&Path>,
) -> Option<std::sync::Arc<sarp_world::World>> {
    let loaded = sarp_world::DataDir::resolve(flag)
        .and_then(|d| sarp_world::World::load(&d))
        .and_then(|w| w.with_site_file(site));
    match loaded {
        Ok(w) => Some(std::sync::Arc::new(w)),
        Err(e) => {
            tracing::warn!(error = %e, "no world: --foxglove writes no /map");
            None
        }
    }
}

async fn wait_for_shutdown() -> anyhow::Result<()> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut term = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    tokio::select! {
        r = tokio::signal::ctrl_c() => r.context("waiting for Ctrl-C")?,
        _ = term.recv() => {}
    }
    Ok(())
}
