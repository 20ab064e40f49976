//! The loopback network every bench runs on, and a counting sink.
//!
//! One session (the hub, a peer) listens on a free loopback port and every other session is
//! its client, as in `sarp search`: a message between two clients takes the same two links
//! whether it is a bench's reference or the path under test.

use anyhow::Context;
use sarp_bus::{free_port, loopback_endpoint, Bus, CallbackSubscriber, Mode, ZenohArgs};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// How long any one wait of a bench may take before it is an error.
pub const WAIT: Duration = Duration::from_secs(60);

pub struct Net {
    pub hub: Bus,
    endpoint: String,
    fleet: String,
}

/// A fleet name no other run on this machine uses.
pub fn fleet(name: &str) -> String {
    format!("bench-{name}-{}", std::process::id())
}

impl Net {
    pub async fn new(name: &str) -> anyhow::Result<Self> {
        let fleet = fleet(name);
        let endpoint = loopback_endpoint(free_port().context("finding a free loopback port")?);
        let hub = Bus::open(
            &ZenohArgs::loopback_peer(&fleet, vec![endpoint.clone()], vec![]),
            "bench-hub",
        )
        .await?;
        Ok(Self {
            hub,
            endpoint,
            fleet,
        })
    }

    /// Arguments of a client of the hub.
    pub fn client_args(&self) -> ZenohArgs {
        ZenohArgs {
            mode: Some(Mode::Client),
            connect: vec![self.endpoint.clone()],
            no_multicast_scouting: true,
            fleet: self.fleet.clone(),
            ..Default::default()
        }
    }

    pub async fn client(&self, sender: &str) -> anyhow::Result<Bus> {
        let bus = Bus::open(&self.client_args(), sender).await?;
        anyhow::ensure!(
            bus.wait_for_link(WAIT).await,
            "{sender}: no link to the hub"
        );
        Ok(bus)
    }

    pub async fn close(self) {
        self.hub.close().await;
    }
}

/// A Zenoh router on a free loopback port (as a deployment's: every other session its
/// client), and the arguments of a client of it.
pub async fn loopback_router(fleet: &str) -> anyhow::Result<(zenoh::Session, ZenohArgs)> {
    let endpoint = loopback_endpoint(free_port()?);
    let args = ZenohArgs {
        mode: Some(Mode::Router),
        listen: vec![endpoint.clone()],
        no_multicast_scouting: true,
        fleet: fleet.to_owned(),
        ..Default::default()
    };
    let router = zenoh::open(args.to_config()?)
        .await
        .map_err(|e| anyhow::anyhow!("cannot start the router on {endpoint}: {e}"))?;
    let client = ZenohArgs {
        mode: Some(Mode::Client),
        connect: vec![endpoint],
        no_multicast_scouting: true,
        fleet: fleet.to_owned(),
        ..Default::default()
    };
    Ok((router, client))
}

/// Counts the samples on a key expression from Zenoh's callback (no queue, no decoding): the
/// fastest a subscriber can take delivery, and so the reference receiver of every bench.
pub struct Counter {
    count: Arc<AtomicU64>,
    _sub: CallbackSubscriber,
}

impl Counter {
    pub async fn on(bus: &Bus, key: &str) -> anyhow::Result<Self> {
        let count = Arc::new(AtomicU64::new(0));
        let c = count.clone();
        let sub = bus
            .subscribe_raw_with(key, move |_| {
                c.fetch_add(1, Ordering::Release);
            })
            .await?;
        Ok(Self { count, _sub: sub })
    }

    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Acquire)
    }

    /// Waits until `n` samples are in (polling at tokio's timer resolution, 1 ms: a bench's
    /// clock stops within that of the last arrival, so runs are sized to last far longer).
    pub async fn wait_for(&self, n: u64, what: &str) -> anyhow::Result<()> {
        let deadline = tokio::time::Instant::now() + WAIT;
        while self.count() < n {
            if tokio::time::Instant::now() > deadline {
                anyhow::bail!(
                    "{what}: {} of {n} messages arrived within {WAIT:?}",
                    self.count()
                );
            }
            tokio::time::sleep(Duration::from_micros(100)).await;
        }
        Ok(())
    }
}

/// Raw Zenoh round trips of a 256-byte payload from `a` to `b` and back (echoed by `b`), in
/// ms: the reference of every latency figure, over whatever links the two sessions have.
pub async fn round_trips(a: &Bus, b: &Bus, n: u64) -> anyhow::Result<Vec<f64>> {
    let z = |e: zenoh::Error| anyhow::anyhow!("{e}");
    let ping = format!("{}/bench/ping", a.keys().root());
    let pong = format!("{}/bench/pong", a.keys().root());
    let sub = b
        .session()
        .declare_subscriber(ping.clone())
        .await
        .map_err(z)?;
    let back = b
        .session()
        .declare_publisher(pong.clone())
        .await
        .map_err(z)?;
    let echo = tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if back.put(s.payload().clone()).await.is_err() {
                break;
            }
        }
    });
    let pongs = a.session().declare_subscriber(pong).await.map_err(z)?;
    a.wait_for_subscribers(&ping, WAIT).await?;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let publisher = a.session().declare_publisher(ping).await.map_err(z)?;
    let mut ms = Vec::new();
    for _ in 0..n {
        let t = std::time::Instant::now();
        publisher.put(vec![0u8; 256]).await.map_err(z)?;
        tokio::time::timeout(WAIT, pongs.recv_async())
            .await
            .context("no pong")?
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    echo.abort();
    Ok(ms)
}
