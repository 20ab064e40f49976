//! The fuzz harness of every decoder a service reads with, on stable Rust
//! with proptest: for each wire type, random bytes, truncations, bit flips, byte overwrites,
//! insertions, huge length prefixes, trailing bytes and other schema versions, derived from
//! valid encodings. No input may panic a decoder; a strict prefix of a valid message, a valid
//! message with trailing bytes and another schema version must be errors. What decodes also
//! goes through the content checks (`sarp_wire::validate::check_envelope`), which must not
//! panic either.
//!
//! `SARP_FUZZ_CASES` sets the inputs per decoder: 100,000 by default (what CI runs), e.g.
//! `SARP_FUZZ_CASES=10000000 cargo test -p sarp-wire --test fuzz_decoders -- --nocapture`
//! outside CI. Each decoder prints its count and time.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use sarp_wire::codec::{decode, decode_as, encode, encode_json, DecodeError, DecodeErrorKind};
use sarp_wire::perception::RawPerception;
use sarp_wire::*;
use std::time::Instant;

fn cases() -> u32 {
    match std::env::var("SARP_FUZZ_CASES") {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("SARP_FUZZ_CASES={v}: expected a whole number")),
        Err(_) => 100_000,
    }
}

fn pose(x: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, 1.5, -2.0),
        UnitQuaternion::from_euler_angles(0.1, 0.7, -0.2),
    )
}

fn local(robot: &str, n: usize) -> LocalSceneGraph {
    LocalSceneGraph {
        robot_id: robot.into(),
        seq: 41,
        stamp_ns: 1_700_000_000_000_000_000,
        pose: pose(1.0),
        detections: (0..n)
            .map(|k| Detection {
                label: ["Apple", "CounterTop", "Mug"][k % 3].into(),
                score: 0.5 + k as f32 * 0.01,
                bbox_xyxy: [1.0, 2.0, 30.0, 40.0],
                centroid_camera: Point3::new(0.1 * k as f64, -1.0, 2.0),
            })
            .collect(),
        relations: (1..n as u32)
            .map(|i| Relation {
                subject: i - 1,
                predicate: "on".into(),
                object: i,
                score: 0.7,
            })
            .collect(),
    }
}

fn instances(n: u64) -> Vec<Instance> {
    (0..n)
        .map(|id| Instance {
            id,
            label: "Bowl".into(),
            position: Point3::new(id as f64, 0.9, 0.5),
            observations: 3,
            seen_by: vec!["r1".into(), "r2".into()],
        })
        .collect()
}

fn relations() -> Vec<InstanceRelation> {
    vec![InstanceRelation {
        subject: 0,
        predicate: "near".into(),
        object: 1,
        observations: 2,
    }]
}

fn env<T>(body: T) -> Envelope<T> {
    Envelope::new("svc.0", 7, 1_700_000_000_000_000_000, body)
}

/// One decoder under test: its name, valid encodings to mutate, and the decode call.
struct Decoder {
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    decode: fn(&[u8]) -> Result<(), DecodeError>,
    /// Whether its bytes start with the envelope's schema version.
    enveloped: bool,
}

/// Decodes as `Envelope<B>`, and runs the content checks on what decodes
/// (`sarp_wire::validate`: they must not panic either, whatever the numbers and sizes).
fn dec<B: Validate>(bytes: &[u8]) -> Result<(), DecodeError>
where
    Envelope<B>: WireType,
{
    decode::<Envelope<B>>("sarp/fuzz/robot/r1/key", bytes).map(|e| {
        let _ = validate::check_envelope("sarp/fuzz/robot/r1/key", &e);
    })
}

fn decoders() -> Vec<Decoder> {
    let e = |v: Vec<Vec<u8>>| v;
    let task = TaskSpec {
        task_id: "t-1".into(),
        scene: "FloorPlan1".into(),
        target: "Apple".into(),
        robots: vec!["r1".into(), "r2".into()],
        start_waypoints: vec![0, 3],
        seed: 9,
    };
    let request = LikelihoodRequest {
        task_id: "t-1".into(),
        kind: LikelihoodKind::Bias,
        request_id: 3,
        target: "Apple".into(),
        min_graph_version: 12,
        waypoints: vec![Point3::new(0.0, 0.0, 1.0), Point3::new(2.0, 0.0, 1.0)],
        radius_m: 1.5,
        images: vec![ImageRef {
            robot_id: "r1".into(),
            seq: 4,
        }],
        images_wait_ms: 3000,
    };
    vec![
        Decoder {
            name: "sarp.LocalSceneGraph",
            seeds: e(vec![
                encode(&env(local("r1", 0))),
                encode(&env(local("r2", 4))),
            ]),
            decode: dec::<LocalSceneGraph>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.GraphDelta",
            seeds: e(vec![
                encode(&env(GraphDelta {
                    base_version: 4,
                    version: 5,
                    source_robot: "r1".into(),
                    source_seq: 2,
                    instances: instances(2),
                    relations: relations(),
                    removed: vec![7, 9],
                })),
                encode(&env(GraphDelta::announcement(17))),
            ]),
            decode: dec::<GraphDelta>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.GraphSnapshot",
            seeds: e(vec![encode(&env(GraphSnapshot {
                version: 30,
                instances: instances(3),
                relations: relations(),
            }))]),
            decode: dec::<GraphSnapshot>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.LikelihoodRequest",
            seeds: e(vec![
                encode(&env(request.clone())),
                encode(&env(LikelihoodRequest {
                    kind: LikelihoodKind::Prior,
                    ..request
                })),
            ]),
            decode: dec::<LikelihoodRequest>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.LikelihoodReply",
            seeds: e(vec![encode(&env(LikelihoodReply {
                task_id: "t-1".into(),
                request_id: 3,
                graph_version: 12,
                lambda: vec![0.2, 0.9, 1.0],
                converged: true,
                iterations: 14,
            }))]),
            decode: dec::<LikelihoodReply>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.Observation",
            seeds: e(vec![encode(&env(Observation {
                task_id: "t-1".into(),
                robot_id: "r1".into(),
                step: 2,
                action: Some(Action::Go(3)),
                observation: TargetObservation::Detected,
                waypoint: 3,
                pose: pose(2.0),
                cost: 4.5,
                local_graph_seq: Some(8),
            }))]),
            decode: dec::<Observation>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.Command",
            seeds: e(vec![encode(&env(Command {
                task_id: "t-1".into(),
                robot_id: "r2".into(),
                step: 3,
                action: Action::Report(1),
                belief: vec![0.1, 0.6, 0.3],
                biased: true,
            }))]),
            decode: dec::<Command>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.TaskEvent",
            seeds: e(vec![
                encode(&env(TaskEvent::Assigned(task))),
                encode(&env(TaskEvent::RobotLost {
                    task_id: "t-1".into(),
                    robot_id: "r2".into(),
                })),
                encode(&env(TaskEvent::Ended(TaskOutcome {
                    task_id: "t-1".into(),
                    reported_location: Some(2),
                    total_cost: 17.25,
                    steps: 6,
                    reason: "reported".into(),
                }))),
            ]),
            decode: dec::<TaskEvent>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.Status",
            seeds: e(vec![encode(&env(Status {
                service: "graph-fusion".into(),
                instance: "0".into(),
                uptime_s: 12.5,
                received: 100,
                rejected: 2,
                published: 98,
                last_seq: vec![("r1@k".into(), 40)],
                gaps: 1,
                duplicates: 0,
                extra: vec![("graph_version".into(), 98.0)],
            }))]),
            decode: dec::<Status>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.Ping",
            seeds: e(vec![encode(&env(Ping {
                index: 5,
                payload: vec![0xAB; 24],
            }))]),
            decode: dec::<Ping>,
            enveloped: true,
        },
        Decoder {
            name: "sarp.RawPerception (bincode)",
            seeds: e(vec![encode(&RawPerception::from_local(&local("r1", 3)))]),
            decode: |b| {
                decode_as::<RawPerception>("sarp/fuzz/raw", RawPerception::TYPE_NAME, b).map(|_| ())
            },
            enveloped: false,
        },
        Decoder {
            name: "sarp.RawPerception (JSON)",
            seeds: e(vec![encode_json(&RawPerception::from_local(&local(
                "r1", 3,
            )))]),
            decode: |b| {
                RawPerception::from_json(b)
                    .map(|_| ())
                    .map_err(|e| DecodeError {
                        key: "sarp/fuzz/raw".into(),
                        type_name: RawPerception::TYPE_NAME.into(),
                        kind: DecodeErrorKind::Invalid(e.to_string()),
                    })
            },
            enveloped: false,
        },
    ]
}

/// How one input is made from a seed.
#[derive(Debug, Clone)]
enum Input {
    Random(Vec<u8>),
    /// A strict prefix of the seed: must be an error.
    Truncate {
        seed: usize,
        len: usize,
    },
    /// The seed plus bytes after it: must be an error.
    Trailing {
        seed: usize,
        extra: Vec<u8>,
    },
    /// The seed with its schema version replaced: must be an error (enveloped types).
    Schema {
        seed: usize,
        version: u16,
    },
    /// The seed with some bytes flipped, overwritten, inserted or removed, or a run of bytes
    /// replaced by a huge varint length (0xFD + 8 bytes).
    Mutate {
        seed: usize,
        edits: Vec<(u8, usize, u8)>,
    },
}

fn input() -> impl Strategy<Value = Input> {
    let seed = 0usize..8;
    prop_oneof![
        2 => prop::collection::vec(any::<u8>(), 0..256).prop_map(Input::Random),
        2 => (seed.clone(), any::<usize>()).prop_map(|(seed, len)| Input::Truncate { seed, len }),
        1 => (seed.clone(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(seed, extra)| Input::Trailing { seed, extra }),
        1 => (seed.clone(), any::<u16>()).prop_map(|(seed, version)| Input::Schema { seed, version }),
        6 => (seed, prop::collection::vec((0u8..5, any::<usize>(), any::<u8>()), 1..6))
            .prop_map(|(seed, edits)| Input::Mutate { seed, edits }),
    ]
}

/// The input's bytes, and whether they must fail to decode.
fn bytes_of(input: &Input, seeds: &[Vec<u8>], enveloped: bool) -> (Vec<u8>, bool) {
    let pick = |i: &usize| &seeds[i % seeds.len()];
    match input {
        Input::Random(b) => (b.clone(), false),
        Input::Truncate { seed, len } => {
            let s = pick(seed);
            (s[..len % s.len()].to_vec(), true)
        }
        Input::Trailing { seed, extra } => {
            let mut b = pick(seed).clone();
            b.extend(extra);
            // JSON allows whitespace after the value.
            let json = b.first() == Some(&b'{');
            (b, !(json && extra.iter().all(u8::is_ascii_whitespace)))
        }
        Input::Schema { seed, version } => {
            let s = pick(seed);
            if !enveloped || *version == SCHEMA_VERSION {
                return (s.clone(), false);
            }
            // The schema version is the first field: a varint (one byte below 251).
            let mut b = encode(version);
            b.extend(&s[1..]);
            // An older version this build reads may decode (a layout that did not change).
            let readable = (OLDEST_READABLE_SCHEMA_VERSION..=SCHEMA_VERSION).contains(version);
            (b, !readable)
        }
        Input::Mutate { seed, edits } => {
            let mut b = pick(seed).clone();
            for &(op, at, v) in edits {
                let n = b.len().max(1);
                match op {
                    0 if !b.is_empty() => b[at % n] ^= 1 << (v % 8),
                    1 if !b.is_empty() => b[at % n] = v,
                    2 => b.insert(at % (b.len() + 1), v),
                    3 if !b.is_empty() => {
                        b.remove(at % n);
                    }
                    _ => {
                        let at = at % (b.len() + 1);
                        let huge = [0xFD, 0, 0, 0, 0, 0, 0, 0, 0x40 | (v & 0x3F)];
                        b.splice(at..(at + 1).min(b.len()), huge);
                    }
                }
            }
            (b, false)
        }
    }
}

#[test]
fn no_input_panics_a_decoder_and_broken_messages_are_errors() {
    let n = cases();
    let mut total = 0.0;
    for d in decoders() {
        for s in &d.seeds {
            assert_eq!((d.decode)(s), Ok(()), "{}: a valid seed decodes", d.name);
        }
        let mut runner = TestRunner::new(Config {
            cases: n,
            failure_persistence: None,
            ..Config::default()
        });
        let (ok, err) = (std::cell::Cell::new(0u64), std::cell::Cell::new(0u64));
        let started = Instant::now();
        let result = runner.run(&input(), |i| {
            let (bytes, must_fail) = bytes_of(&i, &d.seeds, d.enveloped);
            let r = (d.decode)(&bytes);
            match &r {
                Ok(()) => ok.set(ok.get() + 1),
                Err(e) => {
                    err.set(err.get() + 1);
                    if e.to_string().is_empty() {
                        return Err(TestCaseError::fail("an error without a message"));
                    }
                }
            }
            if must_fail && r.is_ok() {
                return Err(TestCaseError::fail(format!(
                    "{}: {i:?} decoded, but must not",
                    d.name
                )));
            }
            Ok(())
        });
        let secs = started.elapsed().as_secs_f64();
        total += secs;
        if let Err(e) = result {
            panic!("{}: {e}", d.name);
        }
        println!(
            "{:<30} {n:>10} inputs in {secs:6.2} s: {} decoded, {} rejected",
            d.name,
            ok.get(),
            err.get()
        );
        assert!(
            err.get() > u64::from(n) / 4,
            "{}: most broken inputs must be rejected",
            d.name
        );
    }
    println!("all decoders: {total:.2} s");
}
