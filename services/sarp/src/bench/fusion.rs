//! `fusion`: the fusion update's per-image cost at graphs of 100, 10,000 and 100,000
//! instances (library, one thread), and local graphs fused and deltas published per second by
//! the graph-fusion service fed by 1, 10 and 100 robots, against the rate at which the relay
//! delivers local graphs (its figure in this run, or raw Zenoh of the same payloads).

use super::net::{Counter, Net, WAIT};
use super::relay::WINDOW;
use super::{BenchName, Ctx, Figure};
use anyhow::Context;
use nalgebra::{Isometry3, Point3};
use rand::{Rng, SeedableRng};
use sarp_bus::bus::bincode_encoding;
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_fusion::{FusionConfig, GlobalGraph};
use sarp_wire::{Detection, Envelope, LocalSceneGraph, Relation, WireType};
use std::time::{Duration, Instant};

const LABELS: [&str; 12] = [
    "Apple", "Bowl", "Cup", "Mug", "Plate", "Knife", "Fork", "Spoon", "Bread", "Tomato", "Lettuce",
    "Pot",
];

/// Objects 1 m apart on a square grid (twice the match radius: every one its own instance).
fn grid_position(i: usize, side: usize) -> Point3<f64> {
    Point3::new((i % side) as f64, 0.9, (i / side) as f64)
}

fn image(robot: &str, seq: u64, objects: &[(usize, Point3<f64>)]) -> LocalSceneGraph {
    let detections: Vec<Detection> = objects
        .iter()
        .map(|(i, p)| detection(LABELS[i % LABELS.len()], *p))
        .collect();
    let relations = on_relations(detections.len());
    local_graph(robot, seq, detections, relations)
}

/// A robot's image taken at the world's origin (camera frame = world frame), stamped `seq`.
pub fn local_graph(
    robot: &str,
    seq: u64,
    detections: Vec<Detection>,
    relations: Vec<Relation>,
) -> LocalSceneGraph {
    LocalSceneGraph {
        robot_id: robot.into(),
        seq,
        stamp_ns: seq,
        pose: Isometry3::identity(),
        detections,
        relations,
    }
}

/// A sure detection of `label` at `at`.
pub fn detection(label: &str, at: Point3<f64>) -> Detection {
    Detection {
        label: label.to_owned(),
        score: 0.9,
        bbox_xyxy: [0.0; 4],
        centroid_camera: at,
    }
}

/// `on` relations between neighbours of an image's `n` detections (1 on 0, 3 on 2, ...).
pub fn on_relations(n: usize) -> Vec<Relation> {
    (1..n as u32)
        .step_by(2)
        .map(|k| Relation {
            subject: k,
            predicate: "on".into(),
            object: k - 1,
            score: 0.9,
        })
        .collect()
}

/// Per-image cost (us) of fusing images of `per_image` re-sightings of random objects of a
/// graph of `size` instances.
fn per_image_cost(size: usize, images: usize, per_image: usize) -> anyhow::Result<(f64, usize)> {
    let side = (size as f64).sqrt().ceil() as usize;
    let mut g = GlobalGraph::new(FusionConfig {
        // A graph of exactly `size` instances, each seen once while it grows: keep them all.
        forget_after_images: None,
        misses: None,
        ..FusionConfig::default()
    })?;
    let all: Vec<(usize, Point3<f64>)> = (0..size).map(|i| (i, grid_position(i, side))).collect();
    for (k, chunk) in all.chunks(50).enumerate() {
        g.fuse(&image("grow", k as u64, chunk))?;
    }
    anyhow::ensure!(g.len() == size, "grew {} instances, not {size}", g.len());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(size as u64);
    let batch: Vec<LocalSceneGraph> = (0..images)
        .map(|k| {
            // Distinct objects: one image shows an object once.
            let picked = rand::seq::index::sample(&mut rng, size, per_image.min(size));
            let objects: Vec<(usize, Point3<f64>)> = picked
                .into_iter()
                .map(|i| {
                    let jitter = nalgebra::Vector3::new(
                        rng.gen_range(-0.1..0.1),
                        0.0,
                        rng.gen_range(-0.1..0.1),
                    );
                    (i, grid_position(i, side) + jitter)
                })
                .collect();
            image(&format!("r{}", k % 10), k as u64, &objects)
        })
        .collect();
    let t = Instant::now();
    for im in &batch {
        std::hint::black_box(g.fuse(im)?);
    }
    let us = t.elapsed().as_secs_f64() * 1e6 / images as f64;
    anyhow::ensure!(
        g.len() == size,
        "re-sightings made new instances ({} of {size})",
        g.len()
    );
    Ok((us, g.len()))
}

pub async fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    library(ctx)?;
    service(ctx).await
}

/// The library: the update must not grow with the graph.
fn library(ctx: &mut Ctx) -> anyhow::Result<()> {
    let images = ctx.pick(500, 20_000);
    let sizes = [100usize, 10_000, 100_000];
    let mut costs = Vec::new();
    for size in sizes {
        let (us, _) = per_image_cost(size, images, 20)?;
        costs.push(us);
    }
    for (size, us) in sizes.iter().zip(&costs) {
        let mut f = Figure::new(
            BenchName::Fusion,
            format!("fuse one image of 20, graph of {size}"),
            *us,
            "us",
        )
        .ceiling(costs[0], "the same at 100 instances")
        .samples(images as u64);
        if *size == 100_000 {
            let met = *us <= 2.0 * costs[0];
            f = f.target("<= 2x the cost at 100", met);
        }
        ctx.push(f);
    }
    Ok(())
}

/// The service on the bus: local graphs from 1, 10 and 100 robots in, deltas out, against the
/// relay's output rate of this run (or raw Zenoh pub/sub of the same graphs).
async fn service(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let sample = super::relay::sample_image(&setup)?;
    let n: u64 = ctx.pick(2_000, 20_000);
    let net = Net::new("fusion").await?;
    let keys = net.hub.keys().clone();
    let (trigger, shutdown) = Shutdown::new();
    let fusion_ctx = ServiceContext::new(
        net.client("graph-fusion.0").await?,
        "graph-fusion",
        "0",
        shutdown,
    );
    let counters = fusion_ctx.counters.clone();
    let service = tokio::spawn(graph_fusion::run(fusion_ctx, Default::default()));
    let rig = Rig {
        robots: net.client("robots").await?,
        sink: net.client("sink").await?,
        encoding: bincode_encoding(<Envelope<LocalSceneGraph>>::TYPE_NAME),
        raw_key: format!("{}/bench/raw", keys.root()),
        n,
    };
    let deltas = Counter::on(&rig.sink, &keys.graph_delta()).await?;
    let raw = Counter::on(&rig.sink, &rig.raw_key).await?;
    rig.robots
        .wait_for_subscribers(&keys.local_graph("r1"), WAIT)
        .await?;
    rig.robots.wait_for_subscribers(&rig.raw_key, WAIT).await?;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let relay_rate = ctx
        .figures
        .iter()
        .find(|f| f.bench == "relay" && f.case.starts_with("bincode in"))
        .map(|f| f.value);
    let mut published = 0;
    // Per robot, its next sequence number (robot r1 sends in every case).
    let mut seqs: std::collections::HashMap<String, u64> = Default::default();
    for robots in [1u64, 10, 100] {
        let stream = super::relay::local_graph_stream(&keys, &sample, n, robots, &mut seqs);
        let rate = rig.fused(&stream, &deltas, published).await?;
        published += n;
        let (ceiling, what) = match relay_rate {
            Some(r) => (r, "the relay's output rate, this run".to_string()),
            None => (
                rig.raw(&stream, &raw).await?,
                "raw Zenoh pub/sub, same local graphs".to_string(),
            ),
        };
        ctx.push(
            Figure::new(
                BenchName::Fusion,
                format!("service, {robots} robot(s), {} B graphs", stream[0].1.len()),
                rate,
                "deltas/s",
            )
            .ceiling(ceiling, what)
            .samples(n),
        );
    }
    let status = counters.status("graph-fusion", "0", 0.0);
    anyhow::ensure!(
        status.rejected == 0 && status.gaps == 0,
        "graph fusion rejected {} and saw {} gaps",
        status.rejected,
        status.gaps
    );
    trigger.trigger();
    tokio::time::timeout(WAIT, service)
        .await
        .context("graph fusion did not stop")??
        .context("graph fusion")?;
    for b in [rig.robots, rig.sink] {
        b.close().await;
    }
    net.close().await;
    Ok(())
}

/// The robots' and the sink's sessions of the service bench.
struct Rig {
    robots: sarp_bus::Bus,
    sink: sarp_bus::Bus,
    encoding: sarp_bus::bus::ZEncoding,
    raw_key: String,
    n: u64,
}

impl Rig {
    /// Puts the stream on the robots' keys, at most WINDOW images ahead of the deltas (see
    /// `relay::WINDOW`), until fusion has published a delta of each; deltas/s.
    async fn fused(
        &self,
        stream: &[(String, Vec<u8>)],
        deltas: &Counter,
        published: u64,
    ) -> anyhow::Result<f64> {
        let t = Instant::now();
        for (k, (key, bytes)) in stream.iter().enumerate() {
            if k as u64 % 100 == 0 {
                deltas
                    .wait_for(
                        (published + k as u64).saturating_sub(WINDOW),
                        "graph deltas",
                    )
                    .await?;
            }
            self.robots
                .put_raw(key, bytes.clone(), self.encoding.clone())
                .await?;
        }
        deltas.wait_for(published + self.n, "graph deltas").await?;
        Ok(self.n as f64 / t.elapsed().as_secs_f64())
    }

    /// The same graphs by raw pub/sub to the sink; messages/s.
    async fn raw(&self, stream: &[(String, Vec<u8>)], raw: &Counter) -> anyhow::Result<f64> {
        let base = raw.count();
        let t = Instant::now();
        for (_, bytes) in stream {
            self.robots
                .put_raw(&self.raw_key, bytes.clone(), self.encoding.clone())
                .await?;
        }
        raw.wait_for(base + self.n, "raw Zenoh").await?;
        Ok(self.n as f64 / t.elapsed().as_secs_f64())
    }
}
