//! A seeded simulator: runs a policy on a model and reports the mean discounted return.

use crate::belief;
use crate::model::Pomdp;
use crate::policy::{AlphaPolicy, PolicyError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Mean and spread of the discounted return over many runs.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SimulationSummary {
    pub runs: usize,
    pub steps: usize,
    pub mean: f64,
    pub std_dev: f64,
    /// Half-width of the 95% confidence interval of the mean (1.96 standard errors).
    pub ci95: f64,
}

/// Errors of simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error(transparent)]
    Belief(#[from] belief::BeliefError),
}

fn sample(rng: &mut ChaCha8Rng, ix: &[u32], vs: &[f64]) -> usize {
    let u: f64 = rng.gen();
    let mut acc = 0.0;
    for (&i, &p) in ix.iter().zip(vs) {
        acc += p;
        if u < acc {
            return i as usize;
        }
    }
    ix.last().map_or(0, |&i| i as usize)
}

/// Runs `runs` episodes of `steps` steps from the model's initial belief, acting greedily on the
/// policy with exact Bayes updates; deterministic for a given seed.
pub fn simulate(
    model: &Pomdp,
    policy: &AlphaPolicy,
    runs: usize,
    steps: usize,
    seed: u64,
) -> Result<SimulationSummary, SimulateError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let b0 = model.initial_belief();
    let mut returns = Vec::with_capacity(runs);
    for _ in 0..runs {
        let mut s = sample(&mut rng, &b0.idx, &b0.val);
        let mut b = b0.clone();
        let mut ret = 0.0;
        let mut disc = 1.0;
        for _ in 0..steps {
            let a = policy.action(&b)?;
            ret += disc * model.reward(s, a);
            disc *= model.discount();
            let (ix, vs) = model.transition(a).row(s);
            let sp = sample(&mut rng, ix, vs);
            let (oix, ov) = model.observation(a).row(sp);
            let o = sample(&mut rng, oix, ov);
            b = belief::update(model, &b, a, o)?;
            s = sp;
        }
        returns.push(ret);
    }
    let n = runs.max(1) as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let var = returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let std_dev = var.sqrt();
    Ok(SimulationSummary {
        runs,
        steps,
        mean,
        std_dev,
        ci95: 1.96 * std_dev / n.sqrt(),
    })
}
