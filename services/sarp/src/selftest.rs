//! `sarp selftest`: two Zenoh peers on loopback in this process, the recorder on one, a
//! publisher on the other; the recording is then read back and checked message by message.

use anyhow::{bail, ensure, Context};
use clap::Args;
use recorder::{Recorder, RecorderOptions};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_mcap::Recording;
use sarp_wire::{Envelope, Ping};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Args)]
pub struct SelftestArgs {
    /// How many messages to publish.
    #[arg(long, default_value_t = 1000)]
    messages: u64,
    /// Payload bytes per message.
    #[arg(long, default_value_t = 256)]
    payload: usize,
    /// Where to write the recording.
    #[arg(long, default_value = "recordings/selftest.mcap")]
    out: PathBuf,
    /// The fleet name used for keys.
    #[arg(long, default_value = "selftest")]
    fleet: String,
    /// Print one JSON object with the figures.
    #[arg(long)]
    json: bool,
}

pub fn run(args: &SelftestArgs) -> anyhow::Result<()> {
    crate::runtime()?.block_on(selftest(args))
}

async fn selftest(args: &SelftestArgs) -> anyhow::Result<()> {
    let endpoint = loopback_endpoint(free_port().context("finding a free loopback port")?);
    let (base, robot) = connect_peers(&args.fleet, &endpoint).await?;
    let recorder = Recorder::start(&base, &RecorderOptions::new(&args.out)).await?;
    let token = robot
        .declare_token(&robot.keys().robot_alive("selftest-publisher"))
        .await?;
    let started = Instant::now();
    let sent = publish_pings(&robot, args).await?;
    let publish_s = started.elapsed().as_secs_f64();
    // The liveliness token adds at least one message.
    wait_received(&recorder, args.messages + 1, Duration::from_secs(30)).await?;
    drop(token);
    // The token's removal is a message too: give it a moment to arrive before finishing.
    let _ = wait_received(&recorder, args.messages + 2, Duration::from_secs(2)).await;
    let stats = recorder.finish().await?;
    robot.close().await;
    base.close().await;
    let channels = check_recording(args, &sent, stats.written)?;
    let rate = args.messages as f64 / publish_s.max(1e-9);
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "messages": args.messages, "recorded": stats.written, "received": stats.received,
                "channels": channels, "publish_s": publish_s,
                "messages_per_s": rate, "out": args.out,
            })
        );
    } else {
        println!(
            "selftest: published {} messages over {endpoint} in {publish_s:.3} s ({rate:.0}/s)",
            args.messages
        );
        println!(
            "selftest: recorded {} messages on {channels} channels to {}; every payload matches, summary complete",
            stats.written,
            args.out.display()
        );
        println!("inspect it with: sarp mcap info {}", args.out.display());
    }
    Ok(())
}

/// The recorder's peer, listening on `endpoint`, and the publisher's, connected to it.
async fn connect_peers(fleet: &str, endpoint: &str) -> anyhow::Result<(Bus, Bus)> {
    let base = Bus::open(
        &ZenohArgs::loopback_peer(fleet, vec![endpoint.to_owned()], vec![]),
        "selftest-recorder",
    )
    .await?;
    let robot = Bus::open(
        &ZenohArgs::loopback_peer(fleet, vec![], vec![endpoint.to_owned()]),
        "selftest-publisher",
    )
    .await?;
    ensure!(
        robot.wait_for_link(Duration::from_secs(10)).await,
        "the two peers did not connect over {endpoint}"
    );
    Ok((base, robot))
}

/// Publishes the pings once the recorder's subscriber has matched; the envelopes sent.
async fn publish_pings(robot: &Bus, args: &SelftestArgs) -> anyhow::Result<Vec<Envelope<Ping>>> {
    let publisher = robot.publisher::<Ping>(&robot.keys().selftest()).await?;
    ensure!(
        publisher
            .wait_for_subscribers(Duration::from_secs(10))
            .await,
        "the recorder's subscriber never matched"
    );
    let mut sent = Vec::with_capacity(args.messages as usize);
    for index in 0..args.messages {
        let payload = (0..args.payload)
            .map(|i| (index as usize + i) as u8)
            .collect();
        sent.push(publisher.put(Ping { index, payload }).await?);
    }
    Ok(sent)
}

/// Waits until the recorder has received `n` messages, up to `timeout`.
async fn wait_received(recorder: &Recorder, n: u64, timeout: Duration) -> anyhow::Result<()> {
    let deadline = Instant::now() + timeout;
    while recorder.received() < n {
        if Instant::now() > deadline {
            bail!("the recorder got {} of {n} messages", recorder.received());
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    Ok(())
}

/// Reads the recording back: every ping, in order, as sent, and a complete summary; the
/// number of channels.
fn check_recording(
    args: &SelftestArgs,
    sent: &[Envelope<Ping>],
    written: u64,
) -> anyhow::Result<usize> {
    let rec = Recording::open(&args.out)?;
    let topic = format!("sarp/{}/selftest", args.fleet);
    let pings: Vec<_> = rec.matching(&topic).collect();
    ensure!(
        pings.len() as u64 == args.messages,
        "the recording holds {} of {} messages",
        pings.len(),
        args.messages
    );
    for (m, e) in pings.iter().zip(sent) {
        let got: Envelope<Ping> = sarp_wire::codec::decode(&m.topic, &m.data)?;
        ensure!(
            &got == e,
            "message {} differs from what was sent",
            e.body.index
        );
    }
    ensure!(
        rec.info.summary_messages == Some(written),
        "summary counts {:?}, the recorder wrote {written}",
        rec.info.summary_messages,
    );
    Ok(rec.info.channels.len())
}
