//! The recorder as a separate process: it records what another Zenoh session publishes over
//! loopback, stops cleanly on SIGTERM, and both our reader and an independent one (Python
//! `mcap`) find every message, in order, byte for byte.

use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_mcap::Recording;
use sarp_tests::{bin, python_with_mcap, unique_fleet, ChildGuard};
use sarp_wire::{Envelope, Ping, Status};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const N: u64 = 1500;

#[tokio::test(flavor = "multi_thread")]
async fn recorder_process_keeps_every_message_across_sigterm() {
    let recorder_bin = bin("recorder", "recorder");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec.mcap");
    let fleet = unique_fleet("rec");
    let endpoint = loopback_endpoint(free_port().unwrap());
    let mut recorder = ChildGuard::spawn(
        "recorder",
        Command::new(&recorder_bin)
            .arg("--out")
            .arg(&out)
            .args([
                "--listen",
                &endpoint,
                "--no-multicast-scouting",
                "--fleet",
                &fleet,
            ])
            .args(["--status-interval", "0.2", "--chunk-size", "65536"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );

    let bus = Bus::open(
        &ZenohArgs::loopback_peer(&fleet, vec![], vec![endpoint.clone()]),
        "tester",
    )
    .await
    .unwrap();
    // The recorder may take a moment to listen: connection retries are Zenoh's job, but the
    // test waits for the link with a bound.
    assert!(
        bus.wait_for_link(Duration::from_secs(20)).await,
        "no link to the recorder"
    );
    let status_sub = bus
        .subscribe::<Status>(&bus.keys().status("recorder", "0"))
        .await
        .unwrap();
    let publisher = bus.publisher::<Ping>(&bus.keys().selftest()).await.unwrap();
    assert!(
        publisher
            .wait_for_subscribers(Duration::from_secs(20))
            .await,
        "the recorder's subscriber never matched"
    );

    let mut sent = Vec::new();
    for index in 0..N {
        let payload = (0..(index % 300) as usize)
            .map(|i| (i as u64 * 31 + index) as u8)
            .collect();
        let env = publisher.put(Ping { index, payload }).await.unwrap();
        sent.push(sarp_wire::codec::encode(&env));
    }
    // A foreign JSON message on another channel, with another encoding.
    let raw_key = bus.keys().perception_raw("r1");
    let raw = br#"{"robot_id":"r1","seq":0,"stamp_ns":5,"pose":{"position":[0,0,0],"orientation_xyzw":[0,0,0,1]},"objects":[],"relations":[]}"#;
    bus.put_raw(
        &raw_key,
        raw.to_vec(),
        zenoh::bytes::Encoding::APPLICATION_JSON,
    )
    .await
    .unwrap();

    // Wait until the recorder's own status says it has everything. It records its own
    // statuses too, so `received > N` alone can hold while pings are still in flight: wait
    // for two statuses in a row past N between which nothing but the recorder's own status
    // arrived.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut last: Option<u64> = None;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "the recorder's count never settled past {N} messages (last: {last:?})"
        );
        match tokio::time::timeout(left, status_sub.recv()).await {
            Ok(Ok(Ok(s))) if s.envelope.body.received > N => {
                let now = s.envelope.body.received;
                if last.is_some_and(|before| now <= before + 1) {
                    break;
                }
                last = Some(now);
            }
            Ok(Ok(_)) => continue,
            Ok(Err(e)) => panic!("status subscriber closed: {e}"),
            Err(_) => panic!("no status from the recorder"),
        }
    }
    let code = recorder.terminate(Duration::from_secs(20));
    assert_eq!(code, Some(0), "the recorder must exit 0 on SIGTERM");
    tokio::time::timeout(Duration::from_secs(10), bus.close())
        .await
        .unwrap();

    // Our reader.
    let rec = Recording::open(&out).unwrap();
    assert!(rec.info.truncated.is_none(), "{:?}", rec.info.truncated);
    let topic = format!("sarp/{fleet}/selftest");
    let pings: Vec<_> = rec.matching(&topic).collect();
    assert_eq!(pings.len() as u64, N);
    for (i, (m, bytes)) in pings.iter().zip(&sent).enumerate() {
        assert_eq!(&m.data, bytes, "payload {i} differs");
        assert_eq!(m.sequence as usize, i, "out of order");
        let env: Envelope<Ping> = sarp_wire::codec::decode(&m.topic, &m.data).unwrap();
        assert_eq!(m.publish_time_ns, env.stamp_ns);
    }
    let json = rec
        .matching(&raw_key)
        .next()
        .expect("the JSON message was recorded");
    assert_eq!(json.message_encoding, "json");
    assert_eq!(json.data, raw);
    let others = rec.info.messages - N;
    assert!(
        others >= 1,
        "the JSON message and status are on the bus too"
    );
    assert_eq!(rec.info.summary_messages, Some(rec.info.messages));

    // The independent reader.
    let Some(py) = python_with_mcap() else {
        sarp_tests::skip_outside_ci(
            "no Python with `mcap` for the independent-reader half (run .ci/run or set SARP_PYTHON)",
        );
        return;
    };
    let script = sarp_tests::repo_root().join("tests/scripts/read_mcap.py");
    let output = Command::new(py).arg(&script).arg(&out).output().unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(v["summary_message_count"], rec.info.messages);
    let msgs = v["messages"].as_array().unwrap();
    assert_eq!(msgs.len() as u64, rec.info.messages);
    let py_pings: Vec<_> = msgs.iter().filter(|m| m[0] == topic.as_str()).collect();
    assert_eq!(py_pings.len() as u64, N);
    for (i, (m, bytes)) in py_pings.iter().zip(&sent).enumerate() {
        assert_eq!(m[1], i as u64, "python: out of order at {i}");
        assert_eq!(m[4], "bincode");
        let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(m[5].as_str().unwrap(), hex, "python: payload {i} differs");
    }
    assert_eq!(v["channel_metadata"][&topic]["sarp_type"], "sarp.Ping");
}
