//! Trials: a held-out floor plan, one ALFRED trial placement of it, a target object (one placed
//! object that a waypoint sees; the robot searches for its *type*) and a start waypoint, all
//! drawn from a seed. Success means the reported waypoint holds an object of the target type.

use crate::error::SimError;
use crate::seed::{mix_seed, plan_number, STREAM_SAMPLE, STREAM_TRIAL};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarp_world::{Scene, WaypointMap, World};
use serde::Serialize;

/// Everything that defines a trial; identical for every method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialSpec {
    pub floor_plan: String,
    pub trial_id: String,
    /// Index of the placement among the floor plan's trials in the placements file.
    pub placement: usize,
    pub target: String,
    pub start: usize,
    pub seed: u64,
}

/// What a draw may be narrowed to.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrialDraw<'a> {
    /// Draw among the placements that have an object of this type, and search for it.
    pub target: Option<&'a str>,
}

/// Draws trial `index` of a floor plan from `seed`: a placement with at least one valid target
/// (uniformly), an object of it, a start waypoint. Depends only on (seed, floor plan, index,
/// draw): the one draw behind the evaluation's trials and every `--seed S [--target T]` command
/// line, so that `sarp search`, `sarp task` and `sim-robot` agree on the placement.
pub fn sample_trial(
    world: &World,
    floor_plan: &str,
    draw: TrialDraw,
    seed: u64,
    index: u64,
) -> Result<TrialSpec, SimError> {
    world.floor_plan(floor_plan)?;
    let wps = world.waypoints(floor_plan)?;
    let mut rng = ChaCha8Rng::seed_from_u64(mix_seed(
        seed,
        &[STREAM_SAMPLE, plan_number(floor_plan), index],
    ));
    // Valid (placement, object label) pairs.
    let mut candidates: Vec<(usize, String, String)> = Vec::new();
    let mut all_labels = std::collections::BTreeSet::new();
    for (p, trial) in world.trials(floor_plan).enumerate() {
        let scene = world.scene_of(trial)?;
        for e in scene.targets() {
            let label = &scene.entities[e].label;
            all_labels.insert(label.clone());
            if draw.target.is_none_or(|t| t == label) {
                candidates.push((p, trial.trial_id.clone(), label.clone()));
            }
        }
    }
    if candidates.is_empty() {
        return Err(match draw.target {
            None => SimError::NoTrials(floor_plan.to_string()),
            Some(t) => SimError::UnknownTarget {
                floor_plan: floor_plan.to_string(),
                target: t.to_string(),
                examples: all_labels.into_iter().take(8).collect(),
            },
        });
    }
    // A placement first (uniformly among those with a target), then an object of it.
    let mut placements: Vec<usize> = candidates.iter().map(|c| c.0).collect();
    placements.dedup();
    let p = *placements
        .choose(&mut rng)
        .ok_or_else(|| SimError::NoTrials(floor_plan.to_string()))?;
    let objects: Vec<&(usize, String, String)> = candidates.iter().filter(|c| c.0 == p).collect();
    let (placement, trial_id, label) = objects[rng.gen_range(0..objects.len())].clone();
    let start = rng.gen_range(0..wps.len());
    Ok(TrialSpec {
        floor_plan: floor_plan.to_string(),
        trial_id,
        placement,
        target: label,
        start,
        seed: mix_seed(seed, &[STREAM_TRIAL, plan_number(floor_plan), index]),
    })
}

/// A trial's world as the simulator sees it.
pub struct TrialWorld<'a> {
    pub scene: Scene,
    pub waypoints: &'a WaypointMap,
    /// Waypoints holding an object of the target type (the ground truth; never the agent's).
    pub truth: Vec<usize>,
}

/// The scene, waypoints and ground truth of a trial.
pub fn trial_world<'a>(world: &'a World, spec: &TrialSpec) -> Result<TrialWorld<'a>, SimError> {
    let trial = world
        .trials(&spec.floor_plan)
        .nth(spec.placement)
        .ok_or_else(|| SimError::NoPlacement {
            floor_plan: spec.floor_plan.clone(),
            placement: spec.placement,
        })?;
    let scene = world.scene_of(trial)?;
    let waypoints = world.waypoints(&spec.floor_plan)?;
    let truth = scene.waypoints_of(&spec.target);
    if truth.is_empty() {
        return Err(SimError::UnknownTarget {
            floor_plan: spec.floor_plan.clone(),
            target: spec.target.clone(),
            examples: scene
                .targets()
                .map(|e| scene.entities[e].label.clone())
                .take(8)
                .collect(),
        });
    }
    Ok(TrialWorld {
        scene,
        waypoints,
        truth,
    })
}
