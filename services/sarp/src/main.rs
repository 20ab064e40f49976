//! `sarp`: the one user-facing command line of the SARP system.
//!
//! Each subcommand lives in its own module and only parses arguments, reads files, calls the
//! library crates and prints; no algorithm lives here.

use clap::{Parser, Subcommand};

mod base_station;
mod bench;
mod bp;
mod building_cmd;
mod certs_cmd;
mod eval;
mod graph_cmd;
mod launch;
mod mcap_cmd;
mod pomdp_cmd;
mod replay_cmd;
mod router;
mod search;
mod selftest;
mod simnet_cmd;
mod site_cmd;
mod solve;
mod task;
mod trial_args;

/// SARP: scene analysis for robot planning. Multi-robot object search with scene graphs, POMDPs
/// and belief propagation, over Zenoh.
#[derive(Debug, Parser)]
#[command(name = "sarp", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the base station (perception relay, graph fusion, inference, policy) in this
    /// process on one Zenoh session, instead of four processes.
    BaseStation(base_station::BaseStationArgs),
    /// Measure the hot paths (relay, fusion, recorder, decision, inference, soak), each next
    /// to its ceiling measured in the same run.
    Bench(bench::BenchArgs),
    /// Marginals of a UAI Markov network by belief propagation (or exact inference).
    Bp(bp::BpArgs),
    /// Buildings: several iTHOR rooms joined by doors (make one, show one).
    Building(building_cmd::BuildingArgs),
    /// Sites: the user's own building as a file (check one, show one, make one from a floor
    /// plan or building).
    Site(site_cmd::SiteArgs),
    /// Certificates for a TLS deployment: a test CA and one certificate per identity.
    Certs(certs_cmd::CertsArgs),
    /// The paper's experiments: Table I and the H-2 scalability study.
    Eval(eval::EvalArgs),
    /// The global scene graph a deployment holds (from graph fusion, or its state directory).
    Graph(graph_cmd::GraphArgs),
    /// Start a deployment's processes (router, services, robots) and watch them until Ctrl-C.
    Launch(launch::LaunchArgs),
    /// Inspect MCAP recordings.
    Mcap(mcap_cmd::McapArgs),
    /// POMDP model tools: export the SARP target-search model as a .pomdp file.
    Pomdp(pomdp_cmd::PomdpArgs),
    /// Publish a recording back onto the bus with its keys, encodings and (scaled) timing.
    Replay(replay_cmd::ReplayArgs),
    /// Run a Zenoh router in this process, from a zenohd JSON5 config (for users without zenohd).
    Router(router::RouterArgs),
    /// Solve a .pomdp model with the point-based solver (like SARSOP's pomdpsol).
    Solve(solve::SolveArgs),
    /// Search for an object with every service embedded in this process (simulated robots).
    Search(search::SearchArgs),
    /// Assign a search task to a running deployment (separate processes) and follow it.
    Task(task::TaskArgs),
    /// Check the bus and the recorder end to end in one process, writing a short recording.
    Selftest(selftest::SelftestArgs),
    /// Run the whole fleet under the deterministic network simulator, seed after seed, with
    /// faults, checking the protocol's invariants.
    Simnet(simnet_cmd::SimnetArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    // The simulator's services refuse the duplicates and stale messages its faults make, as
    // they should: thousands of expected warnings per run, shown only when `RUST_LOG` asks.
    let default_filter = match cli.command {
        Command::Simnet(_) => "error",
        _ => "warn",
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| default_filter.into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let result = match &cli.command {
        Command::BaseStation(a) => base_station::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Bp(a) => bp::run(a),
        Command::Building(a) => building_cmd::run(a),
        Command::Site(a) => site_cmd::run(a),
        Command::Certs(a) => certs_cmd::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Graph(a) => graph_cmd::run(a),
        Command::Launch(a) => launch::run(a),
        Command::Mcap(a) => mcap_cmd::run(a),
        Command::Pomdp(a) => pomdp_cmd::run(a),
        Command::Replay(a) => replay_cmd::run(a),
        Command::Router(a) => router::run(a),
        Command::Search(a) => search::run(a),
        Command::Selftest(a) => selftest::run(a),
        Command::Simnet(a) => simnet_cmd::run(a),
        Command::Solve(a) => solve::run(a),
        Command::Task(a) => task::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A multi-thread tokio runtime for subcommands that touch the bus (Zenoh panics on the
/// current-thread runtime).
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the async runtime: {e}"))
}
