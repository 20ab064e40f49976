//! What a task's `scene` string names, resolved against the world in one place: a floor plan
//! (`FloorPlan1`) with its waypoints, a made building (`building:<rooms>:<seed>`, see
//! [`BuildingName`]) rebuilt as every service rebuilds it, with its map of locations, or the
//! user's site the process holds (`site:<hash>`, see [`SiteName`]). The
//! services, the simulator and the recorder match on the result instead of each telling the
//! two apart and rebuilding the building itself.

use crate::building::{Building, BuildingMap, BuildingName};
use crate::error::WorldError;
use crate::site::{Site, SiteMap, SiteName};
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
    /// The site this process holds, searched like a building over its waypoints.
    Site {
        name: SiteName,
        site: &'w Site,
        map: &'w SiteMap,
    },
}

impl<'w> TaskScene<'w> {
    /// Resolves `scene`: a building's bus name is parsed and the building made and mapped;
    /// anything else must be a floor plan of the world. Errors name the scene and what is
    /// wrong with it.
    pub fn resolve(world: &'w World, scene: &str) -> Result<Self, WorldError> {
        if SiteName::is_site(scene) {
            let Some((site, map)) = world.site() else {
                return Err(WorldError::SiteScene(format!(
                    "the task is for site {scene}, and this process holds no site (start it with --site FILE)"
                )));
            };
            let name = site.name();
            if name.as_str() != scene {
                return Err(WorldError::SiteScene(format!(
                    "the task is for site {scene}; this process holds site {name} ({:?}): refused",
                    site.title
                )));
            }
            return Ok(TaskScene::Site { name, site, map });
        }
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

    /// The scene simulated robots search for this one: a site made by `sarp site from` is its
    /// floor plan or building (the same locations, in the same order); a floor plan or a
    /// building is itself. A site of the user's own has no simulation: its robots are real.
    pub fn simulated(&self, world: &'w World) -> Result<TaskScene<'w>, WorldError> {
        let source = match self {
            TaskScene::Site { site, name, .. } => match &site.source {
                Some(crate::site::SiteSource::Scene(s)) => s.clone(),
                Some(crate::site::SiteSource::Building(b)) => b.clone(),
                None => {
                    return Err(WorldError::SiteScene(format!(
                        "site {name} ({:?}) was not made from a floor plan or building: no simulated robot can search it (its robots join through ros2-bridge)",
                        site.title
                    )))
                }
            },
            other => other.name(),
        };
        let resolved = TaskScene::resolve(world, &source)?;
        if let TaskScene::Site { .. } = resolved {
            return Err(WorldError::SiteScene(format!(
                "site source {source} is itself a site"
            )));
        }
        Ok(resolved)
    }

    /// The scene's name as tasks carry it (a building's in its canonical spelling:
    /// `building:4:07` is `building:4:7`).
    pub fn name(&self) -> String {
        match self {
            TaskScene::FloorPlan { name, .. } => (*name).to_owned(),
            TaskScene::Building { name, .. } => name.to_string(),
            TaskScene::Site { name, .. } => name.to_string(),
        }
    }
}
