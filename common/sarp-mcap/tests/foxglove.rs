//! `sarp_mcap::foxglove::convert` on the committed recordings: the raw channels come out as
//! they went in, and the Foxglove topics say what the search did.

use sarp_mcap::foxglove::{self, MapGeometry, TOPICS};
use sarp_mcap::{Incoming, Recording, RecordingWriter};
use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::PathBuf;

fn recording(name: &str) -> Vec<u8> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../recordings")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn convert(input: &[u8], maps: Option<foxglove::MapSource>) -> (Vec<u8>, foxglove::ConvertReport) {
    let (out, report) = foxglove::convert(input, Cursor::new(Vec::new()), maps).unwrap();
    (out.into_inner(), report)
}

/// A made-up map with as many waypoints as the task's belief, so the belief is drawn at them.
fn test_map(waypoints: usize) -> foxglove::MapSource {
    Box::new(move |scene: &str| {
        if scene != "FloorPlan1" {
            return Err(format!("unknown scene {scene}"));
        }
        Ok(MapGeometry {
            cells: vec![[0.0, 0.0, 0.0], [0.25, 0.0, 0.0]],
            cell_size_m: 0.25,
            receptacles: vec![("CounterTop".into(), [1.0, 0.9, 1.0])],
            waypoints: (0..waypoints).map(|i| [i as f64, 0.0, 2.0]).collect(),
            edges: (1..waypoints).map(|i| (i - 1, i)).collect(),
        })
    })
}

/// A recorded message as the recorder received it.
fn incoming(m: &sarp_mcap::RecordedMessage) -> Incoming {
    if let Some(key) = m.topic.strip_prefix(sarp_mcap::LIVELINESS_PREFIX) {
        let alive = m.data.windows(3).any(|w| w == b"put");
        Incoming::liveliness(key, alive, m.log_time_ns)
    } else {
        Incoming {
            key: m.topic.clone(),
            zenoh_encoding: m.zenoh_encoding.clone().unwrap(),
            payload: m.data.clone(),
            log_time_ns: m.log_time_ns,
        }
    }
}

fn json_of(m: &sarp_mcap::RecordedMessage) -> serde_json::Value {
    serde_json::from_slice(&m.data).unwrap_or_else(|e| panic!("{}: not JSON: {e}", m.topic))
}

#[test]
fn raw_channels_are_copied_byte_for_byte_and_every_topic_is_written() {
    let input = recording("search-2robots.mcap");
    let before = Recording::from_bytes(&input).unwrap();
    let (out, report) = convert(&input, Some(test_map(6)));
    let after = Recording::from_bytes(&out).unwrap();
    assert!(after.info.truncated.is_none(), "{:?}", after.info.truncated);
    assert_eq!(report.copied, before.info.messages);
    assert_eq!(report.converter.undecodable, 0);

    let raw: Vec<_> = after
        .messages
        .iter()
        .filter(|m| !m.topic.starts_with('/'))
        .collect();
    assert_eq!(raw.len(), before.messages.len());
    for (a, b) in before.messages.iter().zip(&raw) {
        assert_eq!(
            (
                &a.topic,
                a.sequence,
                a.log_time_ns,
                a.publish_time_ns,
                &a.message_encoding,
                &a.sarp_type,
                &a.zenoh_encoding,
                &a.data
            ),
            (
                &b.topic,
                b.sequence,
                b.log_time_ns,
                b.publish_time_ns,
                &b.message_encoding,
                &b.sarp_type,
                &b.zenoh_encoding,
                &b.data
            )
        );
    }

    let mut per_topic: BTreeMap<&str, Vec<serde_json::Value>> = BTreeMap::new();
    for m in after.messages.iter().filter(|m| m.topic.starts_with('/')) {
        assert_eq!(m.message_encoding, "json");
        per_topic.entry(&m.topic).or_default().push(json_of(m));
    }
    for t in TOPICS {
        assert!(per_topic.contains_key(t.topic), "no {} messages", t.topic);
    }
    assert_eq!(
        report.converter.output.values().sum::<u64>() as usize,
        per_topic.values().map(Vec::len).sum::<usize>()
    );

    // The search's facts, as the raw messages have them.
    let commands: Vec<_> = before.matching("sarp/*/robot/*/command").collect();
    assert_eq!(per_topic["/belief/plot"].len(), commands.len());
    for (plot, c) in per_topic["/belief/plot"].iter().zip(&commands) {
        let c = c.to_json().unwrap();
        assert_eq!(plot["belief"], c["body"]["belief"]);
        assert_eq!(plot["robot_id"], c["body"]["robot_id"]);
    }
    let last_belief = per_topic["/belief"].last().unwrap();
    let spheres = last_belief["entities"][0]["spheres"].as_array().unwrap();
    assert_eq!(spheres.len(), 6);
    // Drawn at the map's waypoints.
    assert_eq!(spheres[3]["pose"]["position"]["x"], 3.0);

    let observations = before.matching("sarp/*/robot/*/observation").count();
    let robot_tf = per_topic["/tf"]
        .iter()
        .filter(|t| t["child_frame_id"].as_str().unwrap().starts_with("robot/"))
        .count();
    assert_eq!(robot_tf, observations);
    assert_eq!(per_topic["/tf"][0]["child_frame_id"], "sarp_world");

    let ended = per_topic["/events"]
        .iter()
        .find(|l| l["message"].as_str().unwrap().contains("ended (reported)"))
        .expect("the task's end is logged");
    assert_eq!(ended["level"], 2);
    assert!(ended["message"].as_str().unwrap().contains("cost 23.2"));

    let map = &per_topic["/map"][0]["entities"];
    assert_eq!(map[2]["id"], "map/waypoints");
    assert_eq!(map[2]["texts"].as_array().unwrap().len(), 6);

    // The graph: one entity per instance the deltas name, at its position.
    let mut ids = std::collections::BTreeSet::new();
    for d in before.matching("sarp/*/graph/delta") {
        for i in d.to_json().unwrap()["body"]["instances"]
            .as_array()
            .unwrap()
        {
            ids.insert(format!("instance/{}", i["id"]));
        }
    }
    let drawn: std::collections::BTreeSet<String> = per_topic["/graph"]
        .iter()
        .flat_map(|u| u["entities"].as_array().unwrap().clone())
        .map(|e| e["id"].as_str().unwrap().to_owned())
        .filter(|id| id.starts_with("instance/"))
        .collect();
    assert!(!ids.is_empty());
    assert_eq!(drawn, ids);
}

#[test]
fn without_a_map_the_belief_is_a_row_and_a_missing_map_is_logged() {
    let input = recording("search-1robot.mcap");
    let (out, _) = convert(&input, None);
    let after = Recording::from_bytes(&out).unwrap();
    assert_eq!(after.matching("/map").count(), 0);
    let b = after.matching("/belief").last().unwrap();
    let spheres = json_of(b)["entities"][0]["spheres"].clone();
    assert_eq!(spheres[1]["pose"]["position"]["x"], 0.5);

    let (out, _) = convert(
        &input,
        Some(Box::new(|s: &str| Err(format!("{s} is not here")))),
    );
    let after = Recording::from_bytes(&out).unwrap();
    assert!(after
        .matching("/events")
        .any(|m| json_of(m)["message"] == "no map of FloorPlan1: FloorPlan1 is not here"));
}

#[test]
fn rejections_are_warnings_on_events() {
    let (out, _) = convert(&recording("malformed-input.mcap"), None);
    let after = Recording::from_bytes(&out).unwrap();
    let warnings: Vec<String> = after
        .matching("/events")
        .map(json_of)
        .filter(|l| l["level"] == 3)
        .map(|l| l["message"].as_str().unwrap().to_owned())
        .collect();
    let rejected: u64 = warnings
        .iter()
        .filter(|m| m.contains("rejected"))
        .map(|m| m.split(' ').nth(2).unwrap().parse::<u64>().unwrap())
        .sum();
    assert_eq!(rejected, 5, "{warnings:#?}");
}

#[test]
fn conversion_is_deterministic_and_converting_twice_is_converting_once() {
    let input = recording("search-2robots.mcap");
    let once = convert(&input, None).0;
    assert_eq!(once, convert(&input, None).0);
    let (twice, report) = convert(&once, None);
    assert!(report.replaced > 0);
    let messages = |b: &[u8]| {
        Recording::from_bytes(b)
            .unwrap()
            .messages
            .into_iter()
            .map(|m| (m.topic, m.sequence, m.log_time_ns, m.data))
            .collect::<Vec<_>>()
    };
    assert_eq!(messages(&twice), messages(&once));
}

#[test]
fn bad_input_is_an_error_and_a_cut_file_converts_up_to_the_cut() {
    for bad in [
        &b""[..],
        b"not an mcap",
        b"\x89MCAP0\r\n garbage garbage garbage",
    ] {
        let err = foxglove::convert(bad, Cursor::new(Vec::new()), None).unwrap_err();
        assert!(
            err.to_string().contains("MCAP") || err.to_string().contains("readable"),
            "{err}"
        );
    }
    // Small chunks, so that a cut leaves complete ones before it.
    let rec = Recording::from_bytes(&recording("malformed-input.mcap")).unwrap();
    let mut w = RecordingWriter::with_chunk_size(Cursor::new(Vec::new()), 1024).unwrap();
    for m in &rec.messages {
        w.write(&incoming(m)).unwrap();
    }
    let input = w.finish().unwrap().into_inner();
    let cut = &input[..input.len() * 2 / 3];
    let (out, report) = convert(cut, None);
    assert!(report.truncated.is_some());
    let after = Recording::from_bytes(&out).unwrap();
    assert!(
        after.info.truncated.is_none(),
        "the output is a complete file"
    );
    assert_eq!(
        after
            .messages
            .iter()
            .filter(|m| !m.topic.starts_with('/'))
            .count() as u64,
        report.copied
    );
}

#[test]
fn live_writer_adds_foxglove_topics_without_changing_raw_counts() {
    let input = Recording::from_bytes(&recording("search-1robot.mcap")).unwrap();
    let mut w = RecordingWriter::new(Cursor::new(Vec::new()))
        .unwrap()
        .with_foxglove(foxglove::Converter::new(None));
    for m in &input.messages {
        w.write(&incoming(m)).unwrap();
    }
    assert_eq!(w.written(), input.info.messages);
    let fox = w.foxglove_written();
    assert!(fox > 0);
    let out = Recording::from_bytes(&w.finish().unwrap().into_inner()).unwrap();
    assert_eq!(out.info.messages, input.info.messages + fox);
    let raw: Vec<_> = out
        .messages
        .iter()
        .filter(|m| !m.topic.starts_with('/'))
        .collect();
    for (a, b) in input.messages.iter().zip(raw) {
        assert_eq!(
            (&a.topic, &a.data, a.publish_time_ns),
            (&b.topic, &b.data, b.publish_time_ns)
        );
    }
    // The same topics as the offline conversion.
    let (offline, _) = convert(&recording("search-1robot.mcap"), None);
    let offline = Recording::from_bytes(&offline).unwrap();
    let topics = |r: &Recording| {
        r.messages
            .iter()
            .filter(|m| m.topic.starts_with('/'))
            .map(|m| (m.topic.clone(), m.data.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(topics(&out), topics(&offline));
}
