//! Inference: the context model of SARP as a service.
//!
//! It holds the scene-graph datasets ([`Datasets`]: one `D` for the bias on detection, one for
//! the context prior; built from the training floor plans, read from a JSONL file, or Visual
//! Genome's counts), follows the global scene graph (a snapshot at start, so a late joiner catches
//! up, then every delta; a delta that does not follow its version means some were missed, and
//! it re-queries the snapshot; so does graph fusion's announcement of another version after a
//! restart, also of an older one), and answers [`LikelihoodRequest`]s with `lambda(l) = pr(Q = 1 |
//! labels near waypoint l)` once its graph is at least at the requested version and holds the
//! images the request names (each delta names the image that caused it; a policy asks as soon
//! as a round's observations are in, so its request waits here for fusion's delta rather than
//! the policy waiting for it first). Requests that come early wait in a queue; after their
//! image wait, or at the latest after a timeout, they are answered on the graph it has, and the
//! reply says which version that was. Before it answers, the service takes every delta and
//! request already queued, so the requests a burst of deltas made ready (several tasks' rounds
//! at once) are answered together, on as many threads as there are cores ([`answer_all`]).
//!
//! The decisions are a sans-I/O core's ([`InferenceCore`]): it takes each delta, request and
//! snapshot with the time and says what to do (query the snapshot, publish a reply, count or
//! log a note), and when its next deadline is; it reads no clock and does no I/O. [`run`] is its adapter: it subscribes, passes each admitted message
//! to the core, drains what is already queued before asking the core to answer, runs the
//! snapshot queries the core asks for and feeds their answers back, publishes the replies,
//! records the notes, and sleeps until the core's deadline, the next message or the shutdown.
//!
//! The answers are those of `sarp_context::graph_lambda` and `graph_prior` (the Markov network
//! of the graph's labels and relations, CALC phi on `D`, BP with each waypoint's labels), read
//! through a `sarp_context::ContextCache` that keeps the network and each waypoint's labels
//! until the graph's stamps say they changed: two services with equal graphs, and the
//! evaluation with the same images, give bit-identical answers however they got there.

pub mod core;
mod follower;
mod model;
mod settings;

pub use crate::core::MAX_PENDING_REQUESTS;
pub use follower::Follower;
pub use model::{answer, answer_all, Datasets};
pub use settings::InferenceSettings;

use crate::core::{CoreOptions, InferenceCore, Output};
use sarp_bus::core::Clock;
use sarp_bus::service::ServiceContext;
use sarp_bus::{BusError, Received, TypedSubscriber};
use sarp_context::CooccurrenceCounts;
use sarp_fusion::FusionError;
use sarp_wire::{DecodeError, GraphDelta, LikelihoodRequest};
use std::collections::VecDeque;
use std::time::Duration;

/// Why the inference service stopped.
#[derive(Debug, thiserror::Error)]
pub enum InferenceServiceError {
    #[error(transparent)]
    Bus(#[from] BusError),
    #[error("the follower graph: {0}")]
    Graph(#[from] FusionError),
    #[error("inference settings: {0}")]
    Settings(String),
}

/// At most this many queued messages are taken after one before the ready requests are
/// answered (a flood cannot hold the answers back for long).
const DRAIN_AT_ONCE: usize = 256;

/// A message as a subscription hands it over.
type Message<B> = Result<Received<B>, DecodeError>;

/// Runs inference until the shutdown fires.
pub async fn run(
    ctx: ServiceContext,
    datasets: impl Into<Datasets>,
    settings: InferenceSettings,
) -> Result<(), InferenceServiceError> {
    let datasets: Datasets = datasets.into();
    let context = settings
        .context()
        .map_err(InferenceServiceError::Settings)?;
    let keys = ctx.bus.keys().clone();
    // Subscribe before the snapshot, so no delta falls between the two.
    let deltas = ctx.bus.subscribe::<GraphDelta>(&keys.graph_delta()).await?;
    let requests = ctx
        .bus
        .subscribe::<LikelihoodRequest>(&keys.likelihood_requests())
        .await?;
    let presence = ctx.announce().await?;
    let (bias, prior) = (datasets.bias.clone(), datasets.prior.clone());
    let core = InferenceCore::new(CoreOptions {
        datasets,
        context,
        request_timeout: Duration::from_millis(settings.request_timeout_ms),
        snapshot_key: keys.graph_snapshot(),
    })?;
    let mut adapter = Adapter {
        ctx: &ctx,
        core,
        clock: Clock::start(),
        snapshot_timeout: Duration::from_millis(settings.snapshot_timeout_ms),
        replies_key: keys.likelihood_replies(),
    };
    // A query sent before the session has a link goes nowhere and returns at once.
    ctx.bus.wait_for_link(adapter.snapshot_timeout).await;
    let joined = adapter.core.join(adapter.clock.now());
    adapter.execute(joined).await?;
    tracing::info!(
        dataset = bias.source().as_str(),
        images = bias.total_images(),
        prior_dataset = prior.source().as_str(),
        prior_images = prior.total_images(),
        network = context.topology.as_str(),
        potentials = context.potentials.as_str(),
        "inference up"
    );
    adapter.serve(&deltas, &requests).await?;
    // The last status goes out before the token goes.
    presence.close().await;
    Ok(())
}

/// The bus side of an [`InferenceCore`].
struct Adapter<'a> {
    ctx: &'a ServiceContext,
    core: InferenceCore,
    clock: Clock,
    snapshot_timeout: Duration,
    replies_key: String,
}

impl Adapter<'_> {
    /// Hands the core every message and deadline until the shutdown fires or a subscription
    /// ends; answers once what is already queued has been taken.
    async fn serve(
        &mut self,
        deltas: &TypedSubscriber<GraphDelta>,
        requests: &TypedSubscriber<LikelihoodRequest>,
    ) -> Result<(), BusError> {
        let (ctx, clock) = (self.ctx, self.clock);
        loop {
            let deadline = self.core.next_deadline();
            tokio::select! {
                msg = deltas.recv() => {
                    let Ok(msg) = msg else { break };
                    self.delta(msg).await?;
                }
                msg = requests.recv() => {
                    let Ok(msg) = msg else { break };
                    self.request(msg).await?;
                }
                _ = clock.sleep_until(deadline) => {}
                _ = ctx.shutdown.wait() => break,
            }
            self.drain(deltas, requests).await?;
            let asked = self.core.on_timer(clock.now());
            self.execute(asked).await?;
            let answers = self.core.answer_ready(clock.now());
            self.execute(answers).await?;
        }
        Ok(())
    }

    /// Whatever else came meanwhile, before answering: the requests that a burst of deltas
    /// (several tasks' rounds at once) made ready are then answered together.
    async fn drain(
        &mut self,
        deltas: &TypedSubscriber<GraphDelta>,
        requests: &TypedSubscriber<LikelihoodRequest>,
    ) -> Result<(), BusError> {
        for _ in 0..DRAIN_AT_ONCE {
            let delta = deltas.try_recv();
            let request = requests.try_recv();
            if delta.is_none() && request.is_none() {
                break;
            }
            if let Some(msg) = delta {
                self.delta(msg).await?;
            }
            if let Some(msg) = request {
                self.request(msg).await?;
            }
        }
        Ok(())
    }

    async fn delta(&mut self, msg: Message<GraphDelta>) -> Result<(), BusError> {
        let Some(r) = self.ctx.counters.admit(msg) else {
            return Ok(());
        };
        let out = self
            .core
            .on_delta(self.clock.now(), &r.key, r.envelope.body);
        self.execute(out).await
    }

    /// A request passes the gate only while the core's queue has room.
    async fn request(&mut self, msg: Message<LikelihoodRequest>) -> Result<(), BusError> {
        let core = &self.core;
        let Some(r) = self.ctx.counters.admit_with(msg, |_| core.admits_request()) else {
            return Ok(());
        };
        let out = self
            .core
            .on_request(self.clock.now(), r.key, r.envelope.body);
        self.execute(out).await
    }

    /// Carries out the core's outputs in order; a snapshot query's answer goes back to the
    /// core, and what it returns is carried out next.
    async fn execute(&mut self, outputs: Vec<Output>) -> Result<(), BusError> {
        let mut queue = VecDeque::from(outputs);
        while let Some(output) = queue.pop_front() {
            match output {
                Output::QuerySnapshot => {
                    let snapshot = self.ctx.bus.query_snapshot(self.snapshot_timeout).await?;
                    let now = self.clock.now();
                    let next = self.core.on_snapshot(now, snapshot.map(|env| env.body));
                    for output in next.into_iter().rev() {
                        queue.push_front(output);
                    }
                }
                Output::Reply(reply) => match self.ctx.bus.put(&self.replies_key, reply).await {
                    Ok(_) => self.ctx.counters.published(),
                    Err(e) => tracing::warn!("cannot publish a reply: {e}"),
                },
                Output::Figures {
                    graph_version,
                    resyncs,
                } => {
                    let counters = &self.ctx.counters;
                    counters.set_extra("graph_version", graph_version as f64);
                    counters.set_extra("resyncs", resyncs as f64);
                }
                Output::Note(note) => note.record(&self.ctx.counters),
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod fixtures;
