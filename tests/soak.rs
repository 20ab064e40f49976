//! Soak: 20 simulated robots on 5 concurrent tasks (4 robots each), round after round, through
//! a Zenoh router, every service its own process (`deployments/soak.deploy.json5`).
//!
//! Checked: every task ends (a report, or the step limit); no message is lost or duplicated (the sequence
//! numbers seen by this client, by every service's status and by the fleet monitor); and the
//! services' resident memory stays flat from the first round to the last; the global graph
//! levels off (graph fusion forgets the detector's false positives: instances that the images
//! viewing them keep missing, and instances seen once and not again within a window of images;
//! `SARP_SOAK_VIEW_RANGE` sets the camera range, `off` counts no misses, and
//! `SARP_SOAK_FORGET` the window, `off` keeps instances seen once; both default to the
//! service's defaults, 1.5 m and 2,000 images). `SARP_SOAK_ROUNDS` sets the number of rounds
//! (10 in CI); the figures are printed (`-- --nocapture`). Memory is compared with its value
//! after round 100 (or a fifth of the rounds, when fewer).

use sarp_bus::{Bus, ZenohArgs};
use sarp_wire::envelope::peek_header;
use sarp_wire::{SeqTracker, Status};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const TASKS: usize = 5;
const ROBOTS_PER_TASK: usize = 4;

fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

#[tokio::test(flavor = "multi_thread")]
async fn twenty_robots_five_tasks_no_loss_flat_memory() {
    let rounds: usize = std::env::var("SARP_SOAK_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10)
        .max(2);
    sarp_tests::service_binaries();
    let setup = sarp_tests::system_setup();
    let router = format!("tcp/127.0.0.1:{}", sarp_bus::free_port().unwrap());
    // A count, or `off` (to see the graph grow without forgetting).
    let forget = std::env::var("SARP_SOAK_FORGET").unwrap_or_else(|_| "2000".into());
    let view_range = std::env::var("SARP_SOAK_VIEW_RANGE").unwrap_or_else(|_| "1.5".into());
    let logs = tempfile::tempdir().unwrap();
    let sarp_tests::Launched {
        mut launcher,
        pids,
        lines: _lines,
    } = sarp_tests::launch(
        "deployments/soak.deploy.json5",
        &[
            format!("router={router}"),
            format!("forget={forget}"),
            format!("view_range={view_range}"),
        ],
        logs.path(),
        Duration::from_secs(120),
    );
    assert_eq!(pids.len(), 7, "{pids:?}");

    let hub = Arc::new(
        Bus::open(
            &ZenohArgs {
                mode: Some(sarp_bus::Mode::Client),
                connect: vec![router.clone()],
                no_multicast_scouting: true,
                fleet: "soak".into(),
                ..Default::default()
            },
            "soak-driver",
        )
        .await
        .unwrap(),
    );
    // Everything this client sees: sequence numbers per (sender, key), and the last status of
    // every service and robot.
    let seen = Arc::new(Mutex::new((SeqTracker::default(), 0u64)));
    let statuses: Arc<Mutex<BTreeMap<String, Status>>> = Default::default();
    let summary: Arc<Mutex<serde_json::Value>> = Default::default();
    let (seen_cb, statuses_cb, summary_cb) = (seen.clone(), statuses.clone(), summary.clone());
    let _all = tokio::time::timeout(
        Duration::from_secs(5),
        hub.subscribe_raw_with("sarp/soak/**", move |s| {
            let (key, bytes) = (s.key.as_str(), s.payload);
            if key == "sarp/soak/fleet/summary" {
                if let Ok(v) = serde_json::from_slice(&bytes) {
                    *summary_cb.lock().unwrap() = v;
                }
                return;
            }
            if let Some(h) = peek_header(&bytes) {
                let mut seen = seen_cb.lock().unwrap();
                seen.0.observe(&format!("{}@{key}", h.sender), h.seq);
                seen.1 += 1;
            }
            if key.contains("/status") {
                if let Ok(e) = sarp_wire::codec::decode::<sarp_wire::Envelope<Status>>(key, &bytes)
                {
                    statuses_cb
                        .lock()
                        .unwrap()
                        .insert(format!("{}/{}", e.body.service, e.body.instance), e.body);
                }
            }
        }),
    )
    .await
    .unwrap()
    .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;

    let started = Instant::now();
    let mut rss: Vec<BTreeMap<String, u64>> = Vec::new();
    let mut ended = 0;
    let mut reasons: BTreeMap<String, u32> = BTreeMap::new();
    // Instances in the global graph after each round.
    let mut sizes: Vec<usize> = Vec::new();
    for round in 0..rounds {
        let mut set = tokio::task::JoinSet::new();
        for spec in sarp_system::soak_tasks(&setup, round, TASKS, ROBOTS_PER_TASK).unwrap() {
            let hub = hub.clone();
            set.spawn(async move {
                sarp_system::drive_task(&hub, &spec, Duration::from_secs(90), |_| {}, || None)
                    .await
                    .map(|run| (spec.task_id.clone(), run))
            });
        }
        while let Some(done) = set.join_next().await {
            let (task, run) = done.unwrap().unwrap();
            // A search may run out of steps (the policy's call, not the bus's); it must end.
            assert!(
                ["reported", "step limit"].contains(&run.outcome.reason.as_str()),
                "{task}: {:?}",
                run.outcome
            );
            *reasons.entry(run.outcome.reason.clone()).or_insert(0u32) += 1;
            assert!(run.lost.is_empty(), "{task}: lost {:?}", run.lost);
            ended += 1;
        }
        rss.push(
            pids.iter()
                .map(|(n, p)| (n.clone(), rss_kib(*p).unwrap_or(0)))
                .collect(),
        );
        println!(
            "soak: round {} done, RSS KiB {:?}",
            round + 1,
            rss.last().unwrap()
        );
        // What graph fusion holds: without forgetting it grows with every false positive of
        // the detector at a new place (117 instances after round 1, 4,778 after round 300).
        let g = hub
            .query_snapshot(Duration::from_secs(5))
            .await
            .unwrap()
            .map(|e| e.body)
            .expect("graph fusion answers the snapshot query");
        sizes.push(g.instances.len());
        if round == 0 || round + 1 == rounds || (round + 1) % 100 == 0 {
            // Instances by sightings: 1, 2, 3, 4-7, 8+.
            let mut by_sightings = [0usize; 5];
            for i in &g.instances {
                by_sightings[match i.observations {
                    0..=1 => 0,
                    2 => 1,
                    3 => 2,
                    4..=7 => 3,
                    _ => 4,
                }] += 1;
            }
            println!(
                "soak: global graph after round {}: version {}, {} instances (by sightings 1/2/3/4-7/8+: {by_sightings:?}), {} relations",
                round + 1,
                g.version,
                g.instances.len(),
                g.relations.len()
            );
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    // The last statuses (1 s period) and summary.
    tokio::time::sleep(Duration::from_millis(2500)).await;

    let (tracker, messages) = {
        let s = seen.lock().unwrap();
        (s.0.clone(), s.1)
    };
    println!(
        "soak: {rounds} rounds, {ended} tasks ({reasons:?}), {messages} enveloped messages in {elapsed:.1} s ({:.0}/s)",
        messages as f64 / elapsed
    );
    assert_eq!(ended, rounds * TASKS);
    assert_eq!(
        (tracker.gaps, tracker.duplicates),
        (0, 0),
        "seen by this client"
    );
    let statuses = statuses.lock().unwrap().clone();
    assert!(statuses.len() >= 5 + 20, "{:?}", statuses.keys());
    for (who, s) in &statuses {
        assert_eq!((s.gaps, s.duplicates), (0, 0), "{who}: {s:?}");
    }
    let summary = summary.lock().unwrap().clone();
    println!(
        "soak: fleet monitor: lost {} gaps {} duplicates {}, latency {}",
        summary["lost"], summary["gaps"], summary["duplicates"], summary["latency_ms"]
    );
    assert_eq!(summary["lost"], 0, "{summary}");
    assert_eq!(summary["duplicates"], 0, "{summary}");
    // Flat memory: after a warm-up of 100 rounds or a fifth of the rounds when fewer (the
    // policy service caches one solved policy per target and start waypoint, 30 here), to the
    // end of the last round, no process grows by more than 10% + 4 MiB.
    println!("soak: instances after each round {sizes:?}");
    let warm = (rounds / 5).clamp(1, 100) - 1;
    println!(
        "soak: memory compared with its value after round {}",
        warm + 1
    );
    let (first, last) = (&rss[warm], &rss[rss.len() - 1]);
    let mut grew = Vec::new();
    for (name, kib) in last {
        let base = first[name];
        println!(
            "soak: {name}: {base} KiB -> {kib} KiB ({:+.1}%)",
            (*kib as f64 / base.max(1) as f64 - 1.0) * 100.0
        );
        assert!(base > 0, "{name}: no RSS reading");
        if *kib > base + base / 10 + 4096 {
            grew.push(format!("{name} from {base} KiB to {kib} KiB"));
        }
    }
    assert!(
        grew.is_empty(),
        "memory grew over {rounds} rounds: {grew:?}"
    );
    // The graph levels off (images per round: 5 tasks x 4 robots x their steps, about 80; a
    // false positive goes after 26 images that view it): the last round's graph is at most
    // half again as large as the largest of rounds 3 to half the rounds. Without forgetting
    // it grows by about 200 instances a round.
    let fusion = statuses
        .iter()
        .find(|(k, _)| k.starts_with("graph-fusion/"))
        .map(|(_, s)| s.clone())
        .expect("graph fusion's status");
    let extra = |name: &str| {
        fusion
            .extra
            .iter()
            .find(|(k, _)| k == name)
            .map_or(0.0, |(_, v)| *v)
    };
    let (forgotten, by_misses) = (extra("forgotten"), extra("forgotten_by_misses"));
    println!("soak: graph fusion forgot {forgotten} instances, {by_misses} of them by misses");
    if rounds >= 6 && view_range != "off" {
        assert!(by_misses > 0.0, "nothing forgotten: {:?}", fusion.extra);
        // Without misses counted the graph does not level off: a false positive that lands
        // within the match radius of an earlier one is seen twice and stays (rounds 3 to 10:
        // 647 -> 1,602 instances without forgetting; docs/design.md §9 has the long runs).
        let settled = *sizes[2..rounds / 2].iter().max().unwrap();
        let last = *sizes.last().unwrap();
        assert!(
            last as f64 <= 1.5 * settled as f64,
            "the graph kept growing: {sizes:?}"
        );
    }
    drop(_all);
    Arc::try_unwrap(hub).ok().unwrap().close().await;
    assert_eq!(launcher.terminate(Duration::from_secs(60)), Some(0));
}
