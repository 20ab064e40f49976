//! `sarp mcap foxglove` end to end: a committed recording converted by the command line, read
//! back by the independent Python `mcap` reader and validated against Foxglove's JSON schemas
//! with `jsonschema` (`tests/scripts/validate_foxglove.py`); and a malformed input refused.

use sarp_tests::{bin, data_dir, repo_root};
use std::process::Command;

/// Every topic of `sarp_mcap::foxglove::TOPICS`, with its schema name.
const TOPICS: [(&str, &str); 7] = [
    ("/map", "foxglove.SceneUpdate"),
    ("/graph", "foxglove.SceneUpdate"),
    ("/robots", "foxglove.SceneUpdate"),
    ("/tf", "foxglove.FrameTransform"),
    ("/belief", "foxglove.SceneUpdate"),
    ("/belief/plot", "sarp.BeliefPlot"),
    ("/events", "foxglove.Log"),
];

fn sarp_foxglove(input: &std::path::Path, output: &std::path::Path) -> std::process::Output {
    Command::new(bin("sarp", "sarp"))
        .current_dir(repo_root())
        .env("SARP_DATA_DIR", data_dir())
        .args(["mcap", "foxglove"])
        .arg(input)
        .arg(output)
        .args(["--json"])
        .output()
        .expect("sarp runs")
}

#[test]
fn the_topic_table_is_the_libraries() {
    let lib: Vec<(&str, &str)> = sarp_mcap::foxglove::TOPICS
        .iter()
        .map(|t| (t.topic, t.schema_name))
        .collect();
    assert_eq!(lib, TOPICS);
}

#[test]
fn a_converted_recording_validates_against_foxglove_schemas_in_python() {
    let dir = tempfile::tempdir().unwrap();
    let input = repo_root().join("recordings/search-2robots.mcap");
    let output = dir.path().join("search-2robots.foxglove.mcap");
    let run = sarp_foxglove(&input, &output);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    let before = sarp_mcap::Recording::open(&input).unwrap();
    assert_eq!(report["copied"], before.info.messages);
    assert_eq!(report["converter"]["undecodable"], 0);

    let Some(py) = sarp_tests::python_with(&["jsonschema", "mcap"]) else {
        sarp_tests::skip_outside_ci(
            "no Python with jsonschema and mcap for the Python half (.ci/run makes one with \
             tests/scripts/requirements.txt; set SARP_PYTHON)",
        );
        return;
    };
    let checked = Command::new(py)
        .arg(repo_root().join("tests/scripts/validate_foxglove.py"))
        .arg(&input)
        .arg(&output)
        .arg(repo_root().join("common/sarp-mcap/src/foxglove/schemas"))
        .output()
        .expect("python runs");
    assert!(
        checked.status.success(),
        "{}",
        String::from_utf8_lossy(&checked.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&checked.stdout).unwrap();
    assert_eq!(v["raw_compared"], before.info.messages);
    for (topic, schema) in TOPICS {
        assert_eq!(v["topics"][topic]["schema"], schema, "{topic}: {v}");
        let n = v["topics"][topic]["messages"].as_u64().unwrap_or(0);
        assert!(n > 0, "{topic}: no messages");
        assert_eq!(report["converter"]["output"][topic], n, "{topic}");
    }
    assert_eq!(
        v["topics"].as_object().unwrap().len(),
        TOPICS.len(),
        "no other topics: {v}"
    );
}

#[test]
fn a_malformed_recording_is_a_clear_error_and_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("bad.mcap");
    std::fs::write(&input, b"\x89MCAP0\r\nthis is not a record").unwrap();
    let output = dir.path().join("out.mcap");
    let run = sarp_foxglove(&input, &output);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("bad.mcap") && err.contains("not a readable MCAP file"),
        "{err}"
    );
    assert!(!output.exists(), "a failed conversion leaves no file");
}

/// `recorder --foxglove`'s path, in process: a search replayed into a recorder that writes
/// the Foxglove topics live. Its raw channels hold every replayed message, byte for byte
/// (received = written), and its Foxglove topics are exactly what the offline conversion of
/// its own raw channels gives.
#[tokio::test(flavor = "multi_thread")]
async fn a_live_foxglove_recording_equals_its_offline_conversion() {
    use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
    use std::time::Duration;
    use tokio::time::timeout;

    let input =
        sarp_mcap::Recording::open(&repo_root().join("recordings/search-2robots.mcap")).unwrap();
    let fleet = "default";
    let ep = loopback_endpoint(free_port().unwrap());
    let open = |listen: Vec<String>, connect: Vec<String>, name: &'static str| {
        let args = ZenohArgs::loopback_peer(fleet, listen, connect);
        async move {
            timeout(Duration::from_secs(10), Bus::open(&args, name))
                .await
                .expect("open in time")
                .unwrap()
        }
    };
    let rec_bus = open(vec![ep.clone()], vec![], "recorder").await;
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live.mcap");
    let mut options = recorder::RecorderOptions::new(&out);
    options.foxglove = Some(recorder::FoxgloveOptions {
        world: Some(sarp_tests::eval_setup().world.clone()),
    });
    let rec = timeout(
        Duration::from_secs(10),
        recorder::Recorder::start(&rec_bus, &options),
    )
    .await
    .unwrap()
    .unwrap();
    let player = open(vec![], vec![ep], "player").await;
    assert!(player.wait_for_link(Duration::from_secs(20)).await);
    sarp_tests::wait_for_a_subscriber_of(&player, &input).await;
    let replay = recorder::replay::ReplayOptions {
        pace: recorder::replay::Pace::AsFastAsPossible,
        liveliness: false,
        ..Default::default()
    };
    let report = timeout(
        Duration::from_secs(30),
        recorder::replay::replay(&player, &input, &replay, |_| {}),
    )
    .await
    .unwrap()
    .unwrap();
    let data = input.messages.iter().filter(|m| !m.is_liveliness()).count() as u64;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while rec.received() < data {
        assert!(
            tokio::time::Instant::now() < deadline,
            "{} of {data} received ({report:?})",
            rec.received()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stats = timeout(Duration::from_secs(20), rec.finish())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(stats.received, data);
    assert_eq!(stats.written, stats.received);
    assert!(stats.foxglove_written > 0);
    timeout(Duration::from_secs(10), player.close())
        .await
        .unwrap();
    timeout(Duration::from_secs(10), rec_bus.close())
        .await
        .unwrap();

    let live_bytes = std::fs::read(&out).unwrap();
    let live = sarp_mcap::Recording::from_bytes(&live_bytes).unwrap();
    let is_foxglove = |m: &&sarp_mcap::RecordedMessage| m.topic.starts_with('/');
    // The raw channels: every replayed message, per key in order, byte for byte.
    let per_key = |msgs: &mut dyn Iterator<Item = &sarp_mcap::RecordedMessage>| {
        let mut by: std::collections::BTreeMap<String, Vec<Vec<u8>>> = Default::default();
        for m in msgs {
            by.entry(m.topic.clone()).or_default().push(m.data.clone());
        }
        by
    };
    assert_eq!(
        per_key(&mut live.messages.iter().filter(|m| !is_foxglove(m))),
        per_key(&mut input.messages.iter().filter(|m| !m.is_liveliness()))
    );
    for (topic, _) in TOPICS {
        assert!(live.matching(topic).count() > 0, "no {topic} written live");
    }
    let world = sarp_tests::eval_setup().world.clone();
    let (offline, _) = sarp_mcap::foxglove::convert(
        &live_bytes,
        std::io::Cursor::new(Vec::new()),
        Some(recorder::foxglove::map_source(world)),
    )
    .unwrap();
    let offline = sarp_mcap::Recording::from_bytes(&offline.into_inner()).unwrap();
    let foxglove = |r: &sarp_mcap::Recording| {
        r.messages
            .iter()
            .filter(is_foxglove)
            .map(|m| (m.topic.clone(), m.log_time_ns, m.data.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(foxglove(&live), foxglove(&offline));
}
