//! `sarp mcap info|cat|foxglove`: look into recordings without other tools, or make them
//! readable by Foxglove.

use anyhow::Context;
use clap::{Args, Subcommand};
use sarp_mcap::reader::key_matches;
use sarp_mcap::Recording;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct McapArgs {
    #[command(subcommand)]
    command: McapCommand,
}

#[derive(Debug, Subcommand)]
enum McapCommand {
    /// Channels, message counts and time range of a recording.
    Info {
        file: PathBuf,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Print messages as JSON lines, decoded by their channel's type.
    Cat {
        file: PathBuf,
        /// Only topics matching this key expression (repeatable; `*` and `**` wildcards).
        #[arg(long, value_name = "KEYEXPR")]
        topic: Vec<String>,
    },
    /// Write a copy of a recording with Foxglove topics (`/map`, `/graph`, `/robots`, `/tf`,
    /// `/belief`, `/belief/plot`, `/events`) beside its channels, which are copied byte for
    /// byte. Open the output in Foxglove (File > Open local file).
    Foxglove {
        #[arg(value_name = "IN.mcap")]
        input: PathBuf,
        #[arg(value_name = "OUT.mcap")]
        output: PathBuf,
        /// The data directory `/map` is drawn from; else `SARP_DATA_DIR`, else
        /// `../shared/data`.
        #[arg(long, value_name = "DIR")]
        data_dir: Option<PathBuf>,
        /// Write no `/map` (and need no data directory).
        #[arg(long)]
        no_map: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Write the ROS 2 view of a recording as a rosbag2 MCAP (profile ros2, ros2msg schemas,
    /// CDR): `/tf`, `/<robot>/goal_pose`, `/sarp/scene_graph`, `/sarp/belief`,
    /// `/sarp/waypoints`, `/sarp/events`, all in the `map` frame. `ros2 bag play OUT.mcap`
    /// replays it to RViz.
    Ros2 {
        #[arg(value_name = "IN.mcap")]
        input: PathBuf,
        #[arg(value_name = "OUT.mcap")]
        output: PathBuf,
        /// The data directory the tasks' maps come from (goal poses, waypoints); else
        /// `SARP_DATA_DIR`, else `../shared/data`.
        #[arg(long, value_name = "DIR")]
        data_dir: Option<PathBuf>,
        /// The site the recording's tasks ran in.
        #[arg(long, value_name = "FILE")]
        site: Option<PathBuf>,
        /// Write no goal poses or waypoints (and need no data directory).
        #[arg(long)]
        no_map: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
}

fn fmt_ns(ns: Option<u64>) -> String {
    ns.map(|n| format!("{}.{:09}", n / 1_000_000_000, n % 1_000_000_000))
        .unwrap_or_else(|| "-".into())
}

pub fn run(args: &McapArgs) -> anyhow::Result<()> {
    match &args.command {
        McapCommand::Info { file, json } => info(file, *json),
        McapCommand::Foxglove {
            input,
            output,
            data_dir,
            no_map,
            json,
        } => foxglove(input, output, data_dir, *no_map, *json),
        McapCommand::Ros2 {
            input,
            output,
            data_dir,
            site,
            no_map,
            json,
        } => ros2(input, output, data_dir, site.as_deref(), *no_map, *json),
        McapCommand::Cat { file, topic } => cat(file, topic),
    }
}

/// `sarp mcap info`: the recording's summary, as text or JSON.
fn info(file: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let rec = Recording::open(file)?;
    let info = &rec.info;
    if json {
        println!("{}", serde_json::to_string_pretty(info)?);
        return Ok(());
    }
    println!("file:      {}", file.display());
    println!("messages:  {}", info.messages);
    println!("start:     {} s", fmt_ns(info.start_ns));
    println!("end:       {} s", fmt_ns(info.end_ns));
    if let (Some(s), Some(e)) = (info.start_ns, info.end_ns) {
        println!("duration:  {:.3} s", (e - s) as f64 / 1e9);
    }
    match (&info.truncated, info.summary_messages) {
        (None, Some(n)) => println!("summary:   yes ({n} messages)"),
        (Some(why), _) => println!("summary:   no — read up to the cut: {why}"),
        (None, None) => println!("summary:   no"),
    }
    println!("channels:  {}", info.channels.len());
    let width = info
        .channels
        .iter()
        .map(|c| c.topic.len())
        .max()
        .unwrap_or(5);
    for c in &info.channels {
        println!(
            "  {:>4}  {:<width$}  {:>8}  {:<8}  {}",
            c.id,
            c.topic,
            c.messages,
            c.message_encoding,
            c.sarp_type.as_deref().unwrap_or("-"),
        );
    }
    Ok(())
}

/// `sarp mcap cat`: every message (of the topics given) as a JSON line.
fn cat(file: &std::path::Path, topic: &[String]) -> anyhow::Result<()> {
    let rec = Recording::open(file)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for m in &rec.messages {
        if !topic.is_empty() && !topic.iter().any(|t| key_matches(t, &m.topic)) {
            continue;
        }
        let mut line = serde_json::json!({
            "topic": m.topic,
            "sequence": m.sequence,
            "log_time_ns": m.log_time_ns,
            "publish_time_ns": m.publish_time_ns,
            "encoding": m.message_encoding,
            "type": m.sarp_type,
        });
        match m.to_json() {
            Ok(v) => line["message"] = v,
            Err(e) => line["error"] = e.to_string().into(),
        }
        match writeln!(out, "{line}") {
            // A closed pipe (`| head`) is not an error.
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => return Ok(()),
            r => r.context("writing to stdout")?,
        }
    }
    if let Some(why) = &rec.info.truncated {
        eprintln!("note: {}: {why}", file.display());
    }
    Ok(())
}

/// The maps of the tasks' scenes, from the data directory (and the site file, if any).
fn map_source(
    data_dir: &Option<PathBuf>,
    site: Option<&Path>,
    no_map: bool,
) -> anyhow::Result<Option<sarp_mcap::foxglove::MapSource>> {
    if no_map {
        return Ok(None);
    }
    let dir = sarp_world::DataDir::resolve(data_dir.clone())
        .context("the data directory the maps are drawn from (or pass --no-map)")?;
    let world = sarp_world::World::load(&dir)
        .context("loading the world for the maps")?
        .with_site_file(site)?;
    Ok(Some(recorder::foxglove::map_source(std::sync::Arc::new(
        world,
    ))))
}

type BufFile = std::io::BufWriter<std::fs::File>;

/// Runs `convert` into a new file at `output`: synced when it succeeds, removed when it fails
/// (a format error names the input).
fn write_converted<R>(
    input: &Path,
    output: &Path,
    convert: impl FnOnce(BufFile) -> Result<(BufFile, R), sarp_mcap::McapError>,
) -> anyhow::Result<R> {
    anyhow::ensure!(
        input != output,
        "{}: the output would overwrite the input",
        output.display()
    );
    let file =
        std::fs::File::create(output).with_context(|| format!("creating {}", output.display()))?;
    match convert(std::io::BufWriter::new(file)) {
        Ok((w, report)) => {
            w.into_inner()
                .map_err(|e| e.into_error())
                .and_then(|f| f.sync_all())
                .with_context(|| format!("writing {}", output.display()))?;
            Ok(report)
        }
        Err(e) => {
            let _ = std::fs::remove_file(output);
            Err(match e {
                sarp_mcap::McapError::Format { message, .. } => sarp_mcap::McapError::Format {
                    path: input.display().to_string(),
                    message,
                }
                .into(),
                other => anyhow::anyhow!("{}: {other}", input.display()),
            })
        }
    }
}

/// `sarp mcap ros2`: the recording's ROS 2 view as a rosbag2 MCAP.
fn ros2(
    input: &Path,
    output: &Path,
    data_dir: &Option<PathBuf>,
    site: Option<&Path>,
    no_map: bool,
    json: bool,
) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let bytes = std::fs::read(input).with_context(|| format!("reading {}", input.display()))?;
    let maps = map_source(data_dir, site, no_map)?;
    let report = write_converted(input, output, |w| sarp_mcap::ros2::to_bag(&bytes, w, maps))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let out: u64 = report.output.values().sum();
        println!(
            "{} -> {}: {} messages read, {out} ROS 2 messages in {:.2} s",
            input.display(),
            output.display(),
            report.input,
            started.elapsed().as_secs_f64()
        );
        for (topic, n) in &report.output {
            println!("  {topic:<20} {n:>6}");
        }
        if report.undecodable > 0 {
            println!(
                "  {} undecodable message(s) passed over",
                report.undecodable
            );
        }
    }
    if let Some(why) = &report.truncated {
        eprintln!("note: {}: converted up to the cut: {why}", input.display());
    }
    Ok(())
}

fn foxglove(
    input: &Path,
    output: &Path,
    data_dir: &Option<PathBuf>,
    no_map: bool,
    json: bool,
) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let bytes = std::fs::read(input).with_context(|| format!("reading {}", input.display()))?;
    let maps = map_source(data_dir, None, no_map)?;
    let report = write_converted(input, output, |w| {
        sarp_mcap::foxglove::convert(&bytes, w, maps)
    })?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let out: u64 = report.converter.output.values().sum();
        println!(
            "{} -> {}: {} messages copied, {out} Foxglove messages in {:.2} s",
            input.display(),
            output.display(),
            report.copied,
            started.elapsed().as_secs_f64()
        );
        for (topic, n) in &report.converter.output {
            println!("  {topic:<14} {n:>6}");
        }
        if report.converter.undecodable > 0 {
            println!(
                "  {} undecodable message(s), logged on /events",
                report.converter.undecodable
            );
        }
    }
    if let Some(why) = &report.truncated {
        eprintln!("note: {}: converted up to the cut: {why}", input.display());
    }
    Ok(())
}
