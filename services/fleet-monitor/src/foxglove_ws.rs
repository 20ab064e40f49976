//! The live view (`--foxglove-ws`): the Foxglove topics of a recording (`/map`, `/graph`,
//! `/robots`, `/tf`, `/belief`, `/belief/plot`, `/events`), made by the same converter
//! (`sarp_mcap::foxglove::Converter`), served over the Foxglove WebSocket protocol
//! (`sarp_mcap::foxglove::ws`), so that Foxglove's "Open connection" shows a search as it runs.
//!
//! The monitor hands every bus message and liveliness change to [`LiveFeed`] (an unbounded
//! channel: it never waits and loses nothing); one thread converts them and puts each
//! Foxglove message into the queue of every client subscribed to its channel. A client's
//! queue is bounded: when it is full the client's oldest frame is dropped and counted
//! (`LiveCounters::dropped`, the monitor's status extra `foxglove_ws.dropped`, a warning on a
//! client's first drop), so a client that reads slowly, or not at all, costs the monitor and
//! the other clients nothing. A client that subscribes late first gets the state so far
//! (`ws::Latest`): the entities still shown, the last transforms, the last plot, recent logs.

use futures_util::{SinkExt, StreamExt};
use sarp_mcap::foxglove::ws::{self, ClientEvent, ClientState, Latest, StatusLevel};
use sarp_mcap::foxglove::{Converter, MapSource};
use sarp_mcap::Incoming;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::Notify;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};
use tokio_tungstenite::tungstenite::Message;

/// Frames a client may have waiting before its oldest are dropped.
pub const DEFAULT_QUEUE: usize = 1024;

/// How the live view runs.
pub struct LiveOptions {
    /// Per-client queue length (frames).
    pub queue: usize,
    /// Where `/map` comes from (`recorder::foxglove::map_source`); `None`: no `/map`.
    pub maps: Option<MapSource>,
    /// The server name clients are told.
    pub name: String,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            queue: DEFAULT_QUEUE,
            maps: None,
            name: "sarp fleet-monitor".into(),
        }
    }
}

/// What the live view did so far.
#[derive(Debug, Default)]
pub struct LiveCounters {
    /// Clients connected now.
    pub clients: AtomicU64,
    /// Connections accepted (handshakes tried).
    pub connections: AtomicU64,
    /// Bus messages converted.
    pub input: AtomicU64,
    /// Frames sent to clients.
    pub sent: AtomicU64,
    /// Frames dropped from full client queues (the slow clients' oldest).
    pub dropped: AtomicU64,
    /// Failed handshakes and malformed or unsupported client messages.
    pub client_errors: AtomicU64,
}

impl LiveCounters {
    fn add(n: &AtomicU64, v: u64) {
        n.fetch_add(v, Ordering::Relaxed);
    }

    /// The figures for the monitor's status (`foxglove_ws.<name>`).
    pub fn figures(&self) -> [(&'static str, u64); 6] {
        let g = |n: &AtomicU64| n.load(Ordering::Relaxed);
        [
            ("foxglove_ws.clients", g(&self.clients)),
            ("foxglove_ws.connections", g(&self.connections)),
            ("foxglove_ws.input", g(&self.input)),
            ("foxglove_ws.sent", g(&self.sent)),
            ("foxglove_ws.dropped", g(&self.dropped)),
            ("foxglove_ws.client_errors", g(&self.client_errors)),
        ]
    }
}

/// Where the monitor puts what it receives; never blocks.
#[derive(Clone)]
pub struct LiveFeed {
    /// `None` stops the converter thread.
    tx: std::sync::mpsc::Sender<Option<Incoming>>,
}

impl LiveFeed {
    /// A bus message: key, Zenoh encoding string, bytes.
    pub fn sample(&self, key: &str, zenoh_encoding: String, payload: Vec<u8>) {
        // The converter thread lives as long as the view: a send fails only after stop.
        let _ = self.tx.send(Some(Incoming {
            key: key.to_owned(),
            zenoh_encoding,
            payload,
            log_time_ns: sarp_bus::now_ns(),
        }));
    }

    /// A liveliness token joined (`alive`) or left.
    pub fn liveliness(&self, key: &str, alive: bool) {
        let _ = self
            .tx
            .send(Some(Incoming::liveliness(key, alive, sarp_bus::now_ns())));
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A frame waiting for its client, with the subscription it belongs to (none: a status).
struct Frame {
    subscription: Option<u32>,
    message: Message,
}

#[derive(Default)]
struct Queue {
    frames: VecDeque<Frame>,
    /// channel id -> subscription id.
    subscribed: HashMap<u32, u32>,
    dropped: u64,
}

struct Client {
    peer: std::net::SocketAddr,
    capacity: usize,
    queue: Mutex<Queue>,
    wake: Notify,
    counters: Arc<LiveCounters>,
}

impl Client {
    fn push(&self, q: &mut Queue, frame: Frame) {
        if q.frames.len() >= self.capacity.max(1) {
            q.frames.pop_front();
            q.dropped += 1;
            LiveCounters::add(&self.counters.dropped, 1);
            if q.dropped == 1 {
                tracing::warn!(peer = %self.peer, queue = self.capacity,
                    "Foxglove client reads too slowly: dropping its oldest messages");
            }
        }
        q.frames.push_back(frame);
        self.wake.notify_one();
    }

    fn deliver(&self, channel: u32, log_time_ns: u64, data: &[u8]) {
        let mut q = lock(&self.queue);
        if let Some(sub) = q.subscribed.get(&channel).copied() {
            let message = Message::binary(ws::message_data(sub, log_time_ns, data));
            self.push(
                &mut q,
                Frame {
                    subscription: Some(sub),
                    message,
                },
            );
        }
    }

    fn status(&self, level: StatusLevel, text: &str) {
        let mut q = lock(&self.queue);
        self.push(
            &mut q,
            Frame {
                subscription: None,
                message: Message::text(ws::status(level, text)),
            },
        );
    }

    fn take(&self) -> Vec<Message> {
        lock(&self.queue)
            .frames
            .drain(..)
            .map(|f| f.message)
            .collect()
    }
}

/// What the converter thread and the clients share: the state so far and who is connected.
#[derive(Default)]
struct Hub {
    latest: Latest,
    clients: Vec<Arc<Client>>,
}

/// A running live view.
pub struct LiveView {
    feed: LiveFeed,
    counters: Arc<LiveCounters>,
    addr: std::net::SocketAddr,
    accept: tokio::task::JoinHandle<()>,
    converter: std::thread::JoinHandle<()>,
    hub: Arc<Mutex<Hub>>,
}

impl LiveView {
    /// Serves `listener` (bound by the caller: the address is the user's choice) until
    /// [`stop`](Self::stop).
    pub fn start(listener: TcpListener, options: LiveOptions) -> std::io::Result<Self> {
        let addr = listener.local_addr()?;
        let counters = Arc::new(LiveCounters::default());
        let hub = Arc::new(Mutex::new(Hub::default()));
        let (tx, rx) = std::sync::mpsc::channel::<Option<Incoming>>();
        let converter = {
            let (hub, counters, maps) = (hub.clone(), counters.clone(), options.maps);
            std::thread::Builder::new()
                .name("foxglove-live".into())
                .spawn(move || convert(rx, maps, &hub, &counters))?
        };
        let session = sarp_bus::now_ns().to_string();
        let accept = tokio::spawn(accept(
            listener,
            hub.clone(),
            counters.clone(),
            options.queue,
            options.name,
            session,
        ));
        tracing::info!(%addr, "Foxglove live view (foxglove.websocket.v1)");
        Ok(Self {
            feed: LiveFeed { tx },
            counters,
            addr,
            accept,
            converter,
            hub,
        })
    }

    pub fn feed(&self) -> &LiveFeed {
        &self.feed
    }

    pub fn counters(&self) -> &Arc<LiveCounters> {
        &self.counters
    }

    pub fn local_addr(&self) -> std::net::SocketAddr {
        self.addr
    }

    /// Stops converting and closes every connection. What was fed before is converted and
    /// sent first (each client's queue for at most a second), so that the last messages of a
    /// search, its task's end among them, reach the viewers. Clones of the feed may outlive it.
    pub async fn stop(self) {
        let _ = self.feed.tx.send(None);
        let converter = self.converter;
        let _ = tokio::task::spawn_blocking(move || converter.join()).await;
        let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(1);
        loop {
            let pending = lock(&self.hub)
                .clients
                .iter()
                .any(|c| !lock(&c.queue).frames.is_empty());
            if !pending || tokio::time::Instant::now() >= deadline {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        // The frames taken last may still be on their way through the socket.
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        self.accept.abort();
        let _ = self.accept.await;
    }
}

/// The converter thread: bus messages in, every subscribed client's queue out.
fn convert(
    rx: std::sync::mpsc::Receiver<Option<Incoming>>,
    maps: Option<MapSource>,
    hub: &Mutex<Hub>,
    counters: &LiveCounters,
) {
    let mut converter = Converter::new(maps);
    for m in rx.iter().map_while(|m| m) {
        LiveCounters::add(&counters.input, 1);
        let out = converter.on_sample(&m.key, &m.zenoh_encoding, &m.payload, m.log_time_ns);
        if out.is_empty() {
            continue;
        }
        let mut hub = lock(hub);
        for f in &out {
            hub.latest.on_message(f);
            let channel = ws::channel_id(&f.topic);
            for c in &hub.clients {
                c.deliver(channel, f.log_time_ns, &f.data);
            }
        }
    }
}

async fn accept(
    listener: TcpListener,
    hub: Arc<Mutex<Hub>>,
    counters: Arc<LiveCounters>,
    capacity: usize,
    name: String,
    session: String,
) {
    // Dropping the set (when this task is aborted) ends every client's task.
    let mut clients = tokio::task::JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                Ok((stream, peer)) => {
                    LiveCounters::add(&counters.connections, 1);
                    let _ = stream.set_nodelay(true);
                    clients.spawn(serve_client(
                        stream,
                        peer,
                        hub.clone(),
                        counters.clone(),
                        capacity,
                        ws::server_info(&name, &session),
                    ));
                }
                Err(e) => {
                    tracing::warn!(error = %e, "Foxglove live view: cannot accept a connection");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
            },
            Some(_) = clients.join_next(), if !clients.is_empty() => {}
        }
    }
}

/// Accepts the handshake only with the `foxglove.websocket.v1` subprotocol, and selects it.
#[allow(clippy::result_large_err)] // the signature tungstenite's callback has
fn select_subprotocol(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == ws::SUBPROTOCOL);
    if offered {
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            HeaderValue::from_static(ws::SUBPROTOCOL),
        );
        Ok(resp)
    } else {
        let mut e = ErrorResponse::new(Some(format!(
            "this server speaks the WebSocket subprotocol {}: offer it in Sec-WebSocket-Protocol\n",
            ws::SUBPROTOCOL
        )));
        *e.status_mut() = StatusCode::BAD_REQUEST;
        Err(e)
    }
}

async fn serve_client(
    stream: TcpStream,
    peer: std::net::SocketAddr,
    hub: Arc<Mutex<Hub>>,
    counters: Arc<LiveCounters>,
    capacity: usize,
    server_info: String,
) {
    let socket = match tokio_tungstenite::accept_hdr_async(stream, select_subprotocol).await {
        Ok(s) => s,
        Err(e) => {
            LiveCounters::add(&counters.client_errors, 1);
            tracing::warn!(%peer, error = %e, "Foxglove live view: handshake refused or failed");
            return;
        }
    };
    let (mut sink, mut source) = socket.split();
    for hello in [server_info, ws::advertise()] {
        if sink.send(Message::text(hello)).await.is_err() {
            return;
        }
    }
    let client = Arc::new(Client {
        peer,
        capacity,
        queue: Mutex::new(Queue::default()),
        wake: Notify::new(),
        counters: counters.clone(),
    });
    lock(&hub).clients.push(client.clone());
    LiveCounters::add(&counters.clients, 1);
    tracing::info!(%peer, "Foxglove client connected");
    let mut state = ClientState::default();
    'serve: loop {
        tokio::select! {
            incoming = source.next() => match incoming {
                Some(Ok(Message::Text(text))) => {
                    let (events, errors) = state.on_text(text.as_str());
                    apply(&hub, &client, &events);
                    for e in errors {
                        refuse(&client, &counters, &e);
                    }
                }
                Some(Ok(Message::Binary(data))) => {
                    refuse(&client, &counters, &state.on_binary(&data));
                }
                Some(Ok(Message::Close(_))) | None => break,
                // Pings are answered by tungstenite itself.
                Some(Ok(_)) => {}
                Some(Err(e)) => {
                    tracing::debug!(%peer, error = %e, "Foxglove client connection failed");
                    break;
                }
            },
            _ = client.wake.notified() => {
                let frames = client.take();
                let n = frames.len() as u64;
                for f in frames {
                    if sink.feed(f).await.is_err() {
                        break 'serve;
                    }
                }
                if sink.flush().await.is_err() {
                    break;
                }
                LiveCounters::add(&counters.sent, n);
            }
        }
    }
    lock(&hub).clients.retain(|c| !Arc::ptr_eq(c, &client));
    counters.clients.fetch_sub(1, Ordering::Relaxed);
    let dropped = lock(&client.queue).dropped;
    tracing::info!(%peer, dropped, "Foxglove client disconnected");
}

fn refuse(client: &Client, counters: &LiveCounters, e: &ws::ProtocolError) {
    LiveCounters::add(&counters.client_errors, 1);
    tracing::warn!(peer = %client.peer, error = %e, "Foxglove client message refused");
    client.status(StatusLevel::Error, &e.to_string());
}

/// Subscriptions take effect under the hub's lock, so that a new subscriber gets the state so
/// far and then every later message, none twice and none missed.
fn apply(hub: &Mutex<Hub>, client: &Client, events: &[ClientEvent]) {
    if events.is_empty() {
        return;
    }
    let hub = lock(hub);
    let mut q = lock(&client.queue);
    for e in events {
        match *e {
            ClientEvent::Subscribed {
                subscription,
                channel,
            } => {
                q.subscribed.insert(channel, subscription);
                if let Some(topic) = ws::channel_topic(channel) {
                    for (t, data) in hub.latest.replay(&topic) {
                        let message = Message::binary(ws::message_data(subscription, t, &data));
                        client.push(
                            &mut q,
                            Frame {
                                subscription: Some(subscription),
                                message,
                            },
                        );
                    }
                }
            }
            ClientEvent::Unsubscribed {
                subscription,
                channel,
            } => {
                q.subscribed.remove(&channel);
                q.frames.retain(|f| f.subscription != Some(subscription));
            }
        }
    }
}
