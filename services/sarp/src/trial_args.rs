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
    /// Search a site (a file of the user's own building; `sarp site check F` validates it).
    /// The task names it by the hash of its content (`site:<hash>`); every service must hold
    /// the same file (`--site F`). With simulated robots, the site must be one `sarp site
    /// from` made.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["scene", "building"])]
    pub site: Option<PathBuf>,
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
    /// The scene's bus name: the floor plan, the building file's (checked against what
    /// `Building::make` gives), or the site's the world holds (loaded from `--site`).
    pub fn scene(&self, world: &sarp_world::World) -> anyhow::Result<String> {
        Ok(match (&self.building, &self.site) {
            (Some(file), _) => sarp_system::building_scene(world, file)?,
            (None, Some(file)) => match world.site() {
                Some((site, _)) => site.name().to_string(),
                None => anyhow::bail!("--site {}: the site was not loaded", file.display()),
            },
            (None, None) => self.scene.clone(),
        })
    }
}
