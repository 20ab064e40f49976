//! Context for SARP (paper Section IV, Algorithms 1-2): the scene-graph dataset `D` and its
//! count index, CALC phi, the pairwise binary Markov network grown from the global scene graph,
//! loopy belief propagation with an exact reference, the UAI exchange formats, and the
//! per-location likelihood `lambda(l)` that biases the POMDP belief.
//!
//! Design choices are documented where they are made: the pseudo-count and the reading of
//! `phi00` in [`calc_phi`], the Visual Genome reading and the choice of `N` in [`vg`], the
//! schedule, damping and convergence test in [`bp`], warm starts in [`likelihood`].

pub mod bp;
pub mod calc_phi;
pub mod dataset;
pub mod exact;
pub mod factor_graph;
pub mod lambda;
pub mod likelihood;
pub mod marginals;
pub mod network;
pub mod on_graph;
pub mod source;
pub mod synthetic;
pub mod uai;
pub mod vg;

/// Hash maps and sets keyed by labels, node ids and evidence sets: foldhash, not SipHash. A
/// bias request builds a network and looks labels up thousands of times, and SipHash's cost
/// was about a tenth of it (`sarp bench --only inference`). Nothing here reads a map's order;
/// the seed is fixed, so timings repeat process to process. The keys are the dataset's and the
/// fleet's own labels (validated against the vocabulary), not a stranger's.
pub(crate) type FastMap<K, V> = std::collections::HashMap<K, V, foldhash::fast::FixedState>;
pub(crate) type FastSet<K> = std::collections::HashSet<K, foldhash::fast::FixedState>;

pub use bp::{bp_marginals, BpOptions, BpResult, LoopyBp};
pub use calc_phi::{
    CalcPhi, EdgeCounts, PairPotential, Potentials, Relation, DEFAULT_PSEUDO_COUNT,
};
pub use dataset::{
    read_jsonl, read_jsonl_file, write_jsonl, CooccurrenceCounts, DatasetError, ImageRecord, Query,
    SceneGraphDataset, Triplet,
};
pub use exact::exact_marginals;
pub use factor_graph::{Evidence, Factor, FactorError, FactorGraph, InferenceError};
pub use lambda::{
    context_lambda, context_network, context_prior, lambda_on, ContextOptions, Lambda,
};
pub use likelihood::{likelihoods, likelihoods_with, LikelihoodReport};
pub use marginals::{marginals_report, MarginalsReport};
pub use network::{Edge, MarkovNetwork, Topology, Q_NODE, Q_PRIME_NODE};
pub use on_graph::{graph_lambda, graph_prior, ContextCache, GraphQuery};
pub use source::{ContextData, DatasetSource, DEFAULT_PRIOR_DATASET, VG_FILE};
pub use uai::{read_evidence, read_uai, write_evidence, write_uai, UaiError};
pub use vg::{TotalImages, VgCooccurrence, VgTable};
