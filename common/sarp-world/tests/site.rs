//! Sites made from the world (`sarp site from`) are the same search space as what they were
//! made from: the same locations in the same order, the same positions, adjacency and path
//! distances; they survive a round trip through their file; and a world holding a site
//! resolves tasks for it and refuses tasks for another by name.

use sarp_world::site::SiteSource;
use sarp_world::{Building, DataDir, SearchMap, Site, TaskScene, World, WorldError};
use std::sync::OnceLock;

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let dir = DataDir::resolve(Some(sarp_testkit::data_dir())).expect("the data directory");
        World::load(&dir).expect("the world loads")
    })
}

fn same_space(a: &dyn SearchMap, b: &dyn SearchMap) {
    assert_eq!(a.len(), b.len());
    for i in 0..a.len() {
        assert!(
            (a.position(i) - b.position(i)).norm() < 1e-9,
            "position {i}"
        );
        assert_eq!(a.neighbours(i), b.neighbours(i), "neighbours of {i}");
        for j in 0..a.len() {
            assert!(
                (a.distance_m(i, j) - b.distance_m(i, j)).abs() < 1e-9,
                "distance {i}-{j}: {} vs {}",
                a.distance_m(i, j),
                b.distance_m(i, j)
            );
        }
    }
}

#[test]
fn a_floor_plans_site_is_its_search_space() {
    for scene in ["FloorPlan1", "FloorPlan201", "FloorPlan330"] {
        let site = Site::from_scene(world(), scene).unwrap();
        assert_eq!(site.source, Some(SiteSource::Scene(scene.into())));
        let back = Site::parse(&site.to_json(), scene).unwrap();
        assert_eq!(back, site);
        let map = back.map().unwrap();
        same_space(&map.map, world().waypoints(scene).unwrap());
        assert_eq!(map.rooms.len(), 1);
    }
}

#[test]
fn a_buildings_site_is_its_search_space() {
    let b = Building::make(world(), 4, 7).unwrap();
    let site = Site::from_building(world(), &b).unwrap();
    assert_eq!(
        site.source,
        Some(SiteSource::Building("building:4:7".into()))
    );
    assert_eq!(site.rooms.len(), 4);
    let map = Site::parse(&site.to_json(), "b").unwrap().map().unwrap();
    same_space(&map.map, &b.map(world()).unwrap());
    assert_eq!(map.map.locations, b.map(world()).unwrap().locations);
}

#[test]
fn a_world_resolves_its_own_site_and_refuses_another_by_name() {
    let mine = Site::from_scene(world(), "FloorPlan1").unwrap();
    let other = Site::from_scene(world(), "FloorPlan2").unwrap();
    let dir = DataDir::resolve(Some(sarp_testkit::data_dir())).unwrap();
    let w = World::load(&dir).unwrap().with_site(mine.clone()).unwrap();
    match TaskScene::resolve(&w, mine.name().as_str()).unwrap() {
        TaskScene::Site { name, map, .. } => {
            assert_eq!(name, mine.name());
            assert_eq!(map.ids.len(), mine.waypoints.len());
        }
        other => panic!("{other:?}"),
    }
    let e = TaskScene::resolve(&w, other.name().as_str()).unwrap_err();
    assert!(matches!(e, WorldError::SiteScene(_)));
    let msg = e.to_string();
    assert!(
        msg.contains(other.name().as_str()) && msg.contains(mine.name().as_str()),
        "{msg}"
    );
    let none = TaskScene::resolve(world(), mine.name().as_str()).unwrap_err();
    assert!(none.to_string().contains("holds no site"), "{none}");
}
