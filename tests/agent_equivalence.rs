//! One agent, two worlds: the same trials give the same results through the bus (`sarp
//! search`: simulated robots, relay, fusion, inference and the policy service over Zenoh) and
//! through the library (`sarp_eval::run_team_trial`: the same simulated robots and in-process
//! fusion feeding the same `sarp_agent::Task`). Trajectories (every robot's every action and
//! where it was taken), costs and reported locations must be equal.
//!
//! Every method the policy service supports, 1, 2 and 4 robots, four floor plans (one per room
//! type), seeds 1-20 (`SARP_EQUIVALENCE_SEEDS` to change): 960 searches, about 35 s.
//! And the policy service's `turn_order: task` decides as `TurnOrder::Task` does.

use sarp_agent::Method;
use sarp_bus::ZenohArgs;
use sarp_system::{run_search, SearchConfig};
use sarp_tests::{
    assert_same_end, bus_rows, bus_trajectory, how_the_bus_ended, library_trajectory, unique_fleet,
    Trajectory,
};
use std::time::Duration;

const PLANS: [&str; 4] = ["FloorPlan1", "FloorPlan201", "FloorPlan301", "FloorPlan401"];
const METHODS: [Method; 4] = [
    Method::Sarp,
    Method::SarpCarryBias,
    Method::Uniform,
    Method::Predefined,
];

fn seeds() -> u64 {
    std::env::var("SARP_EQUIVALENCE_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20)
}

#[tokio::test(flavor = "multi_thread")]
async fn bus_search_and_library_run_agree() {
    sarp_tests::log_service_warnings();
    let eval = sarp_tests::eval_setup();
    let system = sarp_tests::system_setup();
    let mut compared = 0;
    for plan in PLANS {
        for robots in [1usize, 2, 4] {
            for seed in 1..=seeds() {
                for method in METHODS {
                    compare(&eval, &system, plan, robots, seed, method, |_| {}).await;
                    compared += 1;
                }
            }
        }
    }
    eprintln!("{compared} searches equal through both worlds");
}

/// The policy service's `turn_order` setting is the library's: with `task` (robot 0 first)
/// four robots decide through the bus as `TurnOrder::Task` does in the library, and on some
/// of these trials that is not what the default order decides.
#[tokio::test(flavor = "multi_thread")]
async fn the_policy_service_takes_turns_in_the_order_it_is_set_to() {
    sarp_tests::log_service_warnings();
    let task_order = sarp_eval::Setup::load(sarp_eval::SetupConfig {
        data_dir: Some(sarp_tests::data_dir()),
        turn_order: sarp_agent::TurnOrder::Task,
        ..Default::default()
    })
    .expect("the data directory loads");
    let mass_order = sarp_tests::eval_setup();
    let system = sarp_tests::system_setup();
    let mut differ = 0;
    for plan in PLANS {
        for seed in 1..=5 {
            let task = compare(&task_order, &system, plan, 4, seed, Method::Sarp, |p| {
                p.turn_order = "task".into()
            })
            .await;
            let (mass, _) =
                sarp_tests::library_team_run(&mass_order, &system, plan, 4, seed, Method::Sarp);
            let mass = library_trajectory(&mass);
            differ += usize::from(task != mass);
        }
    }
    eprintln!("{differ} of 20 four-robot trials decided otherwise in mass order");
    assert!(
        differ > 0,
        "task and mass order decided alike on all 20 four-robot trials"
    );
}

/// Runs one trial through the bus (with the policy settings `policy` changes) and through
/// the library, asserts that they agree, and returns the trajectory.
async fn compare(
    eval: &sarp_eval::Setup,
    system: &std::sync::Arc<sarp_system::SystemSetup>,
    plan: &str,
    robots: usize,
    seed: u64,
    method: Method,
    policy: impl FnOnce(&mut policy::PolicySettings),
) -> Trajectory {
    let (lib, planned) = sarp_tests::library_team_run(eval, system, plan, robots, seed, method);
    let mut cfg = SearchConfig {
        scene: plan.into(),
        robots,
        seed,
        zenoh: ZenohArgs {
            fleet: unique_fleet("equiv"),
            ..Default::default()
        },
        timeout: Duration::from_secs(60),
        ..Default::default()
    };
    cfg.policy.method = method.as_str().into();
    policy(&mut cfg.policy);
    let bus = tokio::time::timeout(
        Duration::from_secs(70),
        run_search(&cfg, system.clone(), |_| {}),
    )
    .await
    .expect("the search ends in time")
    .expect("the search runs");
    let what = format!("{plan} {} robots {robots} seed {seed}", method.as_str());
    let bus_path = bus_trajectory(&bus_rows(&bus, &planned.spec.robots));
    let lib_path = library_trajectory(&lib);
    assert_eq!(
        bus_path,
        lib_path,
        "{what}: trajectories differ ({})",
        how_the_bus_ended(&bus)
    );
    assert_same_end(&what, &bus, &lib);
    lib_path
}
