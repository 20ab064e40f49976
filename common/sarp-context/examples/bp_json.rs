//! Stand-in for `sarp bp` (which needs the full workspace build): same arguments, same output.
//!
//! `cargo run -p sarp-context --release --example bp_json -- NETWORK.uai [--evidence FILE.evid]
//! [--exact] [--json] [--damping D] [--tolerance T] [--max-iterations N]`

use std::process::ExitCode;

use sarp_context::{marginals_report, read_evidence, read_uai, BpOptions};

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let (mut network, mut evidence, mut exact, mut json) = (None, None, false, false);
    let mut opts = BpOptions::default();
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().ok_or(format!("{name} needs a value"));
        match a.as_str() {
            "--evidence" => evidence = Some(value("--evidence")?),
            "--exact" => exact = true,
            "--json" => json = true,
            "--damping" => {
                opts.damping = value("--damping")?
                    .parse()
                    .map_err(|e| format!("--damping: {e}"))?
            }
            "--tolerance" => {
                opts.tolerance = value("--tolerance")?
                    .parse()
                    .map_err(|e| format!("--tolerance: {e}"))?
            }
            "--max-iterations" => {
                opts.max_iterations = value("--max-iterations")?
                    .parse()
                    .map_err(|e| format!("--max-iterations: {e}"))?
            }
            _ if a.starts_with("--") => return Err(format!("unknown option {a}")),
            _ => network = Some(a),
        }
    }
    let network =
        network.ok_or("usage: bp_json NETWORK.uai [--evidence FILE] [--exact] [--json]")?;
    let text = std::fs::read_to_string(&network).map_err(|e| format!("{network}: {e}"))?;
    let graph = read_uai(&text).map_err(|e| format!("{network}: {e}"))?;
    let ev = match &evidence {
        Some(p) => {
            let t = std::fs::read_to_string(p).map_err(|e| format!("{p}: {e}"))?;
            read_evidence(&t, &graph).map_err(|e| format!("{p}: {e}"))?
        }
        None => Vec::new(),
    };
    let report = marginals_report(&graph, &ev, exact, &opts).map_err(|e| e.to_string())?;
    if json {
        println!(
            "{}",
            serde_json::to_string(&report).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
