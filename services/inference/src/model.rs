//! The context model's answers: the datasets it reads and `lambda` for a request on a graph.
//! Pure functions of their inputs, shared by the service's core and the evaluation's benches.

use sarp_context::{
    graph_lambda, graph_prior, ContextData, ContextOptions, GraphQuery, InferenceError,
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
/// same graph gives the same vector to the last bit.
pub fn answer(
    graph: &GlobalGraph,
    datasets: &Datasets,
    req: &LikelihoodRequest,
    options: &ContextOptions,
) -> Result<LikelihoodReply, InferenceError> {
    let query = GraphQuery {
        target: &req.target,
        positions: &req.waypoints,
        radius_m: req.radius_m,
    };
    let (values, converged, iterations) = match req.kind {
        LikelihoodKind::Bias => {
            let lambda = graph_lambda(&*datasets.bias, graph, &query, options)?;
            (lambda.values, lambda.converged, lambda.iterations)
        }
        // The context prior is a closed-form naive-Bayes posterior: no BP iterations.
        LikelihoodKind::Prior => (graph_prior(&*datasets.prior, graph, &query), true, 0),
    };
    Ok(LikelihoodReply {
        task_id: req.task_id.clone(),
        request_id: req.request_id,
        graph_version: graph.version(),
        lambda: values,
        converged,
        iterations: iterations as u32,
    })
}

/// Answers of `reqs` on one graph, in order, computed on up to as many threads as the machine
/// has cores (each answer is a pure function of the graph and its request: the threads change
/// when an answer is ready, not what it is).
pub fn answer_all(
    graph: &GlobalGraph,
    datasets: &Datasets,
    reqs: &[LikelihoodRequest],
    options: &ContextOptions,
) -> Vec<Result<LikelihoodReply, InferenceError>> {
    let one_by_one = || {
        reqs.iter()
            .map(|r| answer(graph, datasets, r, options))
            .collect()
    };
    // Asked only when there is more than one: on Linux it reads the cgroup's CPU quota.
    if reqs.len() <= 1 {
        return one_by_one();
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(reqs.len());
    if threads <= 1 {
        return one_by_one();
    }
    let per_thread = reqs.len().div_ceil(threads);
    std::thread::scope(|scope| {
        let chunks: Vec<_> = reqs
            .chunks(per_thread)
            .map(|chunk| {
                scope.spawn(move || {
                    chunk
                        .iter()
                        .map(|r| answer(graph, datasets, r, options))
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
        let together = answer_all(&g, &datasets, &reqs, &options);
        assert_eq!(together.len(), reqs.len());
        for (req, got) in reqs.iter().zip(together) {
            let alone = answer(&g, &datasets, req, &options).unwrap();
            assert_eq!(got.unwrap(), alone);
        }
        assert!(answer_all(&g, &datasets, &[], &options).is_empty());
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
