//! Searches in buildings (`docs/design.md` §8): houses of several iTHOR rooms joined by doors,
//! every method on the same trials, the hierarchical plan against the flat one, and teams.
//!
//! # A building trial
//!
//! [`sarp_sim::sample_building_trial`]: one placement per room, a target among the objects
//! the rooms' waypoints see, a start location; the simulated robots look at the scene of the
//! room they stand in, and their images carry poses in the building's frame, so the global
//! graph, `lambda` and the context prior work on the building as on a room.
//!
//! # The priors across rooms
//!
//! * SARP + context prior: the graph an earlier task left (one robot looked once at every
//!   location, in another placement of every room: objects move between tasks, furniture
//!   stays), `lambda0` from it and the `prior_mix` floor, as in a room.
//! * Room type: how often the target's type is placed in each room type over the training
//!   floor plans' placements, spread evenly over each room's waypoints, with the same
//!   `prior_mix` floor ([`RoomTypeTable`]).
//! * CORPP: its receptacle rules applied to every room's receptacles at once.

use crate::error::EvalError;
use crate::setup::Setup;
use crate::stats::{
    failures, paired_clustered, summarise, vs_oracle, Failures, Interval, Paired, Summary, VsOracle,
};
use crate::trial::{run_episode, survey_tour, Episode, Method, TrialOutcome, STREAM_SURVEY};
use rayon::prelude::*;
use sarp_agent::{
    context_prior_belief, predefined_route, AgentInputs, AgentSpec, Coordination, Plan,
};
use sarp_agent::{HierarchicalPlan, Solved};
use sarp_context::{graph_prior, GraphQuery};
use sarp_fusion::GlobalGraph;
use sarp_sim::{
    building_world, mix_seed, sample_building_trial, BuildingTrialSpec, BuildingWorld, Motion,
    SimRobot, TrialDraw,
};
use sarp_world::split::{floor_plans_of, Split};
use sarp_world::{
    Building, BuildingMap, RoomType, RoomTypeReader, SearchMap, WaypointMap, World, VISIBILITY_M,
};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

/// A building ready to search: its file, its map, and its rooms' waypoints.
#[derive(Debug, Clone)]
pub struct House {
    pub building: Building,
    pub map: Arc<BuildingMap>,
    /// (floor plan, waypoints) per room, in building order.
    pub rooms: Vec<(String, WaypointMap)>,
}

impl House {
    /// A building of `rooms` rooms from `split`'s floor plans, drawn from `seed`.
    pub fn make(world: &World, rooms: usize, seed: u64, split: Split) -> Result<Self, EvalError> {
        Self::new(world, Building::make_from(world, rooms, seed, split)?)
    }

    /// A building loaded from its file (or made elsewhere).
    pub fn new(world: &World, building: Building) -> Result<Self, EvalError> {
        let map = building.map(world)?;
        let rooms = building.room_waypoints(world)?;
        Ok(Self {
            building,
            map: Arc::new(map),
            rooms,
        })
    }

    /// The name the flat policy of this building is cached under.
    pub fn name(&self) -> String {
        let plans: Vec<&str> = self.rooms.iter().map(|r| r.0.as_str()).collect();
        format!("building-{}:{}", self.building.seed, plans.join("+"))
    }

    /// Search locations.
    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// The room of each location.
    pub fn room_of(&self, l: usize) -> usize {
        self.map.locations.get(l).map_or(0, |&(r, _)| r)
    }

    /// Each room's type as its floor plan gives it.
    pub fn room_types(&self, world: &World) -> Vec<Option<RoomType>> {
        self.rooms
            .iter()
            .map(|(plan, _)| world.floor_plan(plan).ok().map(|p| p.room_type))
            .collect()
    }

    /// Each room's type read off the labels `graph` holds in it (an instance is in the room of
    /// its nearest location): what a fleet knows of a building whose rooms are not labelled.
    pub fn read_room_types(
        &self,
        reader: &RoomTypeReader,
        graph: &GlobalGraph,
    ) -> Vec<Option<RoomType>> {
        self.read_room_types_of(reader, graph.instances())
    }

    /// [`House::read_room_types`] on any instances (a part of a graph, say).
    pub fn read_room_types_of(
        &self,
        reader: &RoomTypeReader,
        instances: impl IntoIterator<Item = sarp_wire::Instance>,
    ) -> Vec<Option<RoomType>> {
        let positions = self.map.positions();
        let mut labels: Vec<Vec<String>> = vec![Vec::new(); self.rooms.len()];
        for i in instances {
            let nearest = (0..positions.len()).min_by(|&a, &b| {
                let d = |l: usize| (positions[l] - i.position).norm();
                d(a).total_cmp(&d(b))
            });
            if let Some(l) = nearest {
                labels[self.room_of(l)].push(i.label);
            }
        }
        labels
            .iter()
            .map(|ls| reader.read(ls.iter().map(String::as_str)))
            .collect()
    }
}

/// How a building search plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Planning {
    /// A room-level choice, then the room's own POMDP (the default on buildings).
    Hierarchical,
    /// One POMDP over every location of the building (feasible on small houses only).
    Flat,
}

impl Planning {
    pub fn as_str(self) -> &'static str {
        match self {
            Planning::Hierarchical => "hierarchical",
            Planning::Flat => "flat",
        }
    }
}

impl std::str::FromStr for Planning {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "hierarchical" => Ok(Planning::Hierarchical),
            "flat" => Ok(Planning::Flat),
            _ => Err(format!(
                "unknown planning {s:?}; expected hierarchical or flat"
            )),
        }
    }
}

/// The plan of a house for a target class: hierarchical, or flat (solved for `start`).
pub fn house_plan(
    setup: &Setup,
    house: &House,
    target: &str,
    planning: Planning,
    start: usize,
) -> Result<Arc<dyn Plan>, EvalError> {
    let q = setup.quantised_rates(target);
    Ok(match planning {
        Planning::Hierarchical => Arc::new(HierarchicalPlan::new(
            house.map.clone(),
            house.rooms.clone(),
            setup.planner.clone(),
            q,
        )?),
        Planning::Flat => {
            let solved: Arc<Solved> = setup.planner.policy(&house.name(), &*house.map, q, start)?;
            solved
        }
    })
}

/// How often each object type is placed in each room type, over the training floor plans'
/// placements: the room-type prior's table.
#[derive(Debug, Clone, Default)]
pub struct RoomTypeTable {
    /// type -> per room type (in `RoomType::ALL` order): placements holding it / placements.
    freq: BTreeMap<String, [f64; 4]>,
    /// With the rooms' types hidden, how they are read off the graph an earlier task left.
    reader: Option<RoomTypeReader>,
}

impl RoomTypeTable {
    /// Counts on the training floor plans (never the held-out ones the houses are made of).
    pub fn from_training(world: &World) -> Self {
        let mut placements = [0usize; 4];
        let mut holding: BTreeMap<String, [usize; 4]> = BTreeMap::new();
        for plan in floor_plans_of(world.layouts(), Split::Train) {
            let Some(t) = RoomType::ALL.iter().position(|&rt| rt == plan.room_type) else {
                continue;
            };
            for trial in world.trials(&plan.name) {
                placements[t] += 1;
                let mut types: Vec<&str> = trial
                    .objects
                    .iter()
                    .map(|o| o.object_type.as_str())
                    .collect();
                types.sort_unstable();
                types.dedup();
                for ty in types {
                    holding.entry(ty.to_string()).or_default()[t] += 1;
                }
            }
        }
        let freq = holding
            .into_iter()
            .map(|(ty, c)| {
                let mut f = [0.0; 4];
                for k in 0..4 {
                    if placements[k] > 0 {
                        f[k] = c[k] as f64 / placements[k] as f64;
                    }
                }
                (ty, f)
            })
            .collect();
        Self { freq, reader: None }
    }

    /// The same table for houses whose room types are hidden: the prior reads each room's type
    /// off the labels of the graph an earlier task left (`reader`, learnt on the training
    /// floor plans).
    pub fn reading_types(mut self, reader: RoomTypeReader) -> Self {
        self.reader = Some(reader);
        self
    }

    /// How the rooms' types are read when they are hidden.
    pub fn reader(&self) -> Option<&RoomTypeReader> {
        self.reader.as_ref()
    }

    /// How often `object` is placed in a room of type `room_type` (0 if never seen).
    pub fn frequency(&self, object: &str, room_type: RoomType) -> f64 {
        let k = RoomType::ALL
            .iter()
            .position(|&rt| rt == room_type)
            .unwrap_or(0);
        self.freq.get(object).map_or(0.0, |f| f[k])
    }

    /// The prior over a house's locations, its rooms' types being `types`: each room's
    /// frequency spread over its waypoints (a room of unknown type has none), normalised, then
    /// mixed with the uniform belief by `mix` (as the context prior is).
    pub fn prior(
        &self,
        house: &House,
        types: &[Option<RoomType>],
        object: &str,
        mix: f64,
    ) -> Vec<f64> {
        let n = house.len();
        let mut w = vec![0.0; n];
        for (l, x) in w.iter_mut().enumerate() {
            let r = house.room_of(l);
            let f = types
                .get(r)
                .copied()
                .flatten()
                .map_or(0.0, |t| self.frequency(object, t));
            *x = f / house.rooms[r].1.len().max(1) as f64;
        }
        context_prior_belief(&w, mix)
    }
}

/// The graph an earlier task left in the house: one robot looked once at every location along
/// the predefined tour, with every room in another placement than the trial's. Not charged.
pub fn survey_house(
    setup: &Setup,
    house: &House,
    spec: &BuildingTrialSpec,
    motion: Motion,
) -> Result<GlobalGraph, EvalError> {
    let world = &setup.world;
    let others: Vec<usize> = house
        .building
        .rooms
        .iter()
        .zip(&spec.placements)
        .map(|(r, &p)| {
            let count = world.trials(&r.floor_plan).count();
            if count > 1 {
                (p + 1) % count
            } else {
                p
            }
        })
        .collect();
    let earlier = building_world(world, &house.building, &house.map, &others, &spec.target)?;
    let scenes: Vec<&sarp_world::Scene> = earlier.scenes.iter().collect();
    let mut motion = motion;
    motion.p_move = 1.0;
    let mut robot = SimRobot::in_rooms(
        &setup.detector,
        scenes,
        &*house.map,
        "survey",
        &spec.target,
        0,
        mix_seed(spec.seed, &[STREAM_SURVEY]),
        motion,
    )?;
    survey_tour(&mut robot, &*house.map)
}

/// The agent of `method` on a house trial.
pub fn building_agent_spec(
    setup: &Setup,
    house: &House,
    table: &RoomTypeTable,
    spec: &BuildingTrialSpec,
    method: Method,
    starts: &[usize],
    motion: Motion,
) -> Result<(AgentSpec, Option<GlobalGraph>), EvalError> {
    let n = house.len();
    let mix = setup.config.prior_mix;
    let (inputs, warm) = match method {
        Method::Sarp | Method::SarpCarryBias | Method::Uniform => (AgentInputs::default(), None),
        Method::Predefined => (
            AgentInputs::with_routes(
                starts
                    .iter()
                    .map(|&s| predefined_route(&*house.map, s))
                    .collect(),
            ),
            None,
        ),
        Method::Corpp => {
            let mut receptacles = Vec::new();
            for (r, (plan, waypoints)) in house.rooms.iter().enumerate() {
                for rec in &setup.world.floor_plan(plan)?.receptacles {
                    let l = waypoints
                        .assign(&rec.position)
                        .and_then(|w| house.map.location(r, w));
                    receptacles.push((rec.object_type.as_str(), l));
                }
            }
            let prior = setup.rules.prior_at(&spec.target, &receptacles, n);
            (AgentInputs::with_prior(prior), None)
        }
        Method::RoomType => {
            let types = match table.reader() {
                None => house.room_types(&setup.world),
                Some(reader) => {
                    house.read_room_types(reader, &survey_house(setup, house, spec, motion)?)
                }
            };
            let prior = table.prior(house, &types, &spec.target, mix);
            (AgentInputs::with_prior(prior), None)
        }
        Method::SarpPrior => {
            let graph = survey_house(setup, house, spec, motion)?;
            let positions = house.map.positions();
            let query = GraphQuery {
                target: &spec.target,
                positions: &positions,
                radius_m: VISIBILITY_M,
            };
            let lambda0 = graph_prior(&*setup.prior_data, &graph, &query);
            let prior = context_prior_belief(&lambda0, mix);
            (AgentInputs::with_prior(prior), Some(graph))
        }
    };
    Ok((AgentSpec::of(method, inputs)?, warm))
}

/// The prior an agent starts from, if it has one.
fn prior_of(agent: &AgentSpec) -> Option<&[f64]> {
    match agent {
        AgentSpec::SarpWithPrior { prior }
        | AgentSpec::Corpp { prior }
        | AgentSpec::RoomType { prior } => Some(prior),
        _ => None,
    }
}

/// One method on one house trial, with one robot per start.
#[allow(clippy::too_many_arguments)]
pub fn run_building_trial(
    setup: &Setup,
    house: &House,
    table: &RoomTypeTable,
    spec: &BuildingTrialSpec,
    method: Method,
    starts: &[usize],
    coordination: Coordination,
    planning: Planning,
) -> Result<BuildingOutcome, EvalError> {
    let first = *starts.first().ok_or(EvalError::NoRobots)?;
    let bw: BuildingWorld = building_world(
        &setup.world,
        &house.building,
        &house.map,
        &spec.placements,
        &spec.target,
    )?;
    let plan = house_plan(setup, house, &spec.target, planning, first)?;
    let motion = Motion::of(plan.params());
    let (agent, graph) = building_agent_spec(setup, house, table, spec, method, starts, motion)?;
    // Whether the prior puts its most mass on a room that holds the target.
    let prior_room_hit = prior_of(&agent).map(|p| {
        let mut mass = vec![0.0; house.rooms.len()];
        for (l, &x) in p.iter().enumerate() {
            mass[house.room_of(l)] += x;
        }
        let top = sarp_agent::belief::argmax(&mass);
        bw.truth.iter().any(|&l| house.room_of(l) == top)
    });
    let ep = Episode {
        setup,
        scenes: bw.scenes.iter().collect(),
        truth: &bw.truth,
        target: &spec.target,
        starts: starts.to_vec(),
        seed: spec.seed,
        plan,
        graph,
        coordination,
        first_look: setup.config.first_look.unwrap_or_default(),
        turn_order: setup.config.turn_order,
    };
    let outcome = run_episode(&ep, &*house.map, agent, None)?;
    Ok(BuildingOutcome {
        outcome,
        prior_room_hit,
    })
}

/// A house trial's outcome and how its prior (if any) ranked the rooms.
#[derive(Debug, Clone, Serialize)]
pub struct BuildingOutcome {
    pub outcome: TrialOutcome,
    /// The prior's heaviest room holds the target.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prior_room_hit: Option<bool>,
}

/// `sarp eval building`: methods on the same house trials.
#[derive(Debug, Clone)]
pub struct BuildingConfig {
    pub rooms: usize,
    /// Houses (building seeds `seed`, `seed + 1`, ...).
    pub houses: usize,
    pub trials: usize,
    pub seed: u64,
    pub methods: Vec<Method>,
    /// Also run the uniform POMDP with the flat plan (small houses only).
    pub flat: bool,
    pub split: Split,
    /// Hide the rooms' types from the methods: the room-type prior reads them off the graph
    /// an earlier task left (the one SARP + context prior starts from); no other method uses
    /// them.
    pub hide_room_types: bool,
}

impl Default for BuildingConfig {
    fn default() -> Self {
        Self {
            rooms: 4,
            houses: 20,
            trials: 10,
            seed: 2022,
            methods: vec![
                Method::Uniform,
                Method::Sarp,
                Method::SarpPrior,
                Method::Corpp,
                Method::RoomType,
                Method::Predefined,
            ],
            flat: false,
            split: Split::Eval,
            hide_room_types: false,
        }
    }
}

/// One row of the building table: a method (and its planning).
#[derive(Debug, Clone, Serialize)]
pub struct BuildingRow {
    pub method: Method,
    pub planning: Planning,
    pub summary: Summary,
    /// Mean rounds to the report.
    pub rounds_mean: f64,
    /// Paired against the hierarchical uniform POMDP on the same trials, the intervals
    /// clustered by house ([`crate::stats::paired_clustered`]: a house's trials share its
    /// rooms, doors and placements).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vs_uniform: Option<Paired>,
    /// Share of trials whose prior ranks a room holding the target first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prior_room_top: Option<f64>,
    /// Why trials failed.
    pub failures: Failures,
    /// What the reports rested on.
    pub reports: ReportEvidence,
}

/// How much evidence a method's reports rested on: the detections of the target at the
/// reported location before the report. A belief that is already sure of the room reports
/// on the first detection there (the room's POMDP does, and the building's belief agrees),
/// so a prior that finds the right room also inherits the one-room search's rate of reports
/// at a false detection; a diffuse belief looks again first.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ReportEvidence {
    /// Reports after exactly one detection at the reported location, and how many were wrong.
    pub after_one: usize,
    pub after_one_wrong: usize,
    /// Reports after two or more, and how many were wrong.
    pub after_more: usize,
    pub after_more_wrong: usize,
}

impl ReportEvidence {
    /// Counts over trials; reports without any detection there are left to [`Failures`].
    pub fn of(outcomes: &[&TrialOutcome]) -> Self {
        let mut e = Self::default();
        for o in outcomes {
            let Some(l) = o.reported else { continue };
            let seen = o
                .steps
                .iter()
                .filter(|s| !s.report && s.to == l && s.detected == Some(true))
                .count();
            match seen {
                0 => {}
                1 => {
                    e.after_one += 1;
                    e.after_one_wrong += usize::from(!o.success);
                }
                _ => {
                    e.after_more += 1;
                    e.after_more_wrong += usize::from(!o.success);
                }
            }
        }
        e
    }
}

/// The result of `sarp eval building`.
#[derive(Debug, Clone, Serialize)]
pub struct BuildingResult {
    pub rooms: usize,
    pub houses: usize,
    pub trials_per_house: usize,
    pub seed: u64,
    /// Mean locations per house.
    pub locations_mean: f64,
    pub rows: Vec<BuildingRow>,
    /// Offline solve time: rooms' policies (hierarchical), and the flat policies if run.
    pub solve_seconds_hierarchical: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub solve_seconds_flat: Option<f64>,
    /// With the room types hidden: how well they were read off the trials' survey graphs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub room_types_read: Option<RoomTypesRead>,
    pub seconds: f64,
}

/// Rooms whose type the survey graph gave right, wrong, or not at all (no label a training
/// floor plan holds), over every trial's rooms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct RoomTypesRead {
    pub right: usize,
    pub wrong: usize,
    pub unread: usize,
}

/// How the room types of every trial's house read off the trial's survey graph.
fn room_types_read(
    setup: &Setup,
    houses: &[House],
    work: &[(usize, BuildingTrialSpec)],
    reader: &RoomTypeReader,
) -> Result<RoomTypesRead, EvalError> {
    let per_trial: Vec<RoomTypesRead> = work
        .par_iter()
        .map(|(h, spec)| {
            let house = &houses[*h];
            let plan = house_plan(
                setup,
                house,
                &spec.target,
                Planning::Hierarchical,
                spec.start,
            )?;
            let graph = survey_house(setup, house, spec, Motion::of(plan.params()))?;
            let mut r = RoomTypesRead::default();
            for (read, truth) in house
                .read_room_types(reader, &graph)
                .into_iter()
                .zip(house.room_types(&setup.world))
            {
                match read {
                    None => r.unread += 1,
                    Some(t) if Some(t) == truth => r.right += 1,
                    Some(_) => r.wrong += 1,
                }
            }
            Ok(r)
        })
        .collect::<Result<_, EvalError>>()?;
    Ok(per_trial
        .iter()
        .fold(RoomTypesRead::default(), |a, r| RoomTypesRead {
            right: a.right + r.right,
            wrong: a.wrong + r.wrong,
            unread: a.unread + r.unread,
        }))
}

/// The trials of one house, drawn as `sample_building_trial` draws them.
pub fn house_trials(
    setup: &Setup,
    house: &House,
    trials: usize,
    seed: u64,
) -> Result<Vec<BuildingTrialSpec>, EvalError> {
    (0..trials as u64)
        .map(|i| {
            Ok(sample_building_trial(
                &setup.world,
                &house.building,
                &house.map,
                TrialDraw::default(),
                seed,
                i,
            )?)
        })
        .collect()
}

/// The houses of an experiment (building seeds `seed`, `seed + 1`, ...), their mean number
/// of locations, and every (house, trial) the methods run on.
type HouseTrials = (Vec<House>, f64, Vec<(usize, BuildingTrialSpec)>);

fn houses_and_trials(
    setup: &Setup,
    rooms: usize,
    houses: usize,
    trials: usize,
    seed: u64,
    split: Split,
) -> Result<HouseTrials, EvalError> {
    let houses: Vec<House> = (0..houses as u64)
        .map(|h| House::make(&setup.world, rooms, seed + h, split))
        .collect::<Result<_, _>>()?;
    let locations_mean =
        houses.iter().map(House::len).sum::<usize>() as f64 / houses.len().max(1) as f64;
    let mut work = Vec::new();
    for (h, house) in houses.iter().enumerate() {
        for spec in house_trials(setup, house, trials, seed)? {
            work.push((h, spec));
        }
    }
    Ok((houses, locations_mean, work))
}

/// Runs `sarp eval building`.
pub fn run_building(setup: &Setup, cfg: &BuildingConfig) -> Result<BuildingResult, EvalError> {
    let t0 = Instant::now();
    let mut table = RoomTypeTable::from_training(&setup.world);
    if cfg.hide_room_types {
        let training = floor_plans_of(setup.world.layouts(), Split::Train);
        table = table.reading_types(RoomTypeReader::learn(&setup.world, training));
    }
    let (houses, locations_mean, work) = houses_and_trials(
        setup, cfg.rooms, cfg.houses, cfg.trials, cfg.seed, cfg.split,
    )?;
    let mut variants: Vec<(Method, Planning)> = cfg
        .methods
        .iter()
        .map(|&m| (m, Planning::Hierarchical))
        .collect();
    if !variants.contains(&(Method::Uniform, Planning::Hierarchical)) {
        variants.insert(0, (Method::Uniform, Planning::Hierarchical));
    }
    if cfg.flat {
        variants.push((Method::Uniform, Planning::Flat));
    }
    // Offline: every house's room policies for every trial's target class, timed apart.
    let before = setup.solve_stats().seconds;
    work.par_iter()
        .try_for_each(|(h, spec)| -> Result<(), EvalError> {
            let plan = HierarchicalPlan::new(
                houses[*h].map.clone(),
                houses[*h].rooms.clone(),
                setup.planner.clone(),
                setup.quantised_rates(&spec.target),
            )?;
            plan.solve_all()?;
            Ok(())
        })?;
    let solve_seconds_hierarchical = setup.solve_stats().seconds - before;
    let before = setup.solve_stats().seconds;
    if cfg.flat {
        work.par_iter()
            .try_for_each(|(h, spec)| -> Result<(), EvalError> {
                house_plan(setup, &houses[*h], &spec.target, Planning::Flat, spec.start)?;
                Ok(())
            })?;
    }
    let solve_seconds_flat = cfg.flat.then(|| setup.solve_stats().seconds - before);
    let outcomes: Vec<Vec<BuildingOutcome>> = variants
        .iter()
        .map(|&(m, planning)| {
            work.par_iter()
                .map(|(h, spec)| {
                    run_building_trial(
                        setup,
                        &houses[*h],
                        &table,
                        spec,
                        m,
                        &[spec.start],
                        setup.config.coordination,
                        planning,
                    )
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<_, _>>()?;
    // The trials' houses: the clusters of the paired intervals (a house's trials share it).
    let house_of: Vec<usize> = work.iter().map(|(h, _)| *h).collect();
    let uniform = &outcomes[variants
        .iter()
        .position(|v| *v == (Method::Uniform, Planning::Hierarchical))
        .unwrap_or(0)];
    let rows = variants
        .iter()
        .zip(&outcomes)
        .map(|(&(method, planning), outs)| {
            let list: Vec<&TrialOutcome> = outs.iter().map(|o| &o.outcome).collect();
            let is_reference = (method, planning) == (Method::Uniform, Planning::Hierarchical);
            let pairs: Vec<(&TrialOutcome, &TrialOutcome)> = outs
                .iter()
                .zip(uniform)
                .map(|(a, b)| (&a.outcome, &b.outcome))
                .collect();
            let hits: Vec<bool> = outs.iter().filter_map(|o| o.prior_room_hit).collect();
            BuildingRow {
                method,
                planning,
                summary: summarise(&list),
                rounds_mean: list.iter().map(|o| o.rounds() as f64).sum::<f64>()
                    / list.len().max(1) as f64,
                vs_uniform: (!is_reference).then(|| paired_clustered(&pairs, &house_of)),
                prior_room_top: (!hits.is_empty())
                    .then(|| hits.iter().filter(|&&h| h).count() as f64 / hits.len() as f64),
                failures: failures(&list),
                reports: ReportEvidence::of(&list),
            }
        })
        .collect();
    Ok(BuildingResult {
        rooms: cfg.rooms,
        houses: cfg.houses,
        trials_per_house: cfg.trials,
        seed: cfg.seed,
        locations_mean,
        rows,
        solve_seconds_hierarchical,
        solve_seconds_flat,
        room_types_read: match table.reader() {
            Some(reader) => Some(room_types_read(setup, &houses, &work, reader)?),
            None => None,
        },
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn ci(i: &Option<Interval>) -> String {
    i.as_ref()
        .map_or("-".into(), |i| format!("[{:.3}, {:.3}]", i.lo, i.hi))
}

/// The building table as text.
pub fn building_text(r: &BuildingResult) -> String {
    let mut s = format!(
        "{} houses of {} rooms ({:.1} locations on average) x {} trials, seed {}; one robot\n",
        r.houses, r.rooms, r.locations_mean, r.trials_per_house, r.seed
    );
    if let Some(read) = &r.room_types_read {
        s += &format!(
            "room types hidden from the methods: the room-type prior read them off each trial's \
             survey graph ({} rooms right, {} wrong, {} unread)\n",
            read.right, read.wrong, read.unread
        );
    }
    s += &format!(
        "{:<12} {:<12} {:>8} {:>18} {:>8} {:>18} {:>7} {:>22} {:>9} {:>15} {:>17} {:>22} {:>6}\n",
        "method",
        "planning",
        "cost",
        "cost 95% CI",
        "success",
        "success 95% CI",
        "rounds",
        "cost ratio vs uniform",
        "room top",
        "fail: lim/det/0",
        "1 det/2+ (wrong)",
        "cost/oracle",
        "SPL"
    );
    for row in &r.rows {
        let ratio = row.vs_uniform.as_ref().map_or("-".to_string(), |p| {
            format!(
                "x{:.3} {}",
                p.cost_ratio.unwrap_or(f64::NAN),
                ci(&p.cost_ratio_ci)
            )
        });
        s += &format!(
            "{:<12} {:<12} {:>8.1} {:>18} {:>8.3} {:>18} {:>7.2} {:>22} {:>9} {:>15} {:>17} {:>22} {:>6}\n",
            row.method.as_str(),
            row.planning.as_str(),
            row.summary.cost_mean,
            ci(&row.summary.cost_ci),
            row.summary.success_rate,
            ci(&row.summary.success_ci),
            row.rounds_mean,
            ratio,
            row.prior_room_top.map_or("-".into(), |x| format!("{x:.3}")),
            format!(
                "{}/{}/{}",
                row.failures.step_limit,
                row.failures.wrong_after_detection,
                row.failures.never_detected
            ),
            format!(
                "{} ({})/{} ({})",
                row.reports.after_one,
                row.reports.after_one_wrong,
                row.reports.after_more,
                row.reports.after_more_wrong
            ),
            oracle_ratio(&row.summary.vs_oracle),
            oracle_spl(&row.summary.vs_oracle),
        );
    }
    s += ORACLE_LEGEND;
    s += "cost ratio vs uniform: mean cost over the uniform POMDP's on the same trials, with the 95% interval of the ratio (delta method, paired trials clustered by house)\n";
    s += "fail: trials that failed by reaching the step limit / reporting wrongly after a detection / reporting wrongly without one\n";
    s += "1 det/2+: reports after one detection of the target where reported / after two or more (wrong ones in brackets)\n";
    s += &format!(
        "offline solves: {:.2} s for the rooms' policies",
        r.solve_seconds_hierarchical
    );
    if let Some(f) = r.solve_seconds_flat {
        s += &format!(", {f:.2} s for the flat policies");
    }
    s += &format!("; {:.1} s in all\n", r.seconds);
    s
}

/// `sarp eval team`: K robots on one task in houses, with and without coordination, on the
/// same trials.
#[derive(Debug, Clone)]
pub struct TeamConfig {
    pub rooms: usize,
    pub houses: usize,
    pub trials: usize,
    pub seed: u64,
    pub robots: Vec<usize>,
    pub method: Method,
    pub split: Split,
}

impl Default for TeamConfig {
    fn default() -> Self {
        Self {
            rooms: 4,
            houses: 20,
            trials: 10,
            seed: 2022,
            robots: vec![1, 2, 4, 8],
            method: Method::Sarp,
            split: Split::Eval,
        }
    }
}

/// One row of the team table.
#[derive(Debug, Clone, Serialize)]
pub struct TeamRow {
    pub robots: usize,
    pub coordination: &'static str,
    pub trials: usize,
    /// Rounds to the report (time to find).
    pub rounds_mean: f64,
    pub rounds_ci: Option<Interval>,
    /// Total cost of all robots.
    pub cost_mean: f64,
    pub cost_ci: Option<Interval>,
    pub success_rate: f64,
    pub success_ci: Option<Interval>,
    /// Rounds over one robot's (paired on the same trials).
    pub rounds_ratio: Option<f64>,
    /// 95% interval of `rounds_ratio` over the paired trials, clustered by house
    /// ([`crate::stats::ratio_ci_clustered`]: a house's trials share its map): whether a target
    /// ratio is shown met, or only reached by the point estimate of one sample of houses.
    pub rounds_ratio_ci: Option<Interval>,
    /// Cost over one robot's.
    pub cost_ratio: Option<f64>,
    /// 95% interval of `cost_ratio` (the same method).
    pub cost_ratio_ci: Option<Interval>,
    /// Where the rounds go ([`crate::trial::FirstSight`]): the mean round in which a robot
    /// first stood where the target is (over trials where one did), ...
    pub first_visit_mean: Option<f64>,
    /// ... the mean round of the first true detection (over trials with one), ...
    pub first_detection_mean: Option<f64>,
    /// ... and the mean rounds from it to the end of the task (the same trials).
    pub after_detection_mean: Option<f64>,
    /// Against the best possible search: the team's nearest robot driving straight to the
    /// target ([`crate::oracle`]).
    pub vs_oracle: Option<VsOracle>,
}

/// The result of `sarp eval team`.
#[derive(Debug, Clone, Serialize)]
pub struct TeamResult {
    pub rooms: usize,
    pub houses: usize,
    pub trials_per_house: usize,
    pub seed: u64,
    pub method: Method,
    pub locations_mean: f64,
    pub rows: Vec<TeamRow>,
    pub seconds: f64,
}

/// The starts of `k` robots: spread evenly over the house's locations (which are in room
/// order, so over its rooms) from the trial's start, as `sarp search --robots K` spreads them.
pub fn team_starts(start: usize, k: usize, n: usize) -> Vec<usize> {
    sarp_sim::team_starts(start, k, n)
}

/// Runs `sarp eval team`.
pub fn run_team(setup: &Setup, cfg: &TeamConfig) -> Result<TeamResult, EvalError> {
    let t0 = Instant::now();
    let table = RoomTypeTable::from_training(&setup.world);
    let (houses, locations_mean, work) = houses_and_trials(
        setup, cfg.rooms, cfg.houses, cfg.trials, cfg.seed, cfg.split,
    )?;
    let mut variants = Vec::new();
    for &k in &cfg.robots {
        variants.push((k, Coordination::Sequential));
        if k > 1 {
            variants.push((k, Coordination::None));
        }
    }
    let run = |k: usize, c: Coordination| -> Result<Vec<TrialOutcome>, EvalError> {
        work.par_iter()
            .map(|(h, spec)| {
                let house = &houses[*h];
                let starts = team_starts(spec.start, k, house.len());
                Ok(run_building_trial(
                    setup,
                    house,
                    &table,
                    spec,
                    cfg.method,
                    &starts,
                    c,
                    Planning::Hierarchical,
                )?
                .outcome)
            })
            .collect()
    };
    let single = run(1, Coordination::Sequential)?;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let one_rounds_each: Vec<f64> = single.iter().map(|o| o.rounds() as f64).collect();
    let one_cost_each: Vec<f64> = single.iter().map(|o| o.cost).collect();
    let one_rounds = mean(&one_rounds_each);
    let one_cost = mean(&one_cost_each);
    // The trials' houses, in `run`'s order: the clusters of the ratios' intervals.
    let house_of: Vec<usize> = work.iter().map(|(h, _)| *h).collect();
    let mut rows = Vec::new();
    for (k, c) in variants {
        let outs = if k == 1 { single.clone() } else { run(k, c)? };
        let rounds: Vec<f64> = outs.iter().map(|o| o.rounds() as f64).collect();
        let cost: Vec<f64> = outs.iter().map(|o| o.cost).collect();
        let found = outs.iter().filter(|o| o.success).count();
        let visits: Vec<f64> = outs
            .iter()
            .filter_map(|o| o.first_sight.visit.map(f64::from))
            .collect();
        let (detections, after): (Vec<f64>, Vec<f64>) = outs
            .iter()
            .filter_map(|o| {
                let d = o.first_sight.detection?;
                Some((f64::from(d), o.rounds() as f64 - f64::from(d)))
            })
            .unzip();
        let mean_of = |v: &[f64]| (!v.is_empty()).then(|| mean(v));
        rows.push(TeamRow {
            robots: k,
            coordination: c.as_str(),
            trials: outs.len(),
            rounds_mean: mean(&rounds),
            rounds_ci: crate::stats::mean_ci(&rounds),
            cost_mean: mean(&cost),
            cost_ci: crate::stats::mean_ci(&cost),
            success_rate: found as f64 / outs.len().max(1) as f64,
            success_ci: crate::stats::wilson_ci(found, outs.len()),
            rounds_ratio: (one_rounds > 0.0).then(|| mean(&rounds) / one_rounds),
            rounds_ratio_ci: crate::stats::ratio_ci_clustered(&rounds, &one_rounds_each, &house_of),
            cost_ratio: (one_cost > 0.0).then(|| mean(&cost) / one_cost),
            cost_ratio_ci: crate::stats::ratio_ci_clustered(&cost, &one_cost_each, &house_of),
            first_visit_mean: mean_of(&visits),
            first_detection_mean: mean_of(&detections),
            after_detection_mean: mean_of(&after),
            vs_oracle: vs_oracle(&outs.iter().collect::<Vec<_>>()),
        });
    }
    Ok(TeamResult {
        rooms: cfg.rooms,
        houses: cfg.houses,
        trials_per_house: cfg.trials,
        seed: cfg.seed,
        method: cfg.method,
        locations_mean,
        rows,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// The team table as text.
pub fn team_text(r: &TeamResult) -> String {
    let mut s = format!(
        "{} on {} houses of {} rooms ({:.1} locations on average) x {} trials, seed {}\n",
        r.method.as_str(),
        r.houses,
        r.rooms,
        r.locations_mean,
        r.trials_per_house,
        r.seed
    );
    s += &format!(
        "{:>3} {:<12} {:>7} {:>18} {:>8} {:>18} {:>8} {:>18} {:>22} {:>22} {:>7} {:>7} {:>7} {:>22} {:>6}\n",
        "K",
        "coordination",
        "rounds",
        "rounds 95% CI",
        "cost",
        "cost 95% CI",
        "success",
        "success 95% CI",
        "rounds/K=1",
        "cost/K=1",
        "visit",
        "detect",
        "to end",
        "cost/oracle",
        "SPL"
    );
    let opt = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.2}"));
    let ratio = |x: Option<f64>, i: &Option<Interval>| match (x, i) {
        (Some(x), Some(i)) => format!("{x:.3} [{:.3}, {:.3}]", i.lo, i.hi),
        (Some(x), None) => format!("{x:.3}"),
        (None, _) => "-".into(),
    };
    for row in &r.rows {
        s += &format!(
            "{:>3} {:<12} {:>7.2} {:>18} {:>8.1} {:>18} {:>8.3} {:>18} {:>22} {:>22} {:>7} {:>7} {:>7} {:>22} {:>6}\n",
            row.robots,
            row.coordination,
            row.rounds_mean,
            ci(&row.rounds_ci),
            row.cost_mean,
            ci(&row.cost_ci),
            row.success_rate,
            ci(&row.success_ci),
            ratio(row.rounds_ratio, &row.rounds_ratio_ci),
            ratio(row.cost_ratio, &row.cost_ratio_ci),
            opt(row.first_visit_mean),
            opt(row.first_detection_mean),
            opt(row.after_detection_mean),
            oracle_ratio(&row.vs_oracle),
            oracle_spl(&row.vs_oracle),
        );
    }
    s += ORACLE_LEGEND;
    s += "rounds/K=1, cost/K=1: over one robot's on the same trials, with the 95% interval of the \
          ratio (delta method, paired trials clustered by house)\n";
    s += "visit, detect: the mean round in which a robot first stood where the target is, and first \
          detected it there (0: at the starts); to end: the mean rounds from that detection to the \
          task's end\n";
    s += &format!("{:.1} s\n", r.seconds);
    s
}

/// The team table as CSV.
pub fn team_csv(r: &TeamResult) -> String {
    let f = |i: &Option<Interval>| {
        i.as_ref()
            .map_or(",".to_string(), |i| format!("{:.4},{:.4}", i.lo, i.hi))
    };
    let opt = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:.4}"));
    let mut s = String::from(
        "robots,coordination,trials,rounds_mean,rounds_lo,rounds_hi,cost_mean,cost_lo,cost_hi,success_rate,success_lo,success_hi,rounds_ratio,rounds_ratio_lo,rounds_ratio_hi,cost_ratio,cost_ratio_lo,cost_ratio_hi,first_visit_mean,first_detection_mean,after_detection_mean,oracle_cost_mean,cost_over_oracle,cost_over_oracle_lo,cost_over_oracle_hi,spl_mean,spl_lo,spl_hi\n",
    );
    for row in &r.rows {
        s += &format!(
            "{},{},{},{:.4},{},{:.4},{},{:.4},{},{},{},{},{},{},{},{},{}\n",
            row.robots,
            row.coordination,
            row.trials,
            row.rounds_mean,
            f(&row.rounds_ci),
            row.cost_mean,
            f(&row.cost_ci),
            row.success_rate,
            f(&row.success_ci),
            opt(row.rounds_ratio),
            f(&row.rounds_ratio_ci),
            opt(row.cost_ratio),
            f(&row.cost_ratio_ci),
            opt(row.first_visit_mean),
            opt(row.first_detection_mean),
            opt(row.after_detection_mean),
            oracle_csv(&row.vs_oracle),
        );
    }
    s
}

/// What the tables say under "cost/oracle" and "SPL".
const ORACLE_LEGEND: &str = "cost/oracle: mean cost over the oracle's (the shortest path from the nearest start to the target, one look, the report) with the 95% interval of the ratio over trials; SPL: success weighted by the oracle's path over the path driven\n";

/// `x<ratio> [lo, hi]` of the cost over the oracle's, `-` without an oracle.
fn oracle_ratio(o: &Option<VsOracle>) -> String {
    o.as_ref().map_or("-".into(), |o| {
        format!("x{:.2} {}", o.cost_ratio, ci2(&o.cost_ratio_ci))
    })
}

/// Mean SPL, `-` without an oracle.
fn oracle_spl(o: &Option<VsOracle>) -> String {
    o.as_ref()
        .map_or("-".into(), |o| format!("{:.3}", o.spl_mean))
}

/// The CSV columns `oracle_cost_mean` to `spl_hi` (empty without an oracle).
fn oracle_csv(o: &Option<VsOracle>) -> String {
    let f = |i: &Option<Interval>| {
        i.as_ref()
            .map_or(",".to_string(), |i| format!("{:.4},{:.4}", i.lo, i.hi))
    };
    match o {
        Some(o) => format!(
            "{:.4},{:.4},{},{:.4},{}",
            o.oracle_cost_mean,
            o.cost_ratio,
            f(&o.cost_ratio_ci),
            o.spl_mean,
            f(&o.spl_ci)
        ),
        None => ",,,,,,".into(),
    }
}

/// `[lo, hi]` with two decimals, `-` when unknown.
fn ci2(i: &Option<Interval>) -> String {
    i.as_ref()
        .map_or("-".into(), |i| format!("[{:.2}, {:.2}]", i.lo, i.hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::Step;

    fn go(to: usize, detected: bool) -> Step {
        Step {
            robot: 0,
            report: false,
            waypoint: to,
            from: to,
            to,
            cost: 1.0,
            distance_m: 0.0,
            detected: Some(detected),
        }
    }

    fn trial(steps: Vec<Step>, reported: Option<usize>, success: bool) -> TrialOutcome {
        TrialOutcome {
            method: Method::Uniform,
            steps,
            cost: 0.0,
            distance_m: 0.0,
            reported,
            success,
            hit_step_limit: reported.is_none(),
            biases: vec![],
            first_sight: Default::default(),
            oracle: None,
        }
    }

    /// Only detections where the report was made count, and a report without one is left to
    /// the failure breakdown.
    #[test]
    fn report_evidence_counts_the_detections_where_the_report_was_made() {
        let once_wrong = trial(vec![go(1, true), go(2, true)], Some(2), false);
        let twice_right = trial(vec![go(2, true), go(1, false), go(2, true)], Some(2), true);
        let blind = trial(vec![go(3, false)], Some(3), false);
        let unreported = trial(vec![go(1, true)], None, false);
        let e = ReportEvidence::of(&[&once_wrong, &twice_right, &blind, &unreported]);
        assert_eq!(
            e,
            ReportEvidence {
                after_one: 1,
                after_one_wrong: 1,
                after_more: 1,
                after_more_wrong: 0,
            }
        );
    }
}
