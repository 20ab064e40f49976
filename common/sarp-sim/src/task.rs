//! The task that `--seed S` draws for K robots: `sarp search`, `sarp task` and
//! `sim-robot --seed S` all use it, so a deployment's search is the embedded one. On a
//! building ([`plan_building_task`]) the task's scene is the building's bus name
//! (`building:<rooms>:<seed>`, [`sarp_world::BuildingName`]) and its waypoints are the
//! building's locations ([`sarp_world::BuildingMap::locations`]).

use crate::building::{building_world, sample_building_trial};
use crate::error::SimError;
use crate::trial::{sample_trial, TrialDraw};
use sarp_wire::TaskSpec;
use sarp_world::{Building, BuildingMap, SearchMap, World};

/// A task ready to assign: the spec, the ALFRED placement its robots must stand in, and where
/// the target truly is (for the report, never for the policy).
#[derive(Debug, Clone)]
pub struct PlannedTask {
    pub spec: TaskSpec,
    /// The placement (on a building: the first room's).
    pub placement: usize,
    /// The placement of every room (one entry on a floor plan).
    pub placements: Vec<usize>,
    pub truth: Vec<u32>,
}

/// The starts of `k` robots on `n` locations: spread evenly from `start`, robot `i` at
/// `(start + i * n / k) % n` (on a building, whose locations are in room order, so over its
/// rooms). `sarp search --robots K` and the evaluation's teams both use it.
pub fn team_starts(start: usize, k: usize, n: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    (0..k).map(|i| (start + i * n / k.max(1)) % n).collect()
}

fn robot_names(robots: usize) -> Vec<String> {
    (1..=robots).map(|i| format!("r{i}")).collect()
}

/// Placement, target and first start drawn as the evaluation draws trial 0 of `seed`; robots
/// `r1..rK`, the others spread evenly over the waypoints from the first one's start.
pub fn plan_task(
    world: &World,
    scene: &str,
    target: Option<&str>,
    robots: usize,
    seed: u64,
) -> Result<PlannedTask, SimError> {
    if robots == 0 {
        return Err(SimError::NoRobots);
    }
    let spec = sample_trial(world, scene, TrialDraw { target }, seed, 0)?;
    let trial = world
        .trials(scene)
        .nth(spec.placement)
        .ok_or_else(|| SimError::NoPlacement {
            floor_plan: scene.to_string(),
            placement: spec.placement,
        })?;
    let truth = world.scene_of(trial)?.waypoints_of(&spec.target);
    Ok(Drawn {
        scene: scene.to_owned(),
        locations: world.waypoints(scene)?.len(),
        target: spec.target,
        start: spec.start,
        trial_seed: spec.seed,
        placements: vec![spec.placement],
        truth,
    }
    .planned(seed, robots))
}

/// [`plan_task`] on a building made by [`Building::make`] (`map` is its map): placements,
/// target and first start drawn as the evaluation draws trial 0 of `seed`
/// (`sample_building_trial(.., seed, 0)`), robots `r1..rK` spread by [`team_starts`]. The
/// task's scene is the building's bus name; its waypoints are building locations.
pub fn plan_building_task(
    world: &World,
    building: &Building,
    map: &BuildingMap,
    target: Option<&str>,
    robots: usize,
    seed: u64,
) -> Result<PlannedTask, SimError> {
    if robots == 0 {
        return Err(SimError::NoRobots);
    }
    let name = sarp_world::BuildingName {
        rooms: building.rooms.len(),
        seed: building.seed,
    };
    let spec = sample_building_trial(world, building, map, TrialDraw { target }, seed, 0)?;
    let truth = building_world(world, building, map, &spec.placements, &spec.target)?.truth;
    Ok(Drawn {
        scene: name.to_string(),
        locations: map.len(),
        target: spec.target,
        start: spec.start,
        trial_seed: spec.seed,
        placements: spec.placements,
        truth,
    }
    .planned(seed, robots))
}

/// A trial drawn on a floor plan or a building: what a planned task is made of.
struct Drawn {
    scene: String,
    /// Search locations of the scene (the starts are spread over them).
    locations: usize,
    target: String,
    start: usize,
    trial_seed: u64,
    placements: Vec<usize>,
    /// The locations that hold the target.
    truth: Vec<usize>,
}

impl Drawn {
    /// The task `search-<seed>` with robots `r1..rK` spread by [`team_starts`].
    fn planned(self, seed: u64, robots: usize) -> PlannedTask {
        let to_u32 = |v: Vec<usize>| v.into_iter().map(|x| x as u32).collect();
        PlannedTask {
            spec: TaskSpec {
                task_id: format!("search-{seed}"),
                scene: self.scene,
                target: self.target,
                robots: robot_names(robots),
                start_waypoints: to_u32(team_starts(self.start, robots, self.locations)),
                seed: self.trial_seed,
            },
            placement: self.placements.first().copied().unwrap_or(0),
            placements: self.placements,
            truth: to_u32(self.truth),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::team_starts;

    #[test]
    fn team_starts_spread_from_the_first() {
        assert_eq!(team_starts(3, 1, 10), vec![3]);
        assert_eq!(team_starts(3, 2, 10), vec![3, 8]);
        assert_eq!(team_starts(9, 4, 10), vec![9, 1, 4, 6]);
        assert_eq!(team_starts(0, 3, 2), vec![0, 0, 1]);
        assert!(team_starts(0, 2, 0).is_empty());
    }
}
