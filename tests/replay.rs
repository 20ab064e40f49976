//! Replay of the committed recordings (`recordings/*.mcap`).
//!
//! 1. Every recording, and a truncated copy (a killed recorder: no summary), replays every
//!    message it holds, byte for byte, on its recorded key.
//! 2. Replaying a search's robot-side inputs (the relay's local scene graphs, the robots'
//!    observations, after the recorded task assignment) into fresh graph-fusion, inference
//!    and policy services reproduces, message for message and by content, the global graph
//!    deltas, the likelihood replies and the commands that were recorded, and the outcome.

use sarp_bus::bus::ZEncoding;
use sarp_bus::service::{ServiceContext, Shutdown};
use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_mcap::Recording;
use sarp_tests::repo_root;
use sarp_wire::codec::decode;
use sarp_wire::{Command, Envelope, GraphDelta, LikelihoodReply, TaskEvent, TaskOutcome};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::time::timeout;

fn recording_path(name: &str) -> PathBuf {
    repo_root().join("recordings").join(name)
}

fn setup() -> Arc<sarp_system::SystemSetup> {
    sarp_tests::system_setup()
}

/// The fleet of a recording, from its first `sarp/<fleet>/...` topic.
fn fleet_of(rec: &Recording) -> String {
    rec.messages
        .iter()
        .find_map(|m| {
            let mut parts = m.topic.split('/');
            (parts.next() == Some("sarp")).then(|| parts.next().map(str::to_owned))?
        })
        .expect("a sarp topic in the recording")
}

async fn peer(fleet: &str, listen: Vec<String>, connect: Vec<String>, name: &str) -> Bus {
    timeout(
        Duration::from_secs(10),
        Bus::open(&ZenohArgs::loopback_peer(fleet, listen, connect), name),
    )
    .await
    .expect("open in time")
    .unwrap()
}

/// Per key, the (bytes, encoding) of each message, in order.
type ByKey = BTreeMap<String, Vec<(Vec<u8>, String)>>;

/// Replays `rec` as fast as possible into one subscriber of everything and checks that every
/// data message arrived, per key in order, with its recorded bytes and encoding.
async fn replay_all_and_compare(rec: &Recording, what: &str) {
    let fleet = fleet_of(rec);
    let ep = loopback_endpoint(free_port().unwrap());
    let sink = peer(&fleet, vec![ep.clone()], vec![], "sink").await;
    let got: Arc<Mutex<ByKey>> = Default::default();
    let got_cb = got.clone();
    let _sub = timeout(
        Duration::from_secs(5),
        sink.subscribe_raw_with(&format!("sarp/{fleet}/**"), move |s| {
            got_cb
                .lock()
                .unwrap()
                .entry(s.key)
                .or_default()
                .push((s.payload, s.encoding.to_string()));
        }),
    )
    .await
    .unwrap()
    .unwrap();
    let source = peer(&fleet, vec![], vec![ep], "replayer").await;
    assert!(source.wait_for_link(Duration::from_secs(10)).await);
    sarp_tests::wait_for_a_subscriber_of(&source, rec).await;
    let options = recorder::replay::ReplayOptions {
        pace: recorder::replay::Pace::AsFastAsPossible,
        liveliness: false,
        ..Default::default()
    };
    let report = timeout(
        Duration::from_secs(30),
        recorder::replay::replay(&source, rec, &options, |_| {}),
    )
    .await
    .unwrap()
    .unwrap();
    let mut expected: ByKey = BTreeMap::new();
    for m in rec.messages.iter().filter(|m| !m.is_liveliness()) {
        expected
            .entry(m.topic.clone())
            .or_default()
            .push((m.data.clone(), m.zenoh_encoding.clone().unwrap_or_default()));
    }
    let n: usize = expected.values().map(Vec::len).sum();
    assert_eq!(report.published as usize, n, "{what}: {report:?}");
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let have: usize = got.lock().unwrap().values().map(Vec::len).sum();
        if have >= n || tokio::time::Instant::now() > deadline {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let got = got.lock().unwrap().clone();
    assert_eq!(got.len(), expected.len(), "{what}: topics");
    for (topic, msgs) in &expected {
        let received = &got[topic];
        assert_eq!(received.len(), msgs.len(), "{what}: {topic}");
        for (i, ((b1, e1), (b2, e2))) in msgs.iter().zip(received).enumerate() {
            assert!(b1 == b2, "{what}: {topic} message {i} differs");
            assert_eq!(e1, e2, "{what}: {topic} message {i} encoding");
        }
    }
    sink.close().await;
    source.close().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn every_recording_replays_every_message() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo_root().join("recordings"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    for f in &files {
        let rec = Recording::open(f).unwrap();
        assert!(rec.info.truncated.is_none(), "{}", f.display());
        replay_all_and_compare(&rec, &f.display().to_string()).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_recorders_file_replays_up_to_the_cut() {
    let fleet = sarp_tests::unique_fleet("killed");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.mcap");
    let ep = loopback_endpoint(free_port().unwrap());
    let mut recorder = sarp_tests::ChildGuard::spawn(
        "recorder",
        std::process::Command::new(sarp_tests::bin("recorder", "recorder"))
            .arg("--out")
            .arg(&out)
            .args([
                "--listen",
                &ep,
                "--no-multicast-scouting",
                "--fleet",
                &fleet,
            ])
            .args([
                "--key",
                &format!("sarp/{fleet}/**"),
                "--flush-interval",
                "0.2",
            ])
            .args(["--status-interval", "0"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    );
    let bus = peer(&fleet, vec![], vec![ep], "publisher").await;
    assert!(bus.wait_for_link(Duration::from_secs(20)).await);
    sarp_tests::wait_for_tokens(
        &bus,
        &format!("sarp/{fleet}/service/recorder/*/alive"),
        1,
        Duration::from_secs(20),
    )
    .await;
    let key = bus.keys().selftest();
    for i in 0..300u64 {
        let ping = sarp_wire::Ping {
            index: i,
            payload: vec![7; 64],
        };
        timeout(Duration::from_secs(5), bus.put(&key, ping))
            .await
            .unwrap()
            .unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    // SIGKILL: no summary, no footer; the open chunk is lost.
    sarp_tests::signal(recorder.pid(), "KILL");
    let _ = recorder.child.take().map(|mut c| c.wait());
    let rec = Recording::open(&out).unwrap();
    assert!(
        rec.info.truncated.is_some() || !rec.info.has_summary,
        "{:?}",
        rec.info
    );
    let pings: Vec<u64> = rec
        .matching(&key)
        .map(|m| {
            decode::<Envelope<sarp_wire::Ping>>(&m.topic, &m.data)
                .unwrap()
                .body
                .index
        })
        .collect();
    // Chunks closed every 0.2 s: most of the 1.5 s run survives, in order, without holes.
    assert!(pings.len() >= 100, "{} pings survived", pings.len());
    assert_eq!(pings, (0..pings.len() as u64).collect::<Vec<_>>());
    bus.close().await;
    replay_all_and_compare(&rec, "killed recorder").await;
}

#[tokio::test(flavor = "multi_thread")]
async fn replay_keeps_the_recorded_timing() {
    let rec = Recording::open(&recording_path("search-1robot.mcap")).unwrap();
    let fleet = fleet_of(&rec);
    let bus = peer(
        &fleet,
        vec![loopback_endpoint(free_port().unwrap())],
        vec![],
        "r",
    )
    .await;
    // The search is recorded in about 0.1 s (start-up waits for readiness, not sleeps):
    // replay it at a quarter of its speed, so it must take about 0.4 s.
    let options = recorder::replay::ReplayOptions {
        pace: recorder::replay::Pace::Speed(0.25),
        ..Default::default()
    };
    let report = timeout(
        Duration::from_secs(30),
        recorder::replay::replay(&bus, &rec, &options, |_| {}),
    )
    .await
    .unwrap()
    .unwrap();
    assert!(report.recorded_s > 0.02, "{report:?}");
    // At 0.25x, the replay takes four times the recorded span (never less).
    assert!(
        report.wall_s >= report.recorded_s / 0.25 * 0.95,
        "{report:?}"
    );
    assert!(report.tokens_declared > 0 && report.tokens_declared == report.tokens_undeclared);
    let bad = recorder::replay::ReplayOptions {
        pace: recorder::replay::Pace::Speed(0.0),
        ..Default::default()
    };
    let e = recorder::replay::replay(&bus, &rec, &bad, |_| {})
        .await
        .unwrap_err();
    assert!(e.to_string().contains("--speed 0"), "{e}");
    bus.close().await;
}

/// What the fresh services published, decoded.
#[derive(Default)]
struct Outputs {
    deltas: Vec<GraphDelta>,
    replies: Vec<LikelihoodReply>,
    commands: Vec<Command>,
    ended: Option<TaskOutcome>,
}

fn recorded<T>(rec: &Recording, pattern: &str) -> Vec<T>
where
    Envelope<T>: sarp_wire::WireType,
{
    rec.matching(pattern)
        .map(|m| decode::<Envelope<T>>(&m.topic, &m.data).unwrap().body)
        .collect()
}

async fn replay_into_fresh_services(name: &str) {
    let rec = Recording::open(&recording_path(name)).unwrap();
    let fleet = fleet_of(&rec);
    let root = format!("sarp/{fleet}");
    let ep = loopback_endpoint(free_port().unwrap());
    let hub = peer(&fleet, vec![ep.clone()], vec![], "replay-test").await;
    let keys = hub.keys().clone();
    let (trigger, shutdown) = Shutdown::new();
    let setup = setup();
    let ctx = |bus: Bus, service: &str| ServiceContext::new(bus, service, "0", shutdown.clone());
    let fusion_bus = peer(&fleet, vec![], vec![ep.clone()], "graph-fusion.0").await;
    let inference_bus = peer(&fleet, vec![], vec![ep.clone()], "inference.0").await;
    let policy_bus = peer(&fleet, vec![], vec![ep.clone()], "policy.0").await;
    // The hub does not forward between peers: each service talks to the others over a link
    // of its own, found by gossip. Wait for the mesh (the hub and the two others) first.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    for bus in [&fusion_bus, &inference_bus, &policy_bus] {
        while bus.link_count().await < 3 {
            assert!(
                tokio::time::Instant::now() < deadline,
                "{name}: the services never meshed"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    let fusion = ctx(fusion_bus, "graph-fusion");
    let inference = ctx(inference_bus, "inference");
    let policy = ctx(policy_bus, "policy");
    let mut tasks = Vec::new();
    tasks.push(tokio::spawn(async move {
        graph_fusion::run(fusion, graph_fusion::FusionSettings::default())
            .await
            .map(|_| ())
            .map_err(|e| e.to_string())
    }));
    let data = setup.datasets.clone();
    tasks.push(tokio::spawn(async move {
        inference::run(inference, data, inference::InferenceSettings::default())
            .await
            .map_err(|e| e.to_string())
    }));
    let maps = policy::Maps {
        world: setup.world.clone(),
        planner: setup.planner.clone(),
    };
    // The recordings were made before the robots' first images counted
    // (`recordings/README.md`): the fresh policy decides as the recorded one did.
    let settings = policy::PolicySettings {
        first_look: sarp_agent::FirstLook::Skip.as_str().into(),
        ..Default::default()
    };
    tasks.push(tokio::spawn(async move {
        policy::run(policy, maps, settings)
            .await
            .map_err(|e| e.to_string())
    }));
    // Collect the fresh services' outputs.
    let deltas = hub
        .subscribe::<GraphDelta>(&keys.graph_delta())
        .await
        .unwrap();
    let replies = hub
        .subscribe::<LikelihoodReply>(&keys.likelihood_replies())
        .await
        .unwrap();
    let commands = hub.subscribe::<Command>(&keys.command_any()).await.unwrap();
    let events = hub.subscribe::<TaskEvent>(&keys.tasks()).await.unwrap();
    sarp_tests::wait_for_tokens(
        &hub,
        &format!("{root}/service/*/0/alive"),
        3,
        Duration::from_secs(20),
    )
    .await;
    tokio::time::sleep(Duration::from_millis(300)).await;

    // The recorded assignment, as it was published, then the robots' side of the search.
    let task_key = format!("{root}/tasks");
    let assigned = rec
        .matching(&task_key)
        .find(|m| {
            matches!(
                decode::<Envelope<TaskEvent>>(&m.topic, &m.data).map(|e| e.body),
                Ok(TaskEvent::Assigned(_))
            )
        })
        .expect("a task assignment in the recording");
    hub.put_raw(
        &assigned.topic,
        assigned.data.clone(),
        ZEncoding::from(assigned.zenoh_encoding.clone().unwrap_or_default()),
    )
    .await
    .unwrap();
    // The robots' side: every local scene graph in the recorded order (the order graph
    // fusion saw them in: one publisher, the relay), each followed by its observation. A
    // robot's step-k messages go out once the fresh policy has sent it the command of step k,
    // as the robot did live (step 0 follows the assignment); the bytes are the recorded ones.
    let observations: Vec<(&sarp_mcap::RecordedMessage, sarp_wire::Observation)> = rec
        .matching(&format!("{root}/robot/*/observation"))
        .map(|m| {
            (
                m,
                decode::<Envelope<sarp_wire::Observation>>(&m.topic, &m.data)
                    .unwrap()
                    .body,
            )
        })
        .collect();
    let mut steps: Vec<(String, u32, Vec<&sarp_mcap::RecordedMessage>)> = Vec::new();
    for m in rec.matching(&format!("{root}/graph/local/*")) {
        let g = decode::<Envelope<sarp_wire::LocalSceneGraph>>(&m.topic, &m.data)
            .unwrap()
            .body;
        let (obs_msg, obs) = observations
            .iter()
            .find(|(_, o)| o.robot_id == g.robot_id && o.local_graph_seq == Some(g.seq))
            .expect("every recorded image has its observation");
        steps.push((obs.robot_id.clone(), obs.step, vec![m, *obs_msg]));
    }
    assert_eq!(
        steps.len(),
        observations.len(),
        "{name}: an observation without its image"
    );
    let replayer = peer(&fleet, vec![], vec![ep.clone()], "replayer").await;
    assert!(replayer.wait_for_link(Duration::from_secs(10)).await);
    // A put reaches only the peers whose subscriptions this session knows: wait for a
    // subscriber (fusion's, the policy's) on every key the replay puts on.
    let topics: std::collections::BTreeSet<&str> = steps
        .iter()
        .flat_map(|(_, _, msgs)| msgs.iter().map(|m| m.topic.as_str()))
        .collect();
    for topic in topics {
        replayer
            .wait_for_subscribers(topic, Duration::from_secs(20))
            .await
            .unwrap_or_else(|e| panic!("{name}: no subscriber on {topic}: {e}"));
    }
    let mut commanded: BTreeMap<String, u32> = BTreeMap::new();
    let mut next = 0;
    let mut out = Outputs::default();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while out.ended.is_none() {
        while let Some((robot, step, msgs)) = steps.get(next) {
            if *step > 0 && commanded.get(robot).is_none_or(|s| s < step) {
                break;
            }
            for m in msgs {
                timeout(
                    Duration::from_secs(5),
                    replayer.put_raw(
                        &m.topic,
                        m.data.clone(),
                        ZEncoding::from(m.zenoh_encoding.clone().unwrap_or_default()),
                    ),
                )
                .await
                .unwrap()
                .unwrap();
            }
            next += 1;
        }
        tokio::select! {
            m = deltas.recv() => out.deltas.push(m.unwrap().unwrap().envelope.body),
            m = replies.recv() => out.replies.push(m.unwrap().unwrap().envelope.body),
            m = commands.recv() => {
                let c = m.unwrap().unwrap().envelope.body;
                commanded.insert(c.robot_id.clone(), c.step);
                out.commands.push(c);
            }
            m = events.recv() => {
                if let TaskEvent::Ended(o) = m.unwrap().unwrap().envelope.body {
                    out.ended = Some(o);
                }
            }
            _ = tokio::time::sleep_until(deadline) => panic!("{name}: the replayed task did not end"),
        }
    }
    assert_eq!(
        next,
        steps.len(),
        "{name}: the task ended before every image was replayed"
    );
    let rec_deltas: Vec<GraphDelta> = recorded(&rec, &format!("{root}/graph/delta"));
    let rec_replies: Vec<LikelihoodReply> = recorded(&rec, &format!("{root}/inference/reply"));
    let rec_commands: Vec<Command> = recorded(&rec, &format!("{root}/robot/*/command"));
    let rec_end = recorded::<TaskEvent>(&rec, &format!("{root}/tasks"))
        .into_iter()
        .find_map(|e| match e {
            TaskEvent::Ended(o) => Some(o),
            _ => None,
        })
        .expect("the recorded end");
    // The last graph deltas, likelihoods and commands may trail the end event: wait (up to a
    // deadline) until as many as were recorded have come, then a little more for extras.
    let enough = |o: &Outputs| {
        o.deltas.len() >= rec_deltas.len()
            && o.replies.len() >= rec_replies.len()
            && o.commands.len() >= rec_commands.len()
    };
    let late = tokio::time::Instant::now() + Duration::from_secs(10);
    let mut quiet: Option<tokio::time::Instant> = None;
    loop {
        if quiet.is_none() && enough(&out) {
            quiet = Some(tokio::time::Instant::now() + Duration::from_millis(300));
        }
        let until = quiet.unwrap_or(late);
        tokio::select! {
            m = deltas.recv() => out.deltas.push(m.unwrap().unwrap().envelope.body),
            m = replies.recv() => out.replies.push(m.unwrap().unwrap().envelope.body),
            m = commands.recv() => out.commands.push(m.unwrap().unwrap().envelope.body),
            _ = tokio::time::sleep_until(until) => break,
        }
    }
    trigger.trigger();
    for t in tasks {
        let r = timeout(Duration::from_secs(10), t).await.unwrap().unwrap();
        assert!(r.is_ok(), "{name}: {r:?}");
    }

    assert!(!rec_deltas.is_empty() && !rec_commands.is_empty());
    assert_eq!(out.deltas.len(), rec_deltas.len(), "{name}: graph versions");
    for (a, b) in out.deltas.iter().zip(&rec_deltas) {
        assert_eq!(a, b, "{name}: graph delta {}", b.version);
    }
    assert_eq!(out.replies, rec_replies, "{name}: likelihoods");
    assert_eq!(out.commands.len(), rec_commands.len(), "{name}: commands");
    for (a, b) in out.commands.iter().zip(&rec_commands) {
        assert_eq!(a, b, "{name}: command of step {} to {}", b.step, b.robot_id);
    }
    assert_eq!(out.ended.as_ref(), Some(&rec_end), "{name}: outcome");
    hub.close().await;
    replayer.close().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn one_robot_search_replays_to_the_same_graph_likelihoods_and_commands() {
    replay_into_fresh_services("search-1robot.mcap").await;
}

#[tokio::test(flavor = "multi_thread")]
async fn two_robot_search_replays_to_the_same_graph_likelihoods_and_commands() {
    replay_into_fresh_services("search-2robots.mcap").await;
}

#[tokio::test(flavor = "multi_thread")]
async fn malformed_input_run_replays_to_the_same_graph_likelihoods_and_commands() {
    replay_into_fresh_services("malformed-input.mcap").await;
}

#[test]
fn the_malformed_input_recording_shows_the_rejections() {
    let rec = Recording::open(Path::new(&recording_path("malformed-input.mcap"))).unwrap();
    let json_inputs = rec
        .messages
        .iter()
        .filter(|m| m.topic.ends_with("/perception/raw") && m.message_encoding == "json")
        .count();
    assert_eq!(json_inputs, sarp_system::MALFORMED_INPUTS.len() - 1);
    let status = rec
        .matching("sarp/*/status/perception-relay/*")
        .last()
        .map(|m| {
            decode::<Envelope<sarp_wire::Status>>(&m.topic, &m.data)
                .unwrap()
                .body
        })
        .unwrap();
    assert_eq!(status.rejected, sarp_system::MALFORMED_INPUTS.len() as u64);
    assert_eq!(status.received, status.published + status.rejected);
}

/// An as-fast-as-possible replay into a subscriber that is slower than the replay, with a
/// small queue: the replay waits for it (blocking congestion control, reliable delivery)
/// instead of overflowing it; every message arrives, in order.
#[tokio::test(flavor = "multi_thread")]
async fn a_fast_replay_waits_for_a_slow_subscriber() {
    let rec = Recording::open(&recording_path("selftest.mcap")).unwrap();
    let fleet = fleet_of(&rec);
    let ep = loopback_endpoint(free_port().unwrap());
    let sink = peer(&fleet, vec![ep.clone()], vec![], "slow-sink").await;
    let sub = timeout(
        Duration::from_secs(5),
        sink.session()
            .declare_subscriber(format!("sarp/{fleet}/**"))
            .with(zenoh::handlers::FifoChannel::new(4)),
    )
    .await
    .unwrap()
    .unwrap();
    let source = peer(&fleet, vec![], vec![ep], "replayer").await;
    assert!(source.wait_for_link(Duration::from_secs(10)).await);
    sarp_tests::wait_for_a_subscriber_of(&source, &rec).await;
    let expected: Vec<Vec<u8>> = rec
        .messages
        .iter()
        .filter(|m| !m.is_liveliness())
        .map(|m| m.data.clone())
        .collect();
    let options = recorder::replay::ReplayOptions {
        pace: recorder::replay::Pace::AsFastAsPossible,
        liveliness: false,
        ..Default::default()
    };
    let replay = tokio::spawn(async move {
        let r = recorder::replay::replay(&source, &rec, &options, |_| {}).await;
        source.close().await;
        r
    });
    let mut got = Vec::new();
    while got.len() < expected.len() {
        let s = timeout(Duration::from_secs(20), sub.recv_async())
            .await
            .expect("every replayed message arrives")
            .unwrap();
        got.push(s.payload().to_bytes().into_owned());
        // Slower than the replay: 2 ms per message.
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let report = timeout(Duration::from_secs(20), replay)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(report.published as usize, expected.len());
    assert!(got == expected, "messages lost or reordered");
    sink.close().await;
}
