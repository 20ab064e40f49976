//! Sites end to end, through the command line and the services: `sarp site from` makes a site
//! of a floor plan or a made building, `check` validates it and names its bus name, `show`
//! draws it; a broken file is refused with the line and field of each problem; `sarp search
//! --site` runs a search whose task names the site; and a base station that holds one site
//! refuses a task for another by name.

use sarp_bus::service::Shutdown;
use sarp_bus::Bus;
use sarp_system::{drive_task, plan_task, run_base_station, SystemSetup};
use sarp_tests::{bin, data_dir, repo_root, unique_fleet};
use sarp_world::{DataDir, Site, World};
use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;
use std::time::Duration;

fn sarp(args: &[&str]) -> Output {
    Command::new(bin("sarp", "sarp"))
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", data_dir())
        .args(args)
        .output()
        .expect("sarp runs")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "sarp failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn path(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

#[test]
fn sites_are_made_checked_drawn_and_searched() {
    let dir = tempfile::tempdir().unwrap();
    let (building, site, svg) = (
        dir.path().join("b.json"),
        dir.path().join("site.json"),
        dir.path().join("site.svg"),
    );
    ok(&sarp(&[
        "building",
        "make",
        "--rooms",
        "4",
        "--seed",
        "7",
        "--out",
        path(&building),
    ]));
    let made = ok(&sarp(&[
        "site",
        "from",
        "--building",
        path(&building),
        "--out",
        path(&site),
    ]));
    let loaded = Site::load(&site).expect("the written site loads");
    let name = loaded.name().to_string();
    assert!(made.contains(&name), "{made}");
    let checked = ok(&sarp(&["site", "check", path(&site)]));
    assert!(
        checked.contains(&format!("ok, site {name} (4 rooms, 18 waypoints, 4 doors)")),
        "{checked}"
    );
    let shown = ok(&sarp(&["site", "show", path(&site), "--svg", path(&svg)]));
    assert!(shown.contains("FloorPlan3.0"), "{shown}");
    let drawing = std::fs::read_to_string(&svg).unwrap();
    assert!(drawing.starts_with("<svg") && drawing.matches("<circle").count() == 18);

    // The search's task names the site; the simulated robots move in the building it was
    // made from, and find the target.
    for seed in ["1", "2", "3"] {
        let out = ok(&sarp(&[
            "search",
            "--site",
            path(&site),
            "--robots",
            "2",
            "--seed",
            seed,
        ]));
        let last = out.lines().last().unwrap_or_default();
        assert!(
            last.starts_with("FOUND") && last.contains(&format!("in {name}:")),
            "seed {seed}: {last}"
        );
    }
}

#[test]
fn a_broken_site_is_refused_with_each_problems_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("broken.json");
    std::fs::write(
        &file,
        r#"{
  "format": 1,
  "rooms": [
    {"name": "kitchen", "type": "kitchen"},
    {"name": "garage", "type": "garage"}
  ],
  "waypoints": [
    {"id": "k1", "room": "kitchen", "x": 0, "y": 0},
    {"id": "k1", "room": "kitchen", "x": 1, "y": 0},
    {"id": "g1", "room": "garage", "x": 5, "y": 0}
  ],
  "edges": [{"a": "k1", "b": "k7"}]
}
"#,
    )
    .unwrap();
    let out = sarp(&["site", "check", path(&file)]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let f = path(&file);
    for want in [
        format!("{f}:5: rooms[1].type: unknown room type \"garage\""),
        format!("{f}:9: waypoints[1].id: waypoint \"k1\" is also waypoints[0]"),
        format!("{f}:12: edges[0].b: waypoint \"k7\" is not in the site"),
    ] {
        assert!(err.contains(&want), "missing {want:?} in:\n{err}");
    }
    let out = sarp(&["site", "check", path(&dir.path().join("missing.json"))]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.json"));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_base_station_refuses_a_task_for_another_site_by_name() {
    let shared = sarp_tests::system_setup();
    let dirs = DataDir::resolve(Some(data_dir())).unwrap();
    let world = World::load(&dirs).unwrap();
    let held = Site::from_scene(&world, "FloorPlan1").unwrap();
    let other = Site::from_scene(&world, "FloorPlan2").unwrap();
    let setup = Arc::new(SystemSetup {
        world: Arc::new(world.with_site(held.clone()).unwrap()),
        planner: shared.planner.clone(),
        datasets: shared.datasets.clone(),
        detector: shared.detector.clone(),
        model: shared.model,
    });
    let sarp_tests::LoopbackRouter {
        router,
        endpoint: _,
        client,
    } = sarp_tests::loopback_router(&unique_fleet("site-refusal")).await;
    let (stop_base, stop) = Shutdown::new();
    let base = tokio::spawn({
        let (client, setup) = (client.clone(), setup.clone());
        async move { run_base_station(&client, setup, Default::default(), stop).await }
    });
    let hub = Bus::open(&client, "tester.0")
        .await
        .expect("the tester opens");
    let policy = hub.keys().service_alive("policy", "0");
    hub.wait_alive(&[policy], Duration::from_secs(20))
        .await
        .expect("the base station's policy comes up");

    let mut planned = plan_task(&setup, held.name().as_str(), None, 1, 1).expect("plans");
    planned.spec.scene = other.name().to_string();
    let run = tokio::time::timeout(
        Duration::from_secs(40),
        drive_task(
            &hub,
            &planned.spec,
            Duration::from_secs(30),
            |_| {},
            || None,
        ),
    )
    .await
    .expect("the task ends in time")
    .expect("the task runs");
    let reason = &run.outcome.reason;
    assert!(reason.starts_with("failed:"), "{reason}");
    assert!(
        reason.contains(other.name().as_str()) && reason.contains(held.name().as_str()),
        "the refusal names both sites: {reason}"
    );
    assert_eq!(run.outcome.reported_location, None);
    stop_base.trigger();
    let _ = tokio::time::timeout(Duration::from_secs(20), base).await;
    drop(router);
}
