//! The monitor's adapter on a bus of its own: it sees a robot's token and a service's status,
//! publishes its summary every period, and returns the last one at the shutdown.

use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{Bus, ZenohArgs};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(20);

#[tokio::test(flavor = "multi_thread")]
async fn the_monitor_publishes_what_it_sees_and_returns_the_last_summary() {
    let fleet = format!("fm-run-{}", std::process::id());
    let (bus, _) = Bus::open_on_a_free_port("tester.0", |e| {
        ZenohArgs::loopback_peer(&fleet, vec![e.to_owned()], vec![])
    })
    .await
    .expect("a session");
    let keys = bus.keys().clone();
    let (trigger, shutdown) = Shutdown::new();
    let monitor_bus = bus.share("fleet-monitor.0").expect("a shared handle");
    let ctx = ServiceContext::new(monitor_bus, "fleet-monitor", "0", shutdown);
    let settings = fleet_monitor::MonitorSettings {
        summary_period_ms: 50,
        print: false,
        json: false,
    };
    let summaries = bus.subscribe_raw(&keys.fleet_summary()).await.unwrap();
    let monitor = tokio::spawn(fleet_monitor::run(ctx, settings));
    let up = [keys.service_alive("fleet-monitor", "0")];
    bus.wait_alive(&up, WAIT)
        .await
        .expect("the monitor comes up");
    let robot = keys.robot_alive("r1");
    let _token = bus.declare_token(&robot).await.unwrap();
    let status = sarp_wire::Status::new("x", "0");
    bus.put(&keys.status("x", "0"), status).await.unwrap();
    let seen = tokio::time::timeout(WAIT, async {
        loop {
            let s = summaries.recv().await.expect("a summary");
            let j: serde_json::Value = serde_json::from_slice(&s.payload).unwrap();
            let alive = j["alive"].as_array().cloned().unwrap_or_default();
            if alive.contains(&robot.clone().into()) && j["services"]["x/0"].is_object() {
                return j;
            }
        }
    })
    .await
    .expect("a summary with the robot and the status");
    assert!(
        seen["messages"]["sarp.Status"].as_u64() >= Some(1),
        "{seen}"
    );
    trigger.trigger();
    let last = monitor.await.unwrap().expect("the monitor ends well");
    assert!(last["elapsed_s"].as_f64().unwrap() >= seen["elapsed_s"].as_f64().unwrap());
    assert_eq!(last["services"]["x/0"]["received"], 0);
}
