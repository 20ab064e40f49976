//! `recorder`: messages recorded per second with nothing lost, against a bare `mcap::Writer`
//! fed the same messages and against raw Zenoh delivery of the same stream.
//!
//! The stream is what a fleet mostly sends: local scene graphs of a real image, in their
//! envelopes, from four robots. Three figures: the recorder end to end (a publisher's session,
//! the hub, the recorder's session, its writer thread, the file) against the bare writer and
//! against raw delivery; and the recorder's writer alone (`sarp_mcap::RecordingWriter`, the
//! part that is the recorder's own code) against the bare writer.

use super::net::{Counter, Net, WAIT};
use super::{BenchName, Ctx, Figure};
use anyhow::Context;
use recorder::{Recorder, RecorderOptions};
use sarp_bus::bus::bincode_encoding;
use sarp_mcap::{Incoming, RecordingWriter};
use sarp_wire::{Envelope, LocalSceneGraph, WireType};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::time::{Duration, Instant};

const ROBOTS: u64 = 4;

/// The bare writer: the same bytes, the same compression and chunk size, one channel per key,
/// no classification or bookkeeping.
fn bare_writer(path: &std::path::Path, stream: &[(String, Vec<u8>)]) -> anyhow::Result<f64> {
    let t = Instant::now();
    let file = std::fs::File::create(path).with_context(|| path.display().to_string())?;
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(sarp_mcap::writer::DEFAULT_CHUNK_SIZE))
        .create(BufWriter::new(file))?;
    let mut channels = BTreeMap::new();
    for (i, (key, bytes)) in stream.iter().enumerate() {
        let ch = match channels.get(key) {
            Some(c) => *c,
            None => {
                let c = w.add_channel(0, key, "bincode", &BTreeMap::new())?;
                channels.insert(key.clone(), c);
                c
            }
        };
        let h = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: i as u64,
            publish_time: i as u64,
        };
        w.write_to_known_channel(&h, bytes)?;
    }
    w.finish()?;
    Ok(stream.len() as f64 / t.elapsed().as_secs_f64())
}

fn recording_writer(
    path: &std::path::Path,
    stream: &[(String, Vec<u8>)],
    encoding: &str,
) -> anyhow::Result<f64> {
    // What the recorder's callback hands its writer thread.
    let incoming: Vec<Incoming> = stream
        .iter()
        .enumerate()
        .map(|(i, (key, bytes))| Incoming {
            key: key.clone(),
            zenoh_encoding: encoding.to_owned(),
            payload: bytes.clone(),
            log_time_ns: i as u64,
        })
        .collect();
    let t = Instant::now();
    let file = std::fs::File::create(path).with_context(|| path.display().to_string())?;
    let mut w = RecordingWriter::new(BufWriter::new(file))?;
    for m in &incoming {
        w.write(m)?;
    }
    w.finish()?;
    Ok(stream.len() as f64 / t.elapsed().as_secs_f64())
}

pub async fn run(ctx: &mut Ctx) -> anyhow::Result<()> {
    let setup = ctx.setup()?;
    let n: u64 = ctx.pick(5_000, 50_000);
    let image = super::relay::sample_image(&setup)?;
    let dir = std::env::temp_dir().join(format!("sarp-bench-recorder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;

    let net = Net::new("recorder").await?;
    let keys = net.hub.keys().clone();
    let encoding = bincode_encoding(<Envelope<LocalSceneGraph>>::TYPE_NAME);
    let stream =
        super::relay::local_graph_stream(&keys, &image, n, ROBOTS, &mut Default::default());
    let payload_bytes = stream[0].1.len();

    let bare = bare_writer(&dir.join("bare.mcap"), &stream)?;
    let writer = recording_writer(&dir.join("writer.mcap"), &stream, &encoding.to_string())?;
    ctx.push(
        Figure::new(
            BenchName::Recorder,
            format!("RecordingWriter alone, {payload_bytes} B"),
            writer,
            "msg/s",
        )
        .ceiling(bare, "bare mcap::Writer, same bytes")
        .samples(n)
        .ratio_at_least(0.8),
    );

    let robot = Robot {
        bus: net.client("robot").await?,
        stream: &stream,
        encoding,
        keys: keys.clone(),
    };
    let raw_rate = robot.raw_delivery(&net).await?;
    let (recorded, lossless) = robot.recorded(&net, &dir).await?;
    let case = format!("end to end, {payload_bytes} B, lossless");
    ctx.push(
        Figure::new(BenchName::Recorder, case.clone(), recorded, "msg/s")
            .ceiling(bare, "bare mcap::Writer, same bytes")
            .samples(n)
            .ratio_at_least(0.8)
            .target("received = written = sent", lossless),
    );
    ctx.push(
        Figure::new(BenchName::Recorder, case, recorded, "msg/s")
            .ceiling(raw_rate, "raw Zenoh delivery, same stream")
            .samples(n),
    );
    robot.bus.close().await;
    net.close().await;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// The session that sends the stream.
struct Robot<'a> {
    bus: sarp_bus::Bus,
    stream: &'a [(String, Vec<u8>)],
    encoding: sarp_bus::bus::ZEncoding,
    keys: sarp_wire::keys::Keys,
}

impl Robot<'_> {
    fn n(&self) -> u64 {
        self.stream.len() as u64
    }

    async fn put_all(&self, what: &'static str) -> anyhow::Result<()> {
        for (key, bytes) in self.stream {
            self.bus
                .put_raw(key, bytes.clone(), self.encoding.clone())
                .await
                .with_context(|| what)?;
        }
        Ok(())
    }

    /// Raw delivery of the stream to one session; messages/s.
    async fn raw_delivery(&self, net: &Net) -> anyhow::Result<f64> {
        let sink = net.client("sink").await?;
        let counter = Counter::on(&sink, &self.keys.all()).await?;
        self.bus
            .wait_for_subscribers(&self.keys.local_graph("r1"), WAIT)
            .await?;
        tokio::time::sleep(Duration::from_millis(200)).await;
        let t = Instant::now();
        self.put_all("raw stream").await?;
        counter.wait_for(self.n(), "raw Zenoh delivery").await?;
        let rate = self.n() as f64 / t.elapsed().as_secs_f64();
        drop(counter);
        sink.close().await;
        Ok(rate)
    }

    /// The stream recorded by the recorder on its own session, as the service runs it:
    /// messages/s, and whether every one was received and written. Lost messages are an
    /// error.
    async fn recorded(&self, net: &Net, dir: &std::path::Path) -> anyhow::Result<(f64, bool)> {
        let n = self.n();
        let rec_bus = net.client("recorder.0").await?;
        let mut opts = RecorderOptions::new(dir.join("rec.mcap"));
        opts.keys = vec![self.keys.all()];
        let rec = Recorder::start(&rec_bus, &opts).await?;
        // The closed sink's subscription may still match at the robot; a token the recorder's
        // session declares after its subscription (outside `keys.all()`, so that it is not
        // recorded) says that subscription has arrived.
        let ready = format!("{}-bench/recorder-ready", self.keys.root());
        let _token = rec_bus.declare_token(&ready).await?;
        self.bus
            .wait_alive(std::slice::from_ref(&ready), WAIT)
            .await?;
        self.bus
            .wait_for_subscribers(&self.keys.local_graph("r1"), WAIT)
            .await?;
        let t = Instant::now();
        self.put_all("recorded stream").await?;
        let deadline = Instant::now() + WAIT;
        while rec.written() < n {
            anyhow::ensure!(
                Instant::now() < deadline,
                "the recorder wrote {} of {n} messages within {WAIT:?}",
                rec.written()
            );
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let recorded = n as f64 / t.elapsed().as_secs_f64();
        let stats = rec.finish().await?;
        let lossless = stats.received == n && stats.written == n && stats.write_errors == 0;
        anyhow::ensure!(
            lossless,
            "messages lost: sent {n}, received {}, written {}, write errors {}",
            stats.received,
            stats.written,
            stats.write_errors
        );
        rec_bus.close().await;
        Ok((recorded, lossless))
    }
}
