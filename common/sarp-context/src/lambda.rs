//! The one place that turns a global scene graph into SARP's context likelihood `lambda`
//! (paper Algorithm 1, lines 7-10 and 15): the Markov network grown from the graph's labels and
//! relations (CALC phi potentials on `D`), then belief propagation with each search location's
//! labels clamped.
//!
//! The evaluation (in-process fusion) and the inference service (fusion over the bus) both call
//! [`context_lambda`] with the fused graph's labels and relations, so the two give the same
//! vector to the last bit for the same images, whatever order the images arrived in: the network
//! is built from sorted, de-duplicated inputs.
//!
//! Which network and which potentials is [`ContextOptions`]; its default is our reading of the
//! paper (`docs/design.md` §5: Algorithm 1's network, conditional potentials), what the inference
//! service and the evaluation run. [`ContextOptions::legacy`] (star topology, joint potentials)
//! is the behaviour the original Table I was produced with. [`context_prior`] is the context
//! prior `lambda0` of the same section.

use crate::bp::BpOptions;
use crate::calc_phi::{CalcPhi, Potentials};
use crate::dataset::CooccurrenceCounts;
use crate::factor_graph::InferenceError;
use crate::likelihood::likelihoods_with;
use crate::network::{MarkovNetwork, Topology, Q_NODE};

/// How [`context_lambda`] builds and solves the network. `Default` is [`ContextOptions::paper`],
/// what the inference service runs unless its settings say otherwise, so that a bench or a
/// test that takes the default measures the service's work.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContextOptions {
    pub topology: Topology,
    pub potentials: Potentials,
    pub bp: BpOptions,
}

impl ContextOptions {
    /// Algorithm 1's network with conditional potentials (`docs/design.md` §5): the default.
    pub fn paper() -> Self {
        Self {
            topology: Topology::Paper,
            potentials: Potentials::Conditional,
            bp: BpOptions::default(),
        }
    }

    /// The star network with joint potentials, behind the results made before the paper's
    /// network was adopted (`SetupConfig::legacy`, `--network star --potentials joint`).
    pub fn legacy() -> Self {
        Self {
            topology: Topology::Star,
            potentials: Potentials::Joint,
            bp: BpOptions::default(),
        }
    }
}

/// `lambda` for every search location, with BP's diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct Lambda {
    /// One entry per location. With [`Potentials::Conditional`] each is `Q`'s marginal with the
    /// location's labels clamped, a probability in [0, 1], not rescaled: its value is
    /// meaningful (a location with no tied labels gets `Q`'s prior). With joint or literal
    /// potentials the entries are scaled so that the largest is 1: only
    /// ratios matter once the belief is renormalised, and the raw values underflow in large
    /// star networks (every free label re-applies `Q`'s prior odds).
    pub values: Vec<f64>,
    /// Whether every BP run behind the values converged.
    pub converged: bool,
    /// BP sweeps spent in total.
    pub iterations: usize,
}

/// `lambda(l)` for the target `target` given the global graph's `labels` and relation
/// `triplets` (subject, predicate, object) and the labels seen at each location, with the
/// network and potentials of `options`: [`context_network`] solved by [`lambda_on`].
pub fn context_lambda(
    dataset: &(impl CooccurrenceCounts + ?Sized),
    target: &str,
    labels: &[String],
    triplets: &[(String, String, String)],
    locations: &[Vec<String>],
    options: &ContextOptions,
) -> Result<Lambda, InferenceError> {
    let network = context_network(dataset, target, labels, triplets, options);
    lambda_on(&network, locations, options)
}

/// The Markov network of [`context_lambda`]: a function of the sets of `labels` and
/// `triplets` (sorted and de-duplicated here when they are not), so that a caller may keep it
/// while the graph's labels and triplets stay the same (`crate::ContextCache`).
pub fn context_network<L: AsRef<str> + Ord + Clone, T: AsRef<str> + Ord + Clone>(
    dataset: &(impl CooccurrenceCounts + ?Sized),
    target: &str,
    labels: &[L],
    triplets: &[(T, T, T)],
    options: &ContextOptions,
) -> MarkovNetwork {
    // The global graph hands both over sorted and distinct: copied only when they are not.
    let labels = sorted_distinct(labels);
    let triplets = sorted_distinct(triplets);
    let mut network = MarkovNetwork::with_options(
        target,
        dataset,
        CalcPhi::default(),
        options.topology,
        options.potentials,
    );
    network.add_graph(&labels, &triplets, dataset);
    network
}

/// `lambda(l)` on a built network (of [`context_network`] with the same `options`) for the
/// labels seen at each location.
pub fn lambda_on(
    network: &MarkovNetwork,
    locations: &[Vec<String>],
    options: &ContextOptions,
) -> Result<Lambda, InferenceError> {
    let rep = likelihoods_with(network, locations, &options.bp)?;
    let values = if options.potentials == Potentials::Conditional {
        rep.values.iter().map(|v| v.clamp(0.0, 1.0)).collect()
    } else {
        let max = rep
            .log_values
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        rep.log_values
            .iter()
            .map(|l| {
                if max.is_finite() {
                    (l - max).exp()
                } else {
                    1.0
                }
            })
            .collect()
    };
    Ok(Lambda {
        values,
        converged: rep.converged.iter().all(|c| *c),
        iterations: rep.iterations,
    })
}

/// `items` sorted and without repeats, borrowed when it already is.
fn sorted_distinct<T: Ord + Clone>(items: &[T]) -> std::borrow::Cow<'_, [T]> {
    if items.windows(2).all(|w| w[0] < w[1]) {
        return std::borrow::Cow::Borrowed(items);
    }
    let mut v = items.to_vec();
    v.sort();
    v.dedup();
    std::borrow::Cow::Owned(v)
}

/// The context prior `lambda0(l)` (`docs/design.md` §5, beyond the paper): `Q`'s posterior
/// from the labels known at each location, through `Q - v` co-occurrence edges with
/// conditional potentials (star topology, no relations, `Q`'s prior counted once, labels `D`
/// never saw ignored). Values are probabilities in [0, 1]; a location with no known labels
/// gets `Q`'s prior. The target's own label is not evidence (as in [`context_lambda`]).
///
/// The network is a star, a tree, so this is the exact naive-Bayes posterior
/// `P(Q = 1 | v_1..v_k) ∝ P(Q) prod_i P(v_i | Q)`, computed here in log space from the
/// network's own potentials (the same numbers BP on that network gives, without its
/// iterations or error path).
pub fn context_prior(
    dataset: &(impl CooccurrenceCounts + ?Sized),
    target: &str,
    locations: &[Vec<String>],
) -> Vec<f64> {
    let mut labels: Vec<String> = locations.iter().flatten().cloned().collect();
    labels.sort();
    labels.dedup();
    let mut network = MarkovNetwork::with_options(
        target,
        dataset,
        CalcPhi::default(),
        Topology::Star,
        Potentials::Conditional,
    );
    network.add_local_graph(&labels, &[], dataset);
    // Q - Q' carries prior x P(Q' | Q): its row sums are the prior.
    let q = &network.edges()[0].phi;
    let log_prior = [(q[0][0] + q[0][1]).ln(), (q[1][0] + q[1][1]).ln()];
    // Per node, ln P(v = 1 | Q = x) of its active Q - v edge (Q is always its parent).
    let mut log_lik = vec![None; network.node_count()];
    for e in network.edges().iter().skip(1).filter(|e| e.active) {
        if e.a == Q_NODE {
            log_lik[e.b] = Some([e.phi[0][1].ln(), e.phi[1][1].ln()]);
        }
    }
    locations
        .iter()
        .map(|loc| {
            let mut lp = log_prior;
            for n in network.evidence_nodes(loc) {
                if let Some(ll) = log_lik[n] {
                    lp[0] += ll[0];
                    lp[1] += ll[1];
                }
            }
            // P(Q = 1) = 1 / (1 + exp(lp0 - lp1)), stable for any magnitude.
            let p = 1.0 / (1.0 + (lp[0] - lp[1]).exp());
            p.clamp(0.0, 1.0)
        })
        .collect()
}
