//! A Zenoh session bound to one fleet, with typed publish and subscribe.

use crate::args::{ConfigError, ZenohArgs};
use sarp_wire::codec::{decode, encode, DecodeError};
use sarp_wire::keys::{KeyError, Keys};
use sarp_wire::{Envelope, WireType};
use std::collections::HashMap;
use std::marker::PhantomData;
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use zenoh::bytes::Encoding as ZEncoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::Session;

/// Queue length of typed subscribers. Zenoh's default (256) blocks its own thread when full;
/// a larger queue absorbs bursts (a recording replayed as fast as possible, 20 robots).
pub const SUBSCRIBER_QUEUE: usize = 8192;

/// How long closing a session may take before we give up (a broken link can hang `close`).
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(5);

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error("zenoh: {context}: {message}")]
    Zenoh { context: String, message: String },
    #[error("subscriber on {key} closed")]
    Closed { key: String },
}

fn zerr(context: impl Into<String>) -> impl FnOnce(zenoh::Error) -> BusError {
    let context = context.into();
    move |e| BusError::Zenoh {
        context,
        message: e.to_string(),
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
    /// Per key, the next sequence number. An async lock held across the put: concurrent puts
    /// on one key (several tasks in one service) must leave in sequence order, or receivers
    /// would count reorderings as gaps and duplicates.
    seqs: Mutex<HashMap<String, Arc<tokio::sync::Mutex<u64>>>>,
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

    fn seq_slot(&self, key: &str) -> Arc<tokio::sync::Mutex<u64>> {
        let mut seqs = self.seqs.lock().unwrap_or_else(|p| p.into_inner());
        seqs.entry(key.to_owned()).or_default().clone()
    }

    /// Wraps `body` in an envelope (next sequence number for `key`, current time) and puts it.
    /// Uses blocking congestion control: the system's messages are few and must not be lost.
    pub async fn put<B>(&self, key: &str, body: B) -> Result<Envelope<B>, BusError>
    where
        Envelope<B>: WireType,
    {
        let slot = self.seq_slot(key);
        let mut next = slot.lock().await;
        let envelope = Envelope::new(self.sender.clone(), *next, now_ns(), body);
        // Counted even if the put fails: receivers then see the gap, which is the truth.
        *next += 1;
        self.session
            .put(key, encode(&envelope))
            .encoding(bincode_encoding(<Envelope<B>>::TYPE_NAME))
            .congestion_control(CongestionControl::Block)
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
        let subscriber = self
            .session
            .declare_subscriber(key.to_owned())
            .with(zenoh::handlers::FifoChannel::new(SUBSCRIBER_QUEUE))
            .await
            .map_err(zerr(format!("subscribing to {key}")))?;
        Ok(TypedSubscriber {
            subscriber,
            key: key.to_owned(),
            _body: PhantomData,
        })
    }

    /// Waits until the session has a link to at least one peer or router, or `timeout` passes.
    /// A put right after opening may otherwise go nowhere.
    pub async fn wait_for_link(&self, timeout: Duration) -> bool {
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

    /// Waits until a subscriber matches or `timeout` passes.
    pub async fn wait_for_subscribers(&self, timeout: Duration) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        while !self.has_subscribers().await {
            if tokio::time::Instant::now() >= deadline {
                return false;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        true
    }

    pub fn key(&self) -> &str {
        &self.key
    }
}

/// A subscriber that decodes every sample into `B`.
pub struct TypedSubscriber<B> {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    key: String,
    _body: PhantomData<fn() -> B>,
}

impl<B> TypedSubscriber<B>
where
    Envelope<B>: WireType,
{
    /// The next message. `Ok(Err(_))` is a payload that did not decode (the caller logs and
    /// counts it and goes on); `Err(_)` means the subscriber is closed.
    pub async fn recv(&self) -> Result<Result<Received<B>, DecodeError>, BusError> {
        let sample = self
            .subscriber
            .recv_async()
            .await
            .map_err(|_| BusError::Closed {
                key: self.key.clone(),
            })?;
        let key = sample.key_expr().as_str().to_owned();
        let bytes = sample.payload().to_bytes();
        Ok(decode::<Envelope<B>>(&key, &bytes).map(|envelope| Received { key, envelope }))
    }

    pub fn key(&self) -> &str {
        &self.key
    }
}
