//! What a task's `scene` string names, resolved against the world in one place: a floor plan
//! (`FloorPlan1`) with its waypoints, or a made building (`building:<rooms>:<seed>`, see
//! [`BuildingName`]) rebuilt as every service rebuilds it, with its map of locations. The
//! services, the simulator and the recorder match on the result instead of each telling the
//! two apart and rebuilding the building itself.

use crate::building::{Building, BuildingMap, BuildingName};
use crate::error::WorldError;
use crate::waypoints::WaypointMap;
use crate::world::World;

/// A task's scene, resolved.
#[derive(Debug)]
pub enum TaskScene<'w> {
    /// A floor plan of the world, searched over its waypoints.
    FloorPlan {
        name: &'w str,
        waypoints: &'w WaypointMap,
    },
    /// A building, searched over its locations (every room's waypoints, room by room).
    Building {
        name: BuildingName,
        building: Building,
        map: BuildingMap,
    },
}

impl<'w> TaskScene<'w> {
    /// Resolves `scene`: a building's bus name is parsed and the building made and mapped;
    /// anything else must be a floor plan of the world. Errors name the scene and what is
    /// wrong with it.
    pub fn resolve(world: &'w World, scene: &str) -> Result<Self, WorldError> {
        if BuildingName::is_building(scene) {
            let name = BuildingName::parse(scene)?;
            let building = name.make(world)?;
            let map = building.map(world)?;
            return Ok(TaskScene::Building {
                name,
                building,
                map,
            });
        }
        let plan = world.floor_plan(scene)?;
        Ok(TaskScene::FloorPlan {
            name: &plan.name,
            waypoints: world.waypoints(scene)?,
        })
    }

    /// The scene's name as tasks carry it (a building's in its canonical spelling:
    /// `building:4:07` is `building:4:7`).
    pub fn name(&self) -> String {
        match self {
            TaskScene::FloorPlan { name, .. } => (*name).to_owned(),
            TaskScene::Building { name, .. } => name.to_string(),
        }
    }
}
