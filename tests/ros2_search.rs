//! A whole search with every robot on the ROS 2 side (`sarp search --ros2`): each robot a
//! simulated ROS 2 robot (goal_pose in; amcl_pose and Detection3DArray boxes out, over rmw_zenoh's
//! keys and attachment) with a `ros2-bridge` standing in for it on the sarp side. On a floor
//! plan, another floor plan and a 4-room site made by `sarp site from --building`, the search
//! finds the target and reports what the same search with sarp's own simulated robots reports,
//! in as many rounds; no ROS 2 sample is refused on the way.

use sarp_bus::ros2::Ros2Node;
use sarp_ros2::keys::Qos;
use sarp_ros2::msg::std_msgs::String as RosString;
use sarp_ros2::msg::visualization_msgs::MarkerArray;
use sarp_system::{run_search, SearchConfig};
use sarp_tests::unique_fleet;
use sarp_world::{Building, DataDir, Site, World};
use std::sync::Arc;
use std::time::Duration;

async fn search(
    setup: &Arc<sarp_system::SystemSetup>,
    scene: &str,
    seed: u64,
    ros2: bool,
) -> sarp_system::SearchReport {
    let zenoh = sarp_bus::ZenohArgs {
        fleet: unique_fleet("ros2-search"),
        ..Default::default()
    };
    search_on(setup, scene, seed, ros2, zenoh).await
}

async fn search_on(
    setup: &Arc<sarp_system::SystemSetup>,
    scene: &str,
    seed: u64,
    ros2: bool,
    zenoh: sarp_bus::ZenohArgs,
) -> sarp_system::SearchReport {
    let config = SearchConfig {
        scene: scene.into(),
        robots: 2,
        seed,
        zenoh,
        timeout: Duration::from_secs(100),
        ros2: ros2.then(ros2_bridge::BridgeSettings::default),
        ..Default::default()
    };
    tokio::time::timeout(
        Duration::from_secs(120),
        run_search(&config, setup.clone(), |_| {}),
    )
    .await
    .expect("the search ends in time")
    .expect("the search runs")
}

#[tokio::test(flavor = "multi_thread")]
async fn searches_with_ros2_robots_find_what_sarps_robots_find() {
    let shared = sarp_tests::system_setup();
    let dir = DataDir::resolve(Some(sarp_tests::data_dir())).unwrap();
    let world = World::load(&dir).unwrap();
    let building = Building::make(&world, 4, 7).unwrap();
    let site = Site::from_building(&world, &building).unwrap();
    let name = site.name().to_string();
    let setup = Arc::new(sarp_system::SystemSetup {
        world: Arc::new(world.with_site(site).unwrap()),
        planner: shared.planner.clone(),
        datasets: shared.datasets.clone(),
        detector: shared.detector.clone(),
        model: shared.model,
    });
    for (scene, seed) in [("FloorPlan1", 1), ("FloorPlan201", 1), (name.as_str(), 3)] {
        let ros2 = search(&setup, scene, seed, true).await;
        let sarp = search(&setup, scene, seed, false).await;
        assert!(ros2.found, "{scene} seed {seed}: {ros2:?}");
        assert_eq!(ros2.scene, scene);
        assert_eq!(
            ros2.reported_location, sarp.reported_location,
            "{scene} seed {seed}"
        );
        assert_eq!(ros2.steps, sarp.steps, "{scene} seed {seed}");
        assert!(ros2.lost.is_empty(), "{scene}: robots lost {:?}", ros2.lost);
        // The bridges' own counters: they published (goals, perception, observations).
        let bridge = &ros2.statuses["sim-robot/r1"];
        assert!(bridge.published > 0 && bridge.rejected == 0, "{bridge:?}");
        for (who, status) in &ros2.statuses {
            let refused: f64 = status
                .extra
                .iter()
                .filter(|(k, _)| k.starts_with("ros2_") || k.starts_with("rejected.ros2"))
                .map(|(_, v)| v)
                .sum();
            assert_eq!(
                refused, 0.0,
                "{scene}: {who} refused ROS 2 samples: {status:?}"
            );
        }
    }
}

/// While a ROS 2 search runs, RViz's topics carry the fleet: the fused graph on
/// `/sarp/scene_graph`, the task's events on `/sarp/events` (a subscriber of the views, through
/// a router the search's sessions are clients of).
#[tokio::test(flavor = "multi_thread")]
async fn rviz_sees_the_graph_and_the_events_while_a_ros2_search_runs() {
    let setup = sarp_tests::system_setup();
    let sarp_tests::LoopbackRouter {
        router,
        endpoint: _,
        client,
    } = sarp_tests::loopback_router(&unique_fleet("ros2-views")).await;
    let rviz = Ros2Node::declare(&router, 0, "/", "rviz")
        .await
        .expect("a node");
    let graph = rviz
        .subscription::<MarkerArray>("/sarp/scene_graph", Qos::DEFAULT)
        .await
        .expect("a subscription");
    let events = rviz
        .subscription::<RosString>("/sarp/events", Qos::DEFAULT)
        .await
        .expect("a subscription");
    let report = search_on(&setup, "FloorPlan1", 1, true, client).await;
    assert!(report.found, "{report:?}");
    let mut markers = 0;
    while let Some(Ok((m, _))) = tokio::time::timeout(Duration::from_millis(200), graph.recv())
        .await
        .ok()
        .and_then(Result::ok)
    {
        markers = markers.max(m.markers.len());
    }
    // Every instance of the final graph is a cube and a label (plus the delete-all and lines).
    let instances = report.graph.as_ref().map_or(0, |g| g.instances.len());
    assert!(instances > 0);
    assert_eq!(markers, 2 * instances + 2, "the last graph view");
    let mut texts = Vec::new();
    while let Some(Ok((e, _))) = tokio::time::timeout(Duration::from_millis(200), events.recv())
        .await
        .ok()
        .and_then(Result::ok)
    {
        texts.push(e.data);
    }
    assert!(texts.iter().any(|t| t.contains("Assigned")), "{texts:?}");
    assert!(texts.iter().any(|t| t.contains("Ended")), "{texts:?}");
}
