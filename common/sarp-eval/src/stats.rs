//! Summaries of trial outcomes, their 95% confidence intervals, paired comparisons of two
//! methods on the same trials, and a breakdown of failures.
//!
//! # Intervals
//!
//! Every interval is a two-sided 95% interval ([`CONFIDENCE`]):
//!
//! * a mean (of costs, or of paired cost differences): Student's t on the sample mean,
//!   `mean +- t(0.975, n - 1) * s / sqrt(n)` with the sample standard deviation `s` (n - 1);
//!   unknown (`None`) with fewer than two trials. A constant sample has a zero-width interval.
//! * a success rate: the Wilson score interval ([`wilson_ci`]), defined from one trial on and
//!   never leaving [0, 1].
//! * a ratio of mean costs over paired trials: the delta method (normal approximation,
//!   [`Z_95`]) with the covariance of the pair ([`paired`]).
//! * a difference of success rates over paired trials: the mean of the per-trial differences
//!   `success_a - success_b` (each -1, 0 or 1) with the normal approximation,
//!   `mean +- z * s / sqrt(n)`. It has zero width when every trial's difference is the same
//!   (for example both methods always succeed): the approximation's known degeneracy.
//!
//! When the trials come in clusters that share a map (a building's houses), the clustered
//! variants ([`ratio_ci_clustered`], [`paired_clustered`]) put the cluster-robust variance in
//! the same formulas, with `H - 1` degrees of freedom for the t interval over `H` clusters;
//! they need two clusters, and with every trial its own cluster they are the plain ones.

use crate::trial::TrialOutcome;
use serde::Serialize;

/// The confidence level of every interval of this module.
pub const CONFIDENCE: f64 = 0.95;

/// The standard normal's 0.975 quantile, `Phi^-1(0.975)`.
pub const Z_95: f64 = 1.959_963_984_540_054;

/// A closed interval `[lo, hi]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// `hi - lo`.
    pub fn width(&self) -> f64 {
        self.hi - self.lo
    }

    /// Whether `x` lies in the interval (bounds included).
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    fn around(centre: f64, half: f64) -> Self {
        Self {
            lo: centre - half,
            hi: centre + half,
        }
    }
}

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
    /// 95% interval of the mean cost (Student's t, n - 1 degrees of freedom); `None` with fewer
    /// than two trials.
    pub cost_ci: Option<Interval>,
    /// 95% Wilson score interval of the success rate; `None` with no trials.
    pub success_ci: Option<Interval>,
    /// Against the best possible search of the same trials; `None` when no trial has one.
    pub vs_oracle: Option<VsOracle>,
}

/// A method against the oracle ([`crate::oracle`]) on the trials that have one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VsOracle {
    pub trials: usize,
    pub oracle_cost_mean: f64,
    /// The method's mean cost over the oracle's (ratio of means), and its 95% interval
    /// ([`ratio_ci`]).
    pub cost_ratio: f64,
    pub cost_ratio_ci: Option<Interval>,
    /// Mean SPL and its 95% interval (Student's t).
    pub spl_mean: f64,
    pub spl_ci: Option<Interval>,
}

/// `outs` against the oracle, over those with one.
pub fn vs_oracle(outs: &[&TrialOutcome]) -> Option<VsOracle> {
    let with: Vec<(&TrialOutcome, f64)> = outs
        .iter()
        .filter_map(|o| Some((*o, o.oracle?.cost)))
        .collect();
    if with.is_empty() {
        return None;
    }
    let costs: Vec<f64> = with.iter().map(|(o, _)| o.cost).collect();
    let oracle: Vec<f64> = with.iter().map(|(_, c)| *c).collect();
    let spls: Vec<f64> = with.iter().filter_map(|(o, _)| o.spl()).collect();
    let (cost_mean, _) = mean_var(&costs);
    let (oracle_cost_mean, _) = mean_var(&oracle);
    let (spl_mean, _) = mean_var(&spls);
    Some(VsOracle {
        trials: with.len(),
        oracle_cost_mean,
        cost_ratio: cost_mean / oracle_cost_mean,
        cost_ratio_ci: ratio_ci(&costs, &oracle),
        spl_mean,
        spl_ci: mean_ci(&spls),
    })
}

/// Mean and std of cost, success rate, mean distance, and the intervals of the mean cost and
/// of the success rate.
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
            cost_ci: None,
            success_ci: None,
            vs_oracle: None,
        };
    }
    let nf = n as f64;
    let costs: Vec<f64> = outs.iter().map(|o| o.cost).collect();
    let (mean, var) = mean_var(&costs);
    let successes = outs.iter().filter(|o| o.success).count();
    Summary {
        trials: n,
        cost_mean: mean,
        cost_std: var.sqrt(),
        success_rate: successes as f64 / nf,
        distance_m_mean: outs.iter().map(|o| o.distance_m).sum::<f64>() / nf,
        step_limit_hits: outs.iter().filter(|o| o.hit_step_limit).count(),
        cost_ci: mean_ci(&costs),
        success_ci: wilson_ci(successes, n),
        vs_oracle: vs_oracle(outs),
    }
}

/// Sample mean and variance (n - 1; 0 for fewer than two values).
fn mean_var(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (0.0, 0.0);
    }
    let nf = n as f64;
    let mean = xs.iter().sum::<f64>() / nf;
    let var = if n > 1 {
        xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (nf - 1.0)
    } else {
        0.0
    };
    (mean, var)
}

/// 95% interval of the mean of `xs`: `mean +- t(0.975, n - 1) * s / sqrt(n)` (Student's t).
/// `None` with fewer than two values.
pub fn mean_ci(xs: &[f64]) -> Option<Interval> {
    let n = xs.len();
    if n < 2 {
        return None;
    }
    let (mean, var) = mean_var(xs);
    let t = t_quantile(0.5 + CONFIDENCE / 2.0, (n - 1) as f64);
    Some(Interval::around(mean, t * (var / n as f64).sqrt()))
}

/// 95% Wilson score interval of a proportion `successes / n`:
/// `(p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)`, clamped to [0, 1] (the bound
/// is exactly 0 for no successes and exactly 1 for all). `None` for `n == 0`.
pub fn wilson_ci(successes: usize, n: usize) -> Option<Interval> {
    if n == 0 {
        return None;
    }
    let k = successes.min(n);
    let nf = n as f64;
    let p = k as f64 / nf;
    let z2 = Z_95 * Z_95;
    let denom = 1.0 + z2 / nf;
    let centre = (p + z2 / (2.0 * nf)) / denom;
    let half = Z_95 / denom * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt();
    Some(Interval {
        lo: if k == 0 {
            0.0
        } else {
            (centre - half).max(0.0)
        },
        hi: if k == n {
            1.0
        } else {
            (centre + half).min(1.0)
        },
    })
}

/// The `p` quantile of Student's t distribution with `df > 0` degrees of freedom (bisection on
/// the CDF, which is computed from the regularised incomplete beta function; relative accuracy
/// about 1e-12).
pub fn t_quantile(p: f64, df: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0 && df > 0.0, "t_quantile({p}, {df})");
    if p < 0.5 {
        return -t_quantile(1.0 - p, df);
    }
    if p == 0.5 {
        return 0.0;
    }
    let tail = 1.0 - p;
    // P(T > t) for t >= 0.
    let upper = |t: f64| 0.5 * reg_inc_beta(df / 2.0, 0.5, df / (df + t * t));
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while upper(hi) > tail {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if upper(mid) > tail {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-13 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised incomplete beta function `I_x(a, b)`.
fn reg_inc_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// The continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..100_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// One method against a baseline over the same trials (see the module doc for the intervals).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Paired {
    pub trials: usize,
    /// Mean of `cost_method - cost_baseline` over the trials.
    pub cost_diff_mean: f64,
    /// Student's t interval of `cost_diff_mean` (the paired t interval); `None` with fewer than
    /// two trials ([`paired_clustered`]: two clusters).
    pub cost_diff_ci: Option<Interval>,
    /// `mean(cost_method) / mean(cost_baseline)`; `None` when the baseline's mean cost is 0.
    pub cost_ratio: Option<f64>,
    /// Delta-method interval of `cost_ratio` (normal approximation, with the pair's
    /// covariance); `None` with fewer than two trials (clusters) or no ratio.
    pub cost_ratio_ci: Option<Interval>,
    /// Mean of `success_method - success_baseline` (each 0 or 1): the difference of the
    /// success rates.
    pub success_diff: f64,
    /// Normal-approximation interval of `success_diff` over the paired differences; `None`
    /// with fewer than two trials (clusters).
    pub success_diff_ci: Option<Interval>,
}

/// Compares `(method, baseline)` outcomes of the same trials, one pair per trial.
pub fn paired(pairs: &[(&TrialOutcome, &TrialOutcome)]) -> Paired {
    compare_pairs(pairs, None)
}

/// [`paired`] and [`paired_clustered`]: the same samples and point estimates; the intervals
/// over trials, or over the clusters of `cluster`.
fn compare_pairs(pairs: &[(&TrialOutcome, &TrialOutcome)], cluster: Option<&[usize]>) -> Paired {
    let n = pairs.len();
    let nf = n as f64;
    let a: Vec<f64> = pairs.iter().map(|(m, _)| m.cost).collect();
    let b: Vec<f64> = pairs.iter().map(|(_, u)| u.cost).collect();
    let diff: Vec<f64> = pairs.iter().map(|(m, u)| m.cost - u.cost).collect();
    let sdiff: Vec<f64> = pairs
        .iter()
        .map(|(m, u)| f64::from(u8::from(m.success)) - f64::from(u8::from(u.success)))
        .collect();
    let (diff_mean, _) = mean_var(&diff);
    let (sdiff_mean, sdiff_var) = mean_var(&sdiff);
    let (ma, _) = mean_var(&a);
    let (mb, _) = mean_var(&b);
    let cost_ratio = (n > 0 && mb != 0.0).then(|| ma / mb);
    let (cost_diff_ci, cost_ratio_ci, success_diff_ci) = match cluster {
        None => (
            mean_ci(&diff),
            ratio_ci(&a, &b),
            (n >= 2).then(|| Interval::around(sdiff_mean, Z_95 * (sdiff_var / nf).sqrt())),
        ),
        Some(cluster) => (
            clustered_mean_var(&diff, cluster).map(|(m, v, h)| {
                let t = t_quantile(0.5 + CONFIDENCE / 2.0, (h - 1) as f64);
                Interval::around(m, t * v.sqrt())
            }),
            ratio_ci_clustered(&a, &b, cluster),
            clustered_mean_var(&sdiff, cluster)
                .map(|(m, v, _)| Interval::around(m, Z_95 * v.sqrt())),
        ),
    };
    Paired {
        trials: n,
        cost_diff_mean: diff_mean,
        cost_diff_ci,
        cost_ratio,
        cost_ratio_ci,
        success_diff: sdiff_mean,
        success_diff_ci,
    }
}

/// The delta-method 95% interval of `mean(a) / mean(b)` over paired samples (`a[i]` and `b[i]`
/// from the same trial): `r +- z * sqrt((var_a - 2 r cov + r^2 var_b) / (n mean_b^2))`. Pairing
/// matters: two methods on the same trials move together, and the covariance narrows the
/// interval accordingly. `None` with fewer than two pairs, unequal lengths or `mean(b) == 0`.
pub fn ratio_ci(a: &[f64], b: &[f64]) -> Option<Interval> {
    let n = a.len();
    if n < 2 || b.len() != n {
        return None;
    }
    let nf = n as f64;
    let (ma, va) = mean_var(a);
    let (mb, vb) = mean_var(b);
    if mb == 0.0 {
        return None;
    }
    let r = ma / mb;
    let cov = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - ma) * (y - mb))
        .sum::<f64>()
        / (nf - 1.0);
    let var_r = ((va - 2.0 * r * cov + r * r * vb) / (nf * mb * mb)).max(0.0);
    Some(Interval::around(r, Z_95 * var_r.sqrt()))
}

/// [`ratio_ci`] when the pairs come in clusters (`cluster[i]`, for example the house of trial
/// `i`): trials in one house share its rooms, doors and placements, so they are not
/// independent, and treating them so understates the spread. The ratio's variance is the
/// cluster-robust (linearisation) one, `H / (H - 1) * sum_h (A_h - r B_h)^2 / (sum b)^2` over
/// the `H` clusters' sums `A_h`, `B_h`; with every pair its own cluster it is [`ratio_ci`]'s
/// (the same algebra, summed in another order). `None` with fewer than two clusters, unequal
/// lengths or `sum(b) == 0`.
pub fn ratio_ci_clustered(a: &[f64], b: &[f64], cluster: &[usize]) -> Option<Interval> {
    if a.len() != b.len() || cluster.len() != a.len() {
        return None;
    }
    let mut sums: std::collections::BTreeMap<usize, (f64, f64)> = Default::default();
    for ((x, y), c) in a.iter().zip(b).zip(cluster) {
        let s = sums.entry(*c).or_default();
        s.0 += x;
        s.1 += y;
    }
    let h = sums.len();
    let (ta, tb): (f64, f64) = (a.iter().sum(), b.iter().sum());
    if h < 2 || tb == 0.0 {
        return None;
    }
    let r = ta / tb;
    let hf = h as f64;
    let resid: f64 = sums.values().map(|(x, y)| (x - r * y).powi(2)).sum();
    let var_r = (hf / (hf - 1.0) * resid / (tb * tb)).max(0.0);
    Some(Interval::around(r, Z_95 * var_r.sqrt()))
}

/// The mean of `xs` and the cluster-robust variance of that mean,
/// `H / (H - 1) * sum_h (S_h - n_h mean)^2 / n^2` over the `H` clusters' sums `S_h` of `n_h`
/// values, with `H`. With every value its own cluster the variance is `s^2 / n`. `None` with
/// fewer than two clusters or unequal lengths.
fn clustered_mean_var(xs: &[f64], cluster: &[usize]) -> Option<(f64, f64, usize)> {
    if cluster.len() != xs.len() || xs.is_empty() {
        return None;
    }
    let mut sums: std::collections::BTreeMap<usize, (f64, f64)> = Default::default();
    for (x, c) in xs.iter().zip(cluster) {
        let s = sums.entry(*c).or_default();
        s.0 += x;
        s.1 += 1.0;
    }
    let h = sums.len();
    if h < 2 {
        return None;
    }
    let nf = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / nf;
    let hf = h as f64;
    let resid: f64 = sums.values().map(|(s, k)| (s - k * mean).powi(2)).sum();
    Some((mean, hf / (hf - 1.0) * resid / (nf * nf), h))
}

/// [`paired`] when the trials come in clusters (`cluster[i]`: the house of trial `i`), so that
/// every interval counts the clusters, not the trials, as the independent units: the cost
/// difference's is Student's t with `H - 1` degrees of freedom on the cluster-robust variance,
/// the ratio's is [`ratio_ci_clustered`], the success difference's normal on the
/// cluster-robust variance. With every trial its own cluster it is [`paired`]. Intervals are
/// `None` with fewer than two clusters or when `cluster` does not match `pairs`.
pub fn paired_clustered(pairs: &[(&TrialOutcome, &TrialOutcome)], cluster: &[usize]) -> Paired {
    compare_pairs(pairs, Some(cluster))
}

/// Why a method's trials failed. Every failure is in exactly one of the three counts.
///
/// Detections are the `detected` observations of the trial's `go` steps: the image a robot
/// takes where it starts is not a step, so a detection there alone does not count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Failures {
    pub trials: usize,
    /// Trials that did not succeed.
    pub failures: usize,
    /// Reported a waypoint without the target, the target never detected during the trial
    /// (every step's `detected` is `Some(false)` or `None`).
    pub never_detected: usize,
    /// Reported a waypoint without the target after at least one detection (true or false
    /// positive).
    pub wrong_after_detection: usize,
    /// Reached the step limit without a report.
    pub step_limit: usize,
}

/// Counts the failures of `outs` by cause.
pub fn failures(outs: &[&TrialOutcome]) -> Failures {
    let mut f = Failures {
        trials: outs.len(),
        ..Failures::default()
    };
    for o in outs.iter().filter(|o| !o.success) {
        f.failures += 1;
        if o.hit_step_limit || o.reported.is_none() {
            f.step_limit += 1;
        } else if o.steps.iter().any(|s| s.detected == Some(true)) {
            f.wrong_after_detection += 1;
        } else {
            f.never_detected += 1;
        }
    }
    f
}
