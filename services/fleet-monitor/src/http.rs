//! The fleet dashboard (`fleet-monitor --http ADDR`): one page, its CSS and JavaScript embedded
//! in the binary (no build step, no CDN), `/api/fleet` (the monitor's JSON summary) and
//! `/api/events` (the same summary as server-sent events, one per monitor period) and
//! `/api/map` (the floor plan of the latest task's scene, [`map_json`]; `null` before any).
//!
//! A small HTTP/1.1 server on tokio's TCP listener, GET and HEAD only, one request per
//! connection: the dashboard needs nothing more, and it adds no dependency (hyper or axum
//! would add minutes to a cold build for four routes). The monitor hands summaries over a
//! `watch` channel, which keeps only the latest: a slow or stalled browser never slows the
//! monitor or makes it drop bus messages; it just skips summaries.

use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;

const INDEX_HTML: &str = include_str!("dashboard/index.html");
const STYLE_CSS: &str = include_str!("dashboard/style.css");
const APP_JS: &str = include_str!("dashboard/app.js");

/// The longest request head accepted (request line and headers).
const MAX_REQUEST: usize = 8 * 1024;
/// A client that sends no complete request head within this is dropped.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(10);
/// An SSE client that cannot take an event within this is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(10);

/// What a request gets, decided from its method and path alone (no I/O: unit-tested).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Route {
    Asset {
        content_type: &'static str,
        body: &'static str,
    },
    Fleet,
    Events,
    Map,
    NotFound,
    MethodNotAllowed,
    BadRequest,
}

/// Routes one request head.
pub fn route(head: &str) -> (Route, bool) {
    let mut parts = head.lines().next().unwrap_or("").split(' ');
    let (Some(method), Some(target), Some(version)) = (parts.next(), parts.next(), parts.next())
    else {
        return (Route::BadRequest, false);
    };
    if !version.starts_with("HTTP/1.") {
        return (Route::BadRequest, false);
    }
    let head_only = method == "HEAD";
    if method != "GET" && !head_only {
        return (Route::MethodNotAllowed, false);
    }
    let path = target.split(['?', '#']).next().unwrap_or("");
    let r = match path {
        "/" | "/index.html" => Route::Asset {
            content_type: "text/html; charset=utf-8",
            body: INDEX_HTML,
        },
        "/style.css" => Route::Asset {
            content_type: "text/css; charset=utf-8",
            body: STYLE_CSS,
        },
        "/app.js" => Route::Asset {
            content_type: "text/javascript; charset=utf-8",
            body: APP_JS,
        },
        "/api/fleet" => Route::Fleet,
        "/api/events" => Route::Events,
        "/api/map" => Route::Map,
        _ => Route::NotFound,
    };
    (r, head_only)
}

fn response(status: &str, content_type: &str, body: &[u8], head_only: bool) -> Vec<u8> {
    let mut out = format!(
        "HTTP/1.1 {status}\r\ncontent-type: {content_type}\r\ncontent-length: {}\r\n\
         cache-control: no-store\r\nx-content-type-options: nosniff\r\nconnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    if !head_only {
        out.extend_from_slice(body);
    }
    out
}

/// The map `/api/map` serves, from the plain geometry the Foxglove `/map` is drawn from (the
/// bus's world frame: x and z on the floor): the reachable cells, the receptacles, the
/// waypoints in the task's order (the belief's order) and their edges.
pub fn map_json(scene: &str, g: &sarp_mcap::foxglove::MapGeometry) -> serde_json::Value {
    let xz = |p: &[f64; 3]| [p[0], p[2]];
    serde_json::json!({
        "scene": scene,
        "cell_size_m": g.cell_size_m,
        "cells": g.cells.iter().map(xz).collect::<Vec<_>>(),
        "receptacles": g.receptacles.iter().map(|(t, p)| serde_json::json!({"type": t, "at": xz(p)})).collect::<Vec<_>>(),
        "waypoints": g.waypoints.iter().map(xz).collect::<Vec<_>>(),
        "edges": g.edges,
    })
}

/// Serves the dashboard on `listener` until the task is dropped or aborted, with no map.
pub async fn serve(listener: TcpListener, summaries: watch::Receiver<serde_json::Value>) {
    let (_none, map) = watch::channel(serde_json::Value::Null);
    serve_with_map(listener, summaries, map).await
}

/// [`serve`], with the latest task's map on `/api/map`.
pub async fn serve_with_map(
    listener: TcpListener,
    summaries: watch::Receiver<serde_json::Value>,
    map: watch::Receiver<serde_json::Value>,
) {
    loop {
        match listener.accept().await {
            Ok((stream, _)) => {
                let rx = summaries.clone();
                let map = map.clone();
                tokio::spawn(async move {
                    if let Err(e) = handle(stream, rx, map).await {
                        tracing::debug!(error = %e, "dashboard connection");
                    }
                });
            }
            Err(e) => {
                tracing::warn!(error = %e, "dashboard: accept failed");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

async fn read_head(stream: &mut TcpStream) -> std::io::Result<Option<String>> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 1024];
    while !buf.windows(4).any(|w| w == b"\r\n\r\n") {
        if buf.len() > MAX_REQUEST {
            return Ok(None);
        }
        let n = stream.read(&mut chunk).await?;
        if n == 0 {
            return Ok(None);
        }
        buf.extend_from_slice(&chunk[..n]);
    }
    Ok(Some(String::from_utf8_lossy(&buf).into_owned()))
}

async fn handle(
    mut stream: TcpStream,
    mut summaries: watch::Receiver<serde_json::Value>,
    map: watch::Receiver<serde_json::Value>,
) -> std::io::Result<()> {
    let head = match tokio::time::timeout(REQUEST_TIMEOUT, read_head(&mut stream)).await {
        Ok(r) => r?,
        Err(_) => return Ok(()),
    };
    let Some(head) = head else {
        let r = response("400 Bad Request", "text/plain", b"bad request\n", false);
        return stream.write_all(&r).await;
    };
    let (r, head_only) = route(&head);
    let bytes = match r {
        Route::Asset { content_type, body } => {
            response("200 OK", content_type, body.as_bytes(), head_only)
        }
        Route::Fleet => {
            let body = summaries.borrow().to_string();
            response("200 OK", "application/json", body.as_bytes(), head_only)
        }
        Route::Map => {
            let body = map.borrow().to_string();
            response("200 OK", "application/json", body.as_bytes(), head_only)
        }
        Route::NotFound => response("404 Not Found", "text/plain", b"not found\n", head_only),
        Route::MethodNotAllowed => response(
            "405 Method Not Allowed",
            "text/plain",
            b"GET or HEAD only\n",
            false,
        ),
        Route::BadRequest => response("400 Bad Request", "text/plain", b"bad request\n", false),
        Route::Events => {
            stream
                .write_all(
                    b"HTTP/1.1 200 OK\r\ncontent-type: text/event-stream\r\n\
                      cache-control: no-store\r\nconnection: close\r\n\r\n",
                )
                .await?;
            if head_only {
                return Ok(());
            }
            loop {
                let event = format!("data: {}\n\n", *summaries.borrow_and_update());
                match tokio::time::timeout(WRITE_TIMEOUT, stream.write_all(event.as_bytes())).await
                {
                    Ok(r) => r?,
                    Err(_) => return Ok(()),
                }
                if summaries.changed().await.is_err() {
                    return Ok(());
                }
            }
        }
    };
    stream.write_all(&bytes).await?;
    stream.shutdown().await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes() {
        let get = |p: &str| route(&format!("GET {p} HTTP/1.1\r\nhost: x\r\n\r\n")).0;
        assert!(
            matches!(get("/"), Route::Asset { content_type, .. } if content_type.starts_with("text/html"))
        );
        assert!(matches!(get("/app.js?v=1"), Route::Asset { .. }));
        assert_eq!(get("/api/fleet"), Route::Fleet);
        assert_eq!(get("/api/events"), Route::Events);
        assert_eq!(get("/api/map"), Route::Map);
        assert_eq!(get("/nope"), Route::NotFound);
        assert_eq!(get("/../etc/passwd"), Route::NotFound);
        assert_eq!(route("POST / HTTP/1.1\r\n\r\n").0, Route::MethodNotAllowed);
        assert_eq!(route("garbage\r\n\r\n").0, Route::BadRequest);
        assert_eq!(route("").0, Route::BadRequest);
        assert_eq!(
            route("HEAD /api/fleet HTTP/1.0\r\n\r\n"),
            (Route::Fleet, true)
        );
    }

    #[test]
    fn every_asset_is_embedded_and_nothing_is_fetched_from_elsewhere() {
        for (name, text) in [
            ("index.html", INDEX_HTML),
            ("style.css", STYLE_CSS),
            ("app.js", APP_JS),
        ] {
            for remote in ["http://", "https://", "//cdn", "@import"] {
                assert!(!text.contains(remote), "{name} refers to {remote}");
            }
        }
        assert!(INDEX_HTML.contains(r#"src="/app.js""#));
        assert!(INDEX_HTML.contains(r#"href="/style.css""#));
    }
}
