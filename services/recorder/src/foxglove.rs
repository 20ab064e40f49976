//! What `/map` draws, from the world: the one place that turns a task's scene into the plain
//! [`MapGeometry`] the Foxglove converter of `sarp-mcap` (which knows no world) takes. The
//! recorder (`--foxglove`, live) and `sarp mcap foxglove` (offline) share it.

use sarp_mcap::foxglove::{MapGeometry, MapSource};
use sarp_world::search_map::SearchMap;
use sarp_world::{FloorPlan, TaskScene, World, WorldError};
use std::sync::Arc;

fn add_plan(g: &mut MapGeometry, plan: &FloorPlan, offset: [f64; 2]) {
    g.cell_size_m = plan.grid_size_m;
    g.cells.extend(
        plan.reachable_xz
            .iter()
            .map(|c| [c[0] + offset[0], 0.0, c[1] + offset[1]]),
    );
    g.receptacles.extend(plan.receptacles.iter().map(|r| {
        (
            r.object_type.clone(),
            [
                r.position.x + offset[0],
                r.position.y,
                r.position.z + offset[1],
            ],
        )
    }));
}

fn add_locations(g: &mut MapGeometry, map: &dyn SearchMap) {
    for i in 0..map.len() {
        let p = map.position(i);
        g.waypoints.push([p.x, p.y, p.z]);
        for j in map.neighbours(i) {
            if i < j {
                g.edges.push((i, j));
            }
        }
    }
}

/// The map of a task's scene: a floor plan (`FloorPlan1`) with its waypoints, a building
/// (`building:<rooms>:<seed>`, rebuilt as every service rebuilds it) with its rooms side by
/// side and its locations, room by room, in the building frame, or the site the world holds
/// (its waypoints and receptacles).
pub fn map_geometry(world: &World, scene: &str) -> Result<MapGeometry, WorldError> {
    let mut g = MapGeometry::default();
    match TaskScene::resolve(world, scene)? {
        TaskScene::Building { building, map, .. } => {
            for room in &building.rooms {
                add_plan(&mut g, world.floor_plan(&room.floor_plan)?, room.offset_xz);
            }
            add_locations(&mut g, &map);
        }
        TaskScene::FloorPlan { name, waypoints } => {
            add_plan(&mut g, world.floor_plan(name)?, [0.0, 0.0]);
            add_locations(&mut g, waypoints);
        }
        // A site has no floor grid: its waypoints, paths and receptacles.
        TaskScene::Site { site, map, .. } => {
            g.receptacles.extend(site.receptacles.iter().map(|r| {
                let p = sarp_world::site::to_world(r.x, r.y, r.z);
                (r.object_type.clone(), [p.x, p.y, p.z])
            }));
            add_locations(&mut g, &map.map);
        }
    }
    Ok(g)
}

/// A [`MapSource`] over a loaded world.
pub fn map_source(world: Arc<World>) -> MapSource {
    Box::new(move |scene: &str| map_geometry(&world, scene).map_err(|e| e.to_string()))
}
