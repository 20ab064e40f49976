//! ROS 2 nodes on a sarp session, as rmw_zenoh makes them: a node's liveliness token, a
//! publisher's and a subscription's entity tokens (what `ros2 node list` and `ros2 topic list
//! -t` read), samples in CDR on rmw_zenoh's data keys with the 33-byte attachment. The formats
//! are `sarp_ros2`'s; this module only puts them on Zenoh.
//!
//! A transient-local publisher (a latched topic: [`Qos::LATCHED`]) is, as in rmw_zenoh, a
//! `zenoh_ext` AdvancedPublisher with a cache of the history's depth, detectable by late
//! subscribers (rmw_zenoh's transient-local subscriptions are AdvancedSubscribers that query
//! that cache), and, when reliable, with sample-miss heartbeats; its session needs
//! timestamping ([`crate::ZenohArgs::with_timestamping`]). Every other publisher is a plain put.
//!
//! A received sample that is not what it should be (no attachment, a bad one, CDR that does not
//! decode as the topic's type) comes out as a [`Ros2Refusal`] naming the key, for the caller
//! to count and log: never a panic, never a silent drop.

use crate::bus::{zerr, Bus, BusError, LivelinessToken, Queued};
use sarp_ros2::keys::{self, Durability, Entity, EntityKind, History, Node, Qos, Reliability};
use sarp_ros2::{Attachment, AttachmentError, CdrError, Message, TypeDescription};
use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};
use zenoh::sample::Sample;
use zenoh::Session;
use zenoh_ext::{AdvancedPublisher, AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig};

/// rmw_zenoh's heartbeat period for the sample-miss detection of reliable latched topics.
const LATCHED_HEARTBEAT: std::time::Duration = std::time::Duration::from_millis(500);

/// Node and entity ids, unique in the process (rmw_zenoh's are unique per session).
static NEXT_ID: AtomicU32 = AtomicU32::new(0);

fn next_id() -> u32 {
    NEXT_ID.fetch_add(1, Ordering::Relaxed)
}

/// A ROS 2 node: its token lives as long as the value.
pub struct Ros2Node {
    session: Session,
    node: Node,
    _token: LivelinessToken,
}

impl Ros2Node {
    /// Declares node `name` in `namespace` (`/robot1`, or `/`) on ROS domain `domain`.
    pub async fn declare(
        bus: &Bus,
        domain: u32,
        namespace: &str,
        name: &str,
    ) -> Result<Self, BusError> {
        let node = Node {
            domain,
            zid: bus.session().zid().to_string(),
            node_id: next_id(),
            enclave: String::new(),
            namespace: if namespace.is_empty() {
                "/".into()
            } else {
                namespace.into()
            },
            name: name.into(),
        };
        let token = bus.declare_token(&node.token()).await?;
        Ok(Self {
            session: bus.session().clone(),
            node,
            _token: token,
        })
    }

    /// The node as its token names it.
    pub fn node(&self) -> &Node {
        &self.node
    }

    fn entity(
        &self,
        kind: EntityKind,
        topic: &str,
        ty: &'static TypeDescription,
        qos: Qos,
    ) -> Entity {
        let topic = keys::topic_name(&self.node.namespace, topic);
        Entity::topic(self.node.clone(), next_id(), kind, &topic, ty, qos)
    }

    /// A publisher of `M` on `topic` (relative to the node's namespace unless it starts
    /// with `/`).
    pub async fn publisher<M: Message>(
        &self,
        topic: &str,
        qos: Qos,
    ) -> Result<Ros2Publisher<M>, BusError> {
        Ok(Ros2Publisher {
            raw: self.raw_publisher(topic, M::description(), qos).await?,
            _m: PhantomData,
        })
    }

    /// A publisher of type `ty` that takes CDR payloads made elsewhere (the ROS 2 views of
    /// `sarp_mcap::ros2`).
    pub async fn raw_publisher(
        &self,
        topic: &str,
        ty: &'static TypeDescription,
        qos: Qos,
    ) -> Result<Ros2RawPublisher, BusError> {
        let entity = self.entity(EntityKind::Publisher, topic, ty, qos);
        let key = keys::data_key(self.node.domain, &entity.topic, ty);
        let sink = match qos.durability {
            Durability::Volatile => Sink::Put(
                self.session
                    .declare_publisher(key.clone())
                    .await
                    .map_err(zerr(format!("declaring the publisher on {key}")))?,
            ),
            Durability::TransientLocal => Sink::Cached(self.cached(&key, qos).await?),
        };
        let token_key = entity.token();
        let token = self.token(&token_key).await?;
        Ok(Ros2RawPublisher {
            sink,
            key,
            gid: keys::gid(&token_key),
            sequence: AtomicI64::new(0),
            _token: token,
        })
    }

    /// A latched topic's publisher: the last `depth` samples cached for late subscribers.
    async fn cached(&self, key: &str, qos: Qos) -> Result<AdvancedPublisher<'static>, BusError> {
        let depth = match qos.history {
            History::KeepLast(n) => n.max(1) as usize,
            History::KeepAll => 1000,
        };
        let builder = self
            .session
            .declare_publisher(key.to_owned())
            .cache(CacheConfig::default().max_samples(depth))
            .publisher_detection();
        let builder = match qos.reliability {
            Reliability::Reliable => builder.sample_miss_detection(
                MissDetectionConfig::default().sporadic_heartbeat(LATCHED_HEARTBEAT),
            ),
            Reliability::BestEffort => builder,
        };
        builder.await.map_err(zerr(format!(
            "declaring the latched publisher on {key} (its session needs timestamping enabled)"
        )))
    }

    async fn token(&self, key: &str) -> Result<LivelinessToken, BusError> {
        self.session
            .liveliness()
            .declare_token(key.to_owned())
            .await
            .map_err(zerr(format!("declaring the liveliness token {key}")))
    }

    /// A subscription to `M` on `topic` (relative to the node's namespace unless it starts
    /// with `/`).
    pub async fn subscription<M: Message>(
        &self,
        topic: &str,
        qos: Qos,
    ) -> Result<Ros2Subscription<M>, BusError> {
        let entity = self.entity(EntityKind::Subscription, topic, M::description(), qos);
        let token = self.token(&entity.token()).await?;
        let key = keys::data_key(self.node.domain, &entity.topic, M::description());
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .with(zenoh::handlers::FifoChannel::new(
                crate::bus::SUBSCRIBER_QUEUE,
            ))
            .await
            .map_err(zerr(format!("subscribing to {key}")))?;
        Ok(Ros2Subscription {
            queue: Queued::new(subscriber, &key, Ros2Sample::of),
            _token: token,
            _m: PhantomData,
        })
    }
}

/// Where a publisher's samples go: a declared Zenoh publisher (its key resolved once), or a
/// latched topic's cached one.
enum Sink {
    Put(zenoh::pubsub::Publisher<'static>),
    Cached(AdvancedPublisher<'static>),
}

/// A publisher: each sample carries its sequence number (from 1), the time and the GID.
pub struct Ros2RawPublisher {
    sink: Sink,
    key: String,
    gid: [u8; 16],
    sequence: AtomicI64,
    _token: LivelinessToken,
}

impl Ros2RawPublisher {
    /// Publishes a CDR payload (header included), with the attachment.
    pub async fn put_cdr(&self, cdr: Vec<u8>) -> Result<(), BusError> {
        let attachment = Attachment {
            sequence: self.sequence.fetch_add(1, Ordering::Relaxed) + 1,
            source_timestamp_ns: crate::now_ns() as i64,
            gid: self.gid,
        };
        let attachment = attachment.encode().to_vec();
        let put = match &self.sink {
            Sink::Put(publisher) => publisher.put(cdr).attachment(attachment).await,
            Sink::Cached(publisher) => publisher.put(cdr).attachment(attachment).await,
        };
        put.map_err(zerr(format!("put on {}", self.key)))
    }

    /// The data key samples go out on.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// A publisher of `M` ([`Ros2RawPublisher`] with the encoding).
pub struct Ros2Publisher<M> {
    raw: Ros2RawPublisher,
    _m: PhantomData<M>,
}

impl<M: Message> Ros2Publisher<M> {
    /// Publishes `msg` (CDR, with the attachment).
    pub async fn put(&self, msg: &M) -> Result<(), BusError> {
        self.raw.put_cdr(sarp_ros2::encode(msg)).await
    }

    /// The data key samples go out on.
    pub fn key(&self) -> &str {
        self.raw.key()
    }
}

/// A sample as it came: key, payload, attachment.
#[derive(Debug, Clone)]
pub struct Ros2Sample {
    pub key: String,
    pub payload: Vec<u8>,
    pub attachment: Option<Vec<u8>>,
}

impl Ros2Sample {
    fn of(sample: &Sample) -> Self {
        Self {
            key: sample.key_expr().as_str().to_owned(),
            payload: sample.payload().to_bytes().into_owned(),
            attachment: sample.attachment().map(|a| a.to_bytes().into_owned()),
        }
    }
}

/// Why a received sample is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Ros2Refusal {
    #[error("{key}: a sample without rmw_zenoh's attachment")]
    NoAttachment { key: String },
    #[error("{key}: {error}")]
    Attachment { key: String, error: AttachmentError },
    #[error("{key}: {error}")]
    Cdr { key: String, error: CdrError },
}

impl Ros2Refusal {
    /// The counter it goes under (`rejected.<reason>`).
    pub fn reason(&self) -> &'static str {
        match self {
            Ros2Refusal::NoAttachment { .. } => "ros2_no_attachment",
            Ros2Refusal::Attachment { .. } => "ros2_bad_attachment",
            Ros2Refusal::Cdr { .. } => "ros2_bad_cdr",
        }
    }
}

/// A subscription's queue; its token lives as long as the value.
pub struct Ros2Subscription<M> {
    queue: Queued<Ros2Sample>,
    _token: LivelinessToken,
    _m: PhantomData<M>,
}

impl<M: Message> Ros2Subscription<M> {
    /// The next sample: the message and its attachment, or why it is refused; `Err` once the
    /// subscription is closed.
    pub async fn recv(&self) -> Result<Result<(M, Attachment), Ros2Refusal>, BusError> {
        Ok(check(self.queue.recv().await?))
    }

    /// The data key subscribed to.
    pub fn key(&self) -> &str {
        self.queue.key()
    }
}

/// A sample's message and attachment, or why not.
pub fn check<M: Message>(s: Ros2Sample) -> Result<(M, Attachment), Ros2Refusal> {
    let Some(a) = &s.attachment else {
        return Err(Ros2Refusal::NoAttachment { key: s.key });
    };
    let attachment = Attachment::decode(a).map_err(|error| Ros2Refusal::Attachment {
        key: s.key.clone(),
        error,
    })?;
    let msg = sarp_ros2::decode::<M>(&s.payload).map_err(|error| Ros2Refusal::Cdr {
        key: s.key.clone(),
        error,
    })?;
    Ok((msg, attachment))
}
