//! A building searched over the bus decides exactly as the library does:
//! `sarp search --building` (simulated robots in their rooms, relay, fusion, inference and the
//! policy service's hierarchical plan over Zenoh) against `sarp_eval::building::
//! run_building_trial` (the same robots and in-process fusion feeding the same
//! `sarp_agent::Task`). A 4-room house (`Building::make(world, 4, 7)`), 2 robots, SARP with
//! sequential coordination, seeds 1-10 (`SARP_BUILDING_EQUIVALENCE_SEEDS` to change): every
//! robot's every action, where it was taken and what it saw, the cost and the reported
//! location must be equal.

use sarp_agent::{Coordination, Method};
use sarp_bus::ZenohArgs;
use sarp_eval::building::{House, RoomTypeTable};
use sarp_system::{run_search, SearchConfig};
use sarp_tests::{
    assert_same_end, bus_rows, bus_trajectory, how_the_bus_ended, library_trajectory, unique_fleet,
};
use sarp_world::{Building, BuildingName};
use std::time::Duration;

const ROOMS: usize = 4;
const BUILDING_SEED: u64 = 7;
const ROBOTS: usize = 2;

fn seeds() -> u64 {
    std::env::var("SARP_BUILDING_EQUIVALENCE_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10)
}

#[tokio::test(flavor = "multi_thread")]
async fn bus_building_search_and_library_run_agree() {
    sarp_tests::log_service_warnings();
    let eval = sarp_tests::eval_setup();
    let system = sarp_tests::system_setup();
    let building = Building::make(&eval.world, ROOMS, BUILDING_SEED).unwrap();
    let name = building.bus_name(&eval.world).unwrap();
    assert_eq!(
        name,
        BuildingName {
            rooms: ROOMS,
            seed: BUILDING_SEED
        }
    );
    let house = House::new(&eval.world, building).unwrap();
    let table = RoomTypeTable::from_training(&eval.world);
    let mut compared = 0;
    let mut detections_compared = 0;
    for seed in 1..=seeds() {
        let planned =
            sarp_system::plan_task(&system, &name.to_string(), None, ROBOTS, seed).unwrap();
        let (spec, starts, lib) =
            sarp_tests::library_building_run(&eval, &house, &table, ROBOTS, seed);
        // The bus task is the library trial: placements, target, starts, seed.
        assert_eq!(planned.placements, spec.placements, "seed {seed}");
        assert_eq!(planned.spec.target, spec.target, "seed {seed}");
        assert_eq!(planned.spec.seed, spec.seed, "seed {seed}");
        let bus_starts: Vec<usize> = planned
            .spec
            .start_waypoints
            .iter()
            .map(|&s| s as usize)
            .collect();
        assert_eq!(bus_starts, starts, "seed {seed}");
        let mut cfg = SearchConfig {
            scene: name.to_string(),
            robots: ROBOTS,
            seed,
            zenoh: ZenohArgs {
                fleet: unique_fleet("bequiv"),
                ..Default::default()
            },
            timeout: Duration::from_secs(90),
            ..Default::default()
        };
        cfg.policy.method = Method::Sarp.as_str().into();
        cfg.policy.coordination = Coordination::Sequential.as_str().into();
        let bus = tokio::time::timeout(
            Duration::from_secs(120),
            run_search(&cfg, system.clone(), |_| {}),
        )
        .await
        .expect("the search ends in time")
        .expect("the search runs");
        let what = format!("{name} sarp robots {ROBOTS} seed {seed}");
        let rows = bus_rows(&bus, &planned.spec.robots);
        assert_eq!(
            bus_trajectory(&rows),
            library_trajectory(&lib),
            "{what}: trajectories differ ({})",
            how_the_bus_ended(&bus)
        );
        // What each `go` saw: the library's step i is the bus's row i; the robot's next
        // decision (its row one step later) was taken on that observation.
        for (i, s) in lib.steps.iter().enumerate() {
            let Some(detected) = s.detected else { continue };
            let (step, robot) = (rows[i].0, rows[i].1);
            if let Some(next) = rows.iter().find(|r| r.0 == step + 1 && r.1 == robot) {
                let want = if detected { "Detected" } else { "NotDetected" };
                assert_eq!(next.4, want, "{what}: robot {robot} after step {step}");
                detections_compared += 1;
            }
        }
        assert_same_end(&what, &bus, &lib);
        eprintln!(
            "{what}: target {} reported {:?} (truth {:?}), cost {:.2}, {} actions, found {}",
            spec.target,
            bus.reported_location,
            bus.true_location,
            bus.total_cost,
            lib.steps.len(),
            bus.found
        );
        compared += 1;
    }
    assert!(detections_compared > 0);
    eprintln!(
        "{compared} building searches equal through both worlds ({detections_compared} observations compared)"
    );
}
