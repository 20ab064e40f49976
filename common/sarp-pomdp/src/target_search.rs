//! The SARP target-search POMDP (paper Sec. IV, "POMDP model"; `docs/design.md` §2) and its H-2
//! variant with `k` extra non-target objects. With [`TargetSearchParams::observe_robot`] every
//! observation also carries the robot's waypoint (`Detected_r2`); see that field for why.
//!
//! States are `S^E x S^R` plus one terminal state: state `e * N + r` is "target at waypoint `e`,
//! robot at waypoint `r`" (named `t{e}_r{r}`), and the terminal state is last. In the H-2
//! variant the state also holds the location of every extra object:
//! `((e * N + x_1) * N + ... + x_k) * N + r`, named `t{e}_x{x_1}_..._x{x_k}_r{r}`.
//! Actions are `go_j` (index `j`) then, with [`Termination::Anywhere`] (the default, today's
//! model), `report_j` (index `N + j`); with [`Termination::Here`] (the paper's), one
//! `terminate` (index `N`) that reports the robot's own waypoint.
//!
//! Choices the paper leaves open (`docs/design.md` §2): `go_r` at the robot's own waypoint looks
//! again and costs `stay_cost` (default 1, a look takes time; the paper's "the reward for all
//! actions go_i is -10" is [`PAPER_LOOK_COST`], a named setting for now); `go_j` to a non-neighbour leaves the
//! robot in place but is still charged its path distance (so it is never preferred to a real
//! move); the terminal state absorbs every action with reward 0 and observation `NotApplicable`.
//! The robot position is not observed by the POMDP (it only sees Detected/NotDetected), but a
//! real robot is localised: [`TargetSearchModel::full_belief`] puts the known position into the
//! belief handed to the policy.

use crate::controller::FiniteStateController;
use crate::model::{ModelError, Pomdp, PomdpParts};
use crate::policy::AlphaPolicy;
use crate::solver::{Budget, SolveError, SolveOptions, SolveReport, Solver};
use crate::sparse::{Csr, SparseVec};
use serde::{Deserialize, Serialize};

/// Errors building a target-search model.
#[derive(Debug, thiserror::Error)]
pub enum TargetSearchError {
    /// An input is inconsistent or out of range.
    #[error("target-search model: {field}: {message}")]
    Input { field: String, message: String },
    /// The model itself failed validation (a bug if it happens).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A waypoint-graph JSON file could not be read.
    #[error("waypoint graph JSON: {0}")]
    Json(#[from] serde_json::Error),
}

fn input<T>(field: impl Into<String>, message: impl Into<String>) -> Result<T, TargetSearchError> {
    Err(TargetSearchError::Input {
        field: field.into(),
        message: message.into(),
    })
}

/// The search locations, their adjacency and path distances.
#[derive(Debug, Clone, PartialEq)]
pub struct WaypointGraph {
    /// Waypoint names (free text, used only for display).
    pub names: Vec<String>,
    /// `neighbours[i]`: waypoints reachable from `i` in one `go` action.
    pub neighbours: Vec<Vec<usize>>,
    /// `distance[i][j]`: travel distance along the path from `i` to `j`.
    pub distance: Vec<Vec<f64>>,
}

/// One waypoint of the JSON schema.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WaypointJson {
    /// Optional name.
    #[serde(default)]
    pub name: Option<String>,
    /// Position (metres), used for distances when `distances` is absent.
    #[serde(default)]
    pub x: Option<f64>,
    /// Position (metres).
    #[serde(default)]
    pub z: Option<f64>,
}

/// The waypoint-graph JSON file (`sarp pomdp export --graph`):
/// `{"waypoints":[{"name":"l0","x":0.0,"z":0.0},...], "edges":[[0,1],...], "distances":[[..],..]}`.
/// Edges are undirected. `distances` (an N x N matrix of path lengths) is optional: without it,
/// every waypoint needs `x`/`z` and distances are shortest paths over the edges with Euclidean
/// edge lengths.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointGraphJson {
    pub waypoints: Vec<WaypointJson>,
    pub edges: Vec<[usize; 2]>,
    #[serde(default)]
    pub distances: Option<Vec<Vec<f64>>>,
}

impl WaypointGraph {
    /// A path `l0 - l1 - ... - l(n-1)` with unit spacing (distance `|i - j|`): the smallest
    /// map with a near and a far location, for tests and examples.
    pub fn path(n: usize) -> Self {
        let neighbours = (0..n)
            .map(|i| {
                let mut v = Vec::new();
                if i > 0 {
                    v.push(i - 1);
                }
                if i + 1 < n {
                    v.push(i + 1);
                }
                v
            })
            .collect();
        let distance = (0..n)
            .map(|i| (0..n).map(|j| (i as f64 - j as f64).abs()).collect())
            .collect();
        Self {
            names: (0..n).map(|i| format!("l{i}")).collect(),
            neighbours,
            distance,
        }
    }

    /// Validates sizes, ranges and distances.
    pub fn new(
        names: Vec<String>,
        neighbours: Vec<Vec<usize>>,
        distance: Vec<Vec<f64>>,
    ) -> Result<Self, TargetSearchError> {
        let n = names.len();
        if n == 0 {
            return input("waypoints", "at least one waypoint is needed");
        }
        if neighbours.len() != n {
            return input(
                "neighbours",
                format!("{} lists for {n} waypoints", neighbours.len()),
            );
        }
        for (i, ns) in neighbours.iter().enumerate() {
            if let Some(&j) = ns.iter().find(|&&j| j >= n) {
                return input(
                    format!("neighbours[{i}]"),
                    format!("waypoint {j} out of range (N = {n})"),
                );
            }
        }
        if distance.len() != n || distance.iter().any(|r| r.len() != n) {
            return input("distances", format!("must be a {n} x {n} matrix"));
        }
        for (i, r) in distance.iter().enumerate() {
            if let Some((j, d)) = r
                .iter()
                .enumerate()
                .find(|(_, d)| !(d.is_finite() && **d >= 0.0))
            {
                return input(
                    format!("distances[{i}][{j}]"),
                    format!("{d} is not a finite non-negative distance"),
                );
            }
        }
        Ok(WaypointGraph {
            names,
            neighbours,
            distance,
        })
    }

    /// Parses the JSON schema of [`WaypointGraphJson`].
    pub fn from_json(text: &str) -> Result<Self, TargetSearchError> {
        let g: WaypointGraphJson = serde_json::from_str(text)?;
        let n = g.waypoints.len();
        let names: Vec<String> = g
            .waypoints
            .iter()
            .enumerate()
            .map(|(i, w)| w.name.clone().unwrap_or_else(|| format!("l{i}")))
            .collect();
        let mut neighbours = vec![Vec::new(); n];
        for (k, &[i, j]) in g.edges.iter().enumerate() {
            if i >= n || j >= n {
                return input(
                    format!("edges[{k}]"),
                    format!("waypoint out of range (N = {n})"),
                );
            }
            if i != j {
                if !neighbours[i].contains(&j) {
                    neighbours[i].push(j);
                }
                if !neighbours[j].contains(&i) {
                    neighbours[j].push(i);
                }
            }
        }
        for ns in &mut neighbours {
            ns.sort_unstable();
        }
        let distance = match g.distances {
            Some(d) => d,
            None => {
                let mut pos = Vec::with_capacity(n);
                for (i, w) in g.waypoints.iter().enumerate() {
                    match (w.x, w.z) {
                        (Some(x), Some(z)) if x.is_finite() && z.is_finite() => pos.push((x, z)),
                        _ => {
                            return input(
                                format!("waypoints[{i}]"),
                                "needs finite x and z when 'distances' is absent",
                            )
                        }
                    }
                }
                let mut d = vec![vec![f64::INFINITY; n]; n];
                for i in 0..n {
                    d[i][i] = 0.0;
                    for &j in &neighbours[i] {
                        let (a, b) = (pos[i], pos[j]);
                        d[i][j] = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
                    }
                }
                for k in 0..n {
                    for i in 0..n {
                        for j in 0..n {
                            let via = d[i][k] + d[k][j];
                            if via < d[i][j] {
                                d[i][j] = via;
                            }
                        }
                    }
                }
                d
            }
        };
        WaypointGraph::new(names, neighbours, distance)
    }

    /// Number of waypoints.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True if there are no waypoints (never, after validation).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}

/// The paper's cost of looking again (`go_i` at i): "the reward for all actions go_i is -10".
pub const PAPER_LOOK_COST: f64 = 10.0;

/// How an episode ends (`docs/design.md` §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Termination {
    /// The paper's single `terminate` action: the robot reports its own waypoint (+100 if the
    /// target is there, else -100) and the episode ends (observation `NotApplicable`).
    Here,
    /// `report_j` for every waypoint j, wherever the robot stands (the default, today's
    /// model): a robot may end the search from afar on a belief alone.
    #[default]
    Anywhere,
}

impl Termination {
    pub const ALL: [Termination; 2] = [Termination::Here, Termination::Anywhere];

    /// The CLI spelling (`--termination here|anywhere`).
    pub fn as_str(self) -> &'static str {
        match self {
            Termination::Here => "here",
            Termination::Anywhere => "anywhere",
        }
    }
}

impl std::fmt::Display for Termination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Termination {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Termination::ALL
            .into_iter()
            .find(|t| t.as_str() == s)
            .ok_or_else(|| format!("unknown termination {s:?}; expected here or anywhere"))
    }
}

/// Parameters of the target-search model. Defaults are the paper's (Sec. IV and V: +100/-100,
/// -10 per unit distance moved, discount 0.99, three observations) except the look cost and the
/// termination, which keep the older model (the agents choose theirs in
/// `sarp_agent::ModelConfig`), and `p_move`, which the paper does not give (`docs/design.md`
/// §2). The detector rates must come from the perception's measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetSearchParams {
    /// P(Detected | target at the robot's waypoint).
    pub tpr: f64,
    /// P(Detected | target elsewhere).
    pub fpr: f64,
    /// Probability that `go_j` to a neighbour arrives (else the robot stays).
    pub p_move: f64,
    /// Cost per unit distance of `go_j`.
    pub move_cost: f64,
    /// The distance that costs `move_cost`.
    pub unit_distance: f64,
    /// Cost of `go_r` at the robot's own waypoint (look again). Default 1 (today's model);
    /// the paper's is [`PAPER_LOOK_COST`].
    pub stay_cost: f64,
    /// Reward of a correct report.
    pub correct_report: f64,
    /// Reward of a wrong report.
    pub wrong_report: f64,
    /// Discount factor.
    pub discount: f64,
    /// Waypoint where the robot starts (the initial belief is uniform over the target).
    pub start: usize,
    /// Add the robot's waypoint to every observation (`Detected_r2`, ...). The paper calls
    /// `S^R` fully observable but lists only Detected/NotDetected/NotApplicable; with the
    /// default (off) the model follows that list, so after a failed move (`1 - p_move`) the
    /// robot's position is uncertain to the policy. On, the model matches a localised robot.
    #[serde(default)]
    pub observe_robot: bool,
    /// How the episode ends (default [`Termination::Anywhere`], today's model).
    #[serde(default)]
    pub termination: Termination,
}

impl TargetSearchParams {
    /// The defaults (see [`TargetSearchParams`]) with the given detector rates.
    pub fn new(tpr: f64, fpr: f64) -> Self {
        TargetSearchParams {
            tpr,
            fpr,
            p_move: 0.95,
            move_cost: 10.0,
            unit_distance: 1.0,
            stay_cost: 1.0,
            correct_report: 100.0,
            wrong_report: -100.0,
            discount: 0.99,
            start: 0,
            observe_robot: false,
            termination: Termination::Anywhere,
        }
    }
}

/// Detector rates of one extra (non-target) object in the H-2 variant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectDetector {
    pub tpr: f64,
    pub fpr: f64,
}

/// What an action of the model does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchAction {
    /// Move to (or look again at) waypoint j.
    Go(usize),
    /// Report the target at waypoint j (ends the episode). Under [`Termination::Here`] this is
    /// `terminate`, j being the robot's waypoint.
    Report(usize),
}

/// A decoded non-terminal state.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SearchState {
    pub target: usize,
    pub objects: Vec<usize>,
    pub robot: usize,
}

/// A target-search POMDP together with the description of its indices.
#[derive(Debug, Clone)]
pub struct TargetSearchModel {
    pomdp: Pomdp,
    n: usize,
    k: usize,
    graph: WaypointGraph,
    start: usize,
    /// Robot positions distinguished by observations (N when observed, else 1).
    npos: usize,
    termination: Termination,
}

impl TargetSearchModel {
    /// The paper's model: `S^E x S^R + terminal`, observations Detected/NotDetected/NotApplicable.
    pub fn build(
        graph: &WaypointGraph,
        params: &TargetSearchParams,
    ) -> Result<Self, TargetSearchError> {
        Self::build_with_objects(graph, params, &[])
    }

    /// The H-2 variant: each extra object has its own location in the state and its own
    /// detector; observations are joint (target and every object detected or not).
    pub fn build_with_objects(
        graph: &WaypointGraph,
        params: &TargetSearchParams,
        objects: &[ObjectDetector],
    ) -> Result<Self, TargetSearchError> {
        let n = graph.len();
        let k = objects.len();
        let p = params;
        for (name, v) in [("tpr", p.tpr), ("fpr", p.fpr), ("p_move", p.p_move)] {
            if !(0.0..=1.0).contains(&v) {
                return input(name, format!("{v} is not a probability"));
            }
        }
        for (i, o) in objects.iter().enumerate() {
            if !(0.0..=1.0).contains(&o.tpr) || !(0.0..=1.0).contains(&o.fpr) {
                return input(format!("objects[{i}]"), "tpr and fpr must be probabilities");
            }
        }
        for (name, v) in [
            ("move_cost", p.move_cost),
            ("stay_cost", p.stay_cost),
            ("correct_report", p.correct_report),
            ("wrong_report", p.wrong_report),
        ] {
            if !v.is_finite() {
                return input(name, format!("{v} is not finite"));
            }
        }
        if !(p.unit_distance.is_finite() && p.unit_distance > 0.0) {
            return input("unit_distance", "must be positive");
        }
        if p.start >= n {
            return input(
                "start",
                format!("waypoint {} out of range (N = {n})", p.start),
            );
        }
        if k > 16 {
            return input("objects", "more than 16 extra objects");
        }
        let combos = n
            .checked_pow(k as u32 + 1)
            .filter(|&c| c.saturating_mul(n) < (1 << 22));
        let Some(combos) = combos else {
            return input(
                "objects",
                format!("N^(k+1) x N states is too large for N = {n}, k = {k}"),
            );
        };
        let ns = combos * n + 1;
        let terminal = ns - 1;
        let here = p.termination == Termination::Here;
        let na = if here { n + 1 } else { 2 * n };
        let n_joint = 1usize << (k + 1);
        let npos = if p.observe_robot { n } else { 1 };
        let no = n_joint * npos + 1;
        let not_applicable = (n_joint * npos) as u32;

        // Names.
        let mut state_names = Vec::with_capacity(ns);
        for c in 0..combos {
            let locs = decode_locs(c, n, k);
            for r in 0..n {
                let mut s = format!("t{}", locs[0]);
                for x in &locs[1..] {
                    s.push_str(&format!("_x{x}"));
                }
                s.push_str(&format!("_r{r}"));
                state_names.push(s);
            }
        }
        state_names.push("terminal".to_string());
        let action_names: Vec<String> = if here {
            (0..n)
                .map(|j| format!("go_{j}"))
                .chain(std::iter::once("terminate".to_string()))
                .collect()
        } else {
            (0..n)
                .map(|j| format!("go_{j}"))
                .chain((0..n).map(|j| format!("report_{j}")))
                .collect()
        };
        let mut base_names = Vec::with_capacity(n_joint);
        if k == 0 {
            base_names.extend(["Detected".to_string(), "NotDetected".to_string()]);
        } else {
            for m in 0..n_joint {
                let mut s = String::new();
                for i in 0..=k {
                    let det = m & (1 << i) == 0;
                    if i > 0 {
                        s.push('-');
                    }
                    s.push_str(&if i == 0 {
                        "t".to_string()
                    } else {
                        format!("x{i}")
                    });
                    s.push(if det { 'D' } else { 'N' });
                }
                base_names.push(s);
            }
        }
        let mut observation_names = Vec::with_capacity(no);
        for b in &base_names {
            if npos == 1 {
                observation_names.push(b.clone());
            } else {
                observation_names.extend((0..n).map(|r| format!("{b}_r{r}")));
            }
        }
        observation_names.push("NotApplicable".to_string());

        let rates: Vec<(f64, f64)> = std::iter::once((p.tpr, p.fpr))
            .chain(objects.iter().map(|o| (o.tpr, o.fpr)))
            .collect();
        let mut transitions = Vec::with_capacity(na);
        let mut observations = Vec::with_capacity(na);
        let mut rewards = vec![0.0; na * ns];
        // go_j
        for j in 0..n {
            let mut t_rows = Vec::with_capacity(ns);
            for s in 0..ns {
                if s == terminal {
                    t_rows.push(vec![(terminal as u32, 1.0)]);
                    continue;
                }
                let r = s % n;
                let base = s - r;
                let moves = j != r && graph.neighbours[r].contains(&j);
                let row = if moves && p.p_move >= 1.0 {
                    vec![((base + j) as u32, 1.0)]
                } else if moves && p.p_move > 0.0 {
                    let mut row = vec![
                        ((base + r) as u32, 1.0 - p.p_move),
                        ((base + j) as u32, p.p_move),
                    ];
                    row.sort_by_key(|e| e.0);
                    row
                } else {
                    vec![(s as u32, 1.0)]
                };
                t_rows.push(row);
                rewards[j * ns + s] = if j == r {
                    -p.stay_cost
                } else {
                    -p.move_cost * graph.distance[r][j] / p.unit_distance
                };
            }
            transitions.push(Csr::from_rows(ns, t_rows));
            // Observation after arriving at s' (depends on s' only).
            let mut o_rows = Vec::with_capacity(ns);
            for sp in 0..ns {
                if sp == terminal {
                    o_rows.push(vec![(not_applicable, 1.0)]);
                    continue;
                }
                let r = sp % n;
                let locs = decode_locs(sp / n, n, k);
                let mut row = Vec::with_capacity(n_joint);
                for m in 0..n_joint {
                    let mut pr = 1.0;
                    for (i, &(tpr, fpr)) in rates.iter().enumerate() {
                        let pd = if locs[i] == r { tpr } else { fpr };
                        pr *= if m & (1 << i) == 0 { pd } else { 1.0 - pd };
                    }
                    if pr > 0.0 {
                        let pos = if npos == 1 { 0 } else { r };
                        row.push(((m * npos + pos) as u32, pr));
                    }
                }
                o_rows.push(row);
            }
            observations.push(Csr::from_rows(no, o_rows));
        }
        // terminate (the robot's own waypoint)
        if here {
            let a = n;
            transitions.push(Csr::from_rows(ns, vec![vec![(terminal as u32, 1.0)]; ns]));
            observations.push(Csr::from_rows(no, vec![vec![(not_applicable, 1.0)]; ns]));
            for s in 0..terminal {
                let target = (s / n) / combos_div(n, k);
                rewards[a * ns + s] = if target == s % n {
                    p.correct_report
                } else {
                    p.wrong_report
                };
            }
        }
        // report_j
        for j in (0..n).filter(|_| !here) {
            let a = n + j;
            transitions.push(Csr::from_rows(ns, vec![vec![(terminal as u32, 1.0)]; ns]));
            observations.push(Csr::from_rows(no, vec![vec![(not_applicable, 1.0)]; ns]));
            for s in 0..terminal {
                let target = (s / n) / combos_div(n, k);
                rewards[a * ns + s] = if target == j {
                    p.correct_report
                } else {
                    p.wrong_report
                };
            }
        }
        // Initial belief: uniform over target and objects, robot at start.
        let idx: Vec<u32> = (0..combos).map(|c| (c * n + p.start) as u32).collect();
        let val = vec![1.0 / combos as f64; combos];
        let pomdp = Pomdp::new(PomdpParts {
            discount: p.discount,
            state_names,
            action_names,
            observation_names,
            transitions,
            observations,
            rewards,
            initial: SparseVec { dim: ns, idx, val },
        })?;
        Ok(TargetSearchModel {
            pomdp,
            n,
            k,
            graph: graph.clone(),
            start: p.start,
            npos,
            termination: p.termination,
        })
    }

    /// Sweep controllers that seed the solver's lower bound: visit every waypoint on a
    /// nearest-neighbour tour from the start (moving only between neighbours), sweep back and
    /// repeat; on a target detection either look once more and report if it is confirmed, or
    /// report at once. Their values are exact, so they are valid lower bounds.
    #[allow(clippy::needless_range_loop)] // next[node][observation]
    pub fn sweep_controllers(&self) -> Vec<FiniteStateController> {
        let cycle = self.sweep_cycle();
        let l = cycle.len();
        let no = self.pomdp.num_observations();
        let mut out = Vec::new();
        for confirm in [true, false] {
            let (mv, cf, rp) = (|i: usize| 3 * i, |i: usize| 3 * i + 1, |i: usize| 3 * i + 2);
            let mut actions = vec![0; 3 * l + 1];
            let mut next = vec![vec![0; no]; 3 * l + 1];
            let on_detect = |i: usize| if confirm { cf(i) } else { rp(i) };
            for i in 0..l {
                let j = (i + 1) % l;
                actions[mv(i)] = self.go(cycle[j]);
                actions[cf(i)] = self.go(cycle[i]);
                actions[rp(i)] = self.report(cycle[i]);
                for o in 0..no {
                    let det = self.target_detected(o) == Some(true);
                    // A move seen to fail (robot still at c_i) is retried.
                    let stuck =
                        l > 1 && self.observed_robot(o) == Some(cycle[i]) && cycle[j] != cycle[i];
                    next[mv(i)][o] = match (stuck, det) {
                        (true, true) => on_detect(i),
                        (true, false) => mv(i),
                        (false, true) => on_detect(j),
                        (false, false) => mv(j),
                    };
                    next[cf(i)][o] = if det { rp(i) } else { mv(i) };
                    next[rp(i)][o] = rp(i);
                }
            }
            let look = 3 * l;
            actions[look] = self.go(cycle[0]);
            for o in 0..no {
                next[look][o] = if self.target_detected(o) == Some(true) {
                    on_detect(0)
                } else {
                    mv(0)
                };
            }
            out.push(FiniteStateController { actions, next });
        }
        out
    }

    /// The sweep: the tour's waypoints joined by neighbour-to-neighbour paths, then back.
    fn sweep_cycle(&self) -> Vec<usize> {
        let n = self.n;
        let g = &self.graph;
        let mut visited = vec![false; n];
        let mut seq = vec![self.start];
        visited[self.start] = true;
        let mut cur = self.start;
        loop {
            // Shortest neighbour paths from cur (Dijkstra, n is small).
            let mut dist = vec![f64::INFINITY; n];
            let mut prev = vec![usize::MAX; n];
            let mut done = vec![false; n];
            dist[cur] = 0.0;
            for _ in 0..n {
                let Some(u) = (0..n)
                    .filter(|&u| !done[u] && dist[u].is_finite())
                    .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
                else {
                    break;
                };
                done[u] = true;
                for &v in &g.neighbours[u] {
                    let d = dist[u] + g.distance[u][v].max(1e-9);
                    if d < dist[v] {
                        dist[v] = d;
                        prev[v] = u;
                    }
                }
            }
            let Some(target) = (0..n)
                .filter(|&v| !visited[v] && dist[v].is_finite())
                .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
            else {
                break;
            };
            let mut path = vec![target];
            while let Some(&p) = path.last().map(|v| &prev[*v]) {
                if p == cur || p == usize::MAX {
                    break;
                }
                path.push(p);
            }
            path.reverse();
            for &v in &path {
                visited[v] = true;
                seq.push(v);
            }
            cur = target;
        }
        let m = seq.len();
        if m > 1 {
            for i in (1..m - 1).rev() {
                seq.push(seq[i]);
            }
        }
        seq
    }

    /// A solver for this model with its lower bound seeded by [`Self::sweep_controllers`].
    pub fn solver(&self, opts: SolveOptions) -> Result<Solver<'_>, SolveError> {
        let mut s = Solver::new(&self.pomdp, opts)?;
        for c in self.sweep_controllers() {
            s.seed_controller(&c)
                .map_err(|e| SolveError::Option(e.to_string()))?;
        }
        Ok(s)
    }

    /// Solves the model (seeded solver) within the options' limits.
    pub fn solve(&self, opts: &SolveOptions) -> Result<(AlphaPolicy, SolveReport), SolveError> {
        let mut s = self.solver(opts.clone())?;
        let r = s.run(Budget::default());
        Ok((s.policy(), r))
    }

    /// The POMDP.
    pub fn pomdp(&self) -> &Pomdp {
        &self.pomdp
    }
    /// Consumes the description, keeping the POMDP.
    pub fn into_pomdp(self) -> Pomdp {
        self.pomdp
    }
    /// Number of waypoints N.
    /// The waypoints, their adjacency and path distances the model was built on.
    pub fn graph(&self) -> &WaypointGraph {
        &self.graph
    }

    pub fn num_waypoints(&self) -> usize {
        self.n
    }
    /// Number of extra objects k.
    pub fn num_objects(&self) -> usize {
        self.k
    }
    /// Index of the terminal state.
    pub fn terminal(&self) -> usize {
        self.pomdp.num_states() - 1
    }
    /// State index of (target, objects, robot); `objects.len()` must be k.
    pub fn state_index(&self, target: usize, objects: &[usize], robot: usize) -> Option<usize> {
        if objects.len() != self.k
            || target >= self.n
            || robot >= self.n
            || objects.iter().any(|&x| x >= self.n)
        {
            return None;
        }
        let mut c = target;
        for &x in objects {
            c = c * self.n + x;
        }
        Some(c * self.n + robot)
    }
    /// Decodes a state (None for the terminal state or out of range).
    pub fn decode_state(&self, s: usize) -> Option<SearchState> {
        if s >= self.terminal() {
            return None;
        }
        let locs = decode_locs(s / self.n, self.n, self.k);
        Some(SearchState {
            target: locs[0],
            objects: locs[1..].to_vec(),
            robot: s % self.n,
        })
    }
    /// Action index of `go_j`.
    pub fn go(&self, j: usize) -> usize {
        j
    }
    /// How the model's episodes end.
    pub fn termination(&self) -> Termination {
        self.termination
    }
    /// Action index of `report_j`; under [`Termination::Here`] the `terminate` action, which
    /// reports j only when the robot stands at j.
    pub fn report(&self, j: usize) -> usize {
        match self.termination {
            Termination::Anywhere => self.n + j,
            Termination::Here => {
                let _ = j;
                self.n
            }
        }
    }
    /// Action index of `terminate` (None under [`Termination::Anywhere`]).
    pub fn terminate(&self) -> Option<usize> {
        (self.termination == Termination::Here).then_some(self.n)
    }
    /// What action `a` does, for models built with [`Termination::Anywhere`]. Under
    /// [`Termination::Here`] `terminate` reports the robot's waypoint, which only
    /// [`Self::decode_action_at`] knows: this returns None for it.
    pub fn decode_action(&self, a: usize) -> Option<SearchAction> {
        if a < self.n {
            Some(SearchAction::Go(a))
        } else if self.termination == Termination::Anywhere && a < 2 * self.n {
            Some(SearchAction::Report(a - self.n))
        } else {
            None
        }
    }
    /// What action `a` does with the robot at waypoint `robot`: for both terminations,
    /// `Report(j)` is the waypoint reported (`robot` itself for `terminate`).
    pub fn decode_action_at(&self, a: usize, robot: usize) -> Option<SearchAction> {
        match self.termination {
            Termination::Here if a == self.n && robot < self.n => Some(SearchAction::Report(robot)),
            _ => self.decode_action(a),
        }
    }
    /// Observation index of a joint detection outcome (`detected[0]` is the target, then the
    /// extra objects) with the robot at `robot` (ignored unless the model observes the robot);
    /// for k = 0, `[true]` is Detected and `[false]` NotDetected.
    pub fn observation(&self, detected: &[bool], robot: usize) -> Option<usize> {
        if detected.len() != self.k + 1 || robot >= self.n {
            return None;
        }
        let m: usize = detected
            .iter()
            .enumerate()
            .map(|(i, &d)| if d { 0 } else { 1 << i })
            .sum();
        Some(m * self.npos + if self.npos == 1 { 0 } else { robot })
    }
    /// The NotApplicable observation.
    pub fn not_applicable(&self) -> usize {
        (1 << (self.k + 1)) * self.npos
    }
    /// Whether observation `o` reports the target as detected (None for NotApplicable).
    pub fn target_detected(&self, o: usize) -> Option<bool> {
        if o >= self.not_applicable() {
            None
        } else {
            Some((o / self.npos) & 1 == 0)
        }
    }
    /// The robot's waypoint carried by observation `o` (models built with `observe_robot`).
    pub fn observed_robot(&self, o: usize) -> Option<usize> {
        (self.npos > 1 && o < self.not_applicable()).then_some(o % self.npos)
    }
    /// The full belief for a belief over the target's location (`S^E`) with the robot localised
    /// at `robot`; extra objects (H-2) are uniform and independent.
    pub fn full_belief(
        &self,
        target: &[f64],
        robot: usize,
    ) -> Result<SparseVec, TargetSearchError> {
        if target.len() != self.n {
            return input(
                "target belief",
                format!("{} entries for {} waypoints", target.len(), self.n),
            );
        }
        if robot >= self.n {
            return input("robot", format!("waypoint {robot} out of range"));
        }
        let rest = self.n.pow(self.k as u32);
        let w = 1.0 / rest as f64;
        let mut dense = vec![0.0; self.pomdp.num_states()];
        for (e, &pe) in target.iter().enumerate() {
            if !(pe.is_finite() && pe >= 0.0) {
                return input(
                    format!("target belief[{e}]"),
                    format!("{pe} is not a probability"),
                );
            }
            for x in 0..rest {
                dense[(e * rest + x) * self.n + robot] = pe * w;
            }
        }
        Ok(SparseVec::from_dense(&dense))
    }
    /// The marginal over the target's location of a full belief (terminal mass is dropped).
    pub fn target_marginal(&self, full: &SparseVec) -> Vec<f64> {
        let mut m = vec![0.0; self.n];
        let div = combos_div(self.n, self.k) * self.n;
        for (s, v) in full.iter() {
            if s < self.terminal() {
                m[s / div] += v;
            }
        }
        m
    }
}

/// N^k: how many (object locations) combinations share one target location.
fn combos_div(n: usize, k: usize) -> usize {
    n.pow(k as u32)
}

/// Locations (target, x_1..x_k) from the combination index.
fn decode_locs(mut c: usize, n: usize, k: usize) -> Vec<usize> {
    let mut locs = vec![0; k + 1];
    for i in (0..=k).rev() {
        locs[i] = c % n;
        c /= n;
    }
    locs
}
