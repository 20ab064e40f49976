//! The Foxglove live view's server (`fleet_monitor::foxglove_ws`) against real WebSocket
//! clients on loopback, fed bus messages directly (no Zenoh): a client that never reads
//! does not hold up the others or the feed, and loses only its own oldest frames, counted; a
//! malformed or unsupported client message gets an error status and the connection goes on;
//! a client without the subprotocol is refused; a late subscriber gets the state so far.

use fleet_monitor::foxglove_ws::{LiveOptions, LiveView};
use futures_util::{SinkExt, StreamExt};
use sarp_mcap::foxglove::ws::{channel_id, SUBPROTOCOL};
use sarp_mcap::foxglove::{BELIEF, BELIEF_PLOT, EVENTS};
use sarp_wire::codec::encode;
use sarp_wire::{Action, Command, Envelope};
use serde_json::Value;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::net::TcpStream;
use tokio::time::timeout;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::WebSocketStream;

const T: Duration = Duration::from_secs(20);
const COMMAND_KEY: &str = "sarp/f/robot/r1/command";
const COMMAND_ENCODING: &str = "application/octet-stream;sarp.Command";

fn command(step: u32, waypoints: usize) -> Vec<u8> {
    let mut belief = vec![0.5 / (waypoints - 1) as f64; waypoints];
    belief[(step as usize) % waypoints] = 0.5;
    encode(&Envelope::new(
        "policy",
        step as u64,
        1_000 + step as u64,
        Command {
            task_id: "t".into(),
            robot_id: "r1".into(),
            step,
            action: Action::Go(1),
            belief,
            biased: false,
        },
    ))
}

async fn view(queue: usize) -> LiveView {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    LiveView::start(
        l,
        LiveOptions {
            queue,
            ..Default::default()
        },
    )
    .unwrap()
}

type Ws = WebSocketStream<TcpStream>;

async fn connect_with(
    stream: TcpStream,
    addr: std::net::SocketAddr,
    protocol: Option<&str>,
) -> Result<Ws, tokio_tungstenite::tungstenite::Error> {
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    if let Some(p) = protocol {
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", p.parse().unwrap());
    }
    let (ws, resp) = tokio_tungstenite::client_async(req, stream).await?;
    assert_eq!(
        resp.headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok()),
        Some(SUBPROTOCOL)
    );
    Ok(ws)
}

async fn connect(addr: std::net::SocketAddr) -> Ws {
    let stream = timeout(T, TcpStream::connect(addr)).await.unwrap().unwrap();
    timeout(T, connect_with(stream, addr, Some(SUBPROTOCOL)))
        .await
        .unwrap()
        .unwrap()
}

/// The next text message, as JSON.
async fn next_json(ws: &mut Ws) -> Value {
    loop {
        match timeout(T, ws.next()).await.expect("a message in time") {
            Some(Ok(Message::Text(t))) => return serde_json::from_str(t.as_str()).unwrap(),
            Some(Ok(Message::Binary(_))) => continue,
            other => panic!("expected a text message, got {other:?}"),
        }
    }
}

/// The next binary Message Data frame: (subscription, time stamp, JSON payload).
async fn next_data(ws: &mut Ws) -> (u32, u64, Value) {
    loop {
        match timeout(T, ws.next()).await.expect("a message in time") {
            Some(Ok(Message::Binary(b))) => {
                assert_eq!(b[0], 0x01, "opcode");
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                return (sub, t, serde_json::from_slice(&b[13..]).unwrap());
            }
            Some(Ok(Message::Text(_))) => continue,
            other => panic!("expected a binary message, got {other:?}"),
        }
    }
}

async fn hello(ws: &mut Ws) {
    let info = next_json(ws).await;
    assert_eq!(info["op"], "serverInfo");
    let adv = next_json(ws).await;
    assert_eq!(adv["op"], "advertise");
    assert_eq!(adv["channels"].as_array().unwrap().len(), 7);
}

async fn subscribe(ws: &mut Ws, subs: &[(u32, u32)]) {
    let items: Vec<Value> = subs
        .iter()
        .map(|(id, ch)| serde_json::json!({"id": id, "channelId": ch}))
        .collect();
    let msg = serde_json::json!({"op": "subscribe", "subscriptions": items});
    timeout(T, ws.send(Message::text(msg.to_string())))
        .await
        .unwrap()
        .unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn a_client_that_never_reads_does_not_hold_up_the_others() {
    let live = view(16).await;
    let addr = live.local_addr();
    // The stalled client: a tiny receive buffer, subscribed to everything, never reads again.
    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let stream = timeout(T, socket.connect(addr)).await.unwrap().unwrap();
    let mut stalled = timeout(T, connect_with(stream, addr, Some(SUBPROTOCOL)))
        .await
        .unwrap()
        .unwrap();
    hello(&mut stalled).await;
    let all: Vec<(u32, u32)> = (1..=7).map(|c| (c, c)).collect();
    subscribe(&mut stalled, &all).await;
    // The reading client, on the plot only.
    let mut reader = connect(addr).await;
    hello(&mut reader).await;
    subscribe(&mut reader, &[(42, channel_id(&BELIEF_PLOT))]).await;
    // Both subscriptions are in once the first plot reaches the reader.
    let feed = live.feed().clone();
    feed.sample(COMMAND_KEY, COMMAND_ENCODING.into(), command(0, 50));
    let (sub, _, first) = next_data(&mut reader).await;
    assert_eq!((sub, first["step"].as_u64()), (42, Some(0)));

    // A burst far larger than the stalled client's socket buffers and queue: handing it
    // over never waits (the feed is the monitor's only contact with the view).
    const N: u32 = 2000;
    let started = std::time::Instant::now();
    for step in 1..=N {
        feed.sample(COMMAND_KEY, COMMAND_ENCODING.into(), command(step, 50));
    }
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "feeding took {:?}",
        started.elapsed()
    );
    // The reader gets the newest plot (a full queue drops the oldest, never the newest).
    let last = timeout(T, async {
        loop {
            let (sub, _, v) = next_data(&mut reader).await;
            assert_eq!(sub, 42);
            if v["step"].as_u64() == Some(N as u64) {
                return v;
            }
        }
    })
    .await
    .expect("the reader gets the last plot while the other client is stalled");
    assert_eq!(last["argmax"].as_u64(), Some((N as u64) % 50));
    // Every bus message was converted, and the stalled client's drops were counted.
    let c = live.counters();
    timeout(T, async {
        while c.input.load(Ordering::Relaxed) < N as u64 + 1 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .unwrap();
    assert_eq!(c.input.load(Ordering::Relaxed), N as u64 + 1);
    assert!(c.dropped.load(Ordering::Relaxed) > 0, "no drops counted");
    assert_eq!(c.clients.load(Ordering::Relaxed), 2);
    let figures: std::collections::BTreeMap<_, _> = c.figures().into_iter().collect();
    assert!(figures["foxglove_ws.dropped"] > 0);
    drop(stalled);
    timeout(T, live.stop()).await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn bad_client_messages_get_an_error_status_and_the_connection_goes_on() {
    let live = view(64).await;
    let addr = live.local_addr();
    // Before anyone subscribes: a late subscriber gets this state first.
    live.feed()
        .sample(COMMAND_KEY, COMMAND_ENCODING.into(), command(3, 4));
    let mut ws = connect(addr).await;
    hello(&mut ws).await;
    for (bad, want) in [
        (Message::text("not json"), "not a JSON object"),
        (
            Message::text(r#"{"op":"bogus"}"#),
            "unsupported op \"bogus\"",
        ),
        (
            Message::text(r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":99}]}"#),
            "no channel 99",
        ),
        (
            Message::text(r#"{"op":"unsubscribe","subscriptionIds":[5]}"#),
            "no subscription 5",
        ),
        (
            Message::binary(vec![1u8, 0, 0, 0, 0]),
            "binary client message",
        ),
    ] {
        timeout(T, ws.send(bad)).await.unwrap().unwrap();
        let status = next_json(&mut ws).await;
        assert_eq!(status["op"], "status");
        assert_eq!(status["level"], 2, "{status}");
        let text = status["message"].as_str().unwrap();
        assert!(text.contains(want), "{text:?} lacks {want:?}");
    }
    assert_eq!(live.counters().client_errors.load(Ordering::Relaxed), 5);
    // Still served: a late subscription gets the last plot and the current belief spheres.
    subscribe(
        &mut ws,
        &[(1, channel_id(&BELIEF_PLOT)), (2, channel_id(&BELIEF))],
    )
    .await;
    let mut got = std::collections::BTreeMap::new();
    for _ in 0..2 {
        let (sub, t, v) = next_data(&mut ws).await;
        assert!(t > 0);
        got.insert(sub, v);
    }
    assert_eq!(got[&1]["step"], 3);
    assert_eq!(got[&1]["argmax"], 3);
    assert_eq!(
        got[&2]["entities"][0]["spheres"].as_array().map(Vec::len),
        Some(4)
    );
    // Unsubscribed channels stay quiet; a subscribed one gets the next message.
    subscribe(&mut ws, &[(3, channel_id(&EVENTS))]).await;
    timeout(
        T,
        ws.send(Message::text(
            r#"{"op":"unsubscribe","subscriptionIds":[2]}"#,
        )),
    )
    .await
    .unwrap()
    .unwrap();
    // The unsubscribe is in once a refusal sent after it comes back.
    timeout(T, ws.send(Message::text("{}")))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(next_json(&mut ws).await["level"], 2);
    live.feed()
        .sample(COMMAND_KEY, COMMAND_ENCODING.into(), command(4, 4));
    let (sub, _, v) = next_data(&mut ws).await;
    assert_eq!((sub, v["step"].as_u64()), (1, Some(4)));
    timeout(T, live.stop()).await.unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn a_client_without_the_subprotocol_is_refused() {
    let live = view(8).await;
    let addr = live.local_addr();
    let stream = timeout(T, TcpStream::connect(addr)).await.unwrap().unwrap();
    let refused = timeout(T, connect_with(stream, addr, Some("json")))
        .await
        .unwrap();
    match refused {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
            assert_eq!(resp.status(), 400);
            let body = String::from_utf8_lossy(resp.body().as_deref().unwrap_or_default());
            assert!(body.contains(SUBPROTOCOL), "{body}");
        }
        other => panic!("expected an HTTP 400, got {other:?}"),
    }
    timeout(T, async {
        while live.counters().client_errors.load(Ordering::Relaxed) == 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .unwrap();
    timeout(T, live.stop()).await.unwrap();
}
