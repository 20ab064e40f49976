//! The dashboard's HTTP server on a real socket: the page and its assets, `/api/fleet`, live
//! server-sent events, 404 for unknown paths, and a stalled browser that does not hold up the
//! monitor.

use fleet_monitor::http::serve;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tokio::time::timeout;

const T: Duration = Duration::from_secs(10);

async fn start(
    first: serde_json::Value,
) -> (std::net::SocketAddr, watch::Sender<serde_json::Value>) {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    let (tx, rx) = watch::channel(first);
    tokio::spawn(serve(l, rx));
    (addr, tx)
}

/// One request; the whole response (the server closes the connection).
async fn get(addr: std::net::SocketAddr, request: &str) -> (String, String) {
    let mut s = timeout(T, TcpStream::connect(addr)).await.unwrap().unwrap();
    timeout(T, s.write_all(request.as_bytes()))
        .await
        .unwrap()
        .unwrap();
    let mut out = Vec::new();
    timeout(T, s.read_to_end(&mut out)).await.unwrap().unwrap();
    let text = String::from_utf8(out).unwrap();
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    (head.to_owned(), body.to_owned())
}

fn req(path: &str) -> String {
    format!("GET {path} HTTP/1.1\r\nhost: localhost\r\n\r\n")
}

#[tokio::test(flavor = "multi_thread")]
async fn page_api_and_not_found() {
    let summary =
        serde_json::json!({"alive": ["sarp/f/robot/r1/alive"], "robots": {"r1": {"alive": true}}});
    let (addr, _tx) = start(summary.clone()).await;
    let (head, body) = get(addr, &req("/")).await;
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(head.contains("content-type: text/html"), "{head}");
    assert!(body.contains("<table id=\"robots\""));
    for asset in ["/app.js", "/style.css"] {
        let (head, body) = get(addr, &req(asset)).await;
        assert!(head.starts_with("HTTP/1.1 200"), "{asset}: {head}");
        assert!(!body.is_empty());
    }
    let (head, body) = get(addr, &req("/api/fleet")).await;
    assert!(head.contains("content-type: application/json"), "{head}");
    assert_eq!(
        serde_json::from_str::<serde_json::Value>(&body).unwrap(),
        summary
    );
    let (head, _) = get(addr, &req("/favicon.ico")).await;
    assert!(head.starts_with("HTTP/1.1 404"), "{head}");
    let (head, _) = get(addr, "DELETE /api/fleet HTTP/1.1\r\n\r\n").await;
    assert!(head.starts_with("HTTP/1.1 405"), "{head}");
    let (head, _) = get(addr, "\x00\x01 nonsense\r\n\r\n").await;
    assert!(head.starts_with("HTTP/1.1 400"), "{head}");
    // Still serving after the bad ones.
    let (head, _) = get(addr, &req("/api/fleet")).await;
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
}

/// Reads from an SSE stream until `n` events have arrived; returns their data.
async fn events(s: &mut TcpStream, n: usize, buf: &mut Vec<u8>) -> Vec<serde_json::Value> {
    loop {
        let text = String::from_utf8_lossy(buf).into_owned();
        let body = text.split_once("\r\n\r\n").map(|(_, b)| b).unwrap_or("");
        let got: Vec<serde_json::Value> = body
            .split("\n\n")
            .filter_map(|e| e.strip_prefix("data: "))
            .filter_map(|d| serde_json::from_str(d).ok())
            .collect();
        if got.len() >= n {
            return got;
        }
        let mut chunk = [0u8; 4096];
        let k = timeout(T, s.read(&mut chunk)).await.unwrap().unwrap();
        assert!(k > 0, "the event stream closed after {} events", got.len());
        buf.extend_from_slice(&chunk[..k]);
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn events_are_live_and_a_stalled_client_does_not_hold_up_the_monitor() {
    let (addr, tx) = start(serde_json::json!({"n": 0})).await;
    let mut live = TcpStream::connect(addr).await.unwrap();
    live.write_all(req("/api/events").as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    let first = events(&mut live, 1, &mut buf).await;
    assert_eq!(first[0]["n"], 0);
    assert!(String::from_utf8_lossy(&buf).contains("content-type: text/event-stream"));

    // A client that asks for events and never reads them.
    let mut stalled = TcpStream::connect(addr).await.unwrap();
    stalled
        .write_all(req("/api/events").as_bytes())
        .await
        .unwrap();
    // Big summaries, so that the stalled socket's buffers fill up.
    let big = "x".repeat(64 * 1024);
    let t0 = std::time::Instant::now();
    for n in 1..=200u64 {
        tx.send_replace(serde_json::json!({"n": n, "pad": big}));
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "handing over summaries took {:?}",
        t0.elapsed()
    );
    tx.send_replace(serde_json::json!({"n": 1000}));
    // The live client gets the latest one (maybe skipping some in between).
    let needle = br#"{"n":1000}"#;
    let mut chunk = vec![0u8; 1 << 16];
    while !buf[buf.len().saturating_sub(chunk.len() + needle.len())..]
        .windows(needle.len())
        .any(|w| w == needle)
    {
        let k = timeout(T, live.read(&mut chunk)).await.unwrap().unwrap();
        assert!(k > 0, "the event stream closed before the latest summary");
        buf.extend_from_slice(&chunk[..k]);
    }
    drop(stalled);
}
