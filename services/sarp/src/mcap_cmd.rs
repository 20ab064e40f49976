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

fn foxglove(
    input: &Path,
    output: &Path,
    data_dir: &Option<PathBuf>,
    no_map: bool,
    json: bool,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        input != output,
        "{}: the output would overwrite the input",
        output.display()
    );
    let started = std::time::Instant::now();
    let bytes = std::fs::read(input).with_context(|| format!("reading {}", input.display()))?;
    let maps = if no_map {
        None
    } else {
        let dir = sarp_world::DataDir::resolve(data_dir.clone())
            .context("the data directory /map is drawn from (or pass --no-map)")?;
        let world = sarp_world::World::load(&dir).context("loading the world for /map")?;
        Some(recorder::foxglove::map_source(std::sync::Arc::new(world)))
    };
    let file =
        std::fs::File::create(output).with_context(|| format!("creating {}", output.display()))?;
    let converted = sarp_mcap::foxglove::convert(&bytes, std::io::BufWriter::new(file), maps);
    let report = match converted {
        Ok((w, report)) => {
            w.into_inner()
                .map_err(|e| e.into_error())
                .and_then(|f| f.sync_all())
                .with_context(|| format!("writing {}", output.display()))?;
            report
        }
        Err(e) => {
            let _ = std::fs::remove_file(output);
            return Err(match e {
                sarp_mcap::McapError::Format { message, .. } => sarp_mcap::McapError::Format {
                    path: input.display().to_string(),
                    message,
                }
                .into(),
                other => anyhow::anyhow!("{}: {other}", input.display()),
            });
        }
    };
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
