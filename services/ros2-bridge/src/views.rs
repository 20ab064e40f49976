//! The fleet seen from ROS 2 while it runs: what `sarp mcap ros2` puts in a bag, published
//! live for RViz (`sarp_mcap::ros2::Ros2Converter` fed every task event, graph delta and
//! snapshot, and command): `/sarp/scene_graph` (a cube and a label per instance, lines for
//! relations), `/sarp/belief` (spheres on the waypoints sized by `b'`), `/sarp/waypoints` and
//! `/sarp/events` (the task events as JSON). The robots' own topics are left to the robots: a
//! goal goes out through its robot's bridge only, and `/tf` is the robots' (map -> odom ->
//! base_link); the converter's goal poses and `/tf` are not published here.
//!
//! `/sarp/scene_graph` and `/sarp/waypoints` are latched (transient local, the last one cached:
//! RViz with durability transient local gets them on joining); the graph view is the whole
//! graph, so it goes out at most every [`GRAPH_PERIOD`], the latest graph (a burst of deltas is
//! one view). The belief (at each command) and the events are volatile.

use sarp_bus::ros2::{Ros2Node, Ros2RawPublisher};
use sarp_bus::service::Shutdown;
use sarp_bus::{Bus, BusError, RawSample};
use sarp_mcap::ros2::{Ros2Converter, Ros2Message};
use sarp_ros2::keys::Qos;
use std::collections::BTreeMap;
use std::time::Duration;

/// The scene graph's view goes out at most this often.
pub const GRAPH_PERIOD: Duration = Duration::from_millis(250);

/// The topics published here.
pub const TOPICS: [&str; 4] = [
    "/sarp/scene_graph",
    "/sarp/belief",
    "/sarp/waypoints",
    "/sarp/events",
];

/// The QoS of each of [`TOPICS`]: the graph and the waypoints latched.
fn qos_of(topic: &str) -> Qos {
    match topic {
        "/sarp/scene_graph" | "/sarp/waypoints" => Qos::LATCHED,
        _ => Qos::DEFAULT,
    }
}

/// Publishes the views of the fleet's traffic on `bus` (its session with timestamping on, for
/// the latched topics: [`sarp_bus::ZenohArgs::with_timestamping`]) (ROS 2 domain `domain`) until
/// `shutdown` fires; `maps` places the belief and waypoints on the task's map.
pub async fn run(
    bus: &Bus,
    domain: u32,
    maps: Option<sarp_mcap::foxglove::MapSource>,
    shutdown: Shutdown,
) -> Result<(), BusError> {
    let node = Ros2Node::declare(bus, domain, "/", "sarp_views").await?;
    let keys = bus.keys().clone();
    let tasks = bus.subscribe_raw(&keys.tasks()).await?;
    let graph = bus.subscribe_raw(&keys.graph_delta()).await?;
    let commands = bus.subscribe_raw(&keys.command_any()).await?;
    let mut converter = Ros2Converter::new(maps).graph_on_demand();
    let mut publishers: BTreeMap<String, Ros2RawPublisher> = BTreeMap::new();
    // The graph as fusion holds it now (if it is up): the deltas after it build on it.
    let mut first = Vec::new();
    if let Ok(Some(snapshot)) = bus.query_snapshot(std::time::Duration::from_secs(1)).await {
        let bytes = sarp_wire::codec::encode(&snapshot);
        if let Ok(out) = converter.on_message(
            &keys.graph_snapshot(),
            Some("sarp.GraphSnapshot"),
            "bincode",
            &bytes,
            sarp_bus::now_ns(),
        ) {
            first = out;
        }
    }
    first.extend(converter.graph_view(sarp_bus::now_ns()));
    publish(&node, &mut publishers, first).await?;
    let mut tick = tokio::time::interval(GRAPH_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        let out = tokio::select! {
            s = tasks.recv() => convert(&mut converter, &s?),
            s = graph.recv() => convert(&mut converter, &s?),
            s = commands.recv() => convert(&mut converter, &s?),
            _ = tick.tick() => converter.graph_view(sarp_bus::now_ns()).into_iter().collect(),
            _ = shutdown.wait() => break,
        };
        publish(&node, &mut publishers, out).await?;
    }
    // The graph as it ended, if its last change has not had its view.
    let last = converter.graph_view(sarp_bus::now_ns());
    publish(&node, &mut publishers, last.into_iter().collect()).await
}

/// One bus sample's ROS 2 messages; one that cannot be read is logged and gives none.
fn convert(converter: &mut Ros2Converter, sample: &RawSample) -> Vec<Ros2Message> {
    let encoding = sample.encoding.to_string();
    match converter.on_sample(&sample.key, &encoding, &sample.payload, sarp_bus::now_ns()) {
        Ok(out) => out,
        Err(e) => {
            tracing::warn!("the ROS 2 views cannot read {}: {e}", sample.key);
            Vec::new()
        }
    }
}

/// Publishes the messages on [`TOPICS`], each topic's publisher declared on first use.
async fn publish(
    node: &Ros2Node,
    publishers: &mut BTreeMap<String, Ros2RawPublisher>,
    out: Vec<Ros2Message>,
) -> Result<(), BusError> {
    for m in out
        .into_iter()
        .filter(|m| TOPICS.contains(&m.topic.as_str()))
    {
        if !publishers.contains_key(&m.topic) {
            let p = node.raw_publisher(&m.topic, m.ty, qos_of(&m.topic)).await?;
            publishers.insert(m.topic.clone(), p);
        }
        publishers[&m.topic].put_cdr(m.cdr).await?;
    }
    Ok(())
}
