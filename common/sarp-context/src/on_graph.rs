//! The context model read off a fused global scene graph: the one place that turns a graph and
//! the positions of a map's search locations into `lambda` ([`graph_lambda`]) or the context
//! prior `lambda0` ([`graph_prior`]). The inference service answers its requests with them and
//! the evaluation calls them on its in-process graph, so the two read a graph the same way: the
//! graph's labels and relation triplets for the network, and the labels within the radius of
//! each location as that location's evidence.
//!
//! A service asks these of one graph request after request while images change it a little at
//! a time: [`ContextCache`] keeps the network and each location's labels with the graph's
//! stamps (`sarp_fusion::Stamp`) and recomputes only what an image changed, with the same
//! answers, to the bit, as the functions that compute everything.

use crate::calc_phi::Potentials;
use crate::dataset::CooccurrenceCounts;
use crate::factor_graph::InferenceError;
use crate::lambda::{
    context_lambda, context_network, context_prior, lambda_on, ContextOptions, Lambda,
};
use crate::network::{MarkovNetwork, Topology};
use crate::FastMap;
use nalgebra::Point3;
use sarp_fusion::{GlobalGraph, Stamp};
use std::sync::Arc;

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

/// What [`graph_lambda`] and [`graph_prior`] read off a graph, kept between requests: the
/// Markov network per target (rebuilt when the graph's labels or triplets change, which a
/// fused image seldom does once the fleet has seen a building) and the labels at each location
/// (re-read when an instance within its radius came, went or moved). With it a bias request
/// costs the locations an image changed and the BP runs, not the graph's size.
///
/// One cache serves one dataset: the networks' potentials are its counts. Entries of another
/// graph (a snapshot that replaced the follower's) never match its stamps and are dropped
/// when the cache outgrows its bounds.
#[derive(Debug, Default)]
pub struct ContextCache {
    networks: FastMap<NetworkKey, KeptNetwork>,
    near: FastMap<NearKey, (Stamp, Arc<[String]>)>,
}

type NetworkKey = (String, Topology, Potentials);

/// A network with the graph's stamp and the labels it was built from.
#[derive(Debug)]
struct KeptNetwork {
    stamp: Stamp,
    labels: Vec<String>,
    network: Arc<MarkovNetwork>,
}
/// A location by its position's and radius' bits.
type NearKey = [u64; 4];

/// Targets kept: the vocabulary's size and then some.
const MAX_NETWORKS: usize = 256;
/// Locations kept: the waypoints of many sites.
const MAX_LOCATIONS: usize = 16_384;

impl ContextCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// The labels the graph holds within the radius of each location, as
    /// [`GraphQuery::labels_at`] reads them.
    pub fn labels_at(&mut self, graph: &GlobalGraph, query: &GraphQuery<'_>) -> Vec<Vec<String>> {
        if self.near.len() + query.positions.len() > MAX_LOCATIONS {
            self.near.clear();
        }
        query
            .positions
            .iter()
            .map(|p| {
                let key = [p.x, p.y, p.z, query.radius_m].map(f64::to_bits);
                let stamp = graph.stamp_near(p, query.radius_m);
                match self.near.get(&key) {
                    Some((kept, labels)) if *kept == stamp => labels.to_vec(),
                    _ => {
                        let labels = graph.labels_near(p, query.radius_m);
                        self.near.insert(key, (stamp, labels.as_slice().into()));
                        labels
                    }
                }
            })
            .collect()
    }

    /// The network [`graph_lambda`] builds for `target` on `graph`, kept while the graph's
    /// labels and triplets stay the same; when only the triplets changed, the kept network
    /// trades the relations that went for those that came
    /// ([`MarkovNetwork::replace_relations`]), the same network as one built afresh.
    pub fn network(
        &mut self,
        dataset: &(impl CooccurrenceCounts + ?Sized),
        graph: &GlobalGraph,
        target: &str,
        options: &ContextOptions,
    ) -> Arc<MarkovNetwork> {
        let key = (target.to_owned(), options.topology, options.potentials);
        let stamp = graph.structure_stamp();
        if let Some(kept) = self.networks.get(&key) {
            if kept.stamp == stamp {
                return kept.network.clone();
            }
        }
        let labels = graph.label_strs();
        if let Some(kept) = self.networks.get_mut(&key) {
            if kept
                .labels
                .iter()
                .map(String::as_str)
                .eq(labels.iter().copied())
            {
                Arc::make_mut(&mut kept.network).replace_relations(&graph.triplet_strs(), dataset);
                kept.stamp = stamp;
                return kept.network.clone();
            }
        }
        if self.networks.len() >= MAX_NETWORKS {
            self.networks.clear();
        }
        let network = Arc::new(context_network(
            dataset,
            target,
            &labels,
            &graph.triplet_strs(),
            options,
        ));
        let kept = KeptNetwork {
            stamp,
            labels: labels.into_iter().map(str::to_owned).collect(),
            network: network.clone(),
        };
        self.networks.insert(key, kept);
        network
    }

    /// [`graph_lambda`], from what is kept where the graph did not change.
    pub fn lambda(
        &mut self,
        dataset: &(impl CooccurrenceCounts + ?Sized),
        graph: &GlobalGraph,
        query: &GraphQuery<'_>,
        options: &ContextOptions,
    ) -> Result<Lambda, InferenceError> {
        let network = self.network(dataset, graph, query.target, options);
        lambda_on(&network, &self.labels_at(graph, query), options)
    }

    /// [`graph_prior`], from the kept labels at each location.
    pub fn prior(
        &mut self,
        dataset: &(impl CooccurrenceCounts + ?Sized),
        graph: &GlobalGraph,
        query: &GraphQuery<'_>,
    ) -> Vec<f64> {
        context_prior(dataset, query.target, &self.labels_at(graph, query))
    }
}
