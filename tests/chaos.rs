//! The chaos soak: the 20-robot soak (5 concurrent tasks of 4 robots per
//! round) on `deployments/chaos.deploy.json5`, where every process has `restart:
//! "on-failure"`, and every `SARP_CHAOS_EVERY` rounds (default 2) one service, drawn with a
//! seeded generator (`SARP_CHAOS_SEED`, default 1) from graph fusion, inference, the policy,
//! the perception relay, the fleet monitor, the router and the recorder (without replacement,
//! seven at a time, so each is killed once in every seven kills), is killed with
//! SIGKILL at a random moment of the round: after the round's first command, a random
//! fraction of the previous round's length later (so mid-task, unless the round ended first;
//! the figures say how many were). The launcher starts it again; its new pid comes from the
//! launcher's `launch: started NAME (pid N)` line. Before the next round the test waits until
//! the killed process was started again and every service's and robot's liveliness token is
//! back (a service that does not come back within 60 s fails the test).
//!
//! Checked:
//!
//! - **0 tasks hung**: every task ends with a `TaskEvent::Ended` that gives a reason (a report,
//!   the step limit, or a failure with its reason) within 120 s (`drive_task`'s timeout); a
//!   task that does not end, or whose driving fails, is counted as hung and fails the test.
//! - **0 messages unaccounted for**: every enveloped message this client (a subscriber to
//!   `sarp/soak/**` through the router) saw, identified by its key, sender, sequence number
//!   and stamp (a restarted sender numbers from 0 again, later stamped), is in one of the
//!   recorder's files (`recorder.mcap`, then `recorder.1.mcap`, ... written by each restarted
//!   recorder), or is excused by one of two rules, both on the order in which this client
//!   received the messages:
//!   - the recorder killed: excused are the messages received after the last of them that the
//!     killed recorder's file holds (the rest of what it had received sat in its open chunk,
//!     at most `--flush-interval` 1 s, and died with it) and before the first status of the
//!     restarted recorder (a status whose uptime is shorter than the time since the kill: the
//!     new process, which subscribed before it declared its token and publishes status);
//!   - the router killed: excused are the messages received after the kill and before the
//!     recorder's first status after it (the recorder has reconnected by then; this client may
//!     have reconnected first): the first status to arrive more than the launcher's first
//!     back-off (0.5 s) after the kill, so one sent through the restarted router).
//!
//!   Nothing else is excused: a message lost by the recorder at any other time, or one of a
//!   killed recorder's file older than its last recorded message, fails the test. The files
//!   of killed recorders end without a summary, often in a torn chunk; `sarp_mcap::Recording`
//!   reads each up to its last complete record and says why it stopped (`info.truncated`);
//!   the last file, closed by the recorder's SIGTERM at the end, must be complete.
//!
//! Printed (`-- --nocapture`): every kill (round, service, mid-round or not, time until the
//! deployment was whole again), kills per service, tasks by outcome, and the messages seen,
//! recorded, excused (before and after the kill) and unaccounted for.
//!
//! `SARP_CHAOS_ROUNDS` sets the rounds (14 by default, the CI run: 7 kills, each service
//! once); outside CI:
//!
//! ```sh
//! SARP_CHAOS_ROUNDS=300 cargo test -p sarp-tests --test chaos -- --nocapture
//! ```
//!
//! `SARP_CHAOS_MOVE_MS` sets the robots' move time (default 100 ms), `SARP_CHAOS_DIR` a
//! directory to keep the logs, state and recordings in (default: a temporary one, removed).

use sarp_bus::{free_port, loopback_endpoint, Bus, ZenohArgs};
use sarp_mcap::Recording;
use sarp_tests::{repo_root, signal, Launched};
use sarp_wire::envelope::peek_header;
use sarp_wire::{Envelope, Status};
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const TASKS: usize = 5;
const ROBOTS_PER_TASK: usize = 4;
/// The processes the test kills, each by the deployment's name for it.
const VICTIMS: [&str; 7] = [
    "graph-fusion",
    "inference",
    "policy",
    "perception-relay",
    "fleet-monitor",
    "router",
    "recorder",
];
/// The services' liveliness tokens (`sarp/soak/service/*/0/alive`) of a whole deployment.
const SERVICES: usize = 6;
const ROBOTS: usize = TASKS * ROBOTS_PER_TASK;
const TASK_TIMEOUT: Duration = Duration::from_secs(120);
const BACK_TIMEOUT: Duration = Duration::from_secs(60);
const RECORDER_STATUS: &str = "sarp/soak/status/recorder/0";
/// The launcher's first restart delay: nothing sent through a restarted router arrives sooner.
const ROUTER_BACK_OFF: Duration = Duration::from_millis(500);

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// SplitMix64: a seeded generator, so a run's kills can be replayed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// `items` in a random order (Fisher-Yates).
    fn shuffled<T: Copy>(&mut self, items: &[T]) -> Vec<T> {
        let mut v = items.to_vec();
        for i in (1..v.len()).rev() {
            v.swap(i, (self.next() % (i as u64 + 1)) as usize);
        }
        v
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// What the launcher printed, kept by a thread: every line, and each process's current pid.
#[derive(Default)]
struct LauncherLog {
    lines: Vec<String>,
    pids: BTreeMap<String, u32>,
}

fn follow_launcher(launched: &mut Launched) -> Arc<Mutex<LauncherLog>> {
    let log = Arc::new(Mutex::new(LauncherLog {
        lines: Vec::new(),
        pids: launched.pids.clone(),
    }));
    let (lines, keep) = (
        std::mem::replace(&mut launched.lines, std::sync::mpsc::channel().1),
        log.clone(),
    );
    std::thread::spawn(move || {
        for line in lines.iter() {
            let mut log = keep.lock().unwrap();
            if let Some((name, pid)) = line
                .strip_prefix("launch: started ")
                .and_then(|l| l.split_once(" (pid "))
            {
                if let Ok(pid) = pid.trim_end_matches(')').parse() {
                    log.pids.insert(name.to_owned(), pid);
                }
            }
            log.lines.push(line);
        }
    });
    log
}

/// A message's identity: its key and sender (interned), sequence number and stamp.
type Id = (u32, u32, u64, u64);

/// Everything this client saw, in the order it arrived.
#[derive(Default)]
struct Seen {
    /// Keys and senders, interned.
    names: HashMap<String, u32>,
    name_list: Vec<String>,
    /// Each message's arrival index (the count of enveloped messages before it).
    first: HashMap<Id, u64>,
    arrivals: u64,
    duplicates: u64,
    /// The recorder's statuses: arrival index, when, the recorder's uptime.
    recorder_statuses: Vec<(u64, Instant, f64)>,
    /// Counting stops at the end, before the recorder is stopped.
    closed: bool,
}

impl Seen {
    fn intern(&mut self, name: &str) -> u32 {
        if let Some(&n) = self.names.get(name) {
            return n;
        }
        let n = self.name_list.len() as u32;
        self.names.insert(name.to_owned(), n);
        self.name_list.push(name.to_owned());
        n
    }

    fn observe(&mut self, key: &str, bytes: &[u8]) {
        if self.closed {
            return;
        }
        let Some(h) = peek_header(bytes) else {
            return;
        };
        let index = self.arrivals;
        self.arrivals += 1;
        let id = (self.intern(key), self.intern(&h.sender), h.seq, h.stamp_ns);
        if self.first.insert(id, index).is_some() {
            self.duplicates += 1;
        }
        if key == RECORDER_STATUS {
            if let Ok(e) = sarp_wire::codec::decode::<Envelope<Status>>(key, bytes) {
                self.recorder_statuses
                    .push((index, Instant::now(), e.body.uptime_s));
            }
        }
    }

    /// The identity of a recorded message, if this client saw its key and sender at all.
    fn id_of(&self, key: &str, bytes: &[u8]) -> Option<Id> {
        let h = peek_header(bytes)?;
        Some((
            *self.names.get(key)?,
            *self.names.get(&h.sender)?,
            h.seq,
            h.stamp_ns,
        ))
    }
}

/// One kill: which round, which service, when (and at which arrival index of this client).
struct Kill {
    round: usize,
    victim: &'static str,
    at: Instant,
    index: u64,
    mid_round: bool,
    whole_after: Duration,
}

/// The recorder's files in the order they were written: FILE.mcap, FILE.1.mcap, FILE.2.mcap...
fn recordings(first: &Path) -> Vec<PathBuf> {
    let mut files = vec![first.to_owned()];
    let stem = first.file_stem().unwrap().to_string_lossy().into_owned();
    for n in 1.. {
        let next = first.with_file_name(format!("{stem}.{n}.mcap"));
        if !next.exists() {
            break;
        }
        files.push(next);
    }
    files
}

/// Waits until the deployment is whole: this client has a link, and every service's and
/// robot's liveliness token is there. Liveliness queries fail while the router is down.
async fn wait_whole(hub: &Bus, wait: Duration) -> Result<(), String> {
    let deadline = Instant::now() + wait;
    let (mut services, mut robots) = (0, 0);
    while Instant::now() < deadline {
        if hub.link_count().await > 0 {
            services = hub
                .alive_count("sarp/soak/service/*/0/alive")
                .await
                .unwrap_or(0);
            robots = hub
                .alive_count("sarp/soak/robot/*/alive")
                .await
                .unwrap_or(0);
            if services >= SERVICES && robots >= ROBOTS {
                return Ok(());
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Err(format!(
        "{services} of {SERVICES} services and {robots} of {ROBOTS} robots after {wait:?}"
    ))
}

#[tokio::test(flavor = "multi_thread")]
async fn services_killed_at_random_every_task_ends_and_the_recording_accounts_for_every_message() {
    let rounds: usize = env_or("SARP_CHAOS_ROUNDS", 14usize).max(2);
    let every: usize = env_or("SARP_CHAOS_EVERY", 2usize).max(1);
    let seed: u64 = env_or("SARP_CHAOS_SEED", 1u64);
    let move_ms: u64 = env_or("SARP_CHAOS_MOVE_MS", 100u64);
    sarp_tests::service_binaries();
    let setup = sarp_tests::system_setup();
    let router = loopback_endpoint(free_port().unwrap());
    let temp = tempfile::tempdir().unwrap();
    let dir = std::env::var_os("SARP_CHAOS_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| temp.path().to_owned());
    let recording = dir.join("recordings/recorder.mcap");
    for sub in ["recordings", "state", "logs"] {
        assert!(
            !dir.join(sub).exists(),
            "{}: left from an earlier run",
            dir.join(sub).display()
        );
    }
    let mut launched = sarp_tests::launch(
        "deployments/chaos.deploy.json5",
        &[
            format!("router={router}"),
            format!("move_ms={move_ms}"),
            format!("state={}", dir.join("state").display()),
            format!("recording={}", recording.display()),
        ],
        &dir.join("logs"),
        Duration::from_secs(120),
    );
    assert_eq!(launched.pids.len(), 8, "{:?}", launched.pids);
    let launcher_log = follow_launcher(&mut launched);

    let hub = Arc::new(
        tokio::time::timeout(
            Duration::from_secs(20),
            Bus::open(
                &ZenohArgs {
                    config: Some(repo_root().join("deployments/local/client.json5")),
                    connect: vec![router.clone()],
                    fleet: "soak".into(),
                    ..Default::default()
                },
                "chaos-driver",
            ),
        )
        .await
        .expect("the test client opens in time")
        .expect("the test client opens"),
    );
    let seen: Arc<Mutex<Seen>> = Default::default();
    let seen_cb = seen.clone();
    let all = tokio::time::timeout(
        Duration::from_secs(5),
        hub.subscribe_raw_with("sarp/soak/**", move |s| {
            seen_cb.lock().unwrap().observe(&s.key, &s.payload);
        }),
    )
    .await
    .unwrap()
    .unwrap();
    wait_whole(&hub, Duration::from_secs(30)).await.unwrap();

    let mut rng = Rng(seed);
    // The victims are drawn without replacement, seven at a time: every service is killed once
    // in each seven kills, in a random order.
    let mut bag: Vec<&str> = Vec::new();
    let started = Instant::now();
    let mut kills: Vec<Kill> = Vec::new();
    let mut outcomes: BTreeMap<String, u32> = BTreeMap::new();
    let mut hung: Vec<String> = Vec::new();
    let mut robots_lost = 0;
    let mut last_round = Duration::from_secs(2);
    for round in 0..rounds {
        let victim = ((round + 1) % every == 0).then(|| {
            if bag.is_empty() {
                bag = rng.shuffled(&VICTIMS);
            }
            bag.pop().expect("a full bag")
        });
        let fraction = rng.unit();
        let round_started = Instant::now();
        let commanded = Arc::new(AtomicBool::new(false));
        let over = Arc::new(AtomicBool::new(false));
        let mut set = tokio::task::JoinSet::new();
        for spec in sarp_system::soak_tasks(&setup, round, TASKS, ROBOTS_PER_TASK).unwrap() {
            let (hub, commanded) = (hub.clone(), commanded.clone());
            set.spawn(async move {
                let run = sarp_system::drive_task(
                    &hub,
                    &spec,
                    TASK_TIMEOUT,
                    |row| {
                        if row.step >= 1 {
                            commanded.store(true, Ordering::Relaxed);
                        }
                    },
                    || None,
                )
                .await;
                (spec.task_id, run)
            });
        }
        let tasks = async {
            let mut runs = Vec::new();
            while let Some(done) = set.join_next().await {
                runs.push(done.expect("a task's driver panicked"));
            }
            over.store(true, Ordering::Relaxed);
            runs
        };
        let kill = async {
            let victim = victim?;
            let deadline = Instant::now() + TASK_TIMEOUT;
            while !commanded.load(Ordering::Relaxed) && Instant::now() < deadline {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
            // Within the first 60% of a round as long as the last one: mostly mid-task.
            tokio::time::sleep(last_round.mul_f64(0.6 * fraction)).await;
            let pid = launcher_log.lock().unwrap().pids[victim];
            let index = seen.lock().unwrap().arrivals;
            let at = Instant::now();
            signal(pid, "KILL");
            Some((victim, pid, at, index, !over.load(Ordering::Relaxed)))
        };
        let (runs, killed) = tokio::join!(tasks, kill);
        last_round = round_started.elapsed();
        for (task, run) in runs {
            match run {
                Ok(run) => {
                    assert!(!run.outcome.reason.is_empty(), "{task}: {:?}", run.outcome);
                    let reason = if run.outcome.reason.starts_with("failed") {
                        "failed"
                    } else {
                        run.outcome.reason.as_str()
                    };
                    if reason == "failed" {
                        println!("chaos: {task} {}", run.outcome.reason);
                    }
                    *outcomes.entry(reason.to_owned()).or_default() += 1;
                    robots_lost += run.lost.len();
                }
                Err(e) => {
                    println!("chaos: {task} HUNG: {e:#}");
                    hung.push(format!("{task}: {e:#}"));
                }
            }
        }
        if let Some((victim, pid, at, index, mid_round)) = killed {
            // The launcher started it again (a new pid), and the deployment is whole.
            let deadline = at + BACK_TIMEOUT;
            while launcher_log.lock().unwrap().pids[victim] == pid {
                assert!(
                    Instant::now() < deadline,
                    "{victim} was not started again within {BACK_TIMEOUT:?}: {:#?}",
                    launcher_log.lock().unwrap().lines
                );
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if let Err(e) = wait_whole(&hub, left).await {
                panic!("after {victim} was killed in round {}: {e}", round + 1);
            }
            let whole_after = at.elapsed();
            println!(
                "chaos: round {}: killed {victim} (pid {pid}){}, whole again after {:.1} s",
                round + 1,
                if mid_round {
                    " mid-round"
                } else {
                    " after the round"
                },
                whole_after.as_secs_f64()
            );
            kills.push(Kill {
                round: round + 1,
                victim,
                at,
                index,
                mid_round,
                whole_after,
            });
        }
        if (round + 1) % 10 == 0 || round + 1 == rounds {
            println!(
                "chaos: round {} done after {:.0} s, {} kills, tasks {outcomes:?}, {} hung",
                round + 1,
                started.elapsed().as_secs_f64(),
                kills.len(),
                hung.len()
            );
        }
    }
    let elapsed = started.elapsed().as_secs_f64();
    // Last statuses; then this client stops counting, and the recorder gets time to write
    // what it received before it is stopped.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    seen.lock().unwrap().closed = true;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    drop(all);
    let hub = Arc::try_unwrap(hub).ok().expect("the only reference");
    tokio::time::timeout(Duration::from_secs(10), hub.close())
        .await
        .expect("the test client closes");
    let code = launched.launcher.terminate(Duration::from_secs(90));
    let launcher_lines = launcher_log.lock().unwrap().lines.clone();
    assert_eq!(code, Some(0), "{launcher_lines:#?}");

    // Kills per service, tasks by outcome.
    let mut per_service: BTreeMap<&str, usize> = BTreeMap::new();
    for k in &kills {
        *per_service.entry(k.victim).or_default() += 1;
    }
    let mid = kills.iter().filter(|k| k.mid_round).count();
    let slowest = kills.iter().max_by_key(|k| k.whole_after).map(|k| {
        format!(
            "{} in round {}, {:.1} s",
            k.victim,
            k.round,
            k.whole_after.as_secs_f64()
        )
    });
    println!(
        "chaos: {rounds} rounds in {elapsed:.0} s, seed {seed}, a kill every {every} rounds: {} kills ({mid} mid-round), by service {per_service:?}; slowest back: {slowest:?}",
        kills.len()
    );
    println!(
        "chaos: {} tasks: {outcomes:?}, {} hung, {robots_lost} robots lost from tasks",
        outcomes.values().sum::<u32>() as usize + hung.len(),
        hung.len()
    );

    // The recordings: one file per recorder that ran.
    let seen = std::mem::take(&mut *seen.lock().unwrap());
    let files = recordings(&recording);
    let recorder_kills = per_service.get("recorder").copied().unwrap_or(0);
    assert_eq!(
        files.len(),
        1 + recorder_kills,
        "one recording per recorder run: {files:?}"
    );
    let mut recorded: HashSet<Id> = HashSet::new();
    // Per file: the latest arrival index of a message it holds.
    let mut last_held: Vec<Option<u64>> = Vec::new();
    for (i, file) in files.iter().enumerate() {
        let rec = Recording::open(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let mut last = None;
        for m in rec.messages.iter().filter(|m| !m.is_liveliness()) {
            if let Some(id) = seen.id_of(&m.topic, &m.data) {
                if let Some(&index) = seen.first.get(&id) {
                    recorded.insert(id);
                    last = last.max(Some(index));
                }
            }
        }
        println!(
            "chaos: {}: {} messages{}",
            file.file_name().unwrap().to_string_lossy(),
            rec.info.messages,
            rec.info
                .truncated
                .as_deref()
                .map(|t| format!(", read up to the cut ({t})"))
                .unwrap_or_default()
        );
        if i + 1 == files.len() {
            assert!(
                rec.info.truncated.is_none(),
                "the last recorder was stopped cleanly: {:?}",
                rec.info.truncated
            );
        }
        last_held.push(last);
    }

    // The windows in which a message may be missing from the recordings.
    let first_status_after = |k: &Kill, new_process: bool| {
        seen.recorder_statuses
            .iter()
            .find(|(_, at, uptime)| {
                *at > k.at
                    && if new_process {
                        *uptime < (*at - k.at).as_secs_f64()
                    } else {
                        // Published after the router's restart: its back-off alone is 0.5 s.
                        *at > k.at + ROUTER_BACK_OFF
                    }
            })
            .map(|(index, _, _)| *index)
            .unwrap_or_else(|| {
                panic!(
                    "no recorder status after {} was killed in round {}",
                    k.victim, k.round
                )
            })
    };
    // (first, end, at the kill): excused when first <= index < end. An index counts the
    // messages that arrived before it, so the first message after the kill has the kill's.
    let mut windows: Vec<(u64, u64, u64)> = Vec::new();
    let mut recorder_runs = 0;
    for k in &kills {
        match k.victim {
            "recorder" => {
                let from = last_held[recorder_runs].map_or(k.index, |last| last + 1);
                recorder_runs += 1;
                windows.push((from, first_status_after(k, true), k.index));
            }
            "router" => windows.push((k.index, first_status_after(k, false), k.index)),
            _ => {}
        }
    }
    let (mut excused_before, mut excused_after) = (0u64, 0u64);
    let mut unaccounted: Vec<(u64, Id)> = Vec::new();
    for (id, &index) in &seen.first {
        if recorded.contains(id) {
            continue;
        }
        match windows
            .iter()
            .find(|(from, to, _)| *from <= index && index < *to)
        {
            Some((_, _, kill)) if index < *kill => excused_before += 1,
            Some(_) => excused_after += 1,
            None => unaccounted.push((index, *id)),
        }
    }
    unaccounted.sort();
    println!(
        "chaos: messages seen {} (and {} duplicates), recorded {}, excused {} ({excused_before} in a killed recorder's open chunk, {excused_after} while no recorder was up), unaccounted for {}",
        seen.first.len(),
        seen.duplicates,
        recorded.len(),
        excused_before + excused_after,
        unaccounted.len()
    );
    let name = |n: u32| seen.name_list[n as usize].as_str();
    let shown: Vec<String> = unaccounted
        .iter()
        .take(20)
        .map(|(index, (key, sender, seq, _))| {
            let near = kills
                .iter()
                .min_by_key(|k| k.index.abs_diff(*index))
                .map(|k| format!("{} killed at {}", k.victim, k.index));
            format!(
                "#{index} {} from {} seq {seq} (nearest kill: {near:?})",
                name(*key),
                name(*sender)
            )
        })
        .collect();
    assert!(
        unaccounted.is_empty(),
        "{} messages seen but neither recorded nor excused, the first: {shown:#?}",
        unaccounted.len()
    );
    assert!(hung.is_empty(), "{} tasks hung: {hung:#?}", hung.len());
    assert_eq!(
        outcomes.values().sum::<u32>() as usize,
        rounds * TASKS,
        "every task ended"
    );
    assert!(
        kills.len() >= rounds / every,
        "{} kills in {rounds} rounds",
        kills.len()
    );
}
