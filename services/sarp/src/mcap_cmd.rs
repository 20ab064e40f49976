//! `sarp mcap info|cat`: look into recordings without other tools.

use anyhow::Context;
use clap::{Args, Subcommand};
use sarp_mcap::reader::key_matches;
use sarp_mcap::Recording;
use std::io::Write;
use std::path::PathBuf;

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
}

fn fmt_ns(ns: Option<u64>) -> String {
    ns.map(|n| format!("{}.{:09}", n / 1_000_000_000, n % 1_000_000_000))
        .unwrap_or_else(|| "-".into())
}

pub fn run(args: &McapArgs) -> anyhow::Result<()> {
    match &args.command {
        McapCommand::Info { file, json } => {
            let rec = Recording::open(file)?;
            let info = &rec.info;
            if *json {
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
        McapCommand::Cat { file, topic } => {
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
    }
}
