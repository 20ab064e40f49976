//! Prints figures of the world on the real data: waypoint counts (receptacles only, and with
//! every trial's objects), valid-target fractions, the split and measured detector rates.
//! `cargo run --release -p sarp-world --example world_stats [DATA_DIR]`

use sarp_world::split::{floor_plans_of, Split};
use sarp_world::*;
use std::time::Instant;

fn stats(mut v: Vec<usize>) -> String {
    v.sort_unstable();
    format!(
        "min {} median {} max {}",
        v[0],
        v[v.len() / 2],
        v[v.len() - 1]
    )
}

fn main() -> Result<(), WorldError> {
    let t0 = Instant::now();
    let dir = DataDir::resolve(std::env::args().nth(1).map(Into::into))?;
    let world = World::load(&dir)?;
    println!(
        "loaded {} floor plans, {} trials in {:.2?}",
        world.layouts().len(),
        world.placements().len(),
        t0.elapsed()
    );
    let t1 = Instant::now();
    for mode in [
        WaypointMode::Receptacles,
        WaypointMode::ReceptaclesAndObjects,
    ] {
        let mut counts = Vec::new();
        let mut few = Vec::new();
        let (mut objects, mut valid) = (0usize, 0usize);
        let mut per_type = std::collections::BTreeMap::<&str, Vec<usize>>::new();
        for plan in world.layouts().iter() {
            let wps = world.waypoints_with(&plan.name, mode)?;
            counts.push(wps.len());
            if wps.len() < 3 {
                few.push(format!("{}:{}", plan.name, wps.len()));
            }
            per_type
                .entry(plan.room_type.as_str())
                .or_default()
                .push(wps.len());
            for t in world.trials(&plan.name) {
                for o in &t.objects {
                    objects += 1;
                    valid += usize::from(wps.assign(&o.position).is_some());
                }
            }
        }
        println!(
            "{mode:?}: waypoints {}; valid targets {valid}/{objects} = {:.4}",
            stats(counts),
            valid as f64 / objects as f64
        );
        println!("  fewer than 3 waypoints: {}", few.join(" "));
        for (rt, v) in per_type {
            println!("  {rt}: {}", stats(v));
        }
    }
    println!("waypoints of 240 selections in {:.2?}", t1.elapsed());
    println!("eval floor plans: {}", eval_floor_plans().join(" "));
    let train = floor_plans_of(world.layouts(), Split::Train);
    let t2 = Instant::now();
    let d = build_dataset(&world, &DatasetConfig::default())?;
    let trip: usize = d.iter().map(|i| i.triplets.len()).sum();
    let labels: usize = d.iter().map(|i| i.labels.len()).sum();
    println!(
        "dataset: {} images, {:.1} labels and {:.1} triplets per image, built in {:.2?}",
        d.len(),
        labels as f64 / d.len() as f64,
        trip as f64 / d.len() as f64,
        t2.elapsed()
    );
    let t3 = Instant::now();
    let rates = measure_rates(&world, &train, &DetectorModel::default(), Some(10), 1)?;
    println!(
        "rates over {} training floor plans x 10 trials in {:.2?}:",
        train.len(),
        t3.elapsed()
    );
    for l in [
        "Apple",
        "Knife",
        "Mug",
        "Laptop",
        "Cabinet",
        "Fridge",
        "CounterTop",
        "Pillow",
        "Window",
    ] {
        if let Some(r) = rates.get(l) {
            println!(
                "  {l:12} TPR {:.3} ({}/{})  FPR {:.4} ({}/{})",
                r.tpr(),
                r.detected_present,
                r.present,
                r.fpr(),
                r.detected_absent,
                r.absent
            );
        }
    }
    Ok(())
}
