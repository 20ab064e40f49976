//! A point-based POMDP solver in the SARSOP/HSVI2 family.
//!
//! * Lower bound: a set of alpha vectors, initialised with the blind (fixed-action) policies
//!   `alpha_a = R_a + gamma T_a alpha_a` (iterated from the constant `min_s R(s,a) / (1 - gamma)`,
//!   so every iterate is a valid bound), improved by point-based backups at sampled beliefs.
//! * Upper bound: the fast informed bound (FIB), computed after a QMDP pass (both iterated from
//!   `R_max / (1 - gamma)`, so stopping early still leaves a valid bound). It is used twice: its
//!   Q-vectors (`V*(b) <= max_a b . Q_a`) and its corner values, which anchor the sawtooth
//!   interpolation over belief/value points; the bound at a belief is the smaller of the two.
//! * Sampling: depth-first trials from `b0`; at each belief the action with the largest upper
//!   Q-value and the observation with the largest weighted excess uncertainty
//!   `p(o | b, a) * (gap(b') - eps * gamma^-(t+1))`; a trial stops where the gap is below
//!   `eps * gamma^-t`, with `eps = trial_improvement * gap(b0)` (SARSOP's trial improvement
//!   factor, HSVI2's termination). Every other trial follows the lower bound's greedy action
//!   instead ([`SolveOptions::lower_bound_trial_every`]): on search problems with a cheap
//!   "look again" action the optimistic trials alone leave the lower bound (the policy) behind
//!   for a long time. Both bounds are backed up along the path on the way back.
//! * The belief tree is kept: children of a belief (per action and observation) are computed
//!   once; identical beliefs reached along different paths share a node (hashed).
//! * Pruning: a new vector that does not improve the value at its belief is dropped; vectors
//!   pointwise dominated by a new one are retired; periodically, vectors that are not the best at
//!   any belief of the tree (no witness) are removed. Upper-bound points are only added when they
//!   lower the interpolated value.
//!
//! What is simplified relative to SARSOP: no learned value prediction for selective deep
//! sampling (the L/U target levels), no alpha-vector "delayed" pruning by belief-bound
//! comparison of the whole tree, corner upper-bound values stay at FIB. Sparsity: per `(a, o)`
//! the matrix `M_ao(s, s') = T(s, a, s') O(s', a, o)` is precomputed in CSR form; beliefs are
//! sparse; alpha vectors are dense (`|S|` values).
//!
//! Determinism: all iteration orders are fixed and ties go to the lowest index; with
//! `max_backups` (and no time limit) two runs give identical policies.

use crate::controller::{ControllerError, FiniteStateController};
use crate::model::Pomdp;
use crate::policy::{AlphaPolicy, AlphaVector};
use crate::sparse::{Csr, SparseVec};
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Solver options.
#[derive(Debug, Clone)]
pub struct SolveOptions {
    /// Stop when `UB(b0) - LB(b0) <= precision` (SARSOP's default is 1e-3).
    pub precision: f64,
    /// Wall-clock limit (checked between backups).
    pub time_limit: Option<Duration>,
    /// Limit on point-based backups: a fully deterministic budget.
    pub max_backups: Option<u64>,
    /// Each trial aims to shrink the root gap to this fraction of its current value.
    pub trial_improvement: f64,
    /// Deepest trial.
    pub max_depth: usize,
    /// Every `k`-th trial follows the lower bound's greedy actions instead of the upper
    /// bound's (0 = never). Upper-bound trials alone explore optimistic actions (e.g. cheap
    /// repeated looks) for a long time before the lower bound of the actual search improves.
    pub lower_bound_trial_every: u64,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            precision: 1e-3,
            time_limit: None,
            max_backups: None,
            trial_improvement: 0.5,
            max_depth: 2000,
            lower_bound_trial_every: 2,
        }
    }
}

/// The outcome of a solve (bounds at the initial belief).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SolveReport {
    pub lower_bound: f64,
    pub upper_bound: f64,
    pub time_s: f64,
    pub alpha_vectors: usize,
    pub converged: bool,
    pub backups: u64,
    pub trials: u64,
    pub belief_nodes: usize,
    pub upper_bound_points: usize,
}

/// Errors of the solver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Point-based bounds need a discount below 1.
    #[error("the solver needs a discount below 1 (model has {0})")]
    Discount(f64),
    /// Options out of range.
    #[error("bad solver option: {0}")]
    Option(String),
}

/// A budget for [`Solver::run`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Budget {
    pub time: Option<Duration>,
    pub backups: Option<u64>,
}

struct Alpha {
    id: u64,
    action: usize,
    values: Vec<f64>,
    dead: bool,
}

struct UbPoint {
    b: SparseVec,
    /// `v - corner . b` (< 0).
    delta: f64,
}

struct Kids {
    reward: f64,
    /// (observation, probability, child node)
    obs: Vec<(u32, f64, u32)>,
}

struct Node {
    b: SparseVec,
    kids: Option<Vec<Kids>>,
    lb: f64,
    lb_seen: u64,
    lb_epoch: u64,
    ub: f64,
    ub_seen: usize,
}

/// The solver state; keep it to continue solving with a larger budget.
pub struct Solver<'m> {
    model: &'m Pomdp,
    opts: SolveOptions,
    gamma: f64,
    m: Vec<Csr>,
    corner: Vec<f64>,
    /// FIB Q-vectors `Q_a(.)`, kept as an upper-bound "alpha" set: `V*(b) <= max_a b . Q_a`.
    fib: Vec<Vec<f64>>,
    alphas: Vec<Alpha>,
    next_id: u64,
    epoch: u64,
    live_after_prune: usize,
    points: Vec<UbPoint>,
    nodes: Vec<Node>,
    index: HashMap<u64, Vec<u32>>,
    backups: u64,
    trials: u64,
    elapsed: Duration,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
}

fn belief_hash(b: &SparseVec) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for (i, v) in b.iter() {
        let q = (v * 1e9).round() as i64 as u64;
        for x in [i as u64, q] {
            h ^= x;
            h = h.wrapping_mul(0x100000001b3);
            h ^= h >> 29;
        }
    }
    h
}

fn same_belief(a: &SparseVec, b: &SparseVec) -> bool {
    a.idx == b.idx
        && a.val
            .iter()
            .zip(&b.val)
            .all(|(x, y)| (x - y).abs() <= 1e-12)
}

impl<'m> Solver<'m> {
    /// Precomputes the `(a, o)` matrices and both initial bounds.
    #[allow(clippy::needless_range_loop)] // rows are indexed by (observation, state)
    pub fn new(model: &'m Pomdp, opts: SolveOptions) -> Result<Self, SolveError> {
        let start = Instant::now();
        let gamma = model.discount();
        if gamma >= 1.0 {
            return Err(SolveError::Discount(gamma));
        }
        if !(opts.precision.is_finite() && opts.precision > 0.0) {
            return Err(SolveError::Option(format!(
                "precision {} must be positive",
                opts.precision
            )));
        }
        if !(opts.trial_improvement > 0.0 && opts.trial_improvement < 1.0) {
            return Err(SolveError::Option(
                "trial_improvement must be in (0, 1)".into(),
            ));
        }
        let (ns, na, no) = (
            model.num_states(),
            model.num_actions(),
            model.num_observations(),
        );
        // M_ao(s, s') = T(s,a,s') O(s',a,o).
        let mut m = Vec::with_capacity(na * no);
        for a in 0..na {
            let t = model.transition(a);
            let om = model.observation(a);
            let mut rows: Vec<Vec<Vec<(u32, f64)>>> = vec![vec![Vec::new(); ns]; no];
            for s in 0..ns {
                let (tix, tv) = t.row(s);
                for (&sp, &p) in tix.iter().zip(tv) {
                    let (oix, ov) = om.row(sp as usize);
                    for (&o, &q) in oix.iter().zip(ov) {
                        rows[o as usize][s].push((sp, p * q));
                    }
                }
            }
            for r in rows {
                m.push(Csr::from_rows(ns, r));
            }
        }
        let mut solver = Solver {
            model,
            opts,
            gamma,
            m,
            corner: Vec::new(),
            fib: Vec::new(),
            alphas: Vec::new(),
            next_id: 0,
            epoch: 0,
            live_after_prune: 0,
            points: Vec::new(),
            nodes: Vec::new(),
            index: HashMap::new(),
            backups: 0,
            trials: 0,
            elapsed: Duration::ZERO,
            scratch: vec![0.0; ns],
            scratch2: vec![0.0; ns],
        };
        solver.init_lower();
        solver.init_upper();
        let root = model.initial_belief().clone();
        solver.node_for(root);
        solver.elapsed = start.elapsed();
        Ok(solver)
    }

    fn init_lower(&mut self) {
        let model = self.model;
        let ns = model.num_states();
        let g = self.gamma;
        let mut next = vec![0.0; ns];
        for a in 0..model.num_actions() {
            let r = model.rewards(a);
            let rmin = r.iter().cloned().fold(f64::INFINITY, f64::min);
            let mut alpha = vec![rmin / (1.0 - g); ns];
            let t = model.transition(a);
            for _ in 0..5000 {
                t.mul_dense(&alpha, &mut next);
                let mut change: f64 = 0.0;
                for s in 0..ns {
                    let v = r[s] + g * next[s];
                    change = change.max((v - alpha[s]).abs());
                    alpha[s] = v;
                }
                if change < 1e-9 {
                    break;
                }
            }
            self.add_alpha_raw(a, alpha);
        }
        // Drop blind vectors dominated by another one.
        for i in 0..self.alphas.len() {
            for j in 0..self.alphas.len() {
                if i != j && !self.alphas[j].dead && !self.alphas[i].dead {
                    let (vi, vj) = (&self.alphas[i].values, &self.alphas[j].values);
                    if vj.iter().zip(vi).all(|(x, y)| x >= y) && (vj != vi || j < i) {
                        self.alphas[i].dead = true;
                    }
                }
            }
        }
        self.alphas.retain(|a| !a.dead);
        self.live_after_prune = self.alphas.len();
    }

    fn add_alpha_raw(&mut self, action: usize, values: Vec<f64>) {
        self.alphas.push(Alpha {
            id: self.next_id,
            action,
            values,
            dead: false,
        });
        self.next_id += 1;
    }

    fn init_upper(&mut self) {
        let model = self.model;
        let (ns, na, no) = (
            model.num_states(),
            model.num_actions(),
            model.num_observations(),
        );
        let g = self.gamma;
        let rmax = (0..na)
            .flat_map(|a| model.rewards(a).iter().cloned())
            .fold(f64::NEG_INFINITY, f64::max);
        let top = rmax / (1.0 - g);
        // QMDP (Gauss-Seidel from above).
        let mut v = vec![top; ns];
        for _ in 0..100_000 {
            let mut change: f64 = 0.0;
            for s in 0..ns {
                let mut best = f64::NEG_INFINITY;
                for a in 0..na {
                    let (ix, vs) = model.transition(a).row(s);
                    let mut acc = 0.0;
                    for (&sp, &p) in ix.iter().zip(vs) {
                        acc += p * v[sp as usize];
                    }
                    best = best.max(model.reward(s, a) + g * acc);
                }
                change = change.max((v[s] - best).abs());
                v[s] = best;
            }
            if change < 1e-9 * (1.0 + top.abs()) {
                break;
            }
        }
        // FIB, in place, starting from the QMDP Q-values.
        let mut q = vec![0.0; na * ns];
        for a in 0..na {
            let (t, r) = (model.transition(a), model.rewards(a));
            for s in 0..ns {
                let (ix, vs) = t.row(s);
                q[a * ns + s] = r[s]
                    + g * ix
                        .iter()
                        .zip(vs)
                        .map(|(&sp, &p)| p * v[sp as usize])
                        .sum::<f64>();
            }
        }
        let work: usize = self.m.iter().map(Csr::nnz).sum::<usize>() * na;
        let max_iter = (4e9 / (work as f64 + 1.0)).clamp(20.0, 3000.0) as usize;
        for _ in 0..max_iter {
            let mut change: f64 = 0.0;
            for a in 0..na {
                let r = model.rewards(a);
                for s in 0..ns {
                    let mut total = 0.0;
                    for o in 0..no {
                        let (ix, vs) = self.m[a * no + o].row(s);
                        if ix.is_empty() {
                            continue;
                        }
                        let mut best = f64::NEG_INFINITY;
                        for a2 in 0..na {
                            let qa = &q[a2 * ns..(a2 + 1) * ns];
                            let mut acc = 0.0;
                            for (&sp, &p) in ix.iter().zip(vs) {
                                acc += p * qa[sp as usize];
                            }
                            best = best.max(acc);
                        }
                        total += best;
                    }
                    let nv = r[s] + g * total;
                    change = change.max((q[a * ns + s] - nv).abs());
                    q[a * ns + s] = nv;
                }
            }
            if change < 1e-9 * (1.0 + top.abs()) {
                break;
            }
        }
        self.corner = (0..ns)
            .map(|s| {
                (0..na)
                    .map(|a| q[a * ns + s])
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        // Keep the FIB vectors that are not pointwise dominated by another one.
        let vecs: Vec<Vec<f64>> = (0..na).map(|a| q[a * ns..(a + 1) * ns].to_vec()).collect();
        for (i, v) in vecs.iter().enumerate() {
            let dominated = vecs
                .iter()
                .enumerate()
                .any(|(j, w)| j != i && w.iter().zip(v).all(|(x, y)| x >= y) && (w != v || j < i));
            if !dominated {
                self.fib.push(v.clone());
            }
        }
    }

    fn node_for(&mut self, b: SparseVec) -> u32 {
        let h = belief_hash(&b);
        if let Some(list) = self.index.get(&h) {
            for &id in list {
                if same_belief(&self.nodes[id as usize].b, &b) {
                    return id;
                }
            }
        }
        let id = self.nodes.len() as u32;
        // FIB: V*(b) <= max_a b . Q_a, which is never above the corner interpolation.
        let ub = self
            .fib
            .iter()
            .map(|q| b.dot(q))
            .fold(f64::NEG_INFINITY, f64::max)
            .min(b.dot(&self.corner));
        self.nodes.push(Node {
            b,
            kids: None,
            lb: f64::NEG_INFINITY,
            lb_seen: 0,
            lb_epoch: u64::MAX,
            ub,
            ub_seen: 0,
        });
        self.index.entry(h).or_default().push(id);
        id
    }

    /// Current lower bound at node (incremental over vectors added since the last look).
    fn lower(&mut self, id: u32) -> f64 {
        let node = &mut self.nodes[id as usize];
        let from = if node.lb_epoch == self.epoch {
            self.alphas.partition_point(|a| a.id < node.lb_seen)
        } else {
            node.lb = f64::NEG_INFINITY;
            0
        };
        for a in &self.alphas[from..] {
            if a.dead {
                continue;
            }
            let v = node.b.dot(&a.values);
            if v > node.lb {
                node.lb = v;
            }
        }
        node.lb_seen = self.next_id;
        node.lb_epoch = self.epoch;
        node.lb
    }

    /// Index of the best live alpha vector for a belief (ties: lowest index).
    fn best_alpha(&self, b: &SparseVec) -> usize {
        let mut best = (0, f64::NEG_INFINITY);
        for (i, a) in self.alphas.iter().enumerate() {
            if a.dead {
                continue;
            }
            let v = b.dot(&a.values);
            if v > best.1 {
                best = (i, v);
            }
        }
        best.0
    }

    /// Sawtooth upper bound at node (incremental over new points).
    fn upper(&mut self, id: u32) -> f64 {
        let ns_scratch = &mut self.scratch;
        let node = &mut self.nodes[id as usize];
        if node.ub_seen == self.points.len() {
            return node.ub;
        }
        for (i, v) in node.b.iter() {
            ns_scratch[i] = v;
        }
        let base = node.b.dot(&self.corner);
        let mut ub = node.ub;
        for p in &self.points[node.ub_seen..] {
            let mut phi = f64::INFINITY;
            for (s, x) in p.b.iter() {
                let r = ns_scratch[s] / x;
                if r < phi {
                    phi = r;
                    if phi == 0.0 {
                        break;
                    }
                }
            }
            let v = base + p.delta * phi;
            if v < ub {
                ub = v;
            }
        }
        for (i, _) in node.b.iter() {
            ns_scratch[i] = 0.0;
        }
        node.ub = ub;
        node.ub_seen = self.points.len();
        ub
    }

    fn expand(&mut self, id: u32) {
        if self.nodes[id as usize].kids.is_some() {
            return;
        }
        let model = self.model;
        let (na, no) = (model.num_actions(), model.num_observations());
        let b = self.nodes[id as usize].b.clone();
        let mut kids = Vec::with_capacity(na);
        let mut touched: Vec<u32> = Vec::new();
        for a in 0..na {
            let reward = b.dot(model.rewards(a));
            // Predicted distribution over s'.
            let t = model.transition(a);
            touched.clear();
            for (s, p) in b.iter() {
                let (ix, vs) = t.row(s);
                for (&sp, &q) in ix.iter().zip(vs) {
                    let cell = &mut self.scratch2[sp as usize];
                    if *cell == 0.0 {
                        touched.push(sp);
                    }
                    *cell += p * q;
                    if *cell == 0.0 {
                        *cell = f64::MIN_POSITIVE;
                    }
                }
            }
            touched.sort_unstable();
            let om = model.observation(a);
            let mut per_obs: Vec<SparseVec> = (0..no).map(|_| SparseVec::zeros(b.dim)).collect();
            for &sp in &touched {
                let pr = self.scratch2[sp as usize];
                self.scratch2[sp as usize] = 0.0;
                let (oix, ov) = om.row(sp as usize);
                for (&o, &q) in oix.iter().zip(ov) {
                    let x = pr * q;
                    if x > 0.0 {
                        per_obs[o as usize].idx.push(sp);
                        per_obs[o as usize].val.push(x);
                    }
                }
            }
            let mut obs = Vec::new();
            for (o, mut child) in per_obs.into_iter().enumerate() {
                let p = child.sum();
                if p <= 1e-300 {
                    continue;
                }
                child.scale(1.0 / p);
                let cid = self.node_for(child);
                obs.push((o as u32, p, cid));
            }
            kids.push(Kids { reward, obs });
        }
        self.nodes[id as usize].kids = Some(kids);
    }

    /// Q-values at a node from both bounds: (lower, upper) per action.
    fn q_values(&mut self, id: u32) -> (Vec<f64>, Vec<f64>) {
        self.expand(id);
        let kids = self.nodes[id as usize].kids.take().expect("expanded");
        let mut ql = Vec::with_capacity(kids.len());
        let mut qu = Vec::with_capacity(kids.len());
        for k in &kids {
            let (mut l, mut u) = (0.0, 0.0);
            for &(_, p, c) in &k.obs {
                l += p * self.lower(c);
                u += p * self.upper(c);
            }
            ql.push(k.reward + self.gamma * l);
            qu.push(k.reward + self.gamma * u);
        }
        self.nodes[id as usize].kids = Some(kids);
        (ql, qu)
    }

    /// Point-based backup of both bounds at a node.
    fn backup(&mut self, id: u32) {
        let (ql, qu) = self.q_values(id);
        self.backups += 1;
        // Upper bound: add a point when it improves the interpolation.
        let ub_new = qu.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let ub_old = self.upper(id);
        if ub_new < ub_old - 1e-12 * (1.0 + ub_old.abs()) {
            let b = self.nodes[id as usize].b.clone();
            let delta = ub_new - b.dot(&self.corner);
            if delta < 0.0 {
                self.points.push(UbPoint { b, delta });
            }
        }
        // Lower bound: build the vector for the best lower-bound action only.
        let mut a_best = 0;
        for (a, &v) in ql.iter().enumerate() {
            if v > ql[a_best] {
                a_best = a;
            }
        }
        let lb_old = self.lower(id);
        if ql[a_best] <= lb_old + 1e-12 * (1.0 + lb_old.abs()) {
            return;
        }
        let model = self.model;
        let (ns, no) = (model.num_states(), model.num_observations());
        let mut alpha: Vec<f64> = model.rewards(a_best).to_vec();
        let kids = self.nodes[id as usize].kids.take().expect("expanded");
        let b = self.nodes[id as usize].b.clone();
        let fallback = self.best_alpha(&b);
        let mut g = vec![0.0; ns];
        for o in 0..no {
            let mo = &self.m[a_best * no + o];
            if mo.nnz() == 0 {
                continue;
            }
            // Best vector for the child reached by o (if reachable), else the one best at b.
            let k = match kids[a_best].obs.iter().find(|e| e.0 as usize == o) {
                Some(&(_, _, c)) => self.best_alpha(&self.nodes[c as usize].b),
                None => fallback,
            };
            mo.mul_dense(&self.alphas[k].values, &mut g);
            for s in 0..ns {
                alpha[s] += self.gamma * g[s];
            }
        }
        self.nodes[id as usize].kids = Some(kids);
        self.insert_alpha(a_best, alpha, true);
    }

    fn insert_alpha(&mut self, action: usize, values: Vec<f64>, may_prune: bool) {
        // Dropped when some live vector dominates it pointwise.
        for a in &self.alphas {
            if !a.dead && a.values.iter().zip(&values).all(|(x, y)| x >= y) {
                return;
            }
        }
        for a in &mut self.alphas {
            if !a.dead && values.iter().zip(&a.values).all(|(x, y)| x >= y) {
                a.dead = true;
            }
        }
        self.add_alpha_raw(action, values);
        let live = self.alphas.iter().filter(|a| !a.dead).count();
        if may_prune && live > self.live_after_prune + self.live_after_prune / 2 + 16 {
            self.prune();
        }
    }

    /// Witness pruning: keep the vectors that are best at some belief of the tree (leaves
    /// included: their lower bounds feed their parents' backups).
    fn prune(&mut self) {
        let mut keep = vec![false; self.alphas.len()];
        for id in 0..self.nodes.len() {
            let k = self.best_alpha(&self.nodes[id].b);
            keep[k] = true;
        }
        let mut i = 0;
        self.alphas.retain(|a| {
            let k = keep[i] && !a.dead;
            i += 1;
            k
        });
        self.epoch += 1;
        self.live_after_prune = self.alphas.len();
    }

    /// Adds the value vectors of a finite-state controller to the lower bound (each is the
    /// value of a policy, hence a valid bound). Returns how many were kept (not dominated).
    pub fn seed_controller(
        &mut self,
        fsc: &FiniteStateController,
    ) -> Result<usize, ControllerError> {
        let values = fsc.evaluate(self.model)?;
        let before = self.next_id;
        for (n, v) in values.into_iter().enumerate() {
            self.insert_alpha(fsc.actions[n], v, false);
        }
        let kept = self
            .alphas
            .iter()
            .filter(|a| a.id >= before && !a.dead)
            .count();
        self.live_after_prune = self.alphas.iter().filter(|a| !a.dead).count();
        Ok(kept)
    }

    /// Lower and upper bound at the initial belief.
    pub fn bounds(&mut self) -> (f64, f64) {
        (self.lower(0), self.upper(0))
    }

    fn converged(&mut self) -> bool {
        let (l, u) = self.bounds();
        u - l <= self.opts.precision
    }

    /// Runs trials until the precision is met, or the budget (or the options' limits) run out.
    pub fn run(&mut self, budget: Budget) -> SolveReport {
        let start = Instant::now();
        let base_elapsed = self.elapsed;
        let total_backups = budget.backups.map(|b| self.backups + b);
        let time_cap = match (budget.time, self.opts.time_limit) {
            (Some(t), Some(l)) => Some(t.min(l.saturating_sub(base_elapsed))),
            (t, l) => t.or(l.map(|l| l.saturating_sub(base_elapsed))),
        };
        let backup_cap = match (total_backups, self.opts.max_backups) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let out_of_budget = |s: &Solver| {
            time_cap.is_some_and(|t| start.elapsed() >= t)
                || backup_cap.is_some_and(|b| s.backups >= b)
        };
        let mut stalled = 0;
        let mut last = self.bounds();
        while !self.converged() && !out_of_budget(self) && stalled < 500 {
            let (l, u) = self.bounds();
            let eps = (self.opts.trial_improvement * (u - l)).max(self.opts.precision * 0.5);
            self.trials += 1;
            let before = self.backups;
            let k = self.opts.lower_bound_trial_every;
            let by_lower = k > 0 && self.trials % k == 0;
            self.trial(eps, by_lower, &out_of_budget);
            if self.backups == before {
                // Nothing was sampled: back up the root so progress never stalls.
                self.backup(0);
            }
            let now = self.bounds();
            stalled = if now == last { stalled + 1 } else { 0 };
            last = now;
        }
        self.elapsed = base_elapsed + start.elapsed();
        self.report()
    }

    fn trial(&mut self, eps: f64, by_lower: bool, stop: &dyn Fn(&Solver) -> bool) {
        let mut path: Vec<u32> = Vec::new();
        let mut id = 0u32;
        let mut thresh = eps;
        for _ in 0..self.opts.max_depth {
            let gap = self.upper(id) - self.lower(id);
            if gap <= thresh || stop(self) {
                break;
            }
            path.push(id);
            let (ql, qu) = self.q_values(id);
            let q = if by_lower { &ql } else { &qu };
            let mut a = 0;
            for (i, &v) in q.iter().enumerate() {
                if v > q[a] {
                    a = i;
                }
            }
            let next_thresh = thresh / self.gamma;
            let obs: Vec<(u32, f64, u32)> =
                self.nodes[id as usize].kids.as_ref().expect("expanded")[a]
                    .obs
                    .clone();
            let mut best: Option<(f64, u32)> = None;
            for (_, p, c) in obs {
                let excess = p * (self.upper(c) - self.lower(c) - next_thresh);
                if best.is_none_or(|(e, _)| excess > e) {
                    best = Some((excess, c));
                }
            }
            match best {
                Some((e, c)) if e > 0.0 => {
                    id = c;
                    thresh = next_thresh;
                }
                _ => break,
            }
        }
        for &n in path.iter().rev() {
            if stop(self) {
                break;
            }
            self.backup(n);
        }
    }

    /// The bounds and counters so far.
    pub fn report(&mut self) -> SolveReport {
        let (l, u) = self.bounds();
        SolveReport {
            lower_bound: l,
            upper_bound: u,
            time_s: self.elapsed.as_secs_f64(),
            alpha_vectors: self.alphas.iter().filter(|a| !a.dead).count(),
            converged: u - l <= self.opts.precision,
            backups: self.backups,
            trials: self.trials,
            belief_nodes: self.nodes.len(),
            upper_bound_points: self.points.len(),
        }
    }

    /// The lower-bound policy (live alpha vectors).
    pub fn policy(&self) -> AlphaPolicy {
        let vectors = self
            .alphas
            .iter()
            .filter(|a| !a.dead)
            .map(|a| AlphaVector {
                action: a.action,
                values: a.values.clone(),
            })
            .collect();
        AlphaPolicy::new(
            self.model.num_states(),
            self.model.action_names().to_vec(),
            vectors,
        )
        .expect("the solver always holds at least one valid vector")
    }

    /// The upper bound at an arbitrary belief (sawtooth over the stored points).
    pub fn upper_bound_at(&self, b: &SparseVec) -> f64 {
        let dense = b.to_dense();
        let base = b.dot(&self.corner);
        let mut ub = self
            .fib
            .iter()
            .map(|q| b.dot(q))
            .fold(f64::NEG_INFINITY, f64::max)
            .min(base);
        for p in &self.points {
            let phi =
                p.b.iter()
                    .map(|(s, x)| dense[s] / x)
                    .fold(f64::INFINITY, f64::min);
            ub = ub.min(base + p.delta * phi);
        }
        ub
    }
}

/// Solves a model with the given options; returns the lower-bound policy and the report.
pub fn solve(model: &Pomdp, opts: &SolveOptions) -> Result<(AlphaPolicy, SolveReport), SolveError> {
    let mut s = Solver::new(model, opts.clone())?;
    let report = s.run(Budget::default());
    Ok((s.policy(), report))
}
