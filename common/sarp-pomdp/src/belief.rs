//! Beliefs: the exact sparse Bayes update (paper eq. 2). The two-belief bookkeeping of SARP's
//! Algorithm 1 (`b` and `b'`) lives in the agent, `sarp_agent::belief`.

use crate::model::Pomdp;
use crate::policy::{AlphaPolicy, PolicyError};
use crate::sparse::SparseVec;

/// Errors of belief updates.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BeliefError {
    /// The observation cannot happen after this action from this belief.
    #[error("observation {observation} ('{observation_name}') has probability 0 after action {action} ('{action_name}') from this belief")]
    ZeroProbability {
        action: usize,
        action_name: String,
        observation: usize,
        observation_name: String,
    },
    /// An index or a dimension does not fit the model.
    #[error("{0}")]
    Input(String),
    /// The likelihood vector `lambda` is zero wherever the belief is positive.
    #[error("bias: the likelihood vector is zero on the whole support of the belief")]
    ZeroBias,
}

fn check(model: &Pomdp, b: &SparseVec, a: usize, o: Option<usize>) -> Result<(), BeliefError> {
    if b.dim != model.num_states() {
        return Err(BeliefError::Input(format!(
            "belief has dimension {}, model has {} states",
            b.dim,
            model.num_states()
        )));
    }
    if a >= model.num_actions() {
        return Err(BeliefError::Input(format!(
            "action {a} out of range ({} actions)",
            model.num_actions()
        )));
    }
    if let Some(o) = o {
        if o >= model.num_observations() {
            return Err(BeliefError::Input(format!(
                "observation {o} out of range ({} observations)",
                model.num_observations()
            )));
        }
    }
    Ok(())
}

/// `sum_s b(s) T(s, a, .)`, sparse.
pub fn predict(model: &Pomdp, b: &SparseVec, a: usize) -> Result<SparseVec, BeliefError> {
    check(model, b, a, None)?;
    let mut dense = vec![0.0; model.num_states()];
    let t = model.transition(a);
    for (s, p) in b.iter() {
        let (ix, vs) = t.row(s);
        for (&sp, &q) in ix.iter().zip(vs) {
            dense[sp as usize] += p * q;
        }
    }
    Ok(SparseVec::from_dense(&dense))
}

/// `pr(z | a, b)`, the normaliser of eq. 2.
pub fn observation_probability(
    model: &Pomdp,
    b: &SparseVec,
    a: usize,
    o: usize,
) -> Result<f64, BeliefError> {
    check(model, b, a, Some(o))?;
    let pred = predict(model, b, a)?;
    let om = model.observation(a);
    Ok(pred.iter().map(|(sp, p)| p * om.get(sp, o)).sum())
}

/// The Bayes update of eq. 2: `b'(s') = O(s', a, z) sum_s T(s, a, s') b(s) / pr(z | a, b)`.
pub fn update(model: &Pomdp, b: &SparseVec, a: usize, o: usize) -> Result<SparseVec, BeliefError> {
    check(model, b, a, Some(o))?;
    let mut pred = predict(model, b, a)?;
    let om = model.observation(a);
    let mut norm = 0.0;
    for (k, &sp) in pred.idx.iter().enumerate() {
        pred.val[k] *= om.get(sp as usize, o);
        norm += pred.val[k];
    }
    if norm <= 0.0 {
        return Err(BeliefError::ZeroProbability {
            action: a,
            action_name: model.action_names()[a].clone(),
            observation: o,
            observation_name: model.observation_names()[o].clone(),
        });
    }
    pred.scale(1.0 / norm);
    Ok(SparseVec::from_dense(&pred.to_dense()))
}

/// The expected discounted value of a belief under the policy (its lower-bound estimate).
pub fn expected_value(policy: &AlphaPolicy, b: &SparseVec) -> Result<f64, PolicyError> {
    policy.value(b)
}
