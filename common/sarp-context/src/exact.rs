//! Exact marginals by variable elimination, the reference that checks belief propagation.
//!
//! Evidence is applied by slicing the factors. The elimination order is chosen once per call by
//! the greedy min-fill heuristic on the interaction graph; each variable's marginal then runs
//! elimination over all the others in that order. Intermediate tables are rescaled to max 1 (only
//! normalised marginals are needed, so constants do not matter), which keeps products of
//! hundreds of small potentials from underflowing. A table larger than the limit (default
//! 2^24 entries) is an error rather than a memory blow-up: exact inference is for small or
//! low-treewidth networks.

use std::collections::BTreeSet;

use crate::factor_graph::{normalise, Evidence, FactorGraph, InferenceError};

/// Largest intermediate table [`exact_marginals`] builds.
pub const DEFAULT_MAX_TABLE: usize = 1 << 24;

#[derive(Debug, Clone)]
struct Table {
    vars: Vec<usize>,
    values: Vec<f64>,
}

/// Product of `tables`, with `elim` (if any) summed out. The result's scope is sorted.
fn combine(
    tables: &[&Table],
    elim: Option<usize>,
    cards: &[usize],
    limit: usize,
) -> Result<Table, InferenceError> {
    let mut scope: BTreeSet<usize> = tables.iter().flat_map(|t| t.vars.iter().copied()).collect();
    if let Some(e) = elim {
        scope.remove(&e);
    }
    let mut full: Vec<usize> = scope.into_iter().collect();
    let out_vars = full.clone();
    if let Some(e) = elim {
        full.push(e); // eliminated variable fastest
    }
    let size: u128 = full.iter().map(|&v| cards[v] as u128).product();
    if size > limit as u128 {
        return Err(InferenceError::TooLarge {
            var: elim.unwrap_or(0),
            size,
            limit,
        });
    }
    let size = size as usize;
    // strides[t][pos]: how far table t's index moves when full[pos] increments.
    let strides: Vec<Vec<usize>> = tables
        .iter()
        .map(|t| {
            let mut s = vec![0usize; full.len()];
            let mut stride = 1;
            for &v in t.vars.iter().rev() {
                if let Some(p) = full.iter().position(|&u| u == v) {
                    s[p] = stride;
                }
                stride *= cards[v];
            }
            s
        })
        .collect();
    let ec = elim.map_or(1, |e| cards[e]);
    let mut values = vec![0.0; size / ec];
    let mut x = vec![0usize; full.len()];
    let mut idx = vec![0usize; tables.len()];
    for i in 0..size {
        let mut p = 1.0;
        for (t, &j) in tables.iter().zip(&idx) {
            p *= t.values[j];
        }
        values[i / ec] += p;
        for pos in (0..full.len()).rev() {
            x[pos] += 1;
            for (j, s) in idx.iter_mut().zip(&strides) {
                *j += s[pos];
            }
            if x[pos] < cards[full[pos]] {
                break;
            }
            for (j, s) in idx.iter_mut().zip(&strides) {
                *j -= s[pos] * x[pos];
            }
            x[pos] = 0;
        }
    }
    let max = values.iter().fold(0.0f64, |a, &b| a.max(b));
    if max > 0.0 {
        values.iter_mut().for_each(|v| *v /= max);
    }
    Ok(Table {
        vars: out_vars,
        values,
    })
}

/// Greedy min-fill order over `vars` on the interaction graph of `tables`.
fn min_fill_order(tables: &[Table], n: usize) -> Vec<usize> {
    let mut adj: Vec<BTreeSet<usize>> = vec![BTreeSet::new(); n];
    let mut present = vec![false; n];
    for t in tables {
        for &a in &t.vars {
            present[a] = true;
            for &b in &t.vars {
                if a != b {
                    adj[a].insert(b);
                }
            }
        }
    }
    let mut alive: BTreeSet<usize> = (0..n).filter(|&v| present[v]).collect();
    let mut order = Vec::with_capacity(alive.len());
    while !alive.is_empty() {
        let fill = |v: usize| -> usize {
            let nb: Vec<usize> = adj[v].iter().copied().collect();
            let mut f = 0;
            for (i, &a) in nb.iter().enumerate() {
                for &b in &nb[i + 1..] {
                    if !adj[a].contains(&b) {
                        f += 1;
                    }
                }
            }
            f
        };
        let best = alive
            .iter()
            .copied()
            .min_by_key(|&v| (fill(v), adj[v].len(), v))
            .unwrap_or(0);
        let nb: Vec<usize> = adj[best].iter().copied().collect();
        for &a in &nb {
            adj[a].remove(&best);
            for &b in &nb {
                if a != b {
                    adj[a].insert(b);
                }
            }
        }
        adj[best].clear();
        alive.remove(&best);
        order.push(best);
    }
    order
}

/// Exact marginal of every variable under `evidence` (observed variables get a point mass).
pub fn exact_marginals(
    graph: &FactorGraph,
    evidence: &Evidence,
) -> Result<Vec<Vec<f64>>, InferenceError> {
    exact_marginals_limited(graph, evidence, DEFAULT_MAX_TABLE)
}

/// [`exact_marginals`] with a custom table-size limit.
pub fn exact_marginals_limited(
    graph: &FactorGraph,
    evidence: &Evidence,
    max_table: usize,
) -> Result<Vec<Vec<f64>>, InferenceError> {
    let ev = graph.evidence_vector(evidence)?;
    let cards = graph.cards();
    let n = cards.len();
    // Slice evidence into the factors.
    let mut tables = Vec::with_capacity(graph.factors().len());
    for (fi, f) in graph.factors().iter().enumerate() {
        let vars: Vec<usize> = f
            .vars
            .iter()
            .copied()
            .filter(|&v| ev[v].is_none())
            .collect();
        let size: usize = vars.iter().map(|&v| cards[v]).product();
        let mut values = Vec::with_capacity(size);
        let mut x = vec![0usize; f.vars.len()];
        for &val in &f.table {
            if f.vars
                .iter()
                .zip(&x)
                .all(|(&v, &xv)| ev[v].is_none_or(|e| e == xv))
            {
                values.push(val);
            }
            for k in (0..x.len()).rev() {
                x[k] += 1;
                if x[k] < cards[f.vars[k]] {
                    break;
                }
                x[k] = 0;
            }
        }
        if vars.is_empty() && values.first().is_some_and(|&v| v == 0.0) {
            let var = f.vars.first().copied().unwrap_or(fi);
            return Err(InferenceError::Contradiction { var });
        }
        if !vars.is_empty() {
            tables.push(Table { vars, values });
        }
    }
    let order = min_fill_order(&tables, n);
    let mut out = Vec::with_capacity(n);
    for q in 0..n {
        if let Some(x) = ev[q] {
            let mut m = vec![0.0; cards[q]];
            m[x] = 1.0;
            out.push(m);
            continue;
        }
        let mut pool: Vec<Table> = tables.clone();
        for &v in order.iter().filter(|&&v| v != q) {
            let (with, without): (Vec<Table>, Vec<Table>) =
                pool.into_iter().partition(|t| t.vars.contains(&v));
            pool = without;
            if with.is_empty() {
                continue;
            }
            let refs: Vec<&Table> = with.iter().collect();
            let t = combine(&refs, Some(v), cards, max_table)?;
            if t.values.iter().all(|&x| x == 0.0) {
                return Err(InferenceError::Contradiction { var: v });
            }
            if !t.vars.is_empty() {
                pool.push(t);
            }
        }
        let refs: Vec<&Table> = pool.iter().filter(|t| t.vars == [q]).collect();
        let mut m = if refs.is_empty() {
            vec![1.0; cards[q]]
        } else {
            combine(&refs, None, cards, max_table)?.values
        };
        if !normalise(&mut m) {
            return Err(InferenceError::Contradiction { var: q });
        }
        out.push(m);
    }
    Ok(out)
}
