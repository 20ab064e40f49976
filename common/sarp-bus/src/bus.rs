//! A Zenoh session bound to one fleet, with typed publish and subscribe.

use crate::args::{ConfigError, ZenohArgs};
use sarp_wire::codec::{decode, encode, DecodeError};
use sarp_wire::keys::{KeyError, Keys};
use sarp_wire::{Envelope, GraphSnapshot, WireType};
use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
/// Zenoh's encoding of a payload (MIME type and schema), re-exported so that callers of
/// [`Bus::put_raw`] and readers of [`RawSample::encoding`] need no Zenoh dependency.
pub use zenoh::bytes::Encoding as ZEncoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Locality, Sample, SampleKind};
use zenoh::Session;

pub use zenoh::liveliness::LivelinessToken;

/// Queue length of typed subscribers. Zenoh's default (256) blocks its own thread when full;
/// a larger queue absorbs bursts (a recording replayed as fast as possible, 20 robots).
pub const SUBSCRIBER_QUEUE: usize = 8192;

/// How many loopback ports [`Bus::open_on_a_free_port`] tries before it gives up.
pub const FREE_PORT_TRIES: usize = 5;

/// How long closing a session may take before we give up (a broken link can hang `close`).
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(5);

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Key(#[from] KeyError),
    /// Zenoh refused an operation; `context` says which (the source says why).
    #[error("zenoh: {context}")]
    Zenoh {
        context: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("subscriber on {key} closed")]
    Closed { key: String },
    /// [`Bus::wait_alive`]: some expected liveliness tokens did not appear in time.
    #[error("not up within {waited:?}: no liveliness token on {}", missing.join(", "))]
    NotAlive {
        missing: Vec<String>,
        waited: Duration,
    },
    /// [`Bus::wait_for_subscribers`]: nobody else subscribed to `key` in time.
    #[error("no subscriber on {key} within {waited:?}")]
    NoSubscribers { key: String, waited: Duration },
    /// [`Bus::open_on_a_free_port`]: no loopback port could be found or kept.
    #[error("finding a free loopback port: {0}")]
    NoFreePort(#[source] std::io::Error),
}

pub(crate) fn zerr(context: impl Into<String>) -> impl FnOnce(zenoh::Error) -> BusError {
    let context = context.into();
    move |source| BusError::Zenoh { context, source }
}

/// A key expression as Zenoh reads it (wildcards `*`, `**` and all): what a subscriber may be
/// declared on. Parsing checks it, so that a bad key on a command line is an error that names it
/// before anything is declared; [`KeyExpr::includes`] is Zenoh's own inclusion, which callers
/// use to drop keys that another already covers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyExpr(zenoh::key_expr::OwnedKeyExpr);

impl KeyExpr {
    pub fn parse(key: &str) -> Result<Self, BusError> {
        zenoh::key_expr::OwnedKeyExpr::try_from(key.to_owned())
            .map(Self)
            .map_err(zerr(format!("{key:?} is not a key expression")))
    }

    /// Whether every key that `other` matches, `self` matches too.
    pub fn includes(&self, other: &Self) -> bool {
        self.0.includes(&other.0)
    }

    pub fn as_str(&self) -> &str {
        self.0.as_str()
    }
}

impl std::fmt::Display for KeyExpr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.0.as_str())
    }
}

/// Shows an error with its sources, `outer: inner: innermost` (what anyhow's `{:#}` prints),
/// for log lines: `tracing::warn!("cannot publish: {}", ErrorChain(&e))`.
pub struct ErrorChain<'a>(pub &'a (dyn std::error::Error + 'static));

impl std::fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(e) = source {
            write!(f, ": {e}")?;
            source = e.source();
        }
        Ok(())
    }
}

/// Wall clock in nanoseconds since the Unix epoch (0 if the clock is before 1970).
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The Zenoh encoding of a bincode wire type: `application/octet-stream;<type name>`, so that
/// a recorder knows the type of every payload without a key table.
pub fn bincode_encoding(type_name: &str) -> ZEncoding {
    ZEncoding::APPLICATION_OCTET_STREAM.with_schema(type_name)
}

/// Splits a Zenoh encoding string into (mime, schema).
pub fn split_encoding(encoding: &ZEncoding) -> (String, Option<String>) {
    let s = encoding.to_string();
    match s.split_once(';') {
        Some((mime, schema)) if !schema.is_empty() => (mime.to_owned(), Some(schema.to_owned())),
        Some((mime, _)) => (mime.to_owned(), None),
        None => (s, None),
    }
}

/// One process's handle on the bus: a session, the fleet's keys and this sender's name.
pub struct Bus {
    session: Session,
    keys: Keys,
    sender: String,
    /// Per key, the next sequence number and a publisher declared on first use. An async lock
    /// held across the put: concurrent puts on one key (several tasks in one service) must
    /// leave in sequence order, or receivers would count reorderings as gaps and duplicates.
    seqs: Mutex<HashMap<String, Arc<tokio::sync::Mutex<KeySlot>>>>,
    /// Made by [`Bus::share`]: the session's other services are in this process.
    shared: bool,
}

/// What [`Bus::put`] keeps per key. A declared publisher, not `Session::put`: Zenoh then
/// resolves the key expression and its routes once, not on every message (measured by
/// `sarp bench relay`, whose every output goes through here).
#[derive(Default)]
struct KeySlot {
    next: u64,
    publisher: Option<Publisher<'static>>,
}

/// How long a liveliness query waits for replies.
pub const LIVELINESS_QUERY_TIMEOUT: Duration = Duration::from_millis(500);

/// A decoded message with what Zenoh said about it.
#[derive(Debug, Clone)]
pub struct Received<B> {
    pub key: String,
    pub envelope: Envelope<B>,
}

impl Bus {
    /// Opens a session from the common arguments. `sender` names this process in envelopes.
    pub async fn open(args: &ZenohArgs, sender: &str) -> Result<Self, BusError> {
        let keys = Keys::new(&args.fleet)?;
        Keys::check_id("sender", sender)?;
        let config = args.to_config()?;
        let session = zenoh::open(config)
            .await
            .map_err(zerr("opening the session"))?;
        Ok(Self {
            session,
            keys,
            sender: sender.to_owned(),
            seqs: Mutex::new(HashMap::new()),
            shared: false,
        })
    }

    /// Opens a session listening on a loopback port that was free a moment ago, and returns
    /// it with that endpoint (`args` makes the session's arguments from the endpoint). The
    /// port can be taken between the check and Zenoh's bind, by another process or a test
    /// running alongside that asked at the same moment: a bind that finds it in use tries
    /// another port, up to [`FREE_PORT_TRIES`] ports in all.
    pub async fn open_on_a_free_port(
        sender: &str,
        args: impl Fn(&str) -> ZenohArgs,
    ) -> Result<(Self, String), BusError> {
        let ports = std::iter::repeat_with(crate::free_port).take(FREE_PORT_TRIES);
        Self::open_on_first_bindable(sender, ports, args).await
    }

    /// [`Bus::open_on_a_free_port`] on the ports `ports` offers, in turn.
    async fn open_on_first_bindable(
        sender: &str,
        ports: impl IntoIterator<Item = std::io::Result<u16>>,
        args: impl Fn(&str) -> ZenohArgs,
    ) -> Result<(Self, String), BusError> {
        let mut last = None;
        for port in ports {
            let endpoint = crate::loopback_endpoint(port.map_err(BusError::NoFreePort)?);
            match Self::open(&args(&endpoint), sender).await {
                Ok(bus) => return Ok((bus, endpoint)),
                // Zenoh's error is opaque; its text names the OS's refusal.
                Err(e)
                    if ErrorChain(&e)
                        .to_string()
                        .contains("Address already in use") =>
                {
                    tracing::debug!(
                        endpoint,
                        "loopback port taken before the bind: trying another"
                    );
                    last = Some(e);
                }
                Err(e) => return Err(e),
            }
        }
        Err(last.unwrap_or_else(|| BusError::NoFreePort(std::io::Error::other("no port to try"))))
    }

    /// A handle for another sender on this bus's session, with its own sequence numbers. One
    /// process running several services gives them one session, as Zenoh advises: a message
    /// between two of them is then handed over in the process, with no link crossed (the
    /// embedded search's services, `sarp_system::run_search`). Its subscriptions, publishers
    /// and tokens go when it is dropped; the session closes with its last handle.
    pub fn share(&self, sender: &str) -> Result<Self, BusError> {
        Keys::check_id("sender", sender)?;
        Ok(Self {
            session: self.session.clone(),
            keys: self.keys.clone(),
            sender: sender.to_owned(),
            seqs: Mutex::new(HashMap::new()),
            shared: true,
        })
    }

    pub fn session(&self) -> &Session {
        &self.session
    }
    pub fn keys(&self) -> &Keys {
        &self.keys
    }
    pub fn sender(&self) -> &str {
        &self.sender
    }

    fn seq_slot(&self, key: &str) -> Arc<tokio::sync::Mutex<KeySlot>> {
        let mut seqs = self.seqs.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(slot) = seqs.get(key) {
            return slot.clone();
        }
        seqs.entry(key.to_owned()).or_default().clone()
    }

    /// Wraps `body` in an envelope (next sequence number for `key`, current time) and puts it.
    /// Uses blocking congestion control: the system's messages are few and must not be lost.
    pub async fn put<B>(&self, key: &str, body: B) -> Result<Envelope<B>, BusError>
    where
        Envelope<B>: WireType,
    {
        let slot = self.seq_slot(key);
        let mut slot = slot.lock().await;
        if slot.publisher.is_none() {
            let publisher = self
                .session
                .declare_publisher(key.to_owned())
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(zerr(format!("declaring a publisher on {key}")))?;
            slot.publisher = Some(publisher);
        }
        let envelope = Envelope::new(self.sender.clone(), slot.next, now_ns(), body);
        // Counted even if the put fails: receivers then see the gap, which is the truth.
        slot.next += 1;
        let bytes = encode(&envelope);
        slot.publisher
            .as_ref()
            .expect("declared above")
            .put(bytes)
            .encoding(bincode_encoding(<Envelope<B>>::TYPE_NAME))
            .await
            .map_err(zerr(format!("put on {key}")))?;
        Ok(envelope)
    }

    /// Puts bytes as they are (foreign JSON perception input, replays).
    pub async fn put_raw(
        &self,
        key: &str,
        bytes: Vec<u8>,
        encoding: ZEncoding,
    ) -> Result<(), BusError> {
        self.session
            .put(key, bytes)
            .encoding(encoding)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(zerr(format!("put on {key}")))
    }

    /// Declares a publisher of `B` on a fixed key, with its own sequence numbers.
    pub async fn publisher<B>(&self, key: &str) -> Result<TypedPublisher<B>, BusError>
    where
        Envelope<B>: WireType,
    {
        let publisher = self
            .session
            .declare_publisher(key.to_owned())
            .encoding(bincode_encoding(<Envelope<B>>::TYPE_NAME))
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(zerr(format!("declaring a publisher on {key}")))?;
        Ok(TypedPublisher {
            publisher,
            sender: self.sender.clone(),
            key: key.to_owned(),
            seq: tokio::sync::Mutex::new(0),
            _body: PhantomData,
        })
    }

    /// Subscribes to `B` on `key` (a key expression; wildcards allowed).
    pub async fn subscribe<B>(&self, key: &str) -> Result<TypedSubscriber<B>, BusError>
    where
        Envelope<B>: WireType,
    {
        self.queued(key, received::<B>).await
    }

    /// A subscriber on `key` whose samples queue up (at most `SUBSCRIBER_QUEUE`) and are handed
    /// out as `of` makes them.
    async fn queued<T>(&self, key: &str, of: fn(&Sample) -> T) -> Result<Queued<T>, BusError> {
        let subscriber = self
            .session
            .declare_subscriber(key.to_owned())
            .with(zenoh::handlers::FifoChannel::new(SUBSCRIBER_QUEUE))
            .await
            .map_err(zerr(format!("subscribing to {key}")))?;
        Ok(Queued::new(subscriber, key, of))
    }

    /// Waits until the session has a link to at least one peer or router, or `timeout` passes.
    /// A put right after opening may otherwise go nowhere. A shared handle ([`Bus::share`])
    /// does not wait: the services it talks to are in this process, and the session it shares
    /// may be the hub, whose clients are neither peers nor routers.
    pub async fn wait_for_link(&self, timeout: Duration) -> bool {
        if self.shared {
            return true;
        }
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            let info = self.session.info();
            let peers = info.peers_zid().await.count();
            let routers = info.routers_zid().await.count();
            if peers + routers > 0 {
                return true;
            }
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// How many liveliness tokens match `pattern` now (one query, bounded by
    /// [`LIVELINESS_QUERY_TIMEOUT`]): how launchers and clients tell that a service or robot
    /// is up, since every one declares its token after its subscriptions.
    pub async fn alive_count(&self, pattern: &str) -> Result<usize, BusError> {
        let replies = self
            .session
            .liveliness()
            .get(pattern.to_owned())
            .timeout(LIVELINESS_QUERY_TIMEOUT)
            .await
            .map_err(zerr(format!("liveliness query {pattern}")))?;
        let mut count = 0;
        while let Ok(r) = replies.recv_async().await {
            count += usize::from(r.result().is_ok());
        }
        Ok(count)
    }

    /// How many peers and routers this session has a link to now.
    pub async fn link_count(&self) -> usize {
        let info = self.session.info();
        info.peers_zid().await.count() + info.routers_zid().await.count()
    }

    /// Declares a liveliness token on `key`: others see it appear now and disappear when the
    /// token is dropped, the session closes or its lease expires.
    pub async fn declare_token(&self, key: &str) -> Result<LivelinessToken, BusError> {
        self.session
            .liveliness()
            .declare_token(key.to_owned())
            .await
            .map_err(zerr(format!("declaring the liveliness token {key}")))
    }

    /// Subscribes to the liveliness tokens matching `pattern`: a [`LivelinessChange`] when one
    /// appears or disappears. With `history`, the tokens alive now come first.
    pub async fn subscribe_liveliness(
        &self,
        pattern: &str,
        history: bool,
    ) -> Result<LivelinessSubscriber, BusError> {
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(pattern.to_owned())
            .history(history)
            .with(zenoh::handlers::FifoChannel::new(SUBSCRIBER_QUEUE))
            .await
            .map_err(zerr(format!("subscribing to liveliness {pattern}")))?;
        Ok(Queued::new(subscriber, pattern, LivelinessChange::of))
    }

    /// [`Bus::subscribe_liveliness`] with a callback run on Zenoh's thread for each change
    /// (it must not block; the recorder pushes into a channel).
    pub async fn subscribe_liveliness_with(
        &self,
        pattern: &str,
        history: bool,
        callback: impl Fn(LivelinessChange) + Send + Sync + 'static,
    ) -> Result<CallbackSubscriber, BusError> {
        let subscriber = self
            .session
            .liveliness()
            .declare_subscriber(pattern.to_owned())
            .history(history)
            .callback(move |sample| callback(LivelinessChange::of(&sample)))
            .await
            .map_err(zerr(format!("subscribing to liveliness {pattern}")))?;
        Ok(CallbackSubscriber(subscriber))
    }

    /// Subscribes to `key` without decoding: foreign input (JSON perception), or everything
    /// on the fleet's keys whatever its type (the monitor).
    pub async fn subscribe_raw(&self, key: &str) -> Result<RawSubscriber, BusError> {
        self.queued(key, RawSample::of).await
    }

    /// [`Bus::subscribe_raw`] with a callback run on Zenoh's thread for each sample (it must
    /// not block). Nothing is queued, so nothing is dropped or held up by a full queue.
    pub async fn subscribe_raw_with(
        &self,
        key: &str,
        callback: impl Fn(RawSample) + Send + Sync + 'static,
    ) -> Result<CallbackSubscriber, BusError> {
        let subscriber = self
            .session
            .declare_subscriber(key.to_owned())
            .callback(move |sample| callback(RawSample::of(&sample)))
            .await
            .map_err(zerr(format!("subscribing to {key}")))?;
        Ok(CallbackSubscriber(subscriber))
    }

    /// Declares a queryable on `key` that answers with `B` in an envelope (its own sequence
    /// numbers, this bus's sender).
    pub async fn queryable<B>(&self, key: &str) -> Result<TypedQueryable<B>, BusError>
    where
        Envelope<B>: WireType,
    {
        let queryable = self
            .session
            .declare_queryable(key.to_owned())
            .with(zenoh::handlers::FifoChannel::new(SUBSCRIBER_QUEUE))
            .await
            .map_err(zerr(format!("declaring a queryable on {key}")))?;
        Ok(TypedQueryable {
            queryable,
            sender: self.sender.clone(),
            key: key.to_owned(),
            seq: tokio::sync::Mutex::new(0),
            _body: PhantomData,
        })
    }

    /// Queries `selector` and decodes every reply as `B`, waiting at most `timeout` for them.
    /// Error replies are skipped; a reply that does not decode is an `Err` in the list.
    pub async fn query<B>(
        &self,
        selector: &str,
        timeout: Duration,
    ) -> Result<Vec<Result<Received<B>, DecodeError>>, BusError>
    where
        Envelope<B>: WireType,
    {
        let replies = self
            .session
            .get(selector.to_owned())
            .timeout(timeout)
            .await
            .map_err(zerr(format!("querying {selector}")))?;
        let mut out = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            let Ok(sample) = reply.result() else { continue };
            out.push(received::<B>(sample));
        }
        Ok(out)
    }

    /// Asks the fusion service for the global graph (what late joiners do): the newest of the
    /// snapshots that arrive within `timeout`, `None` when no fusion service answered.
    pub async fn query_snapshot(
        &self,
        timeout: Duration,
    ) -> Result<Option<Envelope<GraphSnapshot>>, BusError> {
        let replies = self
            .query::<GraphSnapshot>(&self.keys.graph_snapshot(), timeout)
            .await?;
        let mut best: Option<Envelope<GraphSnapshot>> = None;
        for reply in replies {
            match reply {
                Ok(r) => {
                    if best
                        .as_ref()
                        .is_none_or(|b| b.body.version < r.envelope.body.version)
                    {
                        best = Some(r.envelope);
                    }
                }
                Err(e) => tracing::warn!("bad snapshot reply: {e}"),
            }
        }
        Ok(best)
    }

    /// Waits until every one of `keys` (token keys or patterns) has a liveliness token, or
    /// `timeout` passes; the error names the missing ones. Every service declares its token
    /// after its subscriptions and queryables, so a token seen means those are declared.
    pub async fn wait_alive(&self, keys: &[String], timeout: Duration) -> Result<(), BusError> {
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<usize>();
        let mut subscribers = Vec::with_capacity(keys.len());
        for (i, key) in keys.iter().enumerate() {
            let tx = tx.clone();
            subscribers.push(
                self.subscribe_liveliness_with(key, true, move |change| {
                    if change.alive {
                        let _ = tx.send(i);
                    }
                })
                .await?,
            );
        }
        drop(tx);
        let mut seen = vec![false; keys.len()];
        let all = async {
            while seen.contains(&false) {
                match rx.recv().await {
                    Some(i) => seen[i] = true,
                    None => break,
                }
            }
        };
        let in_time = tokio::time::timeout(timeout, all).await.is_ok();
        for s in subscribers {
            s.undeclare().await;
        }
        if in_time && !seen.contains(&false) {
            return Ok(());
        }
        Err(BusError::NotAlive {
            missing: keys
                .iter()
                .zip(&seen)
                .filter(|(_, seen)| !**seen)
                .map(|(k, _)| k.clone())
                .collect(),
            waited: timeout,
        })
    }

    /// Waits until a subscriber in another session matches `key` (Zenoh's matching status of
    /// a publisher that only delivers remotely), or `timeout` passes: a put after this reaches
    /// at least one remote subscriber instead of going nowhere.
    pub async fn wait_for_subscribers(&self, key: &str, timeout: Duration) -> Result<(), BusError> {
        let publisher = self
            .session
            .declare_publisher(key.to_owned())
            .allowed_destination(Locality::Remote)
            .await
            .map_err(zerr(format!("declaring a publisher on {key}")))?;
        let matched = wait_matching(&publisher, timeout).await;
        let _ = publisher.undeclare().await;
        match matched? {
            true => Ok(()),
            false => Err(BusError::NoSubscribers {
                key: key.to_owned(),
                waited: timeout,
            }),
        }
    }

    /// Closes the session, giving up after [`CLOSE_TIMEOUT`].
    pub async fn close(self) {
        let _ = tokio::time::timeout(CLOSE_TIMEOUT, self.session.close()).await;
    }
}

/// A publisher of one wire type on one key.
pub struct TypedPublisher<B> {
    publisher: Publisher<'static>,
    sender: String,
    key: String,
    /// Held across the put, so concurrent puts leave in sequence order.
    seq: tokio::sync::Mutex<u64>,
    _body: PhantomData<fn(B)>,
}

impl<B> TypedPublisher<B>
where
    Envelope<B>: WireType,
{
    pub async fn put(&self, body: B) -> Result<Envelope<B>, BusError> {
        let mut next = self.seq.lock().await;
        let envelope = Envelope::new(self.sender.clone(), *next, now_ns(), body);
        *next += 1;
        self.publisher
            .put(encode(&envelope))
            .await
            .map_err(zerr(format!("put on {}", self.key)))?;
        Ok(envelope)
    }

    /// Whether any subscriber matches this publisher now.
    pub async fn has_subscribers(&self) -> bool {
        match self.publisher.matching_status().await {
            Ok(status) => status.matching(),
            Err(_) => false,
        }
    }

    /// Waits until a subscriber matches (Zenoh's matching listener) or `timeout` passes.
    pub async fn wait_for_subscribers(&self, timeout: Duration) -> bool {
        wait_matching(&self.publisher, timeout)
            .await
            .unwrap_or(false)
    }

    pub fn key(&self) -> &str {
        &self.key
    }
}

/// What every queued subscriber of this module holds: Zenoh's subscriber with its bounded
/// queue, and the key expression it was declared on (named when the queue closes).
/// A subscriber's queue of samples, each handed out as `T` (`of` makes one of a sample): the
/// one shape of [`TypedSubscriber`], [`RawSubscriber`] and [`LivelinessSubscriber`].
pub struct Queued<T> {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    key: String,
    of: fn(&Sample) -> T,
}

impl<T> Queued<T> {
    pub(crate) fn new(
        subscriber: Subscriber<FifoChannelHandler<Sample>>,
        key: &str,
        of: fn(&Sample) -> T,
    ) -> Self {
        Self {
            subscriber,
            key: key.to_owned(),
            of,
        }
    }

    /// The next item; `Err` once the subscriber is closed.
    pub async fn recv(&self) -> Result<T, BusError> {
        let sample = self
            .subscriber
            .recv_async()
            .await
            .map_err(|_| BusError::Closed {
                key: self.key.clone(),
            })?;
        Ok((self.of)(&sample))
    }

    /// An item already received, if any: a service that has several to act on takes them all
    /// before it acts (inference answers the requests a burst of deltas made ready at once),
    /// and a recorder drains the queue at shutdown.
    pub fn try_recv(&self) -> Option<T> {
        let sample = self.subscriber.try_recv().ok().flatten()?;
        Some((self.of)(&sample))
    }

    /// The key expression (or liveliness pattern) subscribed to.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// A subscriber that decodes every sample into `B`. `Ok(Err(_))` from `recv` is a payload that
/// did not decode (the caller logs and counts it and goes on); `Err(_)` means the subscriber
/// is closed.
pub type TypedSubscriber<B> = Queued<Result<Received<B>, DecodeError>>;

/// A sample decoded as `B` in an envelope, with the key it came on.
fn received<B>(sample: &Sample) -> Result<Received<B>, DecodeError>
where
    Envelope<B>: WireType,
{
    let key = sample.key_expr().as_str().to_owned();
    let bytes = sample.payload().to_bytes();
    decode::<Envelope<B>>(&key, &bytes).map(|envelope| Received { key, envelope })
}

/// Whether `publisher` has a matching subscriber within `timeout`: its matching listener is
/// declared before the status is read, so a match in between is not missed.
async fn wait_matching(publisher: &Publisher<'_>, timeout: Duration) -> Result<bool, BusError> {
    let key = publisher.key_expr().as_str().to_owned();
    let listener = publisher
        .matching_listener()
        .await
        .map_err(zerr(format!("declaring a matching listener on {key}")))?;
    let now = publisher
        .matching_status()
        .await
        .map_err(zerr(format!("reading the matching status of {key}")))?;
    if now.matching() {
        return Ok(true);
    }
    let matched = async {
        while let Ok(status) = listener.recv_async().await {
            if status.matching() {
                return true;
            }
        }
        false
    };
    Ok(tokio::time::timeout(timeout, matched)
        .await
        .unwrap_or(false))
}

/// A liveliness token appeared (`alive`) or went away (undeclared, session closed, lease
/// expired).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LivelinessChange {
    pub key: String,
    pub alive: bool,
}

impl LivelinessChange {
    fn of(sample: &Sample) -> Self {
        Self {
            key: sample.key_expr().as_str().to_owned(),
            alive: sample.kind() == SampleKind::Put,
        }
    }
}

/// Liveliness changes on a pattern ([`Bus::subscribe_liveliness`]).
pub type LivelinessSubscriber = Queued<LivelinessChange>;

/// A sample as it came, undecoded ([`Bus::subscribe_raw`]).
#[derive(Debug, Clone)]
pub struct RawSample {
    pub key: String,
    pub encoding: ZEncoding,
    pub payload: Vec<u8>,
}

impl RawSample {
    fn of(sample: &Sample) -> Self {
        Self {
            key: sample.key_expr().as_str().to_owned(),
            encoding: sample.encoding().clone(),
            payload: sample.payload().to_bytes().into_owned(),
        }
    }
}

/// Undecoded samples on a key expression ([`Bus::subscribe_raw`]).
pub type RawSubscriber = Queued<RawSample>;

/// A subscriber that runs a callback ([`Bus::subscribe_raw_with`],
/// [`Bus::subscribe_liveliness_with`]); dropping it undeclares it.
pub struct CallbackSubscriber(Subscriber<()>);

impl CallbackSubscriber {
    /// Undeclares the subscriber now: no callback runs after this returns.
    pub async fn undeclare(self) {
        let _ = self.0.undeclare().await;
    }
}

/// A query waiting for its reply ([`TypedQueryable::recv`]).
pub struct IncomingQuery(Query);

impl IncomingQuery {
    /// The selector's parameters (`key?parameters`), empty when there are none.
    pub fn parameters(&self) -> &str {
        self.0.parameters().as_str()
    }
}

/// A queryable that answers with `B` in an envelope ([`Bus::queryable`]).
pub struct TypedQueryable<B> {
    queryable: Queryable<FifoChannelHandler<Query>>,
    sender: String,
    key: String,
    seq: tokio::sync::Mutex<u64>,
    _body: PhantomData<fn(B)>,
}

impl<B> TypedQueryable<B>
where
    Envelope<B>: WireType,
{
    /// The next query; `Err` once the queryable is closed.
    pub async fn recv(&self) -> Result<IncomingQuery, BusError> {
        self.queryable
            .recv_async()
            .await
            .map(IncomingQuery)
            .map_err(|_| BusError::Closed {
                key: self.key.clone(),
            })
    }

    /// Answers `query` with `body` (next sequence number, current time) on this queryable's key.
    pub async fn reply(&self, query: &IncomingQuery, body: B) -> Result<Envelope<B>, BusError> {
        let mut next = self.seq.lock().await;
        let envelope = Envelope::new(self.sender.clone(), *next, now_ns(), body);
        *next += 1;
        query
            .0
            .reply(self.key.clone(), encode(&envelope))
            .encoding(bincode_encoding(<Envelope<B>>::TYPE_NAME))
            .await
            .map_err(zerr(format!("replying to a query on {}", self.key)))?;
        Ok(envelope)
    }

    pub fn key(&self) -> &str {
        &self.key
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A port taken between the check and the bind costs a try, not the session.
    #[tokio::test(flavor = "multi_thread")]
    async fn a_port_taken_before_the_bind_is_passed_over_for_the_next() {
        let taken = std::net::TcpListener::bind(("127.0.0.1", 0)).unwrap();
        let taken_port = taken.local_addr().unwrap().port();
        let free = crate::free_port().unwrap();
        let args = |endpoint: &str| ZenohArgs {
            mode: Some(crate::Mode::Peer),
            listen: vec![endpoint.to_owned()],
            no_multicast_scouting: true,
            fleet: "ports".into(),
            ..Default::default()
        };
        let opened = tokio::time::timeout(
            Duration::from_secs(20),
            Bus::open_on_first_bindable("test", [Ok(taken_port), Ok(free)], args),
        )
        .await
        .expect("the sessions open in time");
        let (bus, endpoint) = opened.expect("the second port binds");
        assert_eq!(endpoint, crate::loopback_endpoint(free));
        bus.close().await;

        // With every port taken, the error is the bind's, not a made-up one.
        let err = tokio::time::timeout(
            Duration::from_secs(20),
            Bus::open_on_first_bindable("test", [Ok(taken_port)], args),
        )
        .await
        .expect("the session fails in time")
        .err()
        .expect("a taken port does not bind");
        assert!(
            ErrorChain(&err)
                .to_string()
                .contains("Address already in use"),
            "{}",
            ErrorChain(&err)
        );
        drop(taken);
    }
}
