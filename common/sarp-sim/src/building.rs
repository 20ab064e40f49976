//! Trials on a building (`docs/design.md` §8): every room gets one of its own ALFRED
//! placements, then a target is drawn among the objects the rooms' waypoints see, and a start
//! location among the building's. Success means the reported location holds an object of the
//! target type, in whichever room. All drawn from a seed, like a one-room trial.

use crate::error::SimError;
use crate::seed::{mix_seed, STREAM_SAMPLE, STREAM_TRIAL};
use crate::task::{plan_building_task, plan_task, PlannedTask};
use crate::trial::TrialDraw;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarp_world::{Building, BuildingMap, Scene, SearchMap, TaskScene, World};
use serde::Serialize;

/// Tag of building draws in the sample stream (apart from any floor plan's number).
const BUILDING_TAG: u64 = 0x4255_494C;

/// Everything that defines a building trial; identical for every method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BuildingTrialSpec {
    /// The building's seed (which building).
    pub building: u64,
    /// Per room, the index of its placement among the floor plan's trials.
    pub placements: Vec<usize>,
    pub target: String,
    /// The room of the drawn target object (others of its type may be elsewhere).
    pub target_room: usize,
    /// Start location (building index).
    pub start: usize,
    pub seed: u64,
}

/// A building trial's world: one scene per room (in its floor plan's frame) and the truth.
pub struct BuildingWorld {
    pub scenes: Vec<Scene>,
    /// Locations holding an object of the target type (never the agent's).
    pub truth: Vec<usize>,
}

/// Draws trial `index` of `building` from `seed` (see the module doc).
pub fn sample_building_trial(
    world: &World,
    building: &Building,
    map: &BuildingMap,
    draw: TrialDraw,
    seed: u64,
    index: u64,
) -> Result<BuildingTrialSpec, SimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(
        seed,
        &[STREAM_SAMPLE, BUILDING_TAG, building.seed, index],
    ));
    let mut placements = Vec::with_capacity(building.rooms.len());
    let mut candidates: Vec<(usize, String)> = Vec::new();
    let mut all_labels = std::collections::BTreeSet::new();
    for (r, room) in building.rooms.iter().enumerate() {
        let mut usable = Vec::new();
        for (p, trial) in world.trials(&room.floor_plan).enumerate() {
            if world.scene_of(trial)?.targets().next().is_some() {
                usable.push(p);
            }
        }
        let p = *usable
            .choose(&mut rng)
            .ok_or_else(|| SimError::NoTrials(room.floor_plan.clone()))?;
        placements.push(p);
        let scene = room_scene(world, &room.floor_plan, p)?;
        for e in scene.targets() {
            let label = &scene.entities[e].label;
            all_labels.insert(label.clone());
            if draw.target.is_none_or(|t| t == label) {
                candidates.push((r, label.clone()));
            }
        }
    }
    if candidates.is_empty() {
        return Err(SimError::UnknownTarget {
            floor_plan: format!("building {}", building.seed),
            target: draw.target.unwrap_or_default().to_string(),
            examples: all_labels.into_iter().take(8).collect(),
        });
    }
    let (target_room, target) = candidates[rng.gen_range(0..candidates.len())].clone();
    let start = rng.gen_range(0..map.len());
    Ok(BuildingTrialSpec {
        building: building.seed,
        placements,
        target,
        target_room,
        start,
        seed: mix_seed(seed, &[STREAM_TRIAL, BUILDING_TAG, building.seed, index]),
    })
}

/// What a simulated robot sees in a task's scene: one scene per room of the map, a room's
/// objects as ALFRED placement `placements[room]` puts them (a floor plan is one room).
pub fn scenes_seen(
    world: &World,
    scene: &TaskScene<'_>,
    placements: &[usize],
) -> Result<Vec<Scene>, SimError> {
    match scene {
        // The truth `building_world` also gives is not the robot's.
        TaskScene::Building { building, map, .. } => {
            Ok(building_world(world, building, map, placements, "")?.scenes)
        }
        TaskScene::FloorPlan { name, .. } => {
            let placement = match placements {
                [p] => *p,
                _ => {
                    return Err(SimError::Building(format!(
                        "{} placements for floor plan {name}, which is one room",
                        placements.len()
                    )))
                }
            };
            Ok(vec![room_scene(world, name, placement)?])
        }
        TaskScene::Site { .. } => scenes_seen(world, &scene.simulated(world)?, placements),
    }
}

/// A task on `scene` ([`plan_task`] on a floor plan, [`plan_building_task`] on a building).
pub fn plan_scene_task(
    world: &World,
    scene: &TaskScene<'_>,
    target: Option<&str>,
    robots: usize,
    seed: u64,
) -> Result<PlannedTask, SimError> {
    match scene {
        TaskScene::Building { building, map, .. } => {
            plan_building_task(world, building, map, target, robots, seed)
        }
        TaskScene::FloorPlan { name, .. } => plan_task(world, name, target, robots, seed),
        // A generated site: the trial of what it was made from, on the same locations; the
        // task names the site.
        TaskScene::Site { name, .. } => {
            let mut planned =
                plan_scene_task(world, &scene.simulated(world)?, target, robots, seed)?;
            planned.spec.scene = name.to_string();
            Ok(planned)
        }
    }
}

fn room_scene(world: &World, floor_plan: &str, placement: usize) -> Result<Scene, SimError> {
    let trial = world
        .trials(floor_plan)
        .nth(placement)
        .ok_or_else(|| SimError::NoPlacement {
            floor_plan: floor_plan.to_string(),
            placement,
        })?;
    Ok(world.scene_of(trial)?)
}

/// The rooms' scenes of a building trial with placements `placements` (one per room), and the
/// locations that hold an object of type `target`.
pub fn building_world(
    world: &World,
    building: &Building,
    map: &BuildingMap,
    placements: &[usize],
    target: &str,
) -> Result<BuildingWorld, SimError> {
    if placements.len() != building.rooms.len() {
        return Err(SimError::Building(format!(
            "{} placements for {} rooms",
            placements.len(),
            building.rooms.len()
        )));
    }
    let mut scenes = Vec::with_capacity(placements.len());
    let mut truth = Vec::new();
    for (r, (room, &p)) in building.rooms.iter().zip(placements).enumerate() {
        let scene = room_scene(world, &room.floor_plan, p)?;
        for w in scene.waypoints_of(target) {
            if let Some(l) = map.location(r, w) {
                truth.push(l);
            }
        }
        scenes.push(scene);
    }
    truth.sort_unstable();
    Ok(BuildingWorld { scenes, truth })
}
