//! The context model read off a fused global scene graph: the one place that turns a graph and
//! the positions of a map's search locations into `lambda` ([`graph_lambda`]) or the context
//! prior `lambda0` ([`graph_prior`]). The inference service answers its requests with them and
//! the evaluation calls them on its in-process graph, so the two read a graph the same way: the
//! graph's labels and relation triplets for the network, and the labels within the radius of
//! each location as that location's evidence.

use crate::dataset::CooccurrenceCounts;
use crate::factor_graph::InferenceError;
use crate::lambda::{context_lambda, context_prior, ContextOptions, Lambda};
use nalgebra::Point3;
use sarp_fusion::GlobalGraph;

/// Where on a graph the context model is asked: the target and the search locations.
#[derive(Debug, Clone, Copy)]
pub struct GraphQuery<'a> {
    pub target: &'a str,
    /// One position per search location (a map's waypoints or locations, in map order).
    pub positions: &'a [Point3<f64>],
    /// How near a label must be to count as seen at a location (`sarp_world::VISIBILITY_M`).
    pub radius_m: f64,
}

impl GraphQuery<'_> {
    /// The labels the graph holds within the radius of each location.
    pub fn labels_at(&self, graph: &GlobalGraph) -> Vec<Vec<String>> {
        self.positions
            .iter()
            .map(|p| graph.labels_near(p, self.radius_m))
            .collect()
    }
}

/// `lambda` for every location of `query` on `graph` ([`context_lambda`] on the graph's labels
/// and relations).
pub fn graph_lambda(
    dataset: &(impl CooccurrenceCounts + ?Sized),
    graph: &GlobalGraph,
    query: &GraphQuery<'_>,
    options: &ContextOptions,
) -> Result<Lambda, InferenceError> {
    context_lambda(
        dataset,
        query.target,
        &graph.labels(),
        &graph.triplets(),
        &query.labels_at(graph),
        options,
    )
}

/// The context prior `lambda0` for every location of `query` on `graph` ([`context_prior`] on
/// the labels seen at each location).
pub fn graph_prior(
    dataset: &(impl CooccurrenceCounts + ?Sized),
    graph: &GlobalGraph,
    query: &GraphQuery<'_>,
) -> Vec<f64> {
    context_prior(dataset, query.target, &query.labels_at(graph))
}
