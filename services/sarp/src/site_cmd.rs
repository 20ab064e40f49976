//! `sarp site check | show | from`: the user's own building as a site file
//! (`sarp_world::site`): validate one, print and draw one, or make one from an AI2-THOR floor
//! plan or a made building (for tests and demos).

use anyhow::{Context, Result};
use sarp_world::search_map::SearchMap;
use sarp_world::{Building, DataDir, Site, World};
use std::path::PathBuf;

/// Arguments of `sarp site`.
#[derive(Debug, clap::Args)]
pub struct SiteArgs {
    #[command(subcommand)]
    pub command: SiteCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum SiteCommand {
    /// Validate a site file: every problem with its line and field; prints the site's bus name.
    Check(CheckArgs),
    /// Print a site's rooms, waypoints and doors; optionally draw it as SVG.
    Show(ShowArgs),
    /// Make a site of an AI2-THOR floor plan or a made building (simulated robots can search
    /// it: it records what it was made from).
    From(FromArgs),
}

#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The site file (JSON).
    pub file: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// The site file (JSON).
    pub file: PathBuf,
    /// Write the plan (waypoints, edges, doors, receptacles) to this SVG file.
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct FromArgs {
    /// An AI2-THOR floor plan (`FloorPlan1`).
    #[arg(
        long,
        required_unless_present = "building",
        conflicts_with = "building"
    )]
    pub scene: Option<String>,
    /// A building file made by `sarp building make`.
    #[arg(long, value_name = "FILE")]
    pub building: Option<PathBuf>,
    /// The site file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

pub fn run(args: &SiteArgs) -> Result<()> {
    match &args.command {
        SiteCommand::Check(a) => {
            let site = Site::load(&a.file)?;
            let map = site.map()?;
            println!(
                "{}: ok, site {} ({} rooms, {} waypoints, {} doors)",
                a.file.display(),
                site.name(),
                site.rooms.len(),
                map.map.len(),
                site.doors.len()
            );
            Ok(())
        }
        SiteCommand::Show(a) => show(a),
        SiteCommand::From(a) => {
            let dir = DataDir::resolve(a.data_dir.clone())?;
            let world = World::load(&dir).context("loading the floor plans")?;
            let site = match (&a.scene, &a.building) {
                (Some(scene), _) => Site::from_scene(&world, scene)?,
                (None, Some(file)) => Site::from_building(&world, &Building::load(file)?)?,
                (None, None) => anyhow::bail!("give --scene FloorPlanN or --building FILE"),
            };
            std::fs::write(&a.out, site.to_json())
                .with_context(|| format!("writing {}", a.out.display()))?;
            println!(
                "wrote {}: site {}, {} rooms, {} waypoints, {} doors",
                a.out.display(),
                site.name(),
                site.rooms.len(),
                site.waypoints.len(),
                site.doors.len()
            );
            Ok(())
        }
    }
}

fn show(a: &ShowArgs) -> Result<()> {
    let site = Site::load(&a.file)?;
    let map = site.map()?;
    println!(
        "site {} {:?} (frame {}): {} rooms, {} waypoints, {} edges, {} doors, {} receptacles",
        site.name(),
        site.title,
        site.frame,
        site.rooms.len(),
        site.waypoints.len(),
        site.edges.len(),
        site.doors.len(),
        site.receptacles.len()
    );
    println!(
        "{:>8}  {:<20} {:<12} {:>9}",
        "location", "room", "type", "waypoint"
    );
    for (l, id) in map.ids.iter().enumerate() {
        let (room, _) = map.map.locations[l];
        let r = &site.rooms[room];
        let (x, y, yaw) = map.goal(l).unwrap_or_default();
        println!(
            "{l:>8}  {:<20} {:<12} {id:>9}  ({x:.2}, {y:.2}) yaw {yaw:.2}",
            r.name, r.room_type
        );
    }
    println!("doors (waypoint - waypoint, metres):");
    for d in &site.doors {
        println!("  {} - {}  {:.2}", d.a, d.b, site.length(d));
    }
    if let Some(path) = &a.svg {
        std::fs::write(path, sarp_world::site::svg(&site, &map))
            .with_context(|| format!("writing {}", path.display()))?;
        println!("plan written to {}", path.display());
    }
    Ok(())
}
