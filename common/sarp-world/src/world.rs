//! The loaded world: layouts, trial placements and each floor plan's waypoints (computed on
//! first use and cached, so loading stays cheap).

use crate::data_dir::DataDir;
use crate::error::WorldError;
use crate::layout::{FloorPlan, Layouts};
use crate::placements::{Placements, Trial};
use crate::scene::Scene;
use crate::waypoints::WaypointMap;
use nalgebra::Point3;
use std::path::Path;
use std::sync::OnceLock;

/// What the waypoints of a floor plan must see (see [`crate::waypoints`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WaypointMode {
    /// Every receptacle of the floor plan: independent of the placements file.
    Receptacles,
    /// Every receptacle and every object position of every trial of the floor plan in the
    /// placements file (those any reachable point sees): still one waypoint set per floor plan,
    /// so one solved policy serves all its trials, but almost no object is left unseen.
    ReceptaclesAndObjects,
}

impl WaypointMode {
    /// What [`World::waypoints`] uses.
    pub const DEFAULT: WaypointMode = WaypointMode::ReceptaclesAndObjects;
}

#[derive(Debug)]
pub struct World {
    layouts: Layouts,
    placements: Placements,
    waypoints: [Vec<OnceLock<WaypointMap>>; 2],
    /// The user's site this process holds (`--site F`), with its map.
    site: Option<(crate::site::Site, crate::site::SiteMap)>,
}

impl World {
    /// Layouts and the ALFRED placements of the data directory.
    pub fn load(dir: &DataDir) -> Result<Self, WorldError> {
        Self::load_with_placements(dir, &dir.placements())
    }

    /// Layouts of the data directory with another placements file (same schema).
    pub fn load_with_placements(dir: &DataDir, placements: &Path) -> Result<Self, WorldError> {
        let layouts = Layouts::load(&dir.layouts())?;
        let placements = Placements::load(placements, &layouts)?;
        Ok(Self::from_parts(layouts, placements))
    }

    pub fn from_parts(layouts: Layouts, placements: Placements) -> Self {
        let cache = || (0..layouts.len()).map(|_| OnceLock::new()).collect();
        let waypoints = [cache(), cache()];
        Self {
            layouts,
            placements,
            waypoints,
            site: None,
        }
    }

    /// The world holding `site` too: tasks that name it (`site:<hash>`) resolve to it, tasks
    /// that name another site are refused by name. The site is validated and mapped here, once.
    pub fn with_site(mut self, site: crate::site::Site) -> Result<Self, WorldError> {
        let map = site.map()?;
        self.site = Some((site, map));
        Ok(self)
    }

    /// [`World::with_site`] with the site file at `path`, if any (a service's `--site FILE`).
    pub fn with_site_file(self, path: Option<&Path>) -> Result<Self, WorldError> {
        match path {
            Some(p) => self.with_site(crate::site::Site::load(p)?),
            None => Ok(self),
        }
    }

    /// The site this process holds, with its map.
    pub fn site(&self) -> Option<(&crate::site::Site, &crate::site::SiteMap)> {
        self.site.as_ref().map(|(s, m)| (s, m))
    }

    pub fn layouts(&self) -> &Layouts {
        &self.layouts
    }

    pub fn placements(&self) -> &Placements {
        &self.placements
    }

    pub fn floor_plan(&self, name: &str) -> Result<&FloorPlan, WorldError> {
        self.layouts.get(name)
    }

    /// The floor plan's waypoints in [`WaypointMode::DEFAULT`] (selected once, then cached).
    /// Scenes, the dataset and the rates all use these.
    pub fn waypoints(&self, name: &str) -> Result<&WaypointMap, WorldError> {
        self.waypoints_with(name, WaypointMode::DEFAULT)
    }

    /// The floor plan's waypoints in a given mode (cached per mode).
    pub fn waypoints_with(
        &self,
        name: &str,
        mode: WaypointMode,
    ) -> Result<&WaypointMap, WorldError> {
        let plan = self.layouts.get(name)?;
        let i = self
            .layouts
            .index_of(name)
            .ok_or_else(|| WorldError::UnknownFloorPlan {
                name: name.to_string(),
                examples: vec![],
            })?;
        let slot = &self.waypoints[mode as usize][i];
        Ok(slot.get_or_init(|| match mode {
            WaypointMode::Receptacles => WaypointMap::select(plan),
            WaypointMode::ReceptaclesAndObjects => {
                let objects: Vec<Point3<f64>> = self
                    .trials(name)
                    .flat_map(|t| t.objects.iter().map(|o| o.position))
                    .collect();
                WaypointMap::select_covering(plan, &objects)
            }
        }))
    }

    pub fn trials<'a>(&'a self, floor_plan: &str) -> impl Iterator<Item = &'a Trial> + 'a {
        self.placements.for_floor_plan(floor_plan)
    }

    /// The scene of one trial of its floor plan.
    pub fn scene_of(&self, trial: &Trial) -> Result<Scene, WorldError> {
        let plan = self.layouts.get(&trial.floor_plan)?;
        Ok(Scene::new(plan, self.waypoints(&plan.name)?, Some(trial)))
    }

    /// The scene of a floor plan with the trial of that id, or with no placed objects.
    pub fn scene(&self, floor_plan: &str, trial_id: Option<&str>) -> Result<Scene, WorldError> {
        let plan = self.layouts.get(floor_plan)?;
        let trial = match trial_id {
            None => None,
            Some(id) => Some(
                self.trials(floor_plan)
                    .find(|t| t.trial_id == id)
                    .ok_or_else(|| WorldError::UnknownTrial {
                        floor_plan: floor_plan.to_string(),
                        trial: id.to_string(),
                    })?,
            ),
        };
        Ok(Scene::new(plan, self.waypoints(floor_plan)?, trial))
    }
}
