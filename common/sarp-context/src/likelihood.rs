//! The context likelihood `lambda(l) = pr(Q = 1 | labels seen at l)` for every search location,
//! the vector Algorithm 1 multiplies into the belief (`b' = eta * lambda .* b`).
//!
//! All locations share one network, so one call builds the factor graph once, runs BP once
//! without evidence (giving `Q`'s prior marginal, used as is for locations with no evidence),
//! and starts every location's run from those prior messages (a warm start: only the messages
//! the evidence changes have to move). Locations with the same evidence set share one run.
//!
//! Evidence is "label present" (value 1) for each label seen at the location. Labels the
//! network does not have carry no information about `Q` and are ignored; so is the target's own
//! label, because the POMDP's observation model already accounts for detecting `Q` and clamping
//! it would make every such location's likelihood 1.

use crate::FastMap;

use crate::bp::{BpOptions, LoopyBp};
use crate::factor_graph::InferenceError;
use crate::network::{MarkovNetwork, Q_NODE};

/// Per-location likelihoods with BP diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct LikelihoodReport {
    pub values: Vec<f64>,
    /// `ln lambda(l)`, finite even where `lambda(l)` underflows to 0 (networks with many
    /// labels: every unobserved label multiplies in `Q`'s prior odds once more). Belief updates
    /// can work with these, since only ratios between locations matter after normalising.
    pub log_values: Vec<f64>,
    /// Whether the BP run behind each value converged (true for prior-only locations when the
    /// prior run converged).
    pub converged: Vec<bool>,
    /// BP sweeps spent in total, prior run included.
    pub iterations: usize,
}

/// `lambda(l)` for every location with default BP options.
///
/// Errors only if BP meets a zero message, which CALC phi's pseudo-count rules out for
/// networks built by [`MarkovNetwork`].
pub fn likelihoods(
    network: &MarkovNetwork,
    locations: &[Vec<String>],
) -> Result<Vec<f64>, InferenceError> {
    Ok(likelihoods_with(network, locations, &BpOptions::default())?.values)
}

/// [`likelihoods`] with explicit BP options and convergence diagnostics.
pub fn likelihoods_with(
    network: &MarkovNetwork,
    locations: &[Vec<String>],
    opts: &BpOptions,
) -> Result<LikelihoodReport, InferenceError> {
    let graph = network.to_factor_graph()?;
    let mut bp = LoopyBp::new(&graph);
    let prior = bp.run(&[], opts)?;
    let prior_msgs = bp.snapshot();
    let prior_q = prior.marginals[Q_NODE][1];
    let prior_log_q = bp.log_marginal(Q_NODE)[1];
    let mut iterations = prior.iterations;
    let mut cache: FastMap<Vec<usize>, (f64, f64, bool)> = FastMap::default();
    let mut values = Vec::with_capacity(locations.len());
    let mut log_values = Vec::with_capacity(locations.len());
    let mut converged = Vec::with_capacity(locations.len());
    for labels in locations {
        let nodes = network.evidence_nodes(labels);
        if nodes.is_empty() {
            values.push(prior_q);
            log_values.push(prior_log_q);
            converged.push(prior.converged);
            continue;
        }
        let (v, lv, c) = match cache.get(&nodes) {
            Some(&hit) => hit,
            None => {
                bp.restore(&prior_msgs);
                let ev: Vec<(usize, usize)> = nodes.iter().map(|&n| (n, 1)).collect();
                let r = bp.run(&ev, opts)?;
                iterations += r.iterations;
                let hit = (
                    r.marginals[Q_NODE][1],
                    bp.log_marginal(Q_NODE)[1],
                    r.converged,
                );
                cache.insert(nodes, hit);
                hit
            }
        };
        values.push(v);
        log_values.push(lv);
        converged.push(c);
    }
    Ok(LikelihoodReport {
        values,
        log_values,
        converged,
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calc_phi::CalcPhi;
    use crate::dataset::SceneGraphDataset;
    use crate::exact::exact_marginals;

    fn s(x: &str) -> String {
        x.to_owned()
    }

    #[test]
    fn matches_exact_and_orders_locations_sensibly() {
        // Apples are mostly on counter tops, never with a toilet.
        let mut d = SceneGraphDataset::new();
        for i in 0..200 {
            let mut labels = vec![];
            if i % 2 == 0 {
                labels.push(s("CounterTop"));
            }
            if i % 4 == 0 {
                labels.push(s("Apple"));
            }
            if i % 5 == 1 && i % 4 != 0 {
                labels.push(s("Toilet"));
            }
            if i % 3 == 0 {
                labels.push(s("Mug"));
            }
            d.push_image(&labels, &[]).unwrap();
        }
        let mut net = MarkovNetwork::new("Apple", &d, CalcPhi::default());
        net.add_local_graph(
            &[s("CounterTop"), s("Toilet"), s("Mug")],
            &[(s("Mug"), s("on"), s("CounterTop"))],
            &d,
        );
        let locs = vec![
            vec![s("CounterTop")],
            vec![s("Toilet")],
            vec![],
            vec![s("CounterTop"), s("Mug")],
            vec![s("Unknown")],
            vec![s("CounterTop")],
        ];
        let rep = likelihoods_with(&net, &locs, &BpOptions::default()).unwrap();
        assert!(rep.converged.iter().all(|&c| c));
        for (v, lv) in rep.values.iter().zip(&rep.log_values) {
            assert!((v.ln() - lv).abs() < 1e-9, "{v} vs exp({lv})");
        }
        let g = net.to_factor_graph().unwrap();
        let prior = exact_marginals(&g, &[]).unwrap()[Q_NODE][1];
        assert!(
            (rep.values[2] - prior).abs() < 1e-2,
            "bp {} exact {prior}",
            rep.values[2]
        );
        eprintln!("lambda = {:?}", rep.values);
        assert_eq!(rep.values[4], rep.values[2]);
        assert_eq!(rep.values[0], rep.values[5]);
        for (i, loc) in locs.iter().enumerate() {
            let ev: Vec<(usize, usize)> = loc
                .iter()
                .filter_map(|l| net.node(l))
                .map(|n| (n, 1))
                .collect();
            let exact = exact_marginals(&g, &ev).unwrap()[Q_NODE][1];
            // The graph has one loop (Q, Mug, CounterTop): BP is close, not exact.
            assert!(
                (rep.values[i] - exact).abs() < 1e-2,
                "location {i}: bp {} exact {exact}",
                rep.values[i]
            );
        }
        assert!(
            rep.values[0] > rep.values[2],
            "counter top raises pr(apple)"
        );
        assert!(rep.values[1] < rep.values[2], "toilet lowers pr(apple)");
        assert_eq!(likelihoods(&net, &locs).unwrap(), rep.values);
    }

    /// Pins the joint/star ablation (`ContextOptions::legacy`): every free label re-applies
    /// `Q`'s prior odds, so `lambda` underflows. Conditional potentials never do this (see
    /// `tests/context_options.rs`).
    #[test]
    fn log_values_survive_underflow() {
        // A rare target and 400 unobserved labels: pr(Q = 1) is far below f64's range.
        let ds = crate::synthetic::random_dataset(5_000, 500, 3);
        let labels: Vec<String> = (0..400).map(|i| format!("L{i}")).collect();
        let mut net = MarkovNetwork::new("L499", &ds, CalcPhi::default());
        net.add_local_graph(&labels, &[], &ds);
        let locs = vec![vec![], vec![s("L1"), s("L2")], vec![s("L300")]];
        let rep = likelihoods_with(&net, &locs, &BpOptions::default()).unwrap();
        assert!(rep.converged.iter().all(|&c| c));
        assert!(
            rep.log_values.iter().all(|l| l.is_finite() && *l < -700.0),
            "{:?}",
            rep.log_values
        );
        assert!(rep
            .values
            .iter()
            .all(|&v| v == 0.0 || v.ln() - 1e-6 < -700.0));
        assert_ne!(rep.log_values[1], rep.log_values[0]);
    }
}
