//! `inference`: `lambda` for a task (the inference service's answer to a bias request, by the
//! library call it makes) on global graphs of 100, 1,000 and 10,000 instances over FloorPlan1.
//!
//! The graphs are the fleet's kind: objects of the floor plan's vocabulary at random places
//! inside the room (so every waypoint sees many), with `on` relations between neighbours.

use super::{quantile, BenchName, Ctx, Figure};
use anyhow::Context;
use nalgebra::{Isometry3, Point3};
use rand::{Rng, SeedableRng};
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_wire::{Detection, LocalSceneGraph};
use std::time::Instant;

fn graph(
    size: usize,
    labels: &[String],
    lo: Point3<f64>,
    hi: Point3<f64>,
) -> anyhow::Result<GlobalGraph> {
    let mut g = GlobalGraph::new(FusionConfig {
        // A graph of exactly `size` instances, each seen once while it grows: keep them all.
        forget_after_images: None,
        misses: None,
        ..FusionConfig::default()
    })?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(size as u64);
    let mut seq = 0;
    // New instances only where no instance of the label is within the match radius; stop at
    // `size` (a room holds only so many of one label: the vocabulary is large enough here).
    let mut tries = 0;
    while g.len() < size {
        tries += 1;
        anyhow::ensure!(tries < 100 * size, "cannot place {size} instances");
        let detections: Vec<Detection> = (0..20.min(size - g.len()))
            .map(|_| Detection {
                label: labels[rng.gen_range(0..labels.len())].clone(),
                score: 0.9,
                bbox_xyxy: [0.0; 4],
                centroid_camera: Point3::new(
                    rng.gen_range(lo.x..hi.x),
                    rng.gen_range(0.0..2.0),
                    rng.gen_range(lo.z..hi.z),
                ),
            })
            .collect();
        let relations = super::fusion::on_relations(detections.len());
        seq += 1;
        g.fuse(&LocalSceneGraph {
            robot_id: "grow".into(),
            seq,
            stamp_ns: seq,
            pose: Isometry3::identity(),
            detections,
            relations,
        })?;
    }
    Ok(g)
}

pub fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let waypoints = setup.world.waypoints("FloorPlan1")?;
    let (mut lo, mut hi) = (waypoints.positions[0], waypoints.positions[0]);
    for p in &waypoints.positions {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    // The room is larger than its waypoints' hull: objects stand up to a metre beyond.
    lo -= nalgebra::Vector3::new(1.0, 0.0, 1.0);
    hi += nalgebra::Vector3::new(1.0, 0.0, 1.0);
    let labels: Vec<String> = setup
        .world
        .layouts()
        .labels()
        .iter()
        .map(str::to_owned)
        .collect();
    anyhow::ensure!(!labels.is_empty(), "the world has no labels");
    let target = "Apple".to_string();
    let req = sarp_wire::LikelihoodRequest {
        kind: sarp_wire::LikelihoodKind::Bias,
        task_id: "bench".into(),
        request_id: 0,
        target: target.clone(),
        min_graph_version: 0,
        waypoints: waypoints.positions.clone(),
        radius_m: sarp_world::VISIBILITY_M,
        images: vec![],
        images_wait_ms: 0,
    };
    // What the inference service runs with its default settings.
    let options = inference::InferenceSettings::default()
        .context()
        .map_err(anyhow::Error::msg)?;
    let calls = ctx.pick(3, 20);
    let mut first = None;
    for size in [100usize, 1_000, 10_000] {
        let g = graph(size, &labels, lo, hi).with_context(|| format!("a graph of {size}"))?;
        let mut ms = Vec::new();
        for _ in 0..calls {
            let t = Instant::now();
            let reply = inference::answer(&g, &setup.datasets, &req, &options)?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
            anyhow::ensure!(
                reply.lambda.len() == waypoints.len(),
                "lambda has {} entries for {} waypoints",
                reply.lambda.len(),
                waypoints.len()
            );
        }
        let p50 = quantile(&mut ms, 0.5);
        let base = *first.get_or_insert(p50);
        ctx.push(
            Figure::new(
                BenchName::Inference,
                format!(
                    "lambda({target}), {size} instances, {} labels, {} waypoints",
                    g.labels().len(),
                    waypoints.len()
                ),
                p50,
                "ms",
            )
            .ceiling(base, "the same at 100 instances")
            .samples(calls as u64),
        );
    }
    Ok(())
}
