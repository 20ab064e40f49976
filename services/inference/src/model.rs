//! The context model's answers: the datasets it reads and `lambda` for a request on a graph.
//! Pure functions of their inputs, shared by the service's core and the evaluation's benches.

use sarp_context::{
    context_prior, graph_lambda, graph_prior, lambda_on, ContextCache, ContextData, ContextOptions,
    GraphQuery, InferenceError, Lambda, MarkovNetwork,
};
use sarp_fusion::GlobalGraph;
use sarp_wire::{LikelihoodKind, LikelihoodReply, LikelihoodRequest};
use std::sync::Arc;

/// The counts inference reads, one per question: the bias on detection (`lambda`, from
/// Algorithm 1) ranks the waypoints of a room from the relations the target took part in;
/// the context prior (`lambda0`) ranks the rooms of a building from the labels already
/// known. Each dataset was chosen on the training floor plans for its job
/// (`docs/results.md`): Visual Genome's counts for the bias, the training views for the prior.
#[derive(Debug, Clone)]
pub struct Datasets {
    pub bias: Arc<ContextData>,
    pub prior: Arc<ContextData>,
}

/// One dataset for both questions (tests, a single `--dataset FILE`).
impl From<Arc<ContextData>> for Datasets {
    fn from(d: Arc<ContextData>) -> Self {
        Self {
            bias: d.clone(),
            prior: d,
        }
    }
}

/// `lambda` (or the context prior `lambda0`) for a request on a graph, by the functions the
/// evaluation calls too (`sarp_context::graph_lambda`, `sarp_context::graph_prior`): the
/// same graph gives the same vector to the last bit. It computes everything from the graph;
/// the service answers with [`answer_all`] and its cache, to the same bits.
pub fn answer(
    graph: &GlobalGraph,
    datasets: &Datasets,
    req: &LikelihoodRequest,
    options: &ContextOptions,
) -> Result<LikelihoodReply, InferenceError> {
    let query = query(req);
    let lambda = match req.kind {
        LikelihoodKind::Bias => graph_lambda(&*datasets.bias, graph, &query, options)?,
        LikelihoodKind::Prior => prior(graph_prior(&*datasets.prior, graph, &query)),
    };
    Ok(reply(graph, req, lambda))
}

fn query(req: &LikelihoodRequest) -> GraphQuery<'_> {
    GraphQuery {
        target: &req.target,
        positions: &req.waypoints,
        radius_m: req.radius_m,
    }
}

/// The context prior is a closed-form naive-Bayes posterior: no BP iterations.
fn prior(values: Vec<f64>) -> Lambda {
    Lambda {
        values,
        converged: true,
        iterations: 0,
    }
}

fn reply(graph: &GlobalGraph, req: &LikelihoodRequest, lambda: Lambda) -> LikelihoodReply {
    LikelihoodReply {
        task_id: req.task_id.clone(),
        request_id: req.request_id,
        graph_version: graph.version(),
        lambda: lambda.values,
        converged: lambda.converged,
        iterations: lambda.iterations as u32,
    }
}

/// What a request needs from the graph, read through the cache: its network (a bias) and the
/// labels at its waypoints.
struct Read<'r> {
    req: &'r LikelihoodRequest,
    network: Option<Arc<MarkovNetwork>>,
    locations: Vec<Vec<String>>,
}

impl Read<'_> {
    fn solve(
        &self,
        graph: &GlobalGraph,
        datasets: &Datasets,
        options: &ContextOptions,
    ) -> Result<LikelihoodReply, InferenceError> {
        let lambda = match &self.network {
            Some(network) => lambda_on(network, &self.locations, options)?,
            None => prior(context_prior(
                &*datasets.prior,
                &self.req.target,
                &self.locations,
            )),
        };
        Ok(reply(graph, self.req, lambda))
    }
}

/// Answers of `reqs` on one graph, in order: [`answer`]'s, to the bit. What they read off the
/// graph comes through `cache` (kept where the graph did not change since the last requests),
/// and the BP runs go on up to as many threads as the machine has cores (each answer is a pure
/// function of the graph and its request: the threads change when an answer is ready, not
/// what it is).
pub fn answer_all(
    graph: &GlobalGraph,
    datasets: &Datasets,
    reqs: &[LikelihoodRequest],
    options: &ContextOptions,
    cache: &mut ContextCache,
) -> Vec<Result<LikelihoodReply, InferenceError>> {
    let reads: Vec<Read<'_>> = reqs
        .iter()
        .map(|req| {
            let query = query(req);
            Read {
                req,
                network: (req.kind == LikelihoodKind::Bias)
                    .then(|| cache.network(&*datasets.bias, graph, &req.target, options)),
                locations: cache.labels_at(graph, &query),
            }
        })
        .collect();
    let one_by_one = || {
        reads
            .iter()
            .map(|r| r.solve(graph, datasets, options))
            .collect()
    };
    // Asked only when there is more than one: on Linux it reads the cgroup's CPU quota.
    if reads.len() <= 1 {
        return one_by_one();
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(reads.len());
    if threads <= 1 {
        return one_by_one();
    }
    let per_thread = reads.len().div_ceil(threads);
    std::thread::scope(|scope| {
        let chunks: Vec<_> = reads
            .chunks(per_thread)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|r| r.solve(graph, datasets, options))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        chunks
            .into_iter()
            .flat_map(|h| match h.join() {
                Ok(answers) => answers,
                Err(panic) => std::panic::resume_unwind(panic),
            })
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixtures::{graph, request, split_datasets};
    use sarp_context::context_prior;

    /// Answered together on several threads, requests get the answers they get one by one,
    /// in their order.
    #[test]
    fn answers_together_are_the_answers_one_by_one_in_order() {
        let datasets = split_datasets();
        let g = graph();
        let options = ContextOptions::paper();
        let reqs: Vec<LikelihoodRequest> = (0..7)
            .map(|i| LikelihoodRequest {
                request_id: i,
                ..request(if i % 2 == 0 {
                    LikelihoodKind::Bias
                } else {
                    LikelihoodKind::Prior
                })
            })
            .collect();
        let mut cache = ContextCache::new();
        let together = answer_all(&g, &datasets, &reqs, &options, &mut cache);
        assert_eq!(together.len(), reqs.len());
        for (req, got) in reqs.iter().zip(together) {
            let alone = answer(&g, &datasets, req, &options).unwrap();
            assert_eq!(got.unwrap(), alone);
        }
        assert!(answer_all(&g, &datasets, &[], &options, &mut cache).is_empty());
    }

    /// The prior reads the prior's dataset and the bias the bias's: with an Apple that goes
    /// with Sinks in one and with Toilets in the other, the prior's heavier waypoint is the
    /// one its own dataset points to, whatever the bias's dataset says.
    #[test]
    fn the_prior_and_the_bias_each_read_their_own_dataset() {
        let datasets = split_datasets();
        let g = graph();
        let options = ContextOptions::paper();
        let prior = answer(&g, &datasets, &request(LikelihoodKind::Prior), &options).unwrap();
        assert_eq!(
            prior.lambda,
            context_prior(
                &*datasets.prior,
                "Apple",
                &[vec!["Sink".into()], vec!["Toilet".into()]]
            )
        );
        assert!(prior.lambda[0] > prior.lambda[1], "{:?}", prior.lambda);
        let swapped = Datasets {
            bias: datasets.prior.clone(),
            prior: datasets.bias.clone(),
        };
        let other = answer(&g, &swapped, &request(LikelihoodKind::Prior), &options).unwrap();
        assert!(other.lambda[1] > other.lambda[0], "{:?}", other.lambda);
        // The bias is unchanged by the prior's dataset.
        let bias = answer(&g, &datasets, &request(LikelihoodKind::Bias), &options).unwrap();
        let same_bias = Datasets {
            bias: datasets.bias.clone(),
            prior: datasets.bias.clone(),
        };
        let bias2 = answer(&g, &same_bias, &request(LikelihoodKind::Bias), &options).unwrap();
        assert_eq!(bias.lambda, bias2.lambda);
    }
}
