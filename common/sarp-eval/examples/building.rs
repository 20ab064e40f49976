//! `cargo run --release -p sarp-eval --example building -- [--rooms 4] [--houses 20]
//! [--trials 10] [--seed S] [--methods a,b] [--flat true] [--split eval|train] [--json]`:
//! `sarp eval building` without the rest of the workspace (no Zenoh to build). With
//! `--robots 1,2,4,8` it runs `sarp eval team` instead.

mod common;

use sarp_eval::building::{
    building_text, run_building, run_team, team_text, BuildingConfig, TeamConfig,
};
use sarp_eval::{Method, Setup, SetupConfig};
use sarp_world::Split;

fn main() -> std::process::ExitCode {
    common::exit(run())
}

fn run() -> Result<(), String> {
    let a = common::Args::parse(&[
        "rooms",
        "houses",
        "trials",
        "seed",
        "methods",
        "flat",
        "split",
        "robots",
        "method",
        "data-dir",
        "set",
        "trace",
        "coordination",
    ])?;
    let split = match a.flags.get("split").map(String::as_str) {
        None | Some("eval") => Split::Eval,
        Some("train") => Split::Train,
        Some(s) => return Err(format!("--split: {s:?} is not eval or train")),
    };
    let mut config = SetupConfig {
        data_dir: a.path("data-dir"),
        ..SetupConfig::default()
    };
    if let Some(kv) = a.flags.get("set") {
        for pair in kv.split(',') {
            let (k, v) = pair
                .split_once('=')
                .ok_or_else(|| format!("--set: {pair:?} is not name=value"))?;
            config.set(k, v).map_err(|e| e.to_string())?;
        }
    }
    let setup = Setup::load(config).map_err(|e| e.to_string())?;
    if let Some(t) = a.flags.get("trace") {
        // --trace H,I: the steps of trial I of house H (seed + H) for --method.
        let (h, i) = t.split_once(',').ok_or("--trace: give HOUSE,TRIAL")?;
        let (h, i): (u64, usize) = (
            h.parse().map_err(|_| "--trace: house")?,
            i.parse().map_err(|_| "--trace: trial")?,
        );
        let seed: u64 = a.num("seed", 2022)?;
        let house =
            sarp_eval::building::House::make(&setup.world, a.num("rooms", 4)?, seed + h, split)
                .map_err(|e| e.to_string())?;
        let spec = &sarp_eval::building::house_trials(&setup, &house, i + 1, seed)
            .map_err(|e| e.to_string())?[i];
        let method: Method = a
            .flags
            .get("method")
            .map_or(Ok(Method::Uniform), |m| m.parse())?;
        let table = sarp_eval::building::RoomTypeTable::from_training(&setup.world);
        let planning = if a.flags.get("flat").is_some_and(|v| v == "true") {
            sarp_eval::building::Planning::Flat
        } else {
            sarp_eval::building::Planning::Hierarchical
        };
        // With --robots K (one count), the trial's K robots start as `sarp eval team` puts
        // them; --coordination none|sequential (default sequential).
        let k: usize = match a.flags.get("robots") {
            None => 1,
            Some(k) => k
                .parse()
                .map_err(|_| format!("--trace: --robots {k:?} is not one robot count"))?,
        };
        let starts = sarp_eval::building::team_starts(spec.start, k, house.len());
        let coordination = match a.flags.get("coordination") {
            None => sarp_agent::Coordination::Sequential,
            Some(c) => c.parse().map_err(|e| format!("--coordination: {e}"))?,
        };
        let o = sarp_eval::building::run_building_trial(
            &setup,
            &house,
            &table,
            spec,
            method,
            &starts,
            coordination,
            planning,
        )
        .map_err(|e| e.to_string())?;
        let truth = sarp_sim::building_world(
            &setup.world,
            &house.building,
            &house.map,
            &spec.placements,
            &spec.target,
        )
        .map_err(|e| e.to_string())?
        .truth;
        println!(
            "{spec:?}\nrooms {:?}\nlocations {:?}\ntruth {truth:?}",
            house
                .building
                .rooms
                .iter()
                .map(|r| (&r.floor_plan, r.waypoints))
                .collect::<Vec<_>>(),
            house.map.locations
        );
        for st in &o.outcome.steps {
            println!("{st:?}");
        }
        println!(
            "starts {starts:?}\nfirst sight {:?}\nrounds {} success {} cost {}",
            o.outcome.first_sight,
            o.outcome.rounds(),
            o.outcome.success,
            o.outcome.cost
        );
        return Ok(());
    }
    if let Some(robots) = a.flags.get("robots") {
        let cfg = TeamConfig {
            rooms: a.num("rooms", 4)?,
            houses: a.num("houses", 20)?,
            trials: a.num("trials", 10)?,
            seed: a.num("seed", 2022)?,
            robots: robots
                .split(',')
                .map(|k| k.parse().map_err(|_| format!("--robots: {k:?}")))
                .collect::<Result<_, _>>()?,
            method: a
                .flags
                .get("method")
                .map_or(Ok(Method::Sarp), |m| m.parse())?,
            split,
        };
        let r = run_team(&setup, &cfg).map_err(|e| e.to_string())?;
        if a.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?
            );
        } else {
            print!("{}", team_text(&r));
        }
        return Ok(());
    }
    let mut cfg = BuildingConfig {
        rooms: a.num("rooms", 4)?,
        houses: a.num("houses", 20)?,
        trials: a.num("trials", 10)?,
        seed: a.num("seed", 2022)?,
        flat: a.flags.get("flat").is_some_and(|v| v == "true"),
        split,
        hide_room_types: a.flags.get("hide-room-types").is_some_and(|v| v == "true"),
        ..BuildingConfig::default()
    };
    if let Some(m) = a.flags.get("methods") {
        cfg.methods = m
            .split(',')
            .map(str::parse)
            .collect::<Result<_, String>>()?;
    }
    let r = run_building(&setup, &cfg).map_err(|e| e.to_string())?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", building_text(&r));
    }
    Ok(())
}
