//! A point-based POMDP solver in the SARSOP/HSVI2 family.
//!
//! * Lower bound: a set of alpha vectors, initialised with the blind (fixed-action) policies
//!   `alpha_a = R_a + gamma T_a alpha_a` (iterated from the constant `min_s R(s,a) / (1 - gamma)`,
//!   so every iterate is a valid bound), improved by point-based backups at sampled beliefs.
//! * Upper bound: the fast informed bound (FIB), computed after a QMDP pass (both iterated from
//!   `R_max / (1 - gamma)`, so stopping early still leaves a valid bound). It is used twice: its
//!   Q-vectors (`V*(b) <= max_a b . Q_a`) and its corner values, which anchor the sawtooth
//!   interpolation over belief/value points; the bound at a belief is the smaller of the two.
//!   An action whose observation can leave the belief unchanged (a self-loop, e.g. looking
//!   again where the target is known not to be) gets the fixed point of its backup,
//!   `(R + gamma sum_other p U) / (1 - gamma p_self)`, instead of one step of it: FIB rates
//!   such cheap looks as if they revealed the state, and one step at a time the optimism
//!   only fades by `1 - gamma p_self` per backup while trials keep going round the loop.
//! * Sampling: depth-first trials from `b0` in SARSOP's manner. At each belief the action
//!   with the largest upper Q-value and the observation with the largest weighted excess
//!   uncertainty `p(o | b, a) * (gap(b') - kappa eps gamma^-(t+1))`, with
//!   `eps = trial_improvement * gap(b0)`. SARSOP's target levels are carried down the path
//!   (`L_0 = L(b0)`, `U_0 = L(b0) + eps`, rescaled through each chosen action and observation
//!   with the siblings' bounds), and a trial stops where the gap is below
//!   `kappa eps gamma^-t` ([`SolveOptions::deep_sampling`]) or where the upper bound is below
//!   the lower-bound target (SARSOP's stop rule with its value prediction replaced by the
//!   upper bound). This samples deeper than HSVI2 where the lower bound lags, which is what
//!   the maze models (tiger-grid, Hallway, Hallway2) need. Every belief of the path is then
//!   backed up, deepest first. Every other trial follows the lower bound's greedy action
//!   ([`SolveOptions::lower_bound_trial_every`]): on search problems with a cheap "look
//!   again" action optimistic trials alone leave the policy behind for a long time. A trial
//!   that changed nothing would repeat itself (everything is deterministic), so the next one
//!   uses HSVI2's rule (`kappa = 1`, no targets), whose deepest backup always shrinks a gap.
//! * The belief tree is kept: children of a belief (per action and observation) are computed
//!   once; identical beliefs reached along different paths share a node (hashed). Each node
//!   caches its bounds incrementally (new vectors, new points) and the id of its best vector,
//!   so a backup reads the children's best vectors without scanning the set.
//! * Pruning: a new vector dominated pointwise is dropped and the vectors it dominates are
//!   retired; rarely (when the live set has doubled), vectors that are not the best at any
//!   backed-up belief are removed, except the blind-policy vectors (exact values of "do `a`
//!   forever", e.g. "report j now" in target search, which certain beliefs need even if no
//!   sampled belief was certain). The upper bound keeps one point per belief (a newer,
//!   lower value replaces the older), points are only added when they lower the bound, and
//!   each carries a support bitmask so that a point whose support is not inside the
//!   belief's is skipped with one test; the sawtooth scan stops a point as soon as its ratio
//!   cannot lower the bound.
//!
//! What is simplified relative to SARSOP: no learned value prediction (the upper bound
//! stands in), no belief-tree pruning by bound comparison, corner upper-bound values stay at
//! FIB. Sparsity: per `(a, o)` the matrix `M_ao(s, s') = T(s, a, s') O(s', a, o)` is
//! precomputed in CSR form; beliefs are sparse; alpha vectors are dense (`|S|` values).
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
    /// SARSOP's `kappa`: a trial stops where the gap is below `kappa * eps * gamma^-t` (or
    /// where the upper bound is below the lower-bound target); below 1 it samples deeper than
    /// HSVI's `eps * gamma^-t`, where the lower bound still has to catch up.
    pub deep_sampling: f64,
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
            deep_sampling: 0.5,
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
    /// Blind-policy vectors: exempt from witness pruning (only pointwise dominance removes
    /// them). They are the exact values of "do `a` forever", e.g. "report j now" in target
    /// search, which a belief certain of the target needs even when no sampled belief was.
    keep: bool,
}

struct UbPoint {
    b: SparseVec,
    /// Bit `s % 64` set for each state of the support: a point can only lower the sawtooth at
    /// a belief whose support contains the point's, so most points are rejected by one test.
    mask: u64,
    /// `v - corner . b` (< 0).
    delta: f64,
    /// Its support in `pt_idx` / `pt_inv` (`1 / b(s)`), largest `b(s)` first: those give the
    /// smallest ratios `b'(s) / b(s)`, so the minimum is found (or ruled out) early.
    start: usize,
    len: usize,
    /// Superseded by a lower value at the same belief.
    dead: bool,
}

struct Kids {
    reward: f64,
    /// (observation, probability, child node)
    obs: Vec<(u32, f64, u32)>,
}

struct Node {
    b: SparseVec,
    mask: u64,
    kids: Option<Vec<Kids>>,
    /// Lower bound and the id of the vector reaching it, valid for vectors with id below
    /// `lb_seen` in pruning epoch `lb_epoch`.
    lb: f64,
    lb_arg: u64,
    lb_seen: u64,
    lb_epoch: u64,
    /// Upper bound over the points before `ub_seen` in point epoch `ub_epoch`.
    ub: f64,
    ub_seen: usize,
    ub_epoch: u64,
    /// The upper-bound point stored at this belief, if any.
    ub_point: Option<usize>,
    /// Backed up at least once: a witness belief for pruning.
    sampled: bool,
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
    pt_idx: Vec<u32>,
    pt_inv: Vec<f64>,
    dead_points: usize,
    ub_epoch: u64,
    nodes: Vec<Node>,
    sampled: Vec<u32>,
    index: HashMap<u64, Vec<u32>>,
    backups: u64,
    trials: u64,
    /// Count of bound changes (vectors or points added), to detect trials that did nothing.
    changes: u64,
    elapsed: Duration,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
}

fn support_mask(b: &SparseVec) -> u64 {
    b.idx.iter().fold(0u64, |m, &i| m | (1u64 << (i % 64)))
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
        if !(opts.deep_sampling > 0.0 && opts.deep_sampling <= 1.0) {
            return Err(SolveError::Option("deep_sampling must be in (0, 1]".into()));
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
            pt_idx: Vec::new(),
            pt_inv: Vec::new(),
            dead_points: 0,
            ub_epoch: 0,
            nodes: Vec::new(),
            sampled: Vec::new(),
            index: HashMap::new(),
            backups: 0,
            trials: 0,
            changes: 0,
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
            self.add_alpha_raw(a, alpha, true);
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

    fn add_alpha_raw(&mut self, action: usize, values: Vec<f64>, keep: bool) {
        self.alphas.push(Alpha {
            id: self.next_id,
            action,
            values,
            dead: false,
            keep,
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
        let ub = self.base_upper(&b);
        let mask = support_mask(&b);
        self.nodes.push(Node {
            b,
            mask,
            kids: None,
            lb: f64::NEG_INFINITY,
            lb_arg: 0,
            lb_seen: 0,
            lb_epoch: u64::MAX,
            ub,
            ub_seen: 0,
            ub_epoch: self.ub_epoch,
            ub_point: None,
            sampled: false,
        });
        self.index.entry(h).or_default().push(id);
        id
    }

    /// FIB: `V*(b) <= max_a b . Q_a`, which is never above the corner interpolation.
    fn base_upper(&self, b: &SparseVec) -> f64 {
        self.fib
            .iter()
            .map(|q| b.dot(q))
            .fold(f64::NEG_INFINITY, f64::max)
            .min(b.dot(&self.corner))
    }

    /// Current lower bound at node (incremental over vectors added since the last look; the
    /// best vector's id is cached so a backup reads it without scanning the set).
    fn lower(&mut self, id: u32) -> f64 {
        let node = &mut self.nodes[id as usize];
        if node.lb_epoch != self.epoch {
            // After a prune the cached maximum still holds if its vector survived (the set
            // only lost vectors); otherwise start over.
            let arg = node.lb_arg;
            let alive = node.lb_epoch != u64::MAX
                && self
                    .alphas
                    .binary_search_by_key(&arg, |a| a.id)
                    .is_ok_and(|k| !self.alphas[k].dead);
            if alive {
                node.lb_epoch = self.epoch;
            } else {
                node.lb = f64::NEG_INFINITY;
                node.lb_seen = 0;
                node.lb_epoch = self.epoch;
            }
        }
        if node.lb_seen == self.next_id {
            return node.lb;
        }
        let from = self.alphas.partition_point(|a| a.id < node.lb_seen);
        for a in &self.alphas[from..] {
            if a.dead {
                continue;
            }
            let v = node.b.dot(&a.values);
            if v > node.lb {
                node.lb = v;
                node.lb_arg = a.id;
            }
        }
        node.lb_seen = self.next_id;
        node.lb_epoch = self.epoch;
        node.lb
    }

    /// Index (in `alphas`) of the vector giving the lower bound at a node. It may have been
    /// retired since by a vector that dominates it pointwise, which is then at least as good
    /// here; either is a valid bound.
    fn best_alpha_at(&mut self, id: u32) -> usize {
        self.lower(id);
        let arg = self.nodes[id as usize].lb_arg;
        self.alphas
            .binary_search_by_key(&arg, |a| a.id)
            .unwrap_or(0)
    }

    /// Sawtooth upper bound at node (incremental over new points).
    fn upper(&mut self, id: u32) -> f64 {
        let n = id as usize;
        if self.nodes[n].ub_epoch != self.ub_epoch {
            let base = self.base_upper(&self.nodes[n].b);
            let node = &mut self.nodes[n];
            node.ub = base;
            node.ub_seen = 0;
            node.ub_epoch = self.ub_epoch;
        }
        let ns_scratch = &mut self.scratch;
        let node = &mut self.nodes[n];
        if node.ub_seen == self.points.len() {
            return node.ub;
        }
        let bmask = node.mask;
        let mut filled = false;
        let mut base = 0.0;
        let mut ub = node.ub;
        for p in &self.points[node.ub_seen..] {
            if p.dead || p.mask & !bmask != 0 {
                continue;
            }
            if !filled {
                for (i, v) in node.b.iter() {
                    ns_scratch[i] = v;
                }
                base = node.b.dot(&self.corner);
                filled = true;
            }
            // The point lowers the bound only if phi > need (delta < 0, ub <= base).
            let need = (ub - base) / p.delta;
            let ix = &self.pt_idx[p.start..p.start + p.len];
            let inv = &self.pt_inv[p.start..p.start + p.len];
            let mut phi = f64::INFINITY;
            for (&s, &r) in ix.iter().zip(inv) {
                let x = ns_scratch[s as usize] * r;
                if x < phi {
                    phi = x;
                    if phi <= need {
                        break;
                    }
                }
            }
            if phi > need {
                ub = base + p.delta * phi;
            }
        }
        if filled {
            for (i, _) in node.b.iter() {
                ns_scratch[i] = 0.0;
            }
        }
        node.ub = ub;
        node.ub_seen = self.points.len();
        ub
    }

    /// Stores the upper-bound value `v` at node `id` (replacing the node's older point).
    fn add_ub_point(&mut self, id: u32, v: f64) {
        let n = id as usize;
        let b = self.nodes[n].b.clone();
        let delta = v - b.dot(&self.corner);
        if delta >= 0.0 {
            return;
        }
        if let Some(k) = self.nodes[n].ub_point {
            self.points[k].dead = true;
            self.dead_points += 1;
        }
        self.changes += 1;
        self.nodes[n].ub_point = Some(self.points.len());
        let mask = self.nodes[n].mask;
        let start = self.push_support(&b);
        self.points.push(UbPoint {
            len: b.nnz(),
            b,
            mask,
            delta,
            start,
            dead: false,
        });
        if self.dead_points > 1000 && self.dead_points * 2 > self.points.len() {
            self.compact_points();
        }
    }

    /// Appends a point's support to the arena, largest entries first; returns its start.
    fn push_support(&mut self, b: &SparseVec) -> usize {
        let start = self.pt_idx.len();
        let mut order: Vec<usize> = (0..b.nnz()).collect();
        order.sort_by(|&i, &j| b.val[j].total_cmp(&b.val[i]).then(i.cmp(&j)));
        for k in order {
            self.pt_idx.push(b.idx[k]);
            self.pt_inv.push(1.0 / b.val[k]);
        }
        start
    }

    /// Drops superseded points; every node recomputes its upper bound on its next look.
    fn compact_points(&mut self) {
        let mut map = vec![usize::MAX; self.points.len()];
        let mut kept = 0;
        for (k, p) in self.points.iter().enumerate() {
            if !p.dead {
                map[k] = kept;
                kept += 1;
            }
        }
        self.points.retain(|p| !p.dead);
        self.pt_idx.clear();
        self.pt_inv.clear();
        for k in 0..self.points.len() {
            let b = std::mem::take(&mut self.points[k].b);
            self.points[k].start = self.push_support(&b);
            self.points[k].b = b;
        }
        for node in &mut self.nodes {
            if let Some(k) = node.ub_point {
                node.ub_point = Some(map[k]);
            }
        }
        self.dead_points = 0;
        self.ub_epoch += 1;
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
            let (mut l, mut u, mut p_self) = (0.0, 0.0, 0.0);
            for &(_, p, c) in &k.obs {
                l += p * self.lower(c);
                if c == id {
                    p_self += p;
                } else {
                    u += p * self.upper(c);
                }
            }
            ql.push(k.reward + self.gamma * l);
            // An observation that leaves the belief unchanged (looking again where the target
            // is known not to be) makes the action a self-loop: `q = c + gamma p_self q` with
            // the other children's bounds fixed, whose fixed point `c / (1 - gamma p_self)` is
            // the limit of repeated backups (each a valid bound), so it is valid too. Without
            // it the optimistic upper bound of such a loop only shrinks by `1 - gamma p_self`
            // per backup and trials spend their depth going round it.
            qu.push((k.reward + self.gamma * u) / (1.0 - self.gamma * p_self));
        }
        self.nodes[id as usize].kids = Some(kids);
        (ql, qu)
    }

    /// Point-based backup of both bounds at a node.
    fn backup(&mut self, id: u32) {
        let (ql, qu) = self.q_values(id);
        self.backups += 1;
        if !self.nodes[id as usize].sampled {
            self.nodes[id as usize].sampled = true;
            self.sampled.push(id);
        }
        // Upper bound: add a point when it improves the interpolation.
        let ub_new = qu.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let ub_old = self.upper(id);
        if ub_new < ub_old - 1e-12 * (1.0 + ub_old.abs()) {
            self.add_ub_point(id, ub_new);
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
        let fallback = self.best_alpha_at(id);
        let mut g = std::mem::take(&mut self.scratch2);
        let mut e = 0;
        for o in 0..no {
            let mo = &self.m[a_best * no + o];
            if mo.nnz() == 0 {
                continue;
            }
            // Best vector for the child reached by o (if reachable), else the one best at b.
            let obs = &kids[a_best].obs;
            while e < obs.len() && (obs[e].0 as usize) < o {
                e += 1;
            }
            let k = if e < obs.len() && obs[e].0 as usize == o {
                self.best_alpha_at(obs[e].2)
            } else {
                fallback
            };
            let mo = &self.m[a_best * no + o];
            mo.mul_dense(&self.alphas[k].values, &mut g);
            for s in 0..ns {
                alpha[s] += self.gamma * g[s];
                g[s] = 0.0;
            }
        }
        self.scratch2 = g;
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
        self.add_alpha_raw(action, values, false);
        self.changes += 1;
        let live = self.alphas.iter().filter(|a| !a.dead).count();
        if may_prune && live > 2 * self.live_after_prune + 64 {
            self.prune();
        }
    }

    /// Witness pruning, done rarely: keep the vectors that are best at some sampled (backed
    /// up) belief, the blind-policy vectors, and nothing pointwise dominated. Vectors best
    /// only at unsampled leaves go; the backups of their parents already used them.
    fn prune(&mut self) {
        let mut keep_ids: Vec<u64> = Vec::with_capacity(self.sampled.len());
        for k in 0..self.sampled.len() {
            let id = self.sampled[k];
            self.lower(id);
            keep_ids.push(self.nodes[id as usize].lb_arg);
        }
        keep_ids.sort_unstable();
        self.alphas
            .retain(|a| !a.dead && (a.keep || keep_ids.binary_search(&a.id).is_ok()));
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
        // A trial that changes no bound anywhere would repeat itself (everything here is
        // deterministic); the next one then uses HSVI's rule (stop where the gap is below
        // `eps gamma^-t`, upper-bound actions), whose deepest backup always shrinks a gap.
        // Three unchanged HSVI trials in a row mean the bounds are stuck numerically.
        let mut plain = false;
        let mut stalled = 0;
        while !self.converged() && !out_of_budget(self) && stalled < 3 {
            let (l, u) = self.bounds();
            let eps = (self.opts.trial_improvement * (u - l)).max(self.opts.precision * 0.5);
            self.trials += 1;
            let before = self.backups;
            let changes = self.changes;
            let k = self.opts.lower_bound_trial_every;
            let by_lower = !plain && k > 0 && self.trials % k == 0;
            self.trial(eps, by_lower, plain, &out_of_budget);
            if self.backups == before {
                // Nothing was sampled: back up the root so progress never stalls.
                self.backup(0);
            }
            if self.changes == changes {
                if plain {
                    stalled += 1;
                }
                plain = true;
            } else {
                plain = false;
                stalled = 0;
            }
        }
        self.elapsed = base_elapsed + start.elapsed();
        self.report()
    }

    /// One trial from the root (SARSOP's sampling with `V^ = U`): at depth `t` with
    /// `thr = eps gamma^-t`, stop where `U - L <= kappa thr`, or where `U <= L_t` (even the
    /// upper bound cannot reach the lower-bound target, so this path cannot raise `L(b0)` to
    /// its target). Targets start at `L_0 = L(b0)`, `U_0 = L(b0) + eps` and are carried down
    /// through the chosen action and observation so that reaching them at the child would
    /// reach them at the parent, the siblings keeping their bounds. This goes deeper than
    /// HSVI's `U - L <= thr` where the lower bound lags. Then every belief of the path is
    /// backed up, deepest first.
    fn trial(&mut self, eps: f64, by_lower: bool, plain: bool, stop: &dyn Fn(&Solver) -> bool) {
        let mut path: Vec<u32> = Vec::new();
        let mut id = 0u32;
        let mut thresh = eps;
        let kappa = if plain { 1.0 } else { self.opts.deep_sampling };
        let mut lt = self.lower(0);
        let mut ut = lt + eps;
        let g = self.gamma;
        for _ in 0..self.opts.max_depth {
            let (lo, up) = (self.lower(id), self.upper(id));
            if up - lo <= kappa * thresh
                || (!plain && up <= lt && up <= ut.max(lo + thresh))
                || stop(self)
            {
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
            let ql_max = ql.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let l1 = lt.max(ql_max);
            let u1 = ut.max(ql_max + thresh);
            let next_thresh = thresh / g;
            let (reward, obs) = {
                let k = &self.nodes[id as usize].kids.as_ref().expect("expanded")[a];
                (k.reward, k.obs.clone())
            };
            let mut best: Option<(f64, usize)> = None;
            let mut sum_l = 0.0;
            let mut sum_u = 0.0;
            let mut child_bounds = Vec::with_capacity(obs.len());
            for (k, &(_, p, c)) in obs.iter().enumerate() {
                let (cl, cu) = (self.lower(c), self.upper(c));
                sum_l += p * cl;
                sum_u += p * cu;
                child_bounds.push((cl, cu));
                let excess = p * (cu - cl - kappa * next_thresh);
                if best.is_none_or(|(e, _)| excess > e) {
                    best = Some((excess, k));
                }
            }
            match best {
                Some((_, k)) => {
                    let (_, p, c) = obs[k];
                    let (cl, cu) = child_bounds[k];
                    lt = ((l1 - reward) / g - (sum_l - p * cl)) / p;
                    ut = ((u1 - reward) / g - (sum_u - p * cu)) / p;
                    id = c;
                    thresh = next_thresh;
                }
                None => break,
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
        for p in self.points.iter().filter(|p| !p.dead) {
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
