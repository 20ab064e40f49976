//! `inference`: `lambda` for a task, as the inference service answers a bias request, on
//! global graphs of 100 to 100,000 instances over FloorPlan1's waypoints.
//!
//! The graphs are the fleet's kind: objects of the floor plan's vocabulary at random places
//! (so every waypoint sees many), with `on` relations between neighbours. Up to 10,000 they
//! stand in the room; 100,000 do not fit one room (a label's instances stand at least a match
//! radius apart), so that graph covers a floor ten times the room's area at the 10,000 graph's
//! density, the room one corner of it, as a large building's graph would.
//!
//! Before each request a robot's image of one waypoint (random order) is fused: it sees again
//! most of what stands there (at a few centimetres from where the graph has it, with the
//! graph's relations among them) and a few new objects related to what it saw. The service's
//! answer (`inference::answer_all` with its cache) is timed against the full computation that
//! reads everything off the graph again (`inference::answer`, what the evaluation calls), and
//! the two must agree to the bit.

use super::fusion::{detection, local_graph as image, on_relations};
use super::{quantile, BenchName, Ctx, Figure};
use anyhow::Context;
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_wire::{Detection, LikelihoodRequest, LocalSceneGraph, Relation};
use std::time::Instant;

/// The targets for the service's answer, by graph size.
const TARGETS_MS: [(usize, f64); 2] = [(10_000, 2.0), (100_000, 5.0)];
/// Objects a robot's image shows again, and new ones.
const SEEN_AGAIN: usize = 18;
const NEW_PER_IMAGE: usize = 2;

/// A floor box to place objects in.
#[derive(Debug, Clone, Copy)]
struct Floor {
    lo: Point3<f64>,
    hi: Point3<f64>,
}

fn grow(size: usize, labels: &[String], floor: Floor) -> anyhow::Result<GlobalGraph> {
    let mut g = GlobalGraph::new(FusionConfig {
        // A graph of exactly `size` instances, each seen once while it grows: keep them all.
        forget_after_images: None,
        misses: None,
        ..FusionConfig::default()
    })?;
    let mut rng = ChaCha8Rng::seed_from_u64(size as u64);
    let mut seq = 0;
    // New instances only where no instance of the label is within the match radius; stop at
    // `size` (a floor holds only so many of one label: the floor is large enough here).
    let mut tries = 0;
    while g.len() < size {
        tries += 1;
        anyhow::ensure!(tries < 100 * size, "cannot place {size} instances");
        let detections: Vec<Detection> = (0..20.min(size - g.len()))
            .map(|_| {
                let at = Point3::new(
                    rng.gen_range(floor.lo.x..floor.hi.x),
                    rng.gen_range(0.0..2.0),
                    rng.gen_range(floor.lo.z..floor.hi.z),
                );
                detection(&labels[rng.gen_range(0..labels.len())], at)
            })
            .collect();
        let relations = on_relations(detections.len());
        seq += 1;
        g.fuse(&image("grow", seq, detections, relations))?;
    }
    Ok(g)
}

/// A robot's image at `waypoint`: [`SEEN_AGAIN`] of the instances within sight again (a few
/// centimetres off), the graph's relations among them, and [`NEW_PER_IMAGE`] new objects,
/// each on one of those seen.
fn look(
    g: &GlobalGraph,
    waypoint: &Point3<f64>,
    labels: &[String],
    rng: &mut ChaCha8Rng,
    seq: u64,
) -> LocalSceneGraph {
    let near: Vec<sarp_wire::Instance> = g
        .instances_near(waypoint, sarp_world::VISIBILITY_M)
        .collect();
    let mut seen: Vec<&sarp_wire::Instance> = (0..SEEN_AGAIN.min(near.len()))
        .map(|_| &near[rng.gen_range(0..near.len())])
        .collect();
    seen.sort_by_key(|i| i.id);
    seen.dedup_by_key(|i| i.id);
    let jitter = |rng: &mut ChaCha8Rng| {
        Vector3::new(
            rng.gen_range(-0.03..0.03),
            rng.gen_range(-0.03..0.03),
            rng.gen_range(-0.03..0.03),
        )
    };
    let mut detections: Vec<Detection> = seen
        .iter()
        .map(|i| detection(&i.label, i.position + jitter(rng)))
        .collect();
    let index = |id: u64| seen.iter().position(|i| i.id == id).map(|k| k as u32);
    let mut relations: Vec<Relation> = g
        .relations()
        .filter_map(|r| {
            Some(Relation {
                subject: index(r.subject)?,
                predicate: r.predicate,
                object: index(r.object)?,
                score: 0.9,
            })
        })
        .collect();
    for _ in 0..NEW_PER_IMAGE {
        let at = waypoint
            + Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.0..2.0),
                rng.gen_range(-1.0..1.0),
            );
        detections.push(detection(&labels[rng.gen_range(0..labels.len())], at));
        if !seen.is_empty() {
            relations.push(Relation {
                subject: detections.len() as u32 - 1,
                predicate: "on".into(),
                object: rng.gen_range(0..seen.len()) as u32,
                score: 0.9,
            });
        }
    }
    image("looker", seq, detections, relations)
}

/// The room around FloorPlan1's waypoints, and a floor of ten times its area with the room in
/// one corner.
fn floors(waypoints: &[Point3<f64>]) -> (Floor, Floor) {
    let (mut lo, mut hi) = (waypoints[0], waypoints[0]);
    for p in waypoints {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    // The room is larger than its waypoints' hull: objects stand up to a metre beyond.
    lo -= Vector3::new(1.0, 0.0, 1.0);
    hi += Vector3::new(1.0, 0.0, 1.0);
    let side = 10f64.sqrt();
    let building = Floor {
        lo,
        hi: lo + (hi - lo).component_mul(&Vector3::new(side, 1.0, side)),
    };
    (Floor { lo, hi }, building)
}

/// What a bench of one graph size shares.
struct Bench<'a> {
    setup: &'a sarp_system::SystemSetup,
    labels: Vec<String>,
    req: LikelihoodRequest,
    options: sarp_context::ContextOptions,
    calls: usize,
}

/// The times (ms) of the service's answers and of the full computation, `calls` requests
/// each after an image, on a graph of `size` grown on `floor`; the graph at the end and the
/// triplets the images added.
struct Timed {
    served: Vec<f64>,
    full: Vec<f64>,
    graph: GlobalGraph,
    new_triplets: usize,
}

impl Bench<'_> {
    fn time(&self, size: usize, floor: Floor) -> anyhow::Result<Timed> {
        let mut g =
            grow(size, &self.labels, floor).with_context(|| format!("a graph of {size}"))?;
        let mut cache = sarp_context::ContextCache::new();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut served, mut full) = (Vec::new(), Vec::new());
        let structure_before = g.triplets().len();
        let (req, datasets, waypoints) = (&self.req, &self.setup.datasets, &self.req.waypoints);
        for call in 0..=self.calls {
            let at = &waypoints[rng.gen_range(0..waypoints.len())];
            let image = look(&g, at, &self.labels, &mut rng, call as u64 + 1);
            g.fuse(&image)?;
            let t = Instant::now();
            let mut replies = inference::answer_all(
                &g,
                datasets,
                std::slice::from_ref(req),
                &self.options,
                &mut cache,
            );
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let reply = replies.pop().context("no reply")??;
            let t = Instant::now();
            let reference = inference::answer(&g, datasets, req, &self.options)?;
            let reference_ms = t.elapsed().as_secs_f64() * 1e3;
            anyhow::ensure!(
                reply == reference,
                "the service's answer on {size} instances differs from the full computation's: {:?} against {:?}",
                reply.lambda,
                reference.lambda
            );
            // The first request fills the cache: a service's first after a start.
            if call > 0 {
                served.push(ms);
                full.push(reference_ms);
            }
        }
        let new_triplets = g.triplets().len() - structure_before;
        Ok(Timed {
            served,
            full,
            graph: g,
            new_triplets,
        })
    }
}

pub fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let waypoints = setup.world.waypoints("FloorPlan1")?;
    let (room, building) = floors(&waypoints.positions);
    let labels: Vec<String> = setup
        .world
        .layouts()
        .labels()
        .iter()
        .map(str::to_owned)
        .collect();
    anyhow::ensure!(!labels.is_empty(), "the world has no labels");
    let target = "Apple";
    let bench = Bench {
        setup: &setup,
        labels,
        req: LikelihoodRequest {
            kind: sarp_wire::LikelihoodKind::Bias,
            task_id: "bench".into(),
            request_id: 0,
            target: target.into(),
            min_graph_version: 0,
            waypoints: waypoints.positions.clone(),
            radius_m: sarp_world::VISIBILITY_M,
            images: vec![],
            images_wait_ms: 0,
        },
        // What the inference service runs with its default settings.
        options: inference::InferenceSettings::default()
            .context()
            .map_err(anyhow::Error::msg)?,
        calls: ctx.pick(5, 40),
    };
    let sizes: &[usize] = ctx.pick(&[100, 1_000, 10_000], &[100, 1_000, 10_000, 100_000]);
    for &size in sizes {
        let floor = if size > 10_000 { building } else { room };
        let mut t = bench.time(size, floor)?;
        let (p50, full_p50) = (quantile(&mut t.served, 0.5), quantile(&mut t.full, 0.5));
        let p99 = quantile(&mut t.served, 0.99);
        let mut f = Figure::new(
            BenchName::Inference,
            format!(
                "lambda({target}), {size} instances, {} labels, {} triplets (+{} over the run), {} waypoints, an image fused before each request: the service's answer, p50 (p99 {p99:.3} ms)",
                t.graph.labels().len(),
                t.graph.triplets().len(),
                t.new_triplets,
                waypoints.len()
            ),
            p50,
            "ms",
        )
        .ceiling(full_p50, "the full computation, equal to the bit")
        .samples(bench.calls as u64);
        if let Some(&(_, max)) = TARGETS_MS.iter().find(|(n, _)| *n == size) {
            f = f.target(format!("<= {max} ms"), p50 <= max);
        }
        ctx.push(f);
    }
    Ok(())
}
