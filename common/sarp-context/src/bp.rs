//! Loopy sum-product belief propagation on a [`FactorGraph`] (paper eq. 4, `BeliefPropagation`).
//!
//! Design choices:
//!
//! - **Messages**: only factor-to-variable messages are stored, normalised to sum 1. Each
//!   variable keeps the product of its incoming messages in log space, with exact zeros counted
//!   apart (UAI tables may contain zeros), updated whenever a message changes and rebuilt at
//!   every sweep. A variable-to-factor message is that product without the factor's own message,
//!   so updating a factor costs O(its table), not O(degree), for variables of degree > 8 (smaller
//!   ones just multiply their few messages): a hub such as `Q` with hundreds of
//!   neighbours stays cheap, and log space keeps its product from underflowing.
//! - **Schedule**: ordered (sequential, Gauss-Seidel) updates: one iteration sweeps the factors
//!   in order, forward on odd sweeps and backward on even ones, each factor using the newest
//!   messages. On a tree a backward sweep settles every message towards lower-numbered
//!   factors and the next forward sweep the rest, so BP is exact after three sweeps (a fourth
//!   confirms it) when factors are numbered root-first, and after a few more otherwise; on loopy
//!   graphs sequential updates converge in fewer iterations than flooding.
//! - **Damping**: `new = (1 - d) * update + d * old`, `d = 0.5` by default, the usual remedy for
//!   oscillation on loopy graphs; it does not move a fixed point. It is adaptive: a run starts
//!   undamped and switches damping on for good at the first sweep (after the second) whose
//!   residual is larger than the previous one's, the sign of oscillation. Well-behaved networks
//!   (most SARP networks: a star around `Q` plus a few triangles) thus converge in a handful of
//!   sweeps, and hard ones still get damped. On a forest damping is never used: undamped
//!   ordered sweeps are exact there after a few sweeps.
//! - **Convergence**: the largest absolute change of any message entry in a sweep must fall
//!   below `tolerance` (default `1e-10`) before `max_iterations` sweeps (default 1000); the
//!   result says whether it did, and callers decide what a non-converged estimate is worth.
//! - **Evidence** clamps a variable: its outgoing messages become a point mass. The message
//!   arrays do not depend on the evidence's shape, so a run can start from another run's
//!   messages (warm start), which is how [`crate::likelihood`] reuses work across locations.

use crate::factor_graph::{normalise, Evidence, FactorGraph, InferenceError};

/// Knobs of the message-passing loop, see the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BpOptions {
    /// In `[0, 0.99]`; switched on when the residual grows, never on forests (module docs).
    pub damping: f64,
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for BpOptions {
    fn default() -> Self {
        Self {
            damping: 0.5,
            tolerance: 1e-10,
            max_iterations: 1000,
        }
    }
}

/// Marginals and how the loop ended.
#[derive(Debug, Clone, PartialEq)]
pub struct BpResult {
    pub marginals: Vec<Vec<f64>>,
    pub iterations: usize,
    pub converged: bool,
    /// The largest message change in the last sweep.
    pub residual: f64,
}

/// Message state of BP over one graph; reusable across runs with different evidence.
#[derive(Debug, Clone)]
pub struct LoopyBp<'g> {
    graph: &'g FactorGraph,
    /// First edge of each factor; edges of factor f are `edge_start[f]..edge_start[f+1]`.
    edge_start: Vec<usize>,
    edge_var: Vec<usize>,
    msg_off: Vec<usize>,
    msgs: Vec<f64>,
    var_edges: Vec<Vec<usize>>,
    /// Per variable and state: sum of the logs of the non-zero incoming messages, and the
    /// number of incoming messages that are exactly zero there (offsets `var_off`).
    log_prod: Vec<f64>,
    zeros: Vec<u32>,
    var_off: Vec<usize>,
    /// Variables with more than `HUB_DEGREE` factors use the cached product; the others
    /// multiply their few messages directly, which is cheaper than logs.
    hub: Vec<bool>,
    /// Evidence of the last run, for [`LoopyBp::log_marginal`].
    last_ev: Vec<Option<usize>>,
    /// No cycles: damping is skipped (see the module docs).
    forest: bool,
}

const HUB_DEGREE: usize = 8;

/// Rescale a running product before it underflows; the scale is irrelevant after normalising.
#[inline]
fn rescale(x: &mut [f64]) {
    let max = x.iter().fold(0.0f64, |a, &b| a.max(b));
    if max > 0.0 && max < 1e-150 {
        let inv = 1.0 / max;
        x.iter_mut().for_each(|v| *v *= inv);
    }
}

impl<'g> LoopyBp<'g> {
    pub fn new(graph: &'g FactorGraph) -> Self {
        let cards = graph.cards();
        let mut edge_start = Vec::with_capacity(graph.factors().len() + 1);
        let mut edge_var = Vec::new();
        let mut msg_off = Vec::new();
        let mut var_edges = vec![Vec::new(); cards.len()];
        let mut off = 0;
        for f in graph.factors() {
            edge_start.push(edge_var.len());
            for &v in &f.vars {
                var_edges[v].push(edge_var.len());
                edge_var.push(v);
                msg_off.push(off);
                off += cards[v];
            }
        }
        edge_start.push(edge_var.len());
        let mut var_off = Vec::with_capacity(cards.len() + 1);
        let mut vo = 0;
        for &c in cards {
            var_off.push(vo);
            vo += c;
        }
        var_off.push(vo);
        let mut bp = Self {
            graph,
            edge_start,
            edge_var,
            msg_off,
            msgs: vec![0.0; off],
            var_edges,
            log_prod: vec![0.0; vo],
            zeros: vec![0; vo],
            var_off,
            hub: Vec::new(),
            last_ev: vec![None; cards.len()],
            forest: graph.is_forest(),
        };
        bp.hub = bp.var_edges.iter().map(|e| e.len() > HUB_DEGREE).collect();
        bp.reset();
        bp
    }

    /// Sets every message to uniform (a cold start).
    pub fn reset(&mut self) {
        let cards = self.graph.cards();
        for (e, &v) in self.edge_var.iter().enumerate() {
            let c = cards[v];
            let o = self.msg_off[e];
            self.msgs[o..o + c].fill(1.0 / c as f64);
        }
    }

    /// The current messages, to restore later with [`LoopyBp::restore`].
    pub fn snapshot(&self) -> Vec<f64> {
        self.msgs.clone()
    }

    /// Restores messages from [`LoopyBp::snapshot`] of the same graph (a warm start).
    pub fn restore(&mut self, msgs: &[f64]) {
        if msgs.len() == self.msgs.len() {
            self.msgs.copy_from_slice(msgs);
        }
    }

    fn msg(&self, e: usize) -> &[f64] {
        let c = self.graph.cards()[self.edge_var[e]];
        &self.msgs[self.msg_off[e]..self.msg_off[e] + c]
    }

    /// Recomputes the per-variable products from the messages (start of every sweep, so
    /// rounding from the incremental updates cannot accumulate).
    fn rebuild_products(&mut self) {
        self.log_prod.fill(0.0);
        self.zeros.fill(0);
        for e in 0..self.edge_var.len() {
            let v = self.edge_var[e];
            if !self.hub[v] {
                continue;
            }
            let (o, vo) = (self.msg_off[e], self.var_off[v]);
            let c = self.var_off[v + 1] - vo;
            for x in 0..c {
                let m = self.msgs[o + x];
                if m > 0.0 {
                    self.log_prod[vo + x] += m.ln();
                } else {
                    self.zeros[vo + x] += 1;
                }
            }
        }
    }

    /// Variable-to-factor message along edge `e` into `out`: the product of the variable's
    /// other incoming messages, read off the cached product in O(cardinality).
    fn incoming(&self, e: usize, ev: &[Option<usize>], out: &mut [f64]) -> Result<(), usize> {
        let v = self.edge_var[e];
        if let Some(x) = ev[v] {
            out.fill(0.0);
            out[x] = 1.0;
            return Ok(());
        }
        if !self.hub[v] {
            out.fill(1.0);
            for &e2 in &self.var_edges[v] {
                if e2 != e {
                    for (o, m) in out.iter_mut().zip(self.msg(e2)) {
                        *o *= m;
                    }
                }
            }
            return if normalise(out) { Ok(()) } else { Err(v) };
        }
        let (o, vo) = (self.msg_off[e], self.var_off[v]);
        let mut max = f64::NEG_INFINITY;
        for (x, slot) in out.iter_mut().enumerate() {
            let m = self.msgs[o + x];
            let z = self.zeros[vo + x] - u32::from(m <= 0.0);
            *slot = if z > 0 {
                f64::NEG_INFINITY
            } else if m > 0.0 {
                self.log_prod[vo + x] - m.ln()
            } else {
                self.log_prod[vo + x]
            };
            max = max.max(*slot);
        }
        if max == f64::NEG_INFINITY {
            return Err(v);
        }
        out.iter_mut().for_each(|l| *l = (*l - max).exp());
        if normalise(out) {
            Ok(())
        } else {
            Err(v)
        }
    }

    /// Updates the messages of factor `f`; returns the largest change.
    fn update_factor(
        &mut self,
        f: usize,
        ev: &[Option<usize>],
        damping: f64,
        inc: &mut Vec<f64>,
        out: &mut Vec<f64>,
        loc: &mut Vec<usize>,
    ) -> Result<f64, InferenceError> {
        let graph = self.graph;
        let cards = graph.cards();
        let factor = &graph.factors()[f];
        let (e0, e1) = (self.edge_start[f], self.edge_start[f + 1]);
        let arity = e1 - e0;
        // Local offsets of each scope position in `inc` / `out` (the caller's buffer: this
        // runs once per factor and sweep).
        loc.clear();
        let mut total = 0;
        for &v in &factor.vars {
            loc.push(total);
            total += cards[v];
        }
        loc.push(total);
        inc.clear();
        inc.resize(total, 0.0);
        out.clear();
        out.resize(total, 0.0);
        for k in 0..arity {
            self.incoming(e0 + k, ev, &mut inc[loc[k]..loc[k + 1]])
                .map_err(|var| InferenceError::Contradiction { var })?;
        }
        let t = &factor.table;
        match arity {
            0 => {}
            1 => out.copy_from_slice(t),
            2 => {
                let (ca, cb) = (cards[factor.vars[0]], cards[factor.vars[1]]);
                let (ia, ib) = inc.split_at(ca);
                let (oa, ob) = out.split_at_mut(ca);
                for a in 0..ca {
                    let row = &t[a * cb..(a + 1) * cb];
                    let mut sa = 0.0;
                    for b in 0..cb {
                        sa += row[b] * ib[b];
                        ob[b] += row[b] * ia[a];
                    }
                    oa[a] = sa;
                }
            }
            _ => {
                // General scope: odometer over the table (last variable fastest), with prefix
                // and suffix products so each entry costs O(arity).
                let mut x = vec![0usize; arity];
                let mut pre = vec![1.0f64; arity + 1];
                let mut suf = vec![1.0f64; arity + 1];
                for &val in t.iter() {
                    if val != 0.0 {
                        for k in 0..arity {
                            pre[k + 1] = pre[k] * inc[loc[k] + x[k]];
                        }
                        for k in (0..arity).rev() {
                            suf[k] = suf[k + 1] * inc[loc[k] + x[k]];
                        }
                        for k in 0..arity {
                            out[loc[k] + x[k]] += val * pre[k] * suf[k + 1];
                        }
                    }
                    for k in (0..arity).rev() {
                        x[k] += 1;
                        if x[k] < cards[factor.vars[k]] {
                            break;
                        }
                        x[k] = 0;
                    }
                }
            }
        }
        let mut delta = 0.0f64;
        for k in 0..arity {
            let o = &mut out[loc[k]..loc[k + 1]];
            let var = factor.vars[k];
            // A clamped value the factor gives no weight to is impossible evidence.
            if !normalise(o) || ev[var].is_some_and(|x| o[x] == 0.0) {
                return Err(InferenceError::Contradiction { var });
            }
            let off = self.msg_off[e0 + k];
            let vo = self.var_off[var];
            let hub = self.hub[var];
            for (x, &new) in o.iter().enumerate() {
                let old = self.msgs[off + x];
                let v = (1.0 - damping) * new + damping * old;
                delta = delta.max((v - old).abs());
                if hub && v != old {
                    if old > 0.0 {
                        self.log_prod[vo + x] -= old.ln();
                    } else {
                        self.zeros[vo + x] -= 1;
                    }
                    if v > 0.0 {
                        self.log_prod[vo + x] += v.ln();
                    } else {
                        self.zeros[vo + x] += 1;
                    }
                }
                self.msgs[off + x] = v;
            }
        }
        Ok(delta)
    }

    /// Runs BP from the current messages under `evidence`.
    pub fn run(
        &mut self,
        evidence: &Evidence,
        opts: &BpOptions,
    ) -> Result<BpResult, InferenceError> {
        let ev = self.graph.evidence_vector(evidence)?;
        self.last_ev.clone_from(&ev);
        let full_damping = if self.forest {
            0.0
        } else {
            opts.damping.clamp(0.0, 0.99)
        };
        let mut damping = 0.0;
        let mut previous = f64::INFINITY;
        let nf = self.graph.factors().len();
        let (mut inc, mut out, mut loc) = (Vec::new(), Vec::new(), Vec::new());
        let mut iterations = 0;
        let mut residual = f64::INFINITY;
        let mut converged = false;
        while iterations < opts.max_iterations.max(1) {
            iterations += 1;
            residual = 0.0;
            self.rebuild_products();
            for i in 0..nf {
                let f = if iterations % 2 == 1 { i } else { nf - 1 - i };
                residual = residual
                    .max(self.update_factor(f, &ev, damping, &mut inc, &mut out, &mut loc)?);
            }
            if residual < opts.tolerance {
                converged = true;
                break;
            }
            // A residual that grows after the first sweeps is the sign of oscillation.
            if iterations > 2 && residual > previous {
                damping = full_damping;
            }
            previous = residual;
        }
        Ok(BpResult {
            marginals: self.marginals(&ev)?,
            iterations,
            converged,
            residual,
        })
    }

    /// Natural log of variable `v`'s normalised belief after the last run, summed in log space
    /// so it stays finite where the belief itself underflows (a label-rich network can make
    /// `pr(Q = 1)` smaller than `f64` can hold). Out-of-range `v` gives an empty vector.
    pub fn log_marginal(&self, v: usize) -> Vec<f64> {
        let Some(&card) = self.graph.cards().get(v) else {
            return Vec::new();
        };
        let mut l = vec![0.0; card];
        if let Some(x) = self.last_ev[v] {
            l.fill(f64::NEG_INFINITY);
            l[x] = 0.0;
            return l;
        }
        for &e in &self.var_edges[v] {
            for (o, m) in l.iter_mut().zip(self.msg(e)) {
                *o += m.ln();
            }
        }
        let max = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if max == f64::NEG_INFINITY {
            return l;
        }
        let lse = max + l.iter().map(|x| (x - max).exp()).sum::<f64>().ln();
        l.iter_mut().for_each(|x| *x -= lse);
        l
    }

    fn marginals(&self, ev: &[Option<usize>]) -> Result<Vec<Vec<f64>>, InferenceError> {
        let cards = self.graph.cards();
        (0..cards.len())
            .map(|v| {
                let mut b = vec![1.0; cards[v]];
                if let Some(x) = ev[v] {
                    b.fill(0.0);
                    b[x] = 1.0;
                    return Ok(b);
                }
                for &e in &self.var_edges[v] {
                    for (o, m) in b.iter_mut().zip(self.msg(e)) {
                        *o *= m;
                    }
                    rescale(&mut b);
                }
                if normalise(&mut b) {
                    Ok(b)
                } else {
                    Err(InferenceError::Contradiction { var: v })
                }
            })
            .collect()
    }
}

/// One cold-start BP run.
pub fn bp_marginals(
    graph: &FactorGraph,
    evidence: &Evidence,
    opts: &BpOptions,
) -> Result<BpResult, InferenceError> {
    LoopyBp::new(graph).run(evidence, opts)
}
