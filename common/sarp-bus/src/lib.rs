//! Zenoh glue shared by every SARP binary.
//!
//! * [`args`]: the command-line arguments every bus-facing binary takes, in the style of Zenoh's
//!   examples (`--config`, `--mode`, `--connect`/`-e`, `--listen`/`-l`,
//!   `--no-multicast-scouting`, `--cfg KEY:VALUE`, `--fleet`), and how they become a
//!   `zenoh::Config`.
//! * [`bus`]: a session bound to a fleet's key space with typed publish and subscribe of the
//!   wire types: every message is wrapped in an envelope with a per-key sequence number, and
//!   every received payload is decoded into `Result<_, DecodeError>`, never a panic. It also
//!   holds everything else services do on the bus (liveliness tokens and subscribers, raw
//!   subscribers, queryables and queries, the graph snapshot query, readiness waits), so no
//!   service needs the Zenoh session itself.
//! * [`service`]: the boilerplate every service shares (liveliness, status, counters,
//!   shutdown, tracing, settings files).
//! * [`core`]: what the services' sans-I/O cores hand their adapters (notes: counters,
//!   rejections, log lines) and the clock the adapters give them the time from.
//! * [`ros2`]: ROS 2 nodes, publishers and subscriptions as rmw_zenoh makes them (tokens, CDR
//!   on its data keys, the attachment), for meeting ROS 2 robots on the same router.
//! * [`net`]: free loopback ports and link waiting for tests and the embedded mode.

pub mod args;
pub mod bus;
pub mod core;
pub mod net;
pub mod ros2;
pub mod service;

pub use args::{Mode, ZenohArgs};
pub use bus::{
    now_ns, Bus, BusError, CallbackSubscriber, ErrorChain, IncomingQuery, KeyExpr,
    LivelinessChange, LivelinessSubscriber, LivelinessToken, Queued, RawSample, RawSubscriber,
    Received, TypedPublisher, TypedQueryable, TypedSubscriber,
};
pub use net::{free_port, loopback_endpoint};
