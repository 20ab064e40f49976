//! The perception relay: the boundary between perception and the rest of the system.
//!
//! Raw scene graphs arrive on `sarp/<fleet>/robot/<id>/perception/raw`, as JSON from a foreign
//! scene-graph network (`application/json`) or as bincode [`RawPerception`] from the simulator
//! (`application/octet-stream;sarp.RawPerception`). Each is validated against the label
//! vocabulary and forwarded as `Envelope<LocalSceneGraph>` on `sarp/<fleet>/graph/local/<id>`.
//! Bad input is logged with its reason and counted; the relay never stops on it. A payload whose
//! `robot_id` differs from the robot of its key is refused: the key is what a router's access
//! control vouches for, so the payload may not claim to be another robot.
//!
//! The decisions live in [`core`]: [`RelayCore`] turns each raw sample, with the time, into
//! [`Output`]s (the graph to forward, or the rejection to count), validating with [`convert`].
//! [`run`] is its adapter: it subscribes to the raw perception keys, counts each sample as
//! received, hands it to the core with the time of a [`Clock`] and carries out what comes back.

pub mod core;

pub use self::core::{Output, RelayCore};
use sarp_bus::bus::split_encoding;
use sarp_bus::core::Clock;
use sarp_bus::service::ServiceContext;
use sarp_bus::{Bus, BusError, ErrorChain};
use sarp_wire::codec::{decode_as, decode_json};
use sarp_wire::perception::{LabelSet, RawPerception};
use sarp_wire::{LocalSceneGraph, Rejection, WireType};

/// Decodes and validates one raw payload that arrived on `key` for robot `key_robot` with MIME
/// type `mime`: JSON when the MIME type says so, bincode otherwise. The rejection's reason is
/// what the relay counts (`sarp_wire::Reason`): a decode error's, `invalid_content` for a
/// field that fails `RawPerception::validate`, `robot_mismatch` for another robot's graph.
pub fn convert(
    key: &str,
    key_robot: &str,
    mime: &str,
    bytes: &[u8],
    labels: &LabelSet,
) -> Result<LocalSceneGraph, Rejection> {
    let raw = if mime == "application/json" || mime == "text/json" {
        decode_json::<RawPerception>(key, RawPerception::TYPE_NAME, bytes)?
    } else {
        decode_as::<RawPerception>(key, RawPerception::TYPE_NAME, bytes)?
    };
    let graph = raw
        .into_local(labels)
        .map_err(|e| Rejection::invalid("raw perception", e))?;
    if graph.robot_id != key_robot {
        return Err(Rejection::RobotMismatch {
            key: key_robot.to_owned(),
            body: graph.robot_id,
        });
    }
    Ok(graph)
}

/// Runs the relay until the context's shutdown fires.
pub async fn run(ctx: ServiceContext, labels: LabelSet) -> Result<(), BusError> {
    let bus = ctx.bus.clone();
    let core = RelayCore::new(bus.keys().clone(), labels);
    let sub = bus.subscribe_raw(&bus.keys().perception_raw_any()).await?;
    let clock = Clock::start();
    let presence = ctx.announce().await?;
    apply(&ctx, &bus, core.start(clock.now())).await;
    loop {
        let sample = tokio::select! {
            s = sub.recv() => match s {
                Ok(s) => s,
                Err(_) => break,
            },
            _ = ctx.shutdown.wait() => break,
        };
        ctx.counters.received_raw();
        let (mime, _) = split_encoding(&sample.encoding);
        let outputs = core.on_raw(clock.now(), &sample.key, &mime, &sample.payload);
        apply(&ctx, &bus, outputs).await;
    }
    presence.close().await;
    Ok(())
}

/// Carries out the core's outputs in order.
async fn apply(ctx: &ServiceContext, bus: &Bus, outputs: Vec<Output>) {
    for output in outputs {
        match output {
            Output::Forward { key, graph } => match bus.put(&key, graph).await {
                Ok(_) => ctx.counters.published(),
                Err(e) => tracing::warn!("cannot forward to {key}: {}", ErrorChain(&e)),
            },
            Output::Note(note) => note.record(&ctx.counters),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use sarp_wire::Reason;

    /// A robot's raw perception, as JSON: one apple in view (the core's tests use it too).
    pub(crate) const GOOD: &str = r#"{"robot_id":"r1","seq":1,"stamp_ns":5,
      "pose":{"position":[1.0,0.0,2.0],"orientation_xyzw":[0,0,0,1]},
      "objects":[{"label":"Apple","score":0.9,"bbox_xyxy":[0,0,1,1],"centroid_camera":[0.1,0.0,0.2]}],
      "relations":[]}"#;

    #[test]
    fn json_bincode_malformed_and_spoofed() {
        let labels = LabelSet::new(["Apple"]);
        let g = convert("k", "r1", "application/json", GOOD.as_bytes(), &labels).unwrap();
        assert_eq!(g.detections[0].label, "Apple");
        let bin = sarp_wire::codec::encode(&RawPerception::from_local(&g));
        let again = convert("k", "r1", "application/octet-stream", &bin, &labels).unwrap();
        assert_eq!(again, g);
        let e = convert("k", "r1", "application/json", b"{not json", &labels).unwrap_err();
        assert_eq!(e.reason(), Reason::Undecodable, "{e}");
        let e = convert("k", "r1", "application/octet-stream", &bin[1..], &labels).unwrap_err();
        assert_eq!(e.reason(), Reason::Undecodable, "{e}");
        let mut trailing = bin.clone();
        trailing.push(0);
        let e = convert("k", "r1", "application/octet-stream", &trailing, &labels).unwrap_err();
        assert_eq!(e.reason(), Reason::TrailingBytes, "{e}");
        let huge = vec![b' '; sarp_wire::codec::MAX_MESSAGE_BYTES + 1];
        let e = convert("k", "r1", "application/json", &huge, &labels).unwrap_err();
        assert_eq!(e.reason(), Reason::TooLarge, "{e}");
        let e = convert("k", "r2", "application/json", GOOD.as_bytes(), &labels).unwrap_err();
        assert_eq!(e.reason(), Reason::RobotMismatch, "{e}");
        let e = convert(
            "k",
            "r1",
            "application/json",
            GOOD.as_bytes(),
            &LabelSet::new(["Pear"]),
        )
        .unwrap_err();
        assert!(e.to_string().contains("objects[0].label"), "{e}");
        assert_eq!(e.reason(), Reason::InvalidContent);
    }
}
