//! Buildings on the real floor plans: deterministic per seed, one room per type, JSON that
//! round-trips, doors that join the rooms' waypoint graphs into one connected map, and files
//! with mistakes rejected with the reason.

use sarp_world::search_map::SearchMap;
use sarp_world::{Building, DataDir, World};
use std::sync::OnceLock;

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        let dir = DataDir::resolve(Some(sarp_testkit::data_dir())).expect("the data directory");
        World::load(&dir).expect("the world loads")
    })
}

#[test]
fn a_house_is_one_room_per_type_joined_into_one_connected_map() {
    let b = Building::make(world(), 4, 7).unwrap();
    assert_eq!(
        b,
        Building::make(world(), 4, 7).unwrap(),
        "deterministic per seed"
    );
    assert_ne!(b.rooms, Building::make(world(), 4, 8).unwrap().rooms);
    let types: std::collections::BTreeSet<&str> =
        b.rooms.iter().map(|r| r.room_type.as_str()).collect();
    assert_eq!(types.len(), 4, "{types:?}");
    assert!(b.doors.len() >= 3, "{:?}", b.doors);
    let map = b.map(world()).unwrap();
    assert!(map.is_connected());
    let n: usize = b.rooms.iter().map(|r| r.waypoints).sum();
    assert_eq!(map.len(), n);
    // A door is an edge; crossing rooms goes through doors.
    let d = &b.doors[0];
    let first = |room: usize| b.rooms[..room].iter().map(|r| r.waypoints).sum::<usize>();
    let (a, c) = (first(d.a.0) + d.a.1, first(d.b.0) + d.b.1);
    assert!(map.is_adjacent(a, c));
    assert!(
        (map.distance_m(a, c) - d.distance_m).abs() < 1e-9 || map.distance_m(a, c) < d.distance_m
    );
    // A waypoint's own position is assigned to it (rooms do not overlap on the plan).
    for i in 0..map.len() {
        assert_eq!(map.assign(&map.position(i)), Some(i), "location {i}");
    }
    let svg = sarp_world::building::svg(&b, world(), &map).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("FloorPlan"));
}

#[test]
fn building_files_round_trip_and_mistakes_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("house.json");
    let b = Building::make(world(), 16, 3).unwrap();
    assert_eq!(b.rooms.len(), 16);
    assert!(b.map(world()).unwrap().is_connected());
    b.save(&path).unwrap();
    assert_eq!(Building::load(&path).unwrap(), b);
    let mut broken = b.clone();
    broken.doors[0].a.1 = 999;
    broken.save(&path).unwrap();
    let e = Building::load(&path).unwrap_err().to_string();
    assert!(e.contains("doors[0]") && e.contains("waypoint 999"), "{e}");
    let mut island = b.clone();
    island.doors.retain(|d| d.a.0 != 15 && d.b.0 != 15);
    let e = island.validate().unwrap_err().to_string();
    assert!(e.contains("room 15"), "{e}");
    std::fs::write(&path, "{\"format\": 1").unwrap();
    assert!(Building::load(&path)
        .unwrap_err()
        .to_string()
        .contains("house.json"));
    assert!(Building::make(world(), 0, 1).is_err());
}

/// A task's scene resolves to a floor plan with its waypoints or to the building its bus name
/// makes; a malformed name or an unknown floor plan is an error that names it.
#[test]
fn a_task_scene_resolves_to_its_floor_plan_or_building() {
    use sarp_world::TaskScene;
    let w = world();
    match TaskScene::resolve(w, "FloorPlan1").unwrap() {
        TaskScene::FloorPlan { name, waypoints } => {
            assert_eq!(name, "FloorPlan1");
            assert_eq!(waypoints, w.waypoints("FloorPlan1").unwrap());
        }
        other => panic!("FloorPlan1 resolved to {other:?}"),
    }
    let scene = TaskScene::resolve(w, "building:4:07").unwrap();
    assert_eq!(scene.name(), "building:4:7");
    match scene {
        TaskScene::Building { building, map, .. } => {
            assert_eq!(building, Building::make(w, 4, 7).unwrap());
            assert_eq!(map.len(), building.map(w).unwrap().len());
        }
        other => panic!("building:4:7 resolved to {other:?}"),
    }
    for bad in ["building:x:7", "FloorPlan9999"] {
        let err = TaskScene::resolve(w, bad).unwrap_err().to_string();
        assert!(err.contains(bad), "{bad}: {err}");
    }
}
