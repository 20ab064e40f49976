//! `relay`: raw perception in (JSON and bincode) to local scene graphs out, against raw Zenoh
//! pub/sub of the same payloads between the same two sessions, and against a bare forwarder
//! (a session that takes each sample and puts its bytes on again, decoding nothing): the relay's
//! path crosses Zenoh twice, robot to relay and relay to sink, and the forwarder is what two
//! crossings cost with no work between them.

use super::net::{Counter, Net, WAIT};
use super::{BenchName, Ctx, Figure};
use anyhow::Context;
use sarp_bus::bus::{bincode_encoding, ZEncoding};
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_wire::perception::RawPerception;
use sarp_wire::{LocalSceneGraph, WireType};
use std::time::{Duration, Instant};

/// A real image: the simulated detector at the first waypoint of FloorPlan1's first placement.
pub fn sample_image(setup: &sarp_system::SystemSetup) -> anyhow::Result<LocalSceneGraph> {
    let trial = setup
        .world
        .trials("FloorPlan1")
        .next()
        .context("FloorPlan1 has no trial")?;
    let scene = setup.world.scene_of(trial)?;
    let wps = setup.world.waypoints("FloorPlan1")?;
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    Ok(setup.detector.observe(
        &scene,
        &sarp_world::camera_pose(&wps.positions[0], 0.0),
        "r1",
        0,
        &mut rng,
    ))
}

/// `n` enveloped copies of `image`, sent by robots r1, r2, ... r`robots` in turn on their
/// local-graph keys, as (key, bytes); each robot's sequence numbers go on from `seqs` (what it
/// sent before), so a stream after another is no duplicate.
pub fn local_graph_stream(
    keys: &sarp_wire::keys::Keys,
    image: &LocalSceneGraph,
    n: u64,
    robots: u64,
    seqs: &mut std::collections::HashMap<String, u64>,
) -> Vec<(String, Vec<u8>)> {
    (0..n)
        .map(|i| {
            let robot = format!("r{}", i % robots + 1);
            let seq = seqs.entry(robot.clone()).or_insert(0);
            let mut g = image.clone();
            g.robot_id = robot.clone();
            g.seq = *seq;
            let env = sarp_wire::Envelope::new(format!("sim-robot.{robot}"), *seq, i, g);
            *seq += 1;
            (keys.local_graph(&robot), sarp_wire::codec::encode(&env))
        })
        .collect()
}

/// Messages a sender may be ahead of its receiver. A sender that outruns a slower stage for
/// seconds fills every queue on the way, and Zenoh then closes the link (blocking congestion
/// control gives up after its `wait_before_close`, 5 s by default), losing what was queued.
pub const WINDOW: u64 = 2_000;

/// Puts `n` copies of `payload` on `key` as fast as blocking congestion control lets them go,
/// at most [`WINDOW`] ahead of what `received` has counted past `base`.
async fn blast(
    bus: &sarp_bus::Bus,
    key: &str,
    payload: &[u8],
    encoding: &ZEncoding,
    n: u64,
    received: &Counter,
    base: u64,
) -> anyhow::Result<()> {
    for i in 0..n {
        if i % 100 == 0 {
            received
                .wait_for((base + i).saturating_sub(WINDOW), key)
                .await?;
        }
        bus.put_raw(key, payload.to_vec(), encoding.clone()).await?;
    }
    Ok(())
}

pub async fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let n: u64 = ctx.pick(2_000, 20_000);
    let image = sample_image(&setup)?;
    let raw = RawPerception::from_local(&image);
    let cases = [
        (
            "bincode",
            sarp_wire::codec::encode(&raw),
            bincode_encoding(RawPerception::TYPE_NAME),
        ),
        (
            "json",
            serde_json::to_vec(&raw)?,
            ZEncoding::APPLICATION_JSON,
        ),
    ];

    let net = Net::new("relay").await?;
    let keys = net.hub.keys().clone();
    let (trigger, shutdown) = Shutdown::new();
    let relay_ctx = ServiceContext::new(
        net.client("perception-relay.0").await?,
        "perception-relay",
        "0",
        shutdown,
    );
    let relay_counters = relay_ctx.counters.clone();
    let relay = tokio::spawn(perception_relay::run(
        relay_ctx,
        setup.world.layouts().labels(),
    ));
    let robot = net.client("robot").await?;
    let sink = net.client("sink").await?;
    let locals = Counter::on(&sink, &keys.local_graph_any()).await?;
    let raw_key = format!("{}/bench/raw", keys.root());
    let raw_sink = Counter::on(&sink, &raw_key).await?;
    let fwd_in = format!("{}/bench/forward/in", keys.root());
    let fwd_out = format!("{}/bench/forward/out", keys.root());
    let forwarded = Counter::on(&sink, &fwd_out).await?;
    let forwarder_bus = net.client("forwarder").await?;
    let forwarder = tokio::spawn(forward(
        forwarder_bus.session().clone(),
        fwd_in.clone(),
        fwd_out,
    ));
    robot
        .wait_for_subscribers(&keys.perception_raw("r1"), WAIT)
        .await?;
    robot.wait_for_subscribers(&raw_key, WAIT).await?;
    robot.wait_for_subscribers(&fwd_in, WAIT).await?;
    tokio::time::sleep(Duration::from_millis(200)).await;

    let mut delivered = 0;
    for (name, payload, encoding) in &cases {
        // Warm-up: first messages pay for route and buffer set-up.
        let warm = n / 10;
        blast(
            &robot,
            &keys.perception_raw("r1"),
            payload,
            encoding,
            warm,
            &locals,
            delivered,
        )
        .await?;
        delivered += warm;
        locals.wait_for(delivered, "relay warm-up").await?;
        let base = raw_sink.count();
        blast(&robot, &raw_key, payload, encoding, warm, &raw_sink, base).await?;
        raw_sink.wait_for(base + warm, "raw Zenoh warm-up").await?;
        let base = forwarded.count();
        blast(&robot, &fwd_in, payload, encoding, warm, &forwarded, base).await?;
        forwarded
            .wait_for(base + warm, "bare forwarder warm-up")
            .await?;

        let t = Instant::now();
        blast(
            &robot,
            &keys.perception_raw("r1"),
            payload,
            encoding,
            n,
            &locals,
            delivered,
        )
        .await?;
        delivered += n;
        locals.wait_for(delivered, "relay").await?;
        let relay_rate = n as f64 / t.elapsed().as_secs_f64();

        let base = raw_sink.count();
        let t = Instant::now();
        blast(&robot, &raw_key, payload, encoding, n, &raw_sink, base).await?;
        raw_sink.wait_for(base + n, "raw Zenoh").await?;
        let raw_rate = n as f64 / t.elapsed().as_secs_f64();

        let base = forwarded.count();
        let t = Instant::now();
        blast(&robot, &fwd_in, payload, encoding, n, &forwarded, base).await?;
        forwarded.wait_for(base + n, "bare forwarder").await?;
        let forward_rate = n as f64 / t.elapsed().as_secs_f64();

        // The relay's own code alone, on this thread: what of the path is not Zenoh's.
        let labels = setup.world.layouts().labels();
        let mime = if *name == "json" {
            "application/json"
        } else {
            "application/octet-stream"
        };
        let t = Instant::now();
        for _ in 0..n {
            let g = perception_relay::convert("k", "r1", mime, payload, &labels)
                .map_err(|e| anyhow::anyhow!("the bench's image was refused: {e}"))?;
            std::hint::black_box(sarp_wire::codec::encode(&sarp_wire::Envelope::new(
                "perception-relay.0",
                0,
                0,
                g,
            )));
        }
        let alone = n as f64 / t.elapsed().as_secs_f64();
        ctx.push(
            Figure::new(
                BenchName::Relay,
                format!("{name}: decode, validate, encode alone"),
                alone,
                "graphs/s",
            )
            .samples(n),
        );

        let f = Figure::new(
            BenchName::Relay,
            format!(
                "{name} in, {} B, {} detections",
                payload.len(),
                image.detections.len()
            ),
            relay_rate,
            "graphs/s",
        )
        .ceiling(raw_rate, "raw Zenoh pub/sub, same payload")
        .samples(n)
        .ratio_at_least(0.5);
        let fast = f.value >= 20_000.0;
        ctx.push(f.target(">= 20000 graphs/s", fast));
        ctx.push(
            Figure::new(
                BenchName::Relay,
                format!("{name} in, {} B, against two crossings", payload.len()),
                relay_rate,
                "graphs/s",
            )
            .ceiling(
                forward_rate,
                "bare forwarder: the same two Zenoh crossings, no decoding",
            )
            .samples(n),
        );
    }
    forwarder.abort();
    forwarder_bus.close().await;
    let status = relay_counters.status("perception-relay", "0", 0.0);
    anyhow::ensure!(
        status.rejected == 0,
        "the relay rejected {} of the bench's images",
        status.rejected
    );
    trigger.trigger();
    tokio::time::timeout(WAIT, relay)
        .await
        .context("the relay did not stop")???;
    for b in [robot, sink] {
        b.close().await;
    }
    net.close().await;
    Ok(())
}

/// Takes every sample on `from` and puts its payload and encoding on `to` as they came, as the
/// relay takes and puts (a queued subscriber, a declared publisher, blocking congestion
/// control), with nothing in between.
async fn forward(session: zenoh::Session, from: String, to: String) -> anyhow::Result<()> {
    let z = |e: zenoh::Error| anyhow::anyhow!("bare forwarder: {e}");
    let sub = session
        .declare_subscriber(from)
        .with(zenoh::handlers::FifoChannel::new(
            sarp_bus::bus::SUBSCRIBER_QUEUE,
        ))
        .await
        .map_err(z)?;
    let publisher = session
        .declare_publisher(to)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(z)?;
    while let Ok(sample) = sub.recv_async().await {
        publisher
            .put(sample.payload().clone())
            .encoding(sample.encoding().clone())
            .await
            .map_err(z)?;
    }
    Ok(())
}
