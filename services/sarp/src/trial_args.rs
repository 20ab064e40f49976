//! The search trial a command line names (`sarp search`, `sarp task`): where, what, how many
//! robots and the seed that draws the rest, as `sarp_system::plan_task` takes them.

use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct TrialArgs {
    /// The AI2-THOR floor plan the robots stand in. A building's bus name
    /// `building:<rooms>:<seed>` works too.
    #[arg(long, default_value = "FloorPlan1")]
    pub scene: String,
    /// Search a building (a file made by `sarp building make`) instead of one floor plan. The
    /// bus names it by its room count and seed, so it must be exactly what `make` gives for
    /// those: a hand-edited building is refused.
    #[arg(long, value_name = "FILE", conflicts_with = "scene")]
    pub building: Option<PathBuf>,
    /// The object type to find; default: the one `--seed` draws from the placement's objects.
    #[arg(long)]
    pub target: Option<String>,
    /// How many robots (r1..rK) share the search.
    #[arg(long, default_value_t = 2)]
    pub robots: usize,
    /// The seed that draws the placement, the target (unless given) and the starts.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl TrialArgs {
    /// The scene's bus name: the floor plan, or the building file's (checked against what
    /// `Building::make` gives).
    pub fn scene(&self, world: &sarp_world::World) -> anyhow::Result<String> {
        Ok(match &self.building {
            Some(file) => sarp_system::building_scene(world, file)?,
            None => self.scene.clone(),
        })
    }
}
