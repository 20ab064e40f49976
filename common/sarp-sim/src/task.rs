//! The task that `--seed S` draws for K robots: `sarp search`, `sarp task` and
//! `sim-robot --seed S` all use it, so a deployment's search is the embedded one.

use crate::error::SimError;
use crate::trial::{sample_trial, TrialDraw};
use sarp_wire::TaskSpec;
use sarp_world::World;

/// A task ready to assign: the spec, the ALFRED placement its robots must stand in, and where
/// the target truly is (for the report, never for the policy).
#[derive(Debug, Clone)]
pub struct PlannedTask {
    pub spec: TaskSpec,
    pub placement: usize,
    pub truth: Vec<u32>,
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
    let n = world.waypoints(scene)?.len();
    let trial = world
        .trials(scene)
        .nth(spec.placement)
        .ok_or_else(|| SimError::NoPlacement {
            floor_plan: scene.to_string(),
            placement: spec.placement,
        })?;
    let truth: Vec<u32> = world
        .scene_of(trial)?
        .waypoints_of(&spec.target)
        .into_iter()
        .map(|w| w as u32)
        .collect();
    let names: Vec<String> = (1..=robots).map(|i| format!("r{i}")).collect();
    let starts: Vec<u32> = (0..robots)
        .map(|i| ((spec.start + i * n / robots) % n) as u32)
        .collect();
    Ok(PlannedTask {
        spec: TaskSpec {
            task_id: format!("search-{seed}"),
            scene: scene.to_owned(),
            target: spec.target.clone(),
            robots: names,
            start_waypoints: starts,
            seed: spec.seed,
        },
        placement: spec.placement,
        truth,
    })
}
