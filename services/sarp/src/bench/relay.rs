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
    let mut rig = Rig::start(&setup).await?;
    for (name, payload, encoding) in &cases {
        let case = Case {
            name,
            payload,
            encoding,
            n,
        };
        let rates = rig.measure(&case).await?;
        let alone = relay_alone(&setup, &case)?;
        push_figures(ctx, &case, &image, rates, alone);
    }
    rig.stop().await
}

/// One payload's run: its name, bytes and encoding, and how many messages.
struct Case<'a> {
    name: &'a str,
    payload: &'a [u8],
    encoding: &'a ZEncoding,
    n: u64,
}

/// Messages per second through the three paths.
struct Rates {
    relay: f64,
    raw: f64,
    forward: f64,
}

/// The relay, a robot, a sink and the bare forwarder on one bench network, with the sink's
/// counters of each path.
struct Rig {
    net: Net,
    keys: sarp_wire::keys::Keys,
    trigger: sarp_bus::service::ShutdownTrigger,
    relay: tokio::task::JoinHandle<Result<(), sarp_bus::BusError>>,
    relay_counters: std::sync::Arc<sarp_bus::service::Counters>,
    robot: sarp_bus::Bus,
    sink: sarp_bus::Bus,
    locals: Counter,
    raw_key: String,
    raw_sink: Counter,
    fwd_in: String,
    forwarded: Counter,
    forwarder: tokio::task::JoinHandle<anyhow::Result<()>>,
    forwarder_bus: sarp_bus::Bus,
    /// Local graphs the sink has had so far.
    delivered: u64,
}

impl Rig {
    async fn start(setup: &sarp_system::SystemSetup) -> anyhow::Result<Self> {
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
        Ok(Self {
            net,
            keys,
            trigger,
            relay,
            relay_counters,
            robot,
            sink,
            locals,
            raw_key,
            raw_sink,
            fwd_in,
            forwarded,
            forwarder,
            forwarder_bus,
            delivered: 0,
        })
    }

    /// `n` messages through the relay (to local graphs), `n` through raw pub/sub, and `n`
    /// through the bare forwarder; each path is warmed up first with a tenth of them (the
    /// first messages pay for route and buffer set-up).
    async fn measure(&mut self, case: &Case<'_>) -> anyhow::Result<Rates> {
        let warm = case.n / 10;
        self.through_relay(case, warm, "relay warm-up").await?;
        through(
            &self.robot,
            &self.raw_key,
            &self.raw_sink,
            case,
            warm,
            "raw Zenoh warm-up",
        )
        .await?;
        let (fwd, forwarded) = (&self.fwd_in, &self.forwarded);
        through(
            &self.robot,
            fwd,
            forwarded,
            case,
            warm,
            "bare forwarder warm-up",
        )
        .await?;
        let rate = |t: Instant| case.n as f64 / t.elapsed().as_secs_f64();
        let t = Instant::now();
        self.through_relay(case, case.n, "relay").await?;
        let relay = rate(t);
        let t = Instant::now();
        through(
            &self.robot,
            &self.raw_key,
            &self.raw_sink,
            case,
            case.n,
            "raw Zenoh",
        )
        .await?;
        let raw = rate(t);
        let t = Instant::now();
        let (fwd, forwarded) = (&self.fwd_in, &self.forwarded);
        through(&self.robot, fwd, forwarded, case, case.n, "bare forwarder").await?;
        let forward = rate(t);
        Ok(Rates {
            relay,
            raw,
            forward,
        })
    }

    /// `n` of the case's messages on the robot's raw key, until the sink has their local
    /// graphs.
    async fn through_relay(&mut self, case: &Case<'_>, n: u64, what: &str) -> anyhow::Result<()> {
        let key = self.keys.perception_raw("r1");
        let (payload, encoding) = (case.payload, case.encoding);
        blast(
            &self.robot,
            &key,
            payload,
            encoding,
            n,
            &self.locals,
            self.delivered,
        )
        .await?;
        self.delivered += n;
        self.locals.wait_for(self.delivered, what).await
    }

    /// Stops the forwarder and the relay (which must have refused none of the images).
    async fn stop(self) -> anyhow::Result<()> {
        self.forwarder.abort();
        self.forwarder_bus.close().await;
        let status = self.relay_counters.status("perception-relay", "0", 0.0);
        anyhow::ensure!(
            status.rejected == 0,
            "the relay rejected {} of the bench's images",
            status.rejected
        );
        self.trigger.trigger();
        tokio::time::timeout(WAIT, self.relay)
            .await
            .context("the relay did not stop")???;
        for b in [self.robot, self.sink] {
            b.close().await;
        }
        self.net.close().await;
        Ok(())
    }
}

/// `n` of the case's messages on `key`, until `sink` has counted them.
async fn through(
    robot: &sarp_bus::Bus,
    key: &str,
    sink: &Counter,
    case: &Case<'_>,
    n: u64,
    what: &str,
) -> anyhow::Result<()> {
    let base = sink.count();
    blast(robot, key, case.payload, case.encoding, n, sink, base).await?;
    sink.wait_for(base + n, what).await
}

/// The relay's own code alone, on this thread: what of the path is not Zenoh's (graphs/s).
fn relay_alone(setup: &sarp_system::SystemSetup, case: &Case<'_>) -> anyhow::Result<f64> {
    let labels = setup.world.layouts().labels();
    let mime = if case.name == "json" {
        "application/json"
    } else {
        "application/octet-stream"
    };
    let t = Instant::now();
    for _ in 0..case.n {
        let g = perception_relay::convert("k", "r1", mime, case.payload, &labels)
            .map_err(|e| anyhow::anyhow!("the bench's image was refused: {e}"))?;
        std::hint::black_box(sarp_wire::codec::encode(&sarp_wire::Envelope::new(
            "perception-relay.0",
            0,
            0,
            g,
        )));
    }
    Ok(case.n as f64 / t.elapsed().as_secs_f64())
}

fn push_figures(ctx: &mut Ctx, case: &Case<'_>, image: &LocalSceneGraph, rates: Rates, alone: f64) {
    let (name, n, bytes) = (case.name, case.n, case.payload.len());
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
            "{name} in, {bytes} B, {} detections",
            image.detections.len()
        ),
        rates.relay,
        "graphs/s",
    )
    .ceiling(rates.raw, "raw Zenoh pub/sub, same payload")
    .samples(n)
    .ratio_at_least(0.5);
    let fast = f.value >= 20_000.0;
    ctx.push(f.target(">= 20000 graphs/s", fast));
    ctx.push(
        Figure::new(
            BenchName::Relay,
            format!("{name} in, {bytes} B, against two crossings"),
            rates.relay,
            "graphs/s",
        )
        .ceiling(
            rates.forward,
            "bare forwarder: the same two Zenoh crossings, no decoding",
        )
        .samples(n),
    );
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
