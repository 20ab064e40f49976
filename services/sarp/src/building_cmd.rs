//! `sarp building make` and `sarp building show`: buildings of several iTHOR rooms joined by
//! doors, as small JSON files (`sarp_world::building`).

use anyhow::{Context, Result};
use sarp_world::search_map::SearchMap;
use sarp_world::{Building, DataDir, World};
use std::path::PathBuf;

/// Arguments of `sarp building`.
#[derive(Debug, clap::Args)]
pub struct BuildingArgs {
    #[command(subcommand)]
    pub command: BuildingCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum BuildingCommand {
    /// Make a building of held-out floor plans (one room per type, repeated) and save it.
    Make(MakeArgs),
    /// Print a building's rooms, doors and waypoint counts; optionally draw its plan as SVG.
    Show(ShowArgs),
}

#[derive(Debug, clap::Args)]
pub struct MakeArgs {
    /// How many rooms (4: a house, one of each type; 16 repeats the types).
    #[arg(long, default_value_t = 4)]
    pub rooms: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The building file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// A building file made by `sarp building make`.
    pub file: PathBuf,
    /// Write the plan (rooms, doors, waypoints, edges) to this SVG file.
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

fn world(data_dir: &Option<PathBuf>) -> Result<World> {
    let dir = DataDir::resolve(data_dir.clone())?;
    World::load(&dir).context("loading the floor plans")
}

pub fn run(args: &BuildingArgs) -> Result<()> {
    match &args.command {
        BuildingCommand::Make(a) => {
            let world = world(&a.data_dir)?;
            let b = Building::make(&world, a.rooms, a.seed)?;
            b.save(&a.out)?;
            let map = b.map(&world)?;
            println!(
                "wrote {}: {} rooms, {} doors, {} waypoints",
                a.out.display(),
                b.rooms.len(),
                b.doors.len(),
                map.len()
            );
            Ok(())
        }
        BuildingCommand::Show(a) => {
            let b = Building::load(&a.file)?;
            let world = world(&a.data_dir)?;
            let map = b.map(&world)?;
            println!(
                "building {} (seed {}): {} rooms, {} doors, {} waypoints",
                a.file.display(),
                b.seed,
                b.rooms.len(),
                b.doors.len(),
                map.len()
            );
            println!(
                "{:>4}  {:<14} {:<12} {:>9}  offset (x, z) m",
                "room", "floor plan", "type", "waypoints"
            );
            for (i, r) in b.rooms.iter().enumerate() {
                println!(
                    "{i:>4}  {:<14} {:<12} {:>9}  ({:.2}, {:.2})",
                    r.floor_plan, r.room_type, r.waypoints, r.offset_xz[0], r.offset_xz[1]
                );
            }
            println!("doors (room:waypoint - room:waypoint, metres):");
            for d in &b.doors {
                println!(
                    "  {}:{} - {}:{}  {:.2}",
                    d.a.0, d.a.1, d.b.0, d.b.1, d.distance_m
                );
            }
            if let Some(path) = &a.svg {
                let svg = sarp_world::building::svg(&b, &world, &map)?;
                std::fs::write(path, svg).with_context(|| format!("writing {}", path.display()))?;
                println!("plan written to {}", path.display());
            }
            Ok(())
        }
    }
}
