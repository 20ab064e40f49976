//! `sarp eval table1` and `sarp eval h2`: the paper's Table I and H-2 experiments on the
//! held-out AI2-THOR floor plans; `sarp eval building` and `sarp eval team`: the methods and
//! teams of robots in houses of several rooms. All logic is in `sarp_eval`; this module parses
//! arguments, shows progress and prints.

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use sarp_eval::{run_h2, run_table1, H2Config, Setup, SetupConfig, Table1Config};
use std::path::PathBuf;

/// Arguments of `sarp eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    #[command(subcommand)]
    pub command: EvalCommand,
}

/// Subcommands of `sarp eval`.
#[derive(Debug, clap::Subcommand)]
pub enum EvalCommand {
    /// Table I: cost and success of SARP and the baselines per room type.
    Table1(Table1Args),
    /// H-2: cost, success and solve time against the number of extra objects.
    H2(H2Args),
    /// Buildings: the methods on the same trials in houses of several rooms (one robot).
    Building(BuildingArgs),
    /// Teams: K robots on one task in houses, with and without coordination.
    Team(TeamArgs),
}

/// Which houses: how many rooms, how many houses, trials per house.
#[derive(Debug, Clone, clap::Args)]
pub struct HouseArgs {
    /// Rooms per house (one of each type in turn: kitchen, living room, bedroom, bathroom).
    #[arg(long, default_value_t = 4)]
    pub rooms: usize,
    /// Houses (building seeds SEED, SEED+1, ...), made of held-out floor plans.
    #[arg(long, default_value_t = 20)]
    pub houses: usize,
    /// Trials per house.
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    #[arg(long, default_value_t = 2022)]
    pub seed: u64,
    /// Make the houses of the training floor plans instead (where choices may be tuned).
    #[arg(long)]
    pub training_houses: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
}

impl HouseArgs {
    fn split(&self) -> sarp_world::Split {
        if self.training_houses {
            sarp_world::Split::Train
        } else {
            sarp_world::Split::Eval
        }
    }
}

/// Arguments of `sarp eval building`.
#[derive(Debug, clap::Args)]
pub struct BuildingArgs {
    #[command(flatten)]
    pub houses: HouseArgs,
    /// The methods to run, comma-separated (default: uniform, sarp, sarp_prior, corpp,
    /// room_type, predefined).
    #[arg(long, value_delimiter = ',', value_parser = parse_method)]
    pub methods: Vec<sarp_eval::Method>,
    /// Also run the uniform POMDP with one flat policy over the whole house (small houses).
    #[arg(long)]
    pub flat: bool,
    /// Hide the rooms' types from the methods (an unlabelled site): the room-type prior reads
    /// each room's type off the graph an earlier task left; the other methods never use them.
    #[arg(long)]
    pub hide_room_types: bool,
    /// Directory for building.{txt,json}.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Arguments of `sarp eval team`.
#[derive(Debug, clap::Args)]
pub struct TeamArgs {
    #[command(flatten)]
    pub houses: HouseArgs,
    /// Robot counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub robots: Vec<usize>,
    /// The method every team runs.
    #[arg(long, default_value = "sarp", value_parser = parse_method)]
    pub method: sarp_eval::Method,
    /// Directory for team.{txt,csv,json,svg}.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Arguments of `sarp eval table1`.
#[derive(Debug, clap::Args)]
pub struct Table1Args {
    /// Held-out floor plans per room type (at most 5).
    #[arg(long, default_value_t = 5)]
    pub scenes_per_type: usize,
    /// Trials per floor plan.
    #[arg(long, default_value_t = 100)]
    pub trials_per_scene: usize,
    /// Another trial-placements file (ALFRED's JSON-lines schema).
    #[arg(long)]
    pub placements: Option<PathBuf>,
    #[arg(long, default_value_t = 2022)]
    pub seed: u64,
    /// Directory for table1.{txt,csv,json,svg}, table1_{ci,paired,failures}.csv and
    /// table1_trials.jsonl.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the JSON summary instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// The methods to run, comma-separated (default: all).
    #[arg(long, value_delimiter = ',', value_parser = parse_method)]
    pub methods: Vec<sarp_eval::Method>,
    #[command(flatten)]
    pub model: ModelArgs,
}

fn parse_method(s: &str) -> Result<sarp_eval::Method, String> {
    s.parse()
}

/// The model and context options shared by `sarp eval table1` and `sarp eval h2` (defaults:
/// the paper's network with conditional potentials on Visual Genome counts, the paper's
/// `terminate` and look cost, the YOLO detector; `docs/design.md`).
#[derive(Debug, Clone, clap::Args)]
pub struct ModelArgs {
    /// The legacy set-up (`ModelOptions::legacy`): star network, joint potentials, training
    /// views, `report_j` anywhere, look cost 1, ideal detector (other flags still apply).
    #[arg(long)]
    pub legacy: bool,
    /// The Markov network: paper (Algorithm 1's relations) or star (every label tied to Q).
    #[arg(long, value_name = "paper|star")]
    pub network: Option<String>,
    /// How Algorithm 2's counts become potentials.
    #[arg(long, value_name = "conditional|joint|literal")]
    pub potentials: Option<String>,
    /// How a search ends: the paper's terminate (here) or a report of any waypoint.
    #[arg(long, value_name = "here|anywhere")]
    pub termination: Option<String>,
    /// The cost of looking again where the robot stands (the paper: 10).
    #[arg(long, value_name = "C")]
    pub look_cost: Option<String>,
    /// The simulated detector's rates: yolo (YOLOv5 in AI2-THOR, per class) or ideal.
    #[arg(long, value_name = "yolo|ideal")]
    pub detector: Option<String>,
    /// Relate each false positive to the nearest true detection (a robustness check).
    #[arg(long)]
    pub fp_relations: bool,
    /// Where CALC phi's counts come from: vg (Visual Genome, the paper's) or views.
    #[arg(long, value_name = "vg|views")]
    pub dataset: Option<String>,
    /// Where the context prior's counts come from (default views: chosen on the training
    /// houses, where it ranks the rooms far better than vg; the bias keeps --dataset).
    #[arg(long, value_name = "vg|views")]
    pub prior_dataset: Option<String>,
    /// The context prior's mixing weight with a uniform belief.
    #[arg(long, value_name = "E")]
    pub prior_mix: Option<String>,
    /// With --placements: skip (and count) objects of types no table knows.
    #[arg(long)]
    pub skip_unknown_types: bool,
    /// How the robots of a team share the decision.
    #[arg(long, value_name = "sequential|none")]
    pub coordination: Option<String>,
    /// Whether the robots' first images (where they start) update the belief. Default: skip
    /// in Table I and H-2 (the paper's loop acts before it observes), use in teams and
    /// buildings (as `sarp search` runs them).
    #[arg(long, value_name = "use|skip")]
    pub first_look: Option<String>,
    /// The order of a coordinated team's turns in a round: the most promising robot first
    /// (mass, the default) or robot 0 first (task, the earlier rule).
    #[arg(long, value_name = "mass|task")]
    pub turn_order: Option<String>,
}

impl ModelArgs {
    fn apply(&self, base: SetupConfig) -> Result<SetupConfig> {
        let mut c = if self.legacy {
            SetupConfig {
                data_dir: base.data_dir.clone(),
                placements: base.placements.clone(),
                ..SetupConfig::legacy()
            }
        } else {
            base
        };
        let named = [
            ("network", self.network.as_deref()),
            ("potentials", self.potentials.as_deref()),
            ("termination", self.termination.as_deref()),
            ("look-cost", self.look_cost.as_deref()),
            ("detector", self.detector.as_deref()),
            ("dataset", self.dataset.as_deref()),
            ("prior-dataset", self.prior_dataset.as_deref()),
            ("prior-mix", self.prior_mix.as_deref()),
            ("coordination", self.coordination.as_deref()),
            ("first-look", self.first_look.as_deref()),
            ("turn-order", self.turn_order.as_deref()),
            ("fp-relations", self.fp_relations.then_some("true")),
            (
                "skip-unknown-types",
                self.skip_unknown_types.then_some("true"),
            ),
        ];
        for (name, value) in named {
            if let Some(v) = value {
                c.set(name, v)?;
            }
        }
        Ok(c)
    }
}

/// Arguments of `sarp eval h2`.
#[derive(Debug, clap::Args)]
pub struct H2Args {
    /// Largest number k of extra (non-target) objects.
    #[arg(long, default_value_t = 3)]
    pub max_extra_objects: usize,
    /// Trials per k.
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    #[arg(long, default_value_t = 2022)]
    pub seed: u64,
    /// Directory for h2.{txt,csv,json,svg}.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Data directory (else SARP_DATA_DIR, else ../shared/data).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArgs,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    match &args.command {
        EvalCommand::Table1(a) => table1(a),
        EvalCommand::H2(a) => h2(a),
        EvalCommand::Building(a) => building(a),
        EvalCommand::Team(a) => team(a),
    }
}

fn bar() -> ProgressBar {
    let pb = ProgressBar::new(0);
    pb.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb
}

fn load(
    data_dir: &Option<PathBuf>,
    placements: Option<PathBuf>,
    model: &ModelArgs,
) -> Result<Setup> {
    // A bad option is named before anything is loaded.
    let config = model.apply(SetupConfig {
        data_dir: data_dir.clone(),
        placements,
        ..SetupConfig::default()
    })?;
    eprintln!("loading the world and measuring the detector on the training floor plans...");
    let setup = Setup::load(config).context("loading the evaluation setup")?;
    let skipped: usize = setup.skipped_types.values().sum();
    if skipped > 0 {
        eprintln!(
            "skipped {skipped} placed objects of types no table knows: {:?}",
            setup.skipped_types
        );
    }
    Ok(setup)
}

fn table1(a: &Table1Args) -> Result<()> {
    let setup = load(&a.data_dir, a.placements.clone(), &a.model)?;
    let t0 = std::time::Instant::now();
    let config = Table1Config {
        scenes_per_type: a.scenes_per_type,
        trials_per_scene: a.trials_per_scene,
        seed: a.seed,
        threads: a.threads,
        methods: if a.methods.is_empty() {
            Table1Config::default().methods
        } else {
            a.methods.clone()
        },
        ..Table1Config::default()
    };
    let pb = bar();
    let result = run_table1(&setup, &config, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .context("running Table I")?;
    pb.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result.to_json())?);
    } else {
        print!("{}", result.to_text());
        println!(
            "{} floor plans x {} trials, seed {}: {:.1} s; {} offline solves ({:.1} s summed over threads)",
            result.floor_plans.len(),
            result.trials_per_scene,
            result.seed,
            t0.elapsed().as_secs_f64(),
            result.solves,
            result.solve_seconds
        );
    }
    if let Some(out) = &a.out {
        result
            .write_all(out)
            .with_context(|| format!("writing results to {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn h2(a: &H2Args) -> Result<()> {
    let setup = load(&a.data_dir, None, &a.model)?;
    let config = H2Config {
        max_extra_objects: a.max_extra_objects,
        trials: a.trials,
        seed: a.seed,
        ..H2Config::default()
    };
    let pb = bar();
    let result = run_h2(&setup, &config, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })
    .context("running H-2")?;
    pb.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print!("{}", result.to_text());
    }
    if let Some(out) = &a.out {
        result
            .write_all(out)
            .with_context(|| format!("writing results to {}", out.display()))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn write_file(dir: &std::path::Path, name: &str, text: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let p = dir.join(name);
    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
}

fn building(a: &BuildingArgs) -> Result<()> {
    use sarp_eval::building::{building_text, run_building, BuildingConfig};
    let setup = load(&a.houses.data_dir, None, &a.model)?;
    let mut config = BuildingConfig {
        rooms: a.houses.rooms,
        houses: a.houses.houses,
        trials: a.houses.trials,
        seed: a.houses.seed,
        flat: a.flat,
        split: a.houses.split(),
        hide_room_types: a.hide_room_types,
        ..BuildingConfig::default()
    };
    if !a.methods.is_empty() {
        config.methods = a.methods.clone();
    }
    eprintln!(
        "{} houses of {} rooms x {} trials...",
        config.houses, config.rooms, config.trials
    );
    let result = run_building(&setup, &config).context("running the building experiment")?;
    let text = building_text(&result);
    let json = serde_json::to_string_pretty(&result)?;
    if a.houses.json {
        println!("{json}");
    } else {
        print!("{text}");
    }
    if let Some(out) = &a.out {
        write_file(out, "building.txt", &text)?;
        write_file(out, "building.json", &(json + "\n"))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

fn team(a: &TeamArgs) -> Result<()> {
    use sarp_eval::building::{run_team, team_csv, team_text, TeamConfig};
    if a.robots.is_empty() || a.robots.contains(&0) {
        anyhow::bail!("--robots: give one or more robot counts of at least 1 (e.g. 1,2,4,8)");
    }
    let setup = load(&a.houses.data_dir, None, &a.model)?;
    let mut robots = a.robots.clone();
    if !robots.contains(&1) {
        // Every ratio is against one robot on the same trials.
        robots.insert(0, 1);
    }
    let config = TeamConfig {
        rooms: a.houses.rooms,
        houses: a.houses.houses,
        trials: a.houses.trials,
        seed: a.houses.seed,
        robots,
        method: a.method,
        split: a.houses.split(),
    };
    eprintln!(
        "{} houses of {} rooms x {} trials, robots {:?}...",
        config.houses, config.rooms, config.trials, config.robots
    );
    let result = run_team(&setup, &config).context("running the team experiment")?;
    let text = team_text(&result);
    let json = serde_json::to_string_pretty(&result)?;
    if a.houses.json {
        println!("{json}");
    } else {
        print!("{text}");
    }
    if let Some(out) = &a.out {
        write_file(out, "team.txt", &text)?;
        write_file(out, "team.csv", &team_csv(&result))?;
        write_file(out, "team.json", &(json + "\n"))?;
        sarp_eval::plot::team_svg(&result, &out.join("team.svg"))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}
