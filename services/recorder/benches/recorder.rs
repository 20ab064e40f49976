//! Recorder and bus benchmarks, each against a reference measured in the same run.
//!
//! 1. Sustained recording rate: messages published from one Zenoh peer and written to MCAP by
//!    the recorder on another, versus a bare `mcap::Writer` writing the same payloads.
//! 2. Round-trip latency of a put/subscribe pair on loopback (echo on a second peer) through
//!    the typed bus helpers, versus raw Zenoh calls with the same payload size.
//!
//! `cargo bench -p recorder --bench recorder` (env `SARP_BENCH_MESSAGES`, default 20000;
//! `SARP_BENCH_ROUNDTRIPS`, default 2000).

use recorder::{Recorder, RecorderOptions};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_wire::{Envelope, Ping};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::time::{Duration, Instant};

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

async fn pair(fleet: &str) -> (Bus, Bus) {
    let ep = loopback_endpoint(free_port().unwrap());
    let a = Bus::open(
        &ZenohArgs::loopback_peer(fleet, vec![ep.clone()], vec![]),
        "bench-a",
    )
    .await
    .unwrap();
    let b = Bus::open(
        &ZenohArgs::loopback_peer(fleet, vec![], vec![ep]),
        "bench-b",
    )
    .await
    .unwrap();
    assert!(b.wait_for_link(Duration::from_secs(10)).await);
    (a, b)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

async fn recording_rate(n: u64, payload: usize) {
    let dir = tempfile::tempdir().unwrap();
    // Reference: bare mcap::Writer, same payload bytes, same compression.
    let bytes: Vec<Vec<u8>> = (0..n)
        .map(|i| {
            sarp_wire::codec::encode(&Envelope::new(
                "b",
                i,
                i,
                Ping {
                    index: i,
                    payload: vec![i as u8; payload],
                },
            ))
        })
        .collect();
    let t = Instant::now();
    {
        let file = std::fs::File::create(dir.path().join("bare.mcap")).unwrap();
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(sarp_mcap::writer::DEFAULT_CHUNK_SIZE))
            .create(BufWriter::new(file))
            .unwrap();
        let ch = w
            .add_channel(0, "sarp/bench/selftest", "bincode", &BTreeMap::new())
            .unwrap();
        for (i, b) in bytes.iter().enumerate() {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            w.write_to_known_channel(&h, b).unwrap();
        }
        w.finish().unwrap();
    }
    let bare = n as f64 / t.elapsed().as_secs_f64();

    let (a, b) = pair("bench").await;
    let rec = Recorder::start(&a, &RecorderOptions::new(dir.path().join("rec.mcap")))
        .await
        .unwrap();
    let publisher = b.publisher::<Ping>(&b.keys().selftest()).await.unwrap();
    assert!(
        publisher
            .wait_for_subscribers(Duration::from_secs(10))
            .await
    );
    let t = Instant::now();
    for i in 0..n {
        publisher
            .put(Ping {
                index: i,
                payload: vec![i as u8; payload],
            })
            .await
            .unwrap();
    }
    while rec.written() < n {
        tokio::time::sleep(Duration::from_micros(200)).await;
    }
    let stats = rec.finish().await.unwrap();
    let recorded = n as f64 / t.elapsed().as_secs_f64();
    assert!(stats.written >= n);
    println!("recording, {n} messages of {payload} B payload:");
    println!("  recorder (zenoh peer -> recorder -> MCAP):  {recorded:>10.0} msg/s");
    println!("  bare mcap::Writer (same bytes, zstd):        {bare:>10.0} msg/s");
    println!(
        "  ratio recorder / bare writer:                {:>10.3}",
        recorded / bare
    );
    a.close().await;
    b.close().await;
}

async fn roundtrip(n: u64, payload: usize) {
    let (a, b) = pair("rtt").await;
    // Typed helpers: echo Envelope<Ping> from ping to pong.
    let ping_key = b.keys().selftest();
    let pong_key = format!("{}/pong", b.keys().root());
    let echo_in = a.subscribe::<Ping>(&ping_key).await.unwrap();
    let echo_out = a.publisher::<Ping>(&pong_key).await.unwrap();
    let echo = tokio::spawn(async move {
        while let Ok(Ok(m)) = echo_in.recv().await {
            if echo_out.put(m.envelope.body).await.is_err() {
                break;
            }
        }
    });
    let pongs = b.subscribe::<Ping>(&pong_key).await.unwrap();
    let pings = b.publisher::<Ping>(&ping_key).await.unwrap();
    assert!(pings.wait_for_subscribers(Duration::from_secs(10)).await);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut typed = Vec::new();
    for i in 0..n {
        let t = Instant::now();
        pings
            .put(Ping {
                index: i,
                payload: vec![0; payload],
            })
            .await
            .unwrap();
        tokio::time::timeout(Duration::from_secs(5), pongs.recv())
            .await
            .unwrap()
            .unwrap()
            .unwrap();
        typed.push(t.elapsed().as_secs_f64() * 1e6);
    }
    echo.abort();

    // Raw Zenoh: the same pattern with bytes.
    let raw_ping = format!("{}/raw/ping", b.keys().root());
    let raw_pong = format!("{}/raw/pong", b.keys().root());
    let sa = a.session().clone();
    let sub = sa.declare_subscriber(raw_ping.clone()).await.unwrap();
    let pong_pub = sa.declare_publisher(raw_pong.clone()).await.unwrap();
    let raw_echo = tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if pong_pub.put(s.payload().clone()).await.is_err() {
                break;
            }
        }
    });
    let rsub = b.session().declare_subscriber(raw_pong).await.unwrap();
    let rpub = b.session().declare_publisher(raw_ping).await.unwrap();
    while !rpub
        .matching_status()
        .await
        .map(|m| m.matching())
        .unwrap_or(false)
    {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    let body = sarp_wire::codec::encode(&Envelope::new(
        "bench-b",
        0,
        0,
        Ping {
            index: 0,
            payload: vec![0; payload],
        },
    ));
    let mut raw = Vec::new();
    for _ in 0..n {
        let t = Instant::now();
        rpub.put(body.clone()).await.unwrap();
        tokio::time::timeout(Duration::from_secs(5), rsub.recv_async())
            .await
            .unwrap()
            .unwrap();
        raw.push(t.elapsed().as_secs_f64() * 1e6);
    }
    raw_echo.abort();
    typed.sort_by(f64::total_cmp);
    raw.sort_by(f64::total_cmp);
    println!("round trip on loopback, {n} put/subscribe pairs, {payload} B payload:");
    println!(
        "  bus helpers (typed, enveloped):  p50 {:>8.1} us  p99 {:>8.1} us",
        percentile(&typed, 0.5),
        percentile(&typed, 0.99)
    );
    println!(
        "  raw zenoh (bytes):               p50 {:>8.1} us  p99 {:>8.1} us",
        percentile(&raw, 0.5),
        percentile(&raw, 0.99)
    );
    println!(
        "  ratio helpers / raw (p50):       {:>8.3}",
        percentile(&typed, 0.5) / percentile(&raw, 0.5)
    );
    a.close().await;
    b.close().await;
}

fn main() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let n = env_or("SARP_BENCH_MESSAGES", 20_000);
    let rtts = env_or("SARP_BENCH_ROUNDTRIPS", 2_000);
    rt.block_on(async {
        recording_rate(n, 256).await;
        roundtrip(rtts, 256).await;
    });
}
