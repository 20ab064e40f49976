//! `sarp base-station` (`sarp_system::run_base_station`): the perception relay, graph fusion,
//! inference and the policy in one process on one Zenoh session, a client of a router, with
//! the robots in sessions of their own as in a deployment. A task through it decides exactly
//! as the embedded search of the same seed does, and the base station stops when told.

use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{Bus, ZenohArgs};
use sarp_system::{
    drive_task, plan_task, run_base_station, run_search, sim_robot_of, SearchConfig,
};
use sarp_tests::unique_fleet;
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "multi_thread")]
async fn a_base_station_behind_a_router_decides_as_the_embedded_search_does() {
    let setup = sarp_tests::system_setup();
    let sarp_tests::LoopbackRouter {
        router,
        endpoint: _,
        client,
    } = sarp_tests::loopback_router(&unique_fleet("base-station")).await;
    let (stop_base, stop) = Shutdown::new();
    let base = tokio::spawn({
        let (client, setup) = (client.clone(), setup.clone());
        async move { run_base_station(&client, setup, Default::default(), stop).await }
    });

    let seed = 4;
    let planned = plan_task(&setup, "FloorPlan1", None, 2, seed).expect("the task plans");
    let (stop_robots, robots_stop) = Shutdown::new();
    let mut robots = Vec::new();
    for r in &planned.spec.robots {
        let bus = Bus::open(&client, &format!("sim-robot.{r}"))
            .await
            .expect("a robot's session opens");
        let ctx = ServiceContext::for_robot(bus, "sim-robot", r, robots_stop.clone());
        let (sim, settings) = sim_robot_of(&setup, &planned, r);
        robots.push(tokio::spawn(sim_robot::run(ctx, sim, settings)));
    }

    let hub = Bus::open(&client, "tester.0")
        .await
        .expect("the tester opens");
    let keys = hub.keys().clone();
    let mut up: Vec<String> = ["perception-relay", "graph-fusion", "inference", "policy"]
        .iter()
        .map(|s| keys.service_alive(s, "0"))
        .collect();
    up.extend(planned.spec.robots.iter().map(|r| keys.robot_alive(r)));
    hub.wait_alive(&up, WAIT)
        .await
        .expect("the base station's services and the robots come up");
    let run = tokio::time::timeout(
        Duration::from_secs(60),
        drive_task(
            &hub,
            &planned.spec,
            Duration::from_secs(50),
            |_| {},
            || None,
        ),
    )
    .await
    .expect("the task ends in time")
    .expect("the task runs");

    let embedded = tokio::time::timeout(
        Duration::from_secs(60),
        run_search(
            &SearchConfig {
                scene: "FloorPlan1".into(),
                robots: 2,
                seed,
                zenoh: ZenohArgs {
                    fleet: unique_fleet("base-station-embedded"),
                    ..Default::default()
                },
                timeout: Duration::from_secs(50),
                ..Default::default()
            },
            setup.clone(),
            |_| {},
        ),
    )
    .await
    .expect("the embedded search ends in time")
    .expect("the embedded search runs");
    assert_eq!(run.outcome.reported_location, embedded.reported_location);
    assert_eq!(run.outcome.steps, embedded.steps);
    assert_eq!(run.outcome.total_cost, embedded.total_cost);
    let moves = |rows: &[sarp_system::StepRow]| -> Vec<(String, u32, String)> {
        rows.iter()
            .map(|r| (r.robot.clone(), r.step, r.action.clone()))
            .collect()
    };
    assert_eq!(moves(&run.rows), moves(&embedded.rows));
    assert!(run.lost.is_empty(), "robots lost: {:?}", run.lost);

    // Told to stop, the base station stops its services, and their tokens go.
    stop_base.trigger();
    let ended = tokio::time::timeout(WAIT, base)
        .await
        .expect("the base station stops in time")
        .expect("the base station does not panic");
    assert!(ended.is_ok(), "{ended:?}");
    // The policy's token is gone (once the router has applied the closed session's
    // undeclarations: it may not have when the base station returns).
    sarp_tests::wait_for_no_tokens(&hub, &keys.service_alive("policy", "*"), WAIT).await;
    stop_robots.trigger();
    for r in robots {
        let _ = tokio::time::timeout(WAIT, r).await;
    }
    hub.close().await;
    router.close().await;
}
