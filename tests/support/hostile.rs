//! What the hostile-input tests (`tests/hostile_input.rs`) share: a bench of one test client
//! and the service under test on loopback, the hostile classes every enveloped key gets, and
//! the checks of a service's `rejected.<reason>` counters.

use sarp_bus::bus::{TypedSubscriber, ZEncoding};
use sarp_bus::service::{ServiceContext, Shutdown, ShutdownTrigger};
use sarp_bus::{free_port, loopback_endpoint, now_ns, Bus, ZenohArgs};
use sarp_wire::codec::{encode, MAX_MESSAGE_BYTES};
use sarp_wire::keys::Keys;
use sarp_wire::{Envelope, Status, WireType};
use serde::Serialize;
use std::time::{Duration, Instant};

/// How long any one wait of these tests may take.
pub const WAIT: Duration = Duration::from_secs(30);

/// One hostile input: the reason it must be counted under, and its bytes.
pub type Hostile = (&'static str, Vec<u8>);

/// `n` bytes that are no message: a fixed xorshift stream after a byte that no schema version
/// varint starts with (so they are `undecodable`, never `schema_version`).
pub fn noise(n: usize) -> Vec<u8> {
    let mut x = 0x9E37_79B9_7F4A_7C15u64;
    let mut out = vec![0xFF];
    out.extend((1..n).map(|_| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x as u8
    }));
    out
}

/// The classes every enveloped key gets, made from a valid envelope of the key's type: random
/// bytes and a truncation (`undecodable`), trailing bytes, another schema version, a payload
/// over the size limit.
pub fn byte_classes<B: Serialize + Clone>(valid: &Envelope<B>) -> Vec<Hostile> {
    let bytes = encode(valid);
    let mut trailing = bytes.clone();
    trailing.extend([0, 1, 2]);
    let mut other = valid.clone();
    other.schema_version = 99;
    vec![
        ("undecodable", noise(37)),
        ("undecodable", bytes[..bytes.len() / 2].to_vec()),
        ("trailing_bytes", trailing),
        ("schema_version", encode(&other)),
        ("too_large", vec![0; MAX_MESSAGE_BYTES + 1]),
    ]
}

/// An envelope from `sender`, stamped now.
pub fn envelope<B>(sender: &str, seq: u64, body: B) -> Envelope<B> {
    Envelope::new(sender, seq, now_ns(), body)
}

/// `body` from the sender of `after`, numbered and stamped before it: once `after` is
/// accepted, a stale message (`stale_seq`).
pub fn before<B>(after: &Envelope<B>, body: B) -> Envelope<B> {
    Envelope::new(
        after.sender.clone(),
        after.seq.saturating_sub(1),
        after.stamp_ns.saturating_sub(1),
        body,
    )
}

/// A test client on its own loopback endpoint, and the shutdown of the service under test.
pub struct Bench {
    pub client: Bus,
    pub keys: Keys,
    fleet: String,
    endpoint: String,
    pub trigger: ShutdownTrigger,
    shutdown: Shutdown,
}

impl Bench {
    /// The client listens on a free loopback port (multicast scouting off); services connect.
    pub async fn new(prefix: &str) -> Self {
        let fleet = crate::unique_fleet(prefix);
        let endpoint = loopback_endpoint(free_port().expect("a free port"));
        let client = Bus::open(
            &ZenohArgs::loopback_peer(&fleet, vec![endpoint.clone()], vec![]),
            "tester.0",
        )
        .await
        .expect("the test client opens");
        let keys = client.keys().clone();
        let (trigger, shutdown) = Shutdown::new();
        Self {
            client,
            keys,
            fleet,
            endpoint,
            trigger,
            shutdown,
        }
    }

    /// A session linked to the client, with the sender name `sender`.
    pub async fn bus(&self, sender: &str) -> Bus {
        Bus::open(
            &ZenohArgs::loopback_peer(&self.fleet, vec![], vec![self.endpoint.clone()]),
            sender,
        )
        .await
        .expect("a service session opens")
    }

    /// The context of the service under test, publishing its status every 100 ms.
    pub async fn service(&self, service: &str, instance: &str) -> ServiceContext {
        let bus = self.bus(&format!("{service}.{instance}")).await;
        let mut ctx = ServiceContext::new(bus, service, instance, self.shutdown.clone());
        ctx.status_period = Duration::from_millis(100);
        ctx
    }

    /// The context of a robot process under test (`ServiceContext::for_robot`).
    pub async fn robot_service(&self, service: &str, robot: &str) -> ServiceContext {
        let bus = self.bus(&format!("{service}.{robot}")).await;
        let mut ctx = ServiceContext::for_robot(bus, service, robot, self.shutdown.clone());
        ctx.status_period = Duration::from_millis(100);
        ctx
    }

    /// Waits for the liveliness token `key` (a service is up once its token is).
    pub async fn wait_alive(&self, key: &str) {
        self.client
            .wait_alive(&[key.to_owned()], WAIT)
            .await
            .unwrap_or_else(|e| panic!("{key} comes up: {e}"));
    }

    /// Puts each input on `key` as bincode (`application/octet-stream`).
    pub async fn send(&self, key: &str, inputs: &[Hostile]) {
        self.send_as(key, inputs, ZEncoding::APPLICATION_OCTET_STREAM)
            .await
    }

    /// Puts each input on `key` with `encoding`.
    pub async fn send_as(&self, key: &str, inputs: &[Hostile], encoding: ZEncoding) {
        for (_, bytes) in inputs {
            tokio::time::timeout(
                WAIT,
                self.client.put_raw(key, bytes.clone(), encoding.clone()),
            )
            .await
            .expect("a put in time")
            .expect("a put");
        }
    }

    /// A subscription of the test client.
    pub async fn subscribe<B>(&self, key: &str) -> TypedSubscriber<B>
    where
        Envelope<B>: WireType,
    {
        self.client
            .subscribe::<B>(key)
            .await
            .expect("a subscription")
    }

    /// Triggers the shutdown and waits (up to 10 s) for the service under test to end; panics
    /// unless it ended cleanly.
    pub async fn stop<T, E: std::fmt::Debug>(
        &self,
        service: tokio::task::JoinHandle<Result<T, E>>,
    ) -> T {
        self.trigger.trigger();
        tokio::time::timeout(Duration::from_secs(10), service)
            .await
            .expect("the service stops in time")
            .expect("the service does not panic")
            .expect("the service stops cleanly")
    }

    /// Puts one envelope (its own sender, seq and stamp) on `key`.
    pub async fn put<B: Serialize>(&self, key: &str, env: &Envelope<B>) {
        self.send(key, &[("", encode(env))]).await
    }
}

/// The next message on `sub`; panics if none comes within [`WAIT`] or it does not decode.
pub async fn next<B>(sub: &TypedSubscriber<B>) -> Envelope<B>
where
    Envelope<B>: WireType,
{
    tokio::time::timeout(WAIT, sub.recv())
        .await
        .expect("a message in time")
        .expect("the subscriber is open")
        .expect("the message decodes")
        .envelope
}

/// A message on `sub` within `wait`, if any (what must not come).
pub async fn within<B>(sub: &TypedSubscriber<B>, wait: Duration) -> Option<Envelope<B>>
where
    Envelope<B>: WireType,
{
    let r = tokio::time::timeout(wait, sub.recv()).await.ok()?;
    Some(r.ok()?.ok()?.envelope)
}

/// A status extra figure (0 when absent).
pub fn extra(s: &Status, name: &str) -> f64 {
    s.extra
        .iter()
        .find(|(n, _)| n == name)
        .map_or(0.0, |(_, v)| *v)
}

/// How often `reason` occurs in `sent`.
fn sent_for(sent: &[Hostile], reason: &str) -> f64 {
    sent.iter().filter(|(r, _)| *r == reason).count() as f64
}

/// The first status on `sub` that has counted every input of `sent` by its reason; panics
/// after [`WAIT`] with the last status. Then checks that it counted exactly those: each
/// reason's `rejected.<reason>` is how often it was sent, and `rejected` their sum.
pub async fn counted(sub: &TypedSubscriber<Status>, sent: &[Hostile]) -> Status {
    let deadline = Instant::now() + WAIT;
    let mut last = None;
    let s = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let got = tokio::time::timeout(left, sub.recv()).await;
        let Ok(Ok(Ok(r))) = got else {
            // The reasons only: the inputs themselves run to megabytes.
            let reasons: Vec<&str> = sent.iter().map(|(r, _)| *r).collect();
            panic!("no status counted every rejection of {reasons:?}; the last: {last:#?}")
        };
        let s = r.envelope.body;
        if s.rejected >= sent.len() as u64 {
            break s;
        }
        last = Some(s);
    };
    for reason in sent.iter().map(|(r, _)| *r) {
        assert_eq!(
            extra(&s, &format!("rejected.{reason}")),
            sent_for(sent, reason),
            "rejected.{reason}: {s:#?}"
        );
    }
    assert_eq!(s.rejected, sent.len() as u64, "{s:#?}");
    s
}
