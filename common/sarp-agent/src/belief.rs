//! Algorithm 1's two beliefs over the target's location `S^E`: `b`, updated by Bayes from
//! (a, z) only (paper eq. 2), and `b'`, the belief the policy acts on.
//!
//! The robot is localised, so a belief over the target's location plus the robot's waypoint
//! is the whole POMDP belief. Unlike `sarp_pomdp::belief::SarpBelief` this one owns its
//! vectors (a task outlives any borrow of its model), can start from any prior (CORPP) and
//! also serves the Bayes-only baselines. The arithmetic is the same, operation for operation.

use crate::error::AgentError;
use crate::plan::Plan;
use sarp_pomdp::belief::BeliefError;
use sarp_pomdp::target_search::TargetSearchModel;

/// What sets `b'` after the Bayes update of `b`.
#[derive(Debug, Clone, Copy)]
pub enum Bias<'a> {
    /// `b' = b` (NotDetected in Algorithm 1, and every update of the Bayes-only agents).
    None,
    /// `b' = eta * lambda .* b` (Detected in Algorithm 1).
    Lambda(&'a [f64]),
}

/// `b` and `b'`.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    b: Vec<f64>,
    acting: Vec<f64>,
    carry_bias: bool,
}

impl Belief {
    /// Uniform `b = b'` over `n` waypoints (Algorithm 1, line 2). `carry_bias` makes the biased
    /// belief the base of later Bayes updates (the reading of the paper's Table II).
    pub fn uniform(n: usize, carry_bias: bool) -> Self {
        let u = vec![1.0 / n as f64; n];
        Self {
            b: u.clone(),
            acting: u,
            carry_bias,
        }
    }

    /// `b = b' = prior` (CORPP's rule-based prior).
    pub fn from_prior(prior: Vec<f64>, n: usize) -> Result<Self, AgentError> {
        if prior.len() != n {
            return Err(AgentError::Prior {
                entries: prior.len(),
                waypoints: n,
            });
        }
        Ok(Self {
            b: prior.clone(),
            acting: prior,
            carry_bias: false,
        })
    }

    /// `b`, the Bayes-only belief.
    pub fn base(&self) -> &[f64] {
        &self.b
    }

    /// `b'`, the belief the policy acts on.
    pub fn acting(&self) -> &[f64] {
        &self.acting
    }

    /// Lines 13-18: Bayes-update `b` with `go_j` (the robot is now at `at`) and the detector's
    /// `detected`, then set `b'` by `bias`.
    pub fn update(
        &mut self,
        model: &TargetSearchModel,
        j: usize,
        at: usize,
        detected: bool,
        bias: Bias,
    ) -> Result<(), AgentError> {
        let likelihood = crate::plan::observation_likelihood(model, j, at, detected)?;
        let (action, pomdp) = (model.go(j), model.pomdp());
        // The likelihood was read at this observation: it exists.
        let z = model.observation(&[detected], at).unwrap_or_default();
        self.apply(&likelihood, bias).map_err(|e| match e {
            AgentError::ZeroProbability => BeliefError::ZeroProbability {
                action,
                action_name: pomdp.action_names()[action].clone(),
                observation: z,
                observation_name: pomdp.observation_names()[z].clone(),
            }
            .into(),
            e => e,
        })
    }

    /// [`Belief::update`] through a [`Plan`] (a flat POMDP or a building's hierarchical plan).
    pub fn update_with(
        &mut self,
        plan: &dyn Plan,
        j: usize,
        at: usize,
        detected: bool,
        bias: Bias,
    ) -> Result<(), AgentError> {
        let likelihood = plan.likelihood(j, at, detected)?;
        self.apply(&likelihood, bias)
    }

    /// `b <- eta * likelihood .* b`, then `b'` by `bias`.
    fn apply(&mut self, likelihood: &[f64], bias: Bias) -> Result<(), AgentError> {
        let n = self.b.len();
        if likelihood.len() != n {
            return Err(AgentError::BeliefLength {
                entries: likelihood.len(),
                locations: n,
            });
        }
        let mut next = self.b.clone();
        let mut norm = 0.0;
        for (v, l) in next.iter_mut().zip(likelihood) {
            *v *= l;
            norm += *v;
        }
        if norm <= 0.0 {
            return Err(AgentError::ZeroProbability);
        }
        for v in &mut next {
            *v /= norm;
        }
        self.b = next;
        match bias {
            Bias::None => self.acting = self.b.clone(),
            Bias::Lambda(lambda) => {
                if lambda.len() != n {
                    return Err(AgentError::Lambda {
                        entries: lambda.len(),
                        waypoints: n,
                    });
                }
                if let Some((l, x)) = lambda
                    .iter()
                    .enumerate()
                    .find(|(_, x)| !(x.is_finite() && **x >= 0.0))
                {
                    return Err(BeliefError::Input(format!(
                        "lambda[{l}] = {x} is not a probability"
                    ))
                    .into());
                }
                let mut biased: Vec<f64> = self.b.iter().zip(lambda).map(|(b, l)| b * l).collect();
                let eta: f64 = biased.iter().sum();
                if eta <= 0.0 {
                    return Err(BeliefError::ZeroBias.into());
                }
                for v in &mut biased {
                    *v /= eta;
                }
                if self.carry_bias {
                    self.b = biased.clone();
                }
                self.acting = biased;
            }
        }
        Ok(())
    }
}

/// The index of the largest entry (the first of equals).
pub fn argmax(b: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in b.iter().enumerate() {
        if v > b[best] {
            best = i;
        }
    }
    best
}
