//! What a process learns from the training floor plans' simulated views: the detector's
//! per-class rates (the POMDP's observation model) and the scene-graph dataset `D` (the
//! context's potentials). Each service builds only what it needs: the policy the rates,
//! inference `D`.

use sarp_context::SceneGraphDataset;
use sarp_world::split::{floor_plans_of, Split};
use sarp_world::{ClassRates, DatasetConfig, World};
use std::collections::BTreeMap;

/// Training floor plans' trials used for the rates and for `D` by default.
pub const TRAINING_TRIALS_PER_SCENE: usize = 20;

/// The training images every process uses unless told otherwise: the first
/// [`TRAINING_TRIALS_PER_SCENE`] trials of each training floor plan, seed 1, the detector with
/// the per-class rates measured for YOLOv5 in AI2-THOR (`docs/design.md` §4). The evaluation, the policy, inference and the simulated robots must agree on it.
pub fn default_training() -> DatasetConfig {
    DatasetConfig {
        trials_per_scene: Some(TRAINING_TRIALS_PER_SCENE),
        seed: 1,
        model: sarp_world::DetectorModel::with_regime(sarp_world::DetectorRegime::Yolo),
    }
}

/// The detector rates measured on the training floor plans.
pub fn training_rates(
    world: &World,
    training: &DatasetConfig,
) -> Result<BTreeMap<String, ClassRates>, crate::SimError> {
    let train = floor_plans_of(world.layouts(), Split::Train);
    Ok(sarp_world::measure_rates(
        world,
        &train,
        &training.model,
        training.trials_per_scene,
        training.seed,
    )?)
}

/// `D` from the training floor plans' local views.
pub fn training_dataset(
    world: &World,
    training: &DatasetConfig,
) -> Result<SceneGraphDataset, crate::SimError> {
    let images = sarp_world::build_dataset(world, training)?;
    let mut dataset = SceneGraphDataset::new();
    for im in &images {
        dataset.push_image(&im.labels, &im.triplets)?;
    }
    Ok(dataset)
}
