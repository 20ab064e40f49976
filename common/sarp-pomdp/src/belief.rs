//! Beliefs: the exact sparse Bayes update (paper eq. 2) and the two-belief bookkeeping of
//! SARP's Algorithm 1.
//!
//! [`SarpBelief`] keeps `b` (Bayes only) and `b'` (what the policy acts on) over `S^E`, the
//! target's location, for a [`TargetSearchModel`] without extra objects. The robot is localised,
//! so the full belief handed to the policy is `b'` placed at the robot's waypoint.

use crate::model::Pomdp;
use crate::policy::{AlphaPolicy, PolicyError};
use crate::sparse::SparseVec;
use crate::target_search::TargetSearchModel;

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

/// What the detector reported on the target after a `go` action.
#[derive(Debug, Clone, Copy)]
pub enum Evidence<'a> {
    /// Detected, with `lambda(l) = pr(Q = 1 | evidence at l)` from the context's belief
    /// propagation, one entry per waypoint.
    Detected(&'a [f64]),
    /// Not detected: no bias.
    NotDetected,
}

/// Algorithm 1's two beliefs over the target's location `S^E`.
#[derive(Debug, Clone)]
pub struct SarpBelief<'m> {
    model: &'m TargetSearchModel,
    b: Vec<f64>,
    biased: Vec<f64>,
    robot: usize,
    carry_bias: bool,
}

impl<'m> SarpBelief<'m> {
    /// Uniform `b = b'` (Algorithm 1, line 2) with the robot at `robot`. `carry_bias` makes the
    /// biased belief the base of later Bayes updates (the reading of the paper's Table II);
    /// Algorithm 1 as written has it off.
    pub fn new(
        model: &'m TargetSearchModel,
        robot: usize,
        carry_bias: bool,
    ) -> Result<Self, BeliefError> {
        if model.num_objects() != 0 {
            return Err(BeliefError::Input(
                "SarpBelief needs the model without extra objects (k = 0)".into(),
            ));
        }
        let n = model.num_waypoints();
        if robot >= n {
            return Err(BeliefError::Input(format!(
                "robot waypoint {robot} out of range ({n} waypoints)"
            )));
        }
        let u = vec![1.0 / n as f64; n];
        Ok(SarpBelief {
            model,
            b: u.clone(),
            biased: u,
            robot,
            carry_bias,
        })
    }

    /// `b`, the Bayes-only belief.
    pub fn base(&self) -> &[f64] {
        &self.b
    }
    /// `b'`, the belief the policy acts on.
    pub fn acting(&self) -> &[f64] {
        &self.biased
    }
    /// The robot's waypoint.
    pub fn robot(&self) -> usize {
        self.robot
    }
    /// `b'` as a full belief over the model's states.
    pub fn full_acting(&self) -> SparseVec {
        self.model
            .full_belief(&self.biased, self.robot)
            .expect("dimensions are kept consistent")
    }
    /// `pi(b')` (Algorithm 1, line 11).
    pub fn select_action(&self, policy: &AlphaPolicy) -> Result<usize, PolicyError> {
        policy.action(&self.full_acting())
    }
    /// The policy's value of `b'`.
    pub fn value(&self, policy: &AlphaPolicy) -> Result<f64, PolicyError> {
        policy.value(&self.full_acting())
    }

    /// Lines 13-18: Bayes-update `b` with the outcome of `action` (the robot is now at
    /// `robot_after`), then set `b' = eta * lambda .* b` on Detected or `b' = b` on NotDetected.
    /// A `report` action ends the episode and leaves both beliefs as they are.
    pub fn update(
        &mut self,
        action: usize,
        robot_after: usize,
        evidence: Evidence,
    ) -> Result<(), BeliefError> {
        let n = self.model.num_waypoints();
        if robot_after >= n {
            return Err(BeliefError::Input(format!(
                "robot waypoint {robot_after} out of range ({n} waypoints)"
            )));
        }
        let pomdp = self.model.pomdp();
        if action >= pomdp.num_actions() {
            return Err(BeliefError::Input(format!("action {action} out of range")));
        }
        if action >= n {
            return Ok(());
        }
        let detected = matches!(evidence, Evidence::Detected(_));
        let z = self
            .model
            .observation(&[detected], robot_after)
            .expect("k = 0 has one detection flag");
        let om = pomdp.observation(action);
        let mut next = self.b.clone();
        let mut norm = 0.0;
        for (e, v) in next.iter_mut().enumerate() {
            let s = self
                .model
                .state_index(e, &[], robot_after)
                .expect("indices are in range");
            *v *= om.get(s, z);
            norm += *v;
        }
        if norm <= 0.0 {
            return Err(BeliefError::ZeroProbability {
                action,
                action_name: pomdp.action_names()[action].clone(),
                observation: z,
                observation_name: pomdp.observation_names()[z].clone(),
            });
        }
        for v in &mut next {
            *v /= norm;
        }
        self.b = next;
        self.robot = robot_after;
        match evidence {
            Evidence::NotDetected => self.biased = self.b.clone(),
            Evidence::Detected(lambda) => {
                if lambda.len() != n {
                    return Err(BeliefError::Input(format!(
                        "lambda has {} entries for {n} waypoints",
                        lambda.len()
                    )));
                }
                if let Some((l, x)) = lambda
                    .iter()
                    .enumerate()
                    .find(|(_, x)| !(x.is_finite() && **x >= 0.0))
                {
                    return Err(BeliefError::Input(format!(
                        "lambda[{l}] = {x} is not a probability"
                    )));
                }
                let mut biased: Vec<f64> = self.b.iter().zip(lambda).map(|(b, l)| b * l).collect();
                let eta: f64 = biased.iter().sum();
                if eta <= 0.0 {
                    return Err(BeliefError::ZeroBias);
                }
                for v in &mut biased {
                    *v /= eta;
                }
                if self.carry_bias {
                    self.b = biased.clone();
                }
                self.biased = biased;
            }
        }
        Ok(())
    }
}
