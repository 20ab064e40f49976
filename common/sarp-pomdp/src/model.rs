//! The discrete POMDP type and its validation.
//!
//! Layout: one CSR matrix per action for `T(s, a, s')` (rows `s`, columns `s'`) and one per
//! action for `O(s', a, o)` (rows `s'`, columns `o`); the immediate reward `R(s, a)` is a dense
//! `|A| x |S|` table because every backup reads all of it anyway (it is the size of one alpha
//! vector per action). Rewards that depend on `s'` or `o` in a file are reduced to `R(s, a)` by
//! expectation when the file is read, as SARSOP and pomdp-solve do.

use crate::sparse::{Csr, SparseVec};
use std::fmt;

/// Tolerance for a row of `T` or `O` (or the start belief) to count as summing to 1.
pub const ROW_SUM_TOLERANCE: f64 = 1e-9;

/// Which table a validation error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Table {
    /// `T(s, a, s')`.
    Transition,
    /// `O(s', a, o)`.
    Observation,
    /// `R(s, a)`.
    Reward,
    /// The initial belief.
    Start,
}

impl fmt::Display for Table {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Table::Transition => "transition table T",
            Table::Observation => "observation table O",
            Table::Reward => "reward table R",
            Table::Start => "start belief",
        })
    }
}

/// Why a model is invalid. Each variant names the table, action and state involved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A probability row does not sum to 1.
    #[error("{table}: row for action {action} ('{action_name}'), state {state} ('{state_name}') sums to {sum} (off by {off:.3e}, tolerance {tolerance:e})")]
    RowSum {
        table: Table,
        action: usize,
        action_name: String,
        state: usize,
        state_name: String,
        sum: f64,
        off: f64,
        tolerance: f64,
    },
    /// A column index is outside its dimension, or columns are not strictly increasing.
    #[error("{table}: row for action {action}, state {state}: column {column} out of range or out of order (dimension {dim})")]
    Index {
        table: Table,
        action: usize,
        state: usize,
        column: usize,
        dim: usize,
    },
    /// A probability is negative or not finite, or a reward is not finite.
    #[error("{table}: action {action}, state {state}, column {column}: bad value {value}")]
    Value {
        table: Table,
        action: usize,
        state: usize,
        column: usize,
        value: f64,
    },
    /// Discount outside (0, 1].
    #[error("discount {0} is outside (0, 1]")]
    Discount(f64),
    /// Sizes of the parts do not agree.
    #[error("inconsistent dimensions: {0}")]
    Dimension(String),
    /// A name is empty, duplicated or cannot be written in the .pomdp format.
    #[error("bad {kind} name '{name}': {why}")]
    Name {
        kind: &'static str,
        name: String,
        why: &'static str,
    },
}

/// The parts of a POMDP, before validation.
#[derive(Debug, Clone)]
pub struct PomdpParts {
    pub discount: f64,
    pub state_names: Vec<String>,
    pub action_names: Vec<String>,
    pub observation_names: Vec<String>,
    /// Per action, `|S| x |S|`.
    pub transitions: Vec<Csr>,
    /// Per action, `|S| x |O|` (rows are the state reached).
    pub observations: Vec<Csr>,
    /// `R(s, a)` at index `a * |S| + s`.
    pub rewards: Vec<f64>,
    pub initial: SparseVec,
}

/// A validated discrete POMDP with sparse tables.
#[derive(Debug, Clone, PartialEq)]
pub struct Pomdp {
    discount: f64,
    state_names: Vec<String>,
    action_names: Vec<String>,
    observation_names: Vec<String>,
    transitions: Vec<Csr>,
    observations: Vec<Csr>,
    rewards: Vec<f64>,
    initial: SparseVec,
}

fn check_names(kind: &'static str, names: &[String]) -> Result<(), ModelError> {
    let mut seen = std::collections::HashSet::with_capacity(names.len());
    for n in names {
        let why = if n.is_empty() {
            Some("empty")
        } else if n
            .bytes()
            .any(|b| b.is_ascii_whitespace() || b == b':' || b == b'#')
        {
            Some("contains whitespace, ':' or '#'")
        } else if n == "*" {
            Some("'*' is the wildcard")
        } else if !seen.insert(n.as_str()) {
            Some("duplicated")
        } else {
            None
        };
        if let Some(why) = why {
            return Err(ModelError::Name {
                kind,
                name: n.clone(),
                why,
            });
        }
    }
    Ok(())
}

impl Pomdp {
    /// Validates the parts: every `T` and `O` row and the start belief sum to 1 within
    /// [`ROW_SUM_TOLERANCE`], probabilities are in `[0, 1]`, indices are in range, rewards are
    /// finite, the discount is in `(0, 1]`, names are unique and writable.
    pub fn new(p: PomdpParts) -> Result<Self, ModelError> {
        if !(p.discount > 0.0 && p.discount <= 1.0) {
            return Err(ModelError::Discount(p.discount));
        }
        let (ns, na, no) = (
            p.state_names.len(),
            p.action_names.len(),
            p.observation_names.len(),
        );
        if ns == 0 || na == 0 || no == 0 {
            return Err(ModelError::Dimension(format!(
                "{ns} states, {na} actions, {no} observations: each must be at least 1"
            )));
        }
        check_names("state", &p.state_names)?;
        check_names("action", &p.action_names)?;
        check_names("observation", &p.observation_names)?;
        if p.transitions.len() != na || p.observations.len() != na {
            return Err(ModelError::Dimension(format!(
                "{} transition and {} observation matrices for {na} actions",
                p.transitions.len(),
                p.observations.len()
            )));
        }
        if p.rewards.len() != na * ns {
            return Err(ModelError::Dimension(format!(
                "{} rewards for {na} actions x {ns} states",
                p.rewards.len()
            )));
        }
        if p.initial.dim != ns {
            return Err(ModelError::Dimension(format!(
                "start belief has dimension {}, model has {ns} states",
                p.initial.dim
            )));
        }
        for (table, mats, cols) in [
            (Table::Transition, &p.transitions, ns),
            (Table::Observation, &p.observations, no),
        ] {
            for (a, m) in mats.iter().enumerate() {
                if m.rows() != ns || m.cols() != cols {
                    return Err(ModelError::Dimension(format!(
                        "{table} for action {a} is {}x{}, expected {ns}x{cols}",
                        m.rows(),
                        m.cols()
                    )));
                }
                for s in 0..ns {
                    let (ix, vs) = m.row(s);
                    check_row(table, a, s, ix, vs, cols, &p.action_names, &p.state_names)?;
                }
            }
        }
        for (k, &r) in p.rewards.iter().enumerate() {
            if !r.is_finite() {
                return Err(ModelError::Value {
                    table: Table::Reward,
                    action: k / ns,
                    state: k % ns,
                    column: 0,
                    value: r,
                });
            }
        }
        check_row(
            Table::Start,
            0,
            0,
            &p.initial.idx,
            &p.initial.val,
            ns,
            &["-".to_string()],
            &["-".to_string()],
        )?;
        Ok(Pomdp {
            discount: p.discount,
            state_names: p.state_names,
            action_names: p.action_names,
            observation_names: p.observation_names,
            transitions: p.transitions,
            observations: p.observations,
            rewards: p.rewards,
            initial: p.initial,
        })
    }

    /// Discount factor.
    pub fn discount(&self) -> f64 {
        self.discount
    }
    /// |S|.
    pub fn num_states(&self) -> usize {
        self.state_names.len()
    }
    /// |A|.
    pub fn num_actions(&self) -> usize {
        self.action_names.len()
    }
    /// |O|.
    pub fn num_observations(&self) -> usize {
        self.observation_names.len()
    }
    /// State names (generated as "0", "1", ... when a file gave a count).
    pub fn state_names(&self) -> &[String] {
        &self.state_names
    }
    /// Action names.
    pub fn action_names(&self) -> &[String] {
        &self.action_names
    }
    /// Observation names.
    pub fn observation_names(&self) -> &[String] {
        &self.observation_names
    }
    /// `T(., a, .)` as a CSR matrix, rows = from-state.
    pub fn transition(&self, a: usize) -> &Csr {
        &self.transitions[a]
    }
    /// `O(., a, .)` as a CSR matrix, rows = reached state.
    pub fn observation(&self, a: usize) -> &Csr {
        &self.observations[a]
    }
    /// `R(s, a)` for all `s`.
    pub fn rewards(&self, a: usize) -> &[f64] {
        let n = self.num_states();
        &self.rewards[a * n..(a + 1) * n]
    }
    /// `R(s, a)`.
    pub fn reward(&self, s: usize, a: usize) -> f64 {
        self.rewards[a * self.num_states() + s]
    }
    /// The initial belief `b0`.
    pub fn initial_belief(&self) -> &SparseVec {
        &self.initial
    }
    /// Replaces the initial belief (validated like the model's own).
    pub fn with_initial_belief(mut self, b0: SparseVec) -> Result<Self, ModelError> {
        let b0 = SparseVec::from_dense(&b0.to_dense());
        if b0.dim != self.num_states() {
            return Err(ModelError::Dimension(format!(
                "start belief has dimension {}, model has {} states",
                b0.dim,
                self.num_states()
            )));
        }
        check_row(
            Table::Start,
            0,
            0,
            &b0.idx,
            &b0.val,
            b0.dim,
            &["-".into()],
            &["-".into()],
        )?;
        self.initial = b0;
        Ok(self)
    }
    /// Index of a state by name.
    pub fn state_index(&self, name: &str) -> Option<usize> {
        self.state_names.iter().position(|n| n == name)
    }
    /// Index of an action by name.
    pub fn action_index(&self, name: &str) -> Option<usize> {
        self.action_names.iter().position(|n| n == name)
    }
    /// Index of an observation by name.
    pub fn observation_index(&self, name: &str) -> Option<usize> {
        self.observation_names.iter().position(|n| n == name)
    }
    /// Largest |R(s,a)|, useful for scale-aware tolerances.
    pub fn max_abs_reward(&self) -> f64 {
        self.rewards.iter().fold(0.0f64, |m, r| m.max(r.abs()))
    }
}

#[allow(clippy::too_many_arguments)]
fn check_row(
    table: Table,
    a: usize,
    s: usize,
    ix: &[u32],
    vs: &[f64],
    dim: usize,
    action_names: &[String],
    state_names: &[String],
) -> Result<(), ModelError> {
    let mut prev: Option<u32> = None;
    let mut sum = 0.0;
    for (&c, &v) in ix.iter().zip(vs) {
        if (c as usize) >= dim || prev.is_some_and(|p| c <= p) {
            return Err(ModelError::Index {
                table,
                action: a,
                state: s,
                column: c as usize,
                dim,
            });
        }
        prev = Some(c);
        if !(v.is_finite() && (0.0..=1.0 + ROW_SUM_TOLERANCE).contains(&v)) {
            return Err(ModelError::Value {
                table,
                action: a,
                state: s,
                column: c as usize,
                value: v,
            });
        }
        sum += v;
    }
    let off = (sum - 1.0).abs();
    if off > ROW_SUM_TOLERANCE {
        return Err(ModelError::RowSum {
            table,
            action: a,
            action_name: action_names.get(a).cloned().unwrap_or_default(),
            state: s,
            state_name: state_names.get(s).cloned().unwrap_or_default(),
            sum,
            off,
            tolerance: ROW_SUM_TOLERANCE,
        });
    }
    Ok(())
}

/// Divides a row by its sum when the sum is within `tolerance` of 1 (files are written with
/// ~6 digits, so their rows are only accurate to ~1e-5). Returns the sum for error reporting.
pub(crate) fn renormalise(vals: &mut [f64], tolerance: f64) -> Result<(), f64> {
    let sum: f64 = vals.iter().sum();
    if (sum - 1.0).abs() > tolerance || !sum.is_finite() {
        return Err(sum);
    }
    // Leave rows that already meet the in-memory tolerance bit-for-bit alone, so that writing a
    // model and reading it back gives the same numbers.
    if (sum - 1.0).abs() > 1e-12 {
        for v in vals {
            *v /= sum;
        }
    }
    Ok(())
}
