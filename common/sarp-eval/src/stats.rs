//! Summaries of trial outcomes.

use crate::trial::TrialOutcome;
use serde::Serialize;

/// One cell of a results table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    pub trials: usize,
    pub cost_mean: f64,
    /// Sample standard deviation (n - 1), 0 for one trial.
    pub cost_std: f64,
    pub success_rate: f64,
    pub distance_m_mean: f64,
    pub step_limit_hits: usize,
}

/// Mean and std of cost, success rate, mean distance.
pub fn summarise(outs: &[&TrialOutcome]) -> Summary {
    let n = outs.len();
    if n == 0 {
        return Summary {
            trials: 0,
            cost_mean: 0.0,
            cost_std: 0.0,
            success_rate: 0.0,
            distance_m_mean: 0.0,
            step_limit_hits: 0,
        };
    }
    let nf = n as f64;
    let mean = outs.iter().map(|o| o.cost).sum::<f64>() / nf;
    let var = if n > 1 {
        outs.iter().map(|o| (o.cost - mean).powi(2)).sum::<f64>() / (nf - 1.0)
    } else {
        0.0
    };
    Summary {
        trials: n,
        cost_mean: mean,
        cost_std: var.sqrt(),
        success_rate: outs.iter().filter(|o| o.success).count() as f64 / nf,
        distance_m_mean: outs.iter().map(|o| o.distance_m).sum::<f64>() / nf,
        step_limit_hits: outs.iter().filter(|o| o.hit_step_limit).count(),
    }
}
