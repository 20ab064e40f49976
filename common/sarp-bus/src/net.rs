//! Loopback helpers for tests and the embedded mode.

use std::net::TcpListener;

/// A TCP port on 127.0.0.1 that was free a moment ago. There is a small race with other
/// processes; tests use one per session so parallel tests never hear each other.
pub fn free_port() -> std::io::Result<u16> {
    Ok(TcpListener::bind(("127.0.0.1", 0))?.local_addr()?.port())
}

/// `tcp/127.0.0.1:<port>`
pub fn loopback_endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}
