//! The whole fleet under a deterministic network simulator.
//!
//! Every core of a deployment (the policy, inference, graph fusion, the perception relay, K
//! simulated robots) and an operator that assigns the task run in one thread on a virtual
//! clock, exchanging the bus's messages over a simulated network whose faults one seed draws
//! ([`FaultKinds`], [`faults::FaultPlan`]): per-link delays that reorder messages across keys,
//! duplicates, robots cut off for a while (what is sent meanwhile is lost, their liveliness
//! token goes), robots that die, the policy killed at any point and restarted with only its
//! task journals, graph fusion killed and restarted from its state directory, a process's
//! clock that jumps forward (and every restarted process's clock starting again at zero). The
//! invariants ([`check::invariant`]) are checked as the run goes; a failure names the seed, the
//! step and the invariant, and `trace` replays the run's every delivery and fault in order.
//!
//! No I/O but one: a run that restarts graph fusion gives it a state directory in a temporary
//! directory, so that its restart is the real store's recovery.
//!
//! The cores are the services' own (`policy::core`, `inference::core`, `graph_fusion::core`,
//! `perception_relay::core`, `sim_robot::core`): the simulator replaces only the bus and the
//! clock, so what it finds is in the services' code. With no faults, a run decides what the
//! library's run of the same trial decides (`tests/simnet.rs` checks it against `sarp_eval`).

pub mod check;
pub mod faults;
mod sim;

pub use faults::{FaultKinds, FaultPlan, UnknownFault};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sarp_sim::PlannedTask;
use sarp_system::SystemSetup;
use sarp_wire::{Action, TaskOutcome, TaskSpec};
use sarp_world::{Scene, SearchMap, TaskScene};
use std::collections::BTreeMap;
use std::time::Duration;

/// One run's set-up.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// A floor plan (`FloorPlan1`) or a building's bus name (`building:<rooms>:<seed>`).
    pub scene: String,
    pub robots: usize,
    /// The trial (target, placement, starts: `sarp_system::plan_task`) and the faults.
    pub seed: u64,
    pub faults: FaultKinds,
    /// The policy's settings: its defaults, what the service runs, with a state directory (the
    /// simulator keeps its journals in memory), as a deployment that restarts the policy runs
    /// it.
    pub policy: policy::PolicySettings,
    /// Keep every delivery and fault of the run in [`SimReport::trace`].
    pub trace: bool,
    /// The virtual time after which a task still running has failed to end.
    pub horizon: Duration,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            scene: "FloorPlan1".into(),
            robots: 2,
            seed: 1,
            faults: FaultKinds::default(),
            policy: policy::PolicySettings {
                state_dir: Some("simnet/policy".into()),
                ..Default::default()
            },
            trace: false,
            horizon: Duration::from_secs(3_600),
        }
    }
}

/// The floor plans a seed's run is drawn in when no scene is given: one of each room type.
pub const PLANS: [&str; 4] = ["FloorPlan1", "FloorPlan201", "FloorPlan301", "FloorPlan401"];

impl SimConfig {
    /// Seed `seed`'s run as the tests and `sarp simnet` draw it when no scene or robot count
    /// is given: the floor plans of [`PLANS`] in turn, one to three robots.
    pub fn of_seed(seed: u64, faults: FaultKinds) -> Self {
        Self {
            scene: PLANS[(seed % 4) as usize].into(),
            robots: 1 + (seed / 4 % 3) as usize,
            seed,
            faults,
            ..Default::default()
        }
    }
}

/// A broken invariant.
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    pub seed: u64,
    /// The number of the event whose handling broke it.
    pub step: u64,
    /// The virtual time.
    pub at: Duration,
    pub invariant: &'static str,
    pub detail: String,
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "seed {} step {} ({:.3} s): {}: {}",
            self.seed,
            self.step,
            self.at.as_secs_f64(),
            self.invariant,
            self.detail
        )
    }
}

/// A robot's decided action of one round.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub action: Action,
    pub biased: bool,
}

/// What one run did.
#[derive(Debug, Clone)]
pub struct SimReport {
    pub seed: u64,
    pub spec: TaskSpec,
    pub outcome: Option<TaskOutcome>,
    /// Every decided action by (step, robot index), as the operator heard the commands.
    pub steps_decided: BTreeMap<(u32, usize), Step>,
    /// Where each robot's observation of each step was taken (step, robot index).
    pub observed: BTreeMap<(u32, usize), u32>,
    /// Faults injected, by kind.
    pub faults: BTreeMap<&'static str, u64>,
    /// The faults the seed drew.
    pub plan: FaultPlan,
    pub failures: Vec<Failure>,
    /// What a core could not do (a store that failed): errors of the run, not invariants.
    pub errors: Vec<String>,
    /// Every delivery and fault in order, when asked for.
    pub trace: Vec<String>,
    pub deliveries: u64,
    /// Events handled.
    pub steps: u64,
    /// The virtual time at the end.
    pub end_time: Duration,
    /// When the operator heard the task's end.
    pub ended_at: Option<Duration>,
    /// The task's round limit.
    pub step_limit: u32,
    /// Object instances in graph fusion's global graph at the end (none while fusion is down).
    pub instances: Option<usize>,
    /// The images graph fusion fused, in its order: (robot, image sequence number).
    pub fused: Vec<(String, u64)>,
    /// Graph fusion against the seed's run without faults, when it was run again.
    pub against_clean: Option<AgainstClean>,
}

/// A run's graph fusion against the same seed's without faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgainstClean {
    /// Another sequence of images fused (the same ones in another order, or one twice).
    pub fused_reordered: bool,
    /// An image fused twice (the network delivered its raw image twice).
    pub fused_twice: bool,
    /// Another count of instances at the end.
    pub instances_differ: bool,
}

impl SimReport {
    /// The images graph fusion fused, each once, sorted.
    pub fn fused_distinct(&self) -> Vec<(String, u64)> {
        let mut f = self.fused.clone();
        f.sort();
        f.dedup();
        f
    }

    /// The run's decisions in `tests/support`'s trajectory form: (robot index, `go_j` or
    /// `report_j`, the waypoint it was decided at), by step then robot.
    pub fn trajectory(&self) -> Vec<(usize, String, u32)> {
        self.steps_decided
            .iter()
            .map(|(&(step, robot), s)| {
                let from = if step == 0 {
                    0
                } else {
                    self.observed
                        .get(&(step - 1, robot))
                        .copied()
                        .unwrap_or(u32::MAX)
                };
                let verb = match s.action {
                    Action::Go(j) => format!("go_{j}"),
                    Action::Report(j) => format!("report_{j}"),
                };
                (robot, verb, from)
            })
            .collect()
    }
}

/// Why a run could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Policy(#[from] policy::PolicyError),
    #[error(transparent)]
    Fusion(#[from] sarp_fusion::FusionError),
    #[error(transparent)]
    FusionService(#[from] graph_fusion::FusionServiceError),
    #[error("inference settings: {0}")]
    Settings(String),
    #[error(transparent)]
    World(#[from] sarp_world::WorldError),
    #[error(transparent)]
    Sim(#[from] sarp_sim::SimError),
    #[error("the trial: {0}")]
    Trial(String),
}

/// Runs one seed.
///
/// When its faults lose nothing for good ([`FaultKinds::lose_nothing`]: delays, duplicates,
/// the policy's restarts), the seed is run again without faults too: a decision that
/// differs is a failure of [`check::invariant::SAME_DECISIONS`], an end later than the faults
/// explain of [`check::invariant::NO_STALL`], and a global graph with another count of
/// instances of [`check::invariant::SAME_INSTANCES`].
pub fn run(setup: &SystemSetup, cfg: &SimConfig) -> Result<SimReport, SimError> {
    let mut report = run_once(setup, cfg)?;
    if cfg.faults.any() && cfg.faults.lose_nothing() {
        let clean = SimConfig {
            faults: FaultKinds::default(),
            trace: false,
            ..cfg.clone()
        };
        let clean = run_once(setup, &clean)?;
        report
            .failures
            .extend(check::same_decisions(&report, &clean));
        report
            .failures
            .extend(check::same_instances(&report, &clean));
        report.against_clean = Some(AgainstClean {
            fused_reordered: report.fused != clean.fused,
            fused_twice: report.fused_distinct().len() < report.fused.len(),
            instances_differ: report.instances != clean.instances,
        });
    }
    Ok(report)
}

/// One run of the seed, with its faults.
fn run_once(setup: &SystemSetup, cfg: &SimConfig) -> Result<SimReport, SimError> {
    let planned = sarp_system::plan_task(setup, &cfg.scene, None, cfg.robots, cfg.seed)
        .map_err(|e| SimError::Trial(format!("{e:#}")))?;
    let world = &setup.world;
    // A generated site's robots move in what it was made from (the same locations).
    let scene = TaskScene::resolve(world, &cfg.scene)?.simulated(world)?;
    let scenes = sarp_sim::scenes_seen(world, &scene, &planned.placements)?;
    match &scene {
        TaskScene::Building { map, .. } => run_on(setup, cfg, &planned, &scenes, map),
        TaskScene::FloorPlan { waypoints, .. } => run_on(setup, cfg, &planned, &scenes, *waypoints),
        TaskScene::Site { name, .. } => Err(SimError::Trial(format!(
            "site {name}: simulated robots need a site made from a floor plan or building"
        ))),
    }
}

fn run_on<M: SearchMap>(
    setup: &SystemSetup,
    cfg: &SimConfig,
    planned: &PlannedTask,
    scenes: &[Scene],
    map: &M,
) -> Result<SimReport, SimError> {
    let sim_world = sim_robot::SimWorld {
        world: setup.world.clone(),
        detector: setup.detector.clone(),
        model: setup.model,
    };
    let robots = sim::robot_cores(&sim_world, setup, planned, scenes, map);
    // The fault plan and the link draws come from their own stream of the seed, apart from
    // the trial's.
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x005e_ed0f_fa17);
    let plan = FaultPlan::draw(cfg.faults, cfg.robots, &mut rng);
    let step_limit = cfg
        .policy
        .max_rounds
        .unwrap_or(sarp_agent::step_limit(map.len()) as u32);
    let sim = sim::Sim::new(cfg, setup, planned, robots, rng, plan.clone(), step_limit)?;
    let mut report = sim.run();
    report.plan = plan;
    Ok(report)
}

/// Many seeds' summary.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub seeds: u64,
    pub tasks_ended: u64,
    pub found: u64,
    pub faults: BTreeMap<&'static str, u64>,
    pub failures: Vec<Failure>,
    pub errors: Vec<String>,
    /// Seeds run again without faults whose fusion took another sequence of the same images,
    /// of those, how many ended with another count of instances (legitimately: the doc of
    /// `check::invariant::SAME_INSTANCES`), and how many fused an image twice.
    pub fused_reordered: u64,
    pub reordered_instances_differ: u64,
    pub fused_twice: u64,
}

impl Summary {
    pub fn add(&mut self, r: &SimReport) {
        self.seeds += 1;
        self.tasks_ended += u64::from(r.outcome.is_some());
        self.found += u64::from(
            r.outcome
                .as_ref()
                .is_some_and(|o| o.reported_location.is_some()),
        );
        for (k, n) in &r.faults {
            *self.faults.entry(k).or_default() += n;
        }
        self.failures.extend(r.failures.iter().cloned());
        self.errors.extend(r.errors.iter().cloned());
        if let Some(a) = r.against_clean {
            self.fused_reordered += u64::from(a.fused_reordered);
            self.reordered_instances_differ += u64::from(a.fused_reordered && a.instances_differ);
            self.fused_twice += u64::from(a.fused_twice);
        }
    }
}
