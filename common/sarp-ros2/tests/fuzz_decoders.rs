//! The fuzz harness of every decoder that reads ROS 2 input, on stable Rust with proptest: the
//! CDR decoder of every message type sarp reads from robots (and of the others, on their
//! defaults), the attachment and the entity-token parser. Inputs are random bytes and
//! truncations, trailing bytes, bit flips, overwrites, insertions, removals and huge sequence or
//! string counts written into valid encodings. No input may panic; a strict prefix of a valid
//! payload and one with four or more bytes after it must be errors.
//!
//! `SARP_FUZZ_CASES` sets the inputs per decoder: 100,000 by default (what CI runs), e.g.
//! `SARP_FUZZ_CASES=1000000 cargo test --release -p sarp-ros2 --test fuzz_decoders -- --nocapture`.
//! Each decoder prints its count and time.

use proptest::prelude::*;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use sarp_ros2::keys::{Entity, EntityKind, Node, Qos};
use sarp_ros2::msg::builtin_interfaces::Time;
use sarp_ros2::msg::geometry_msgs::*;
use sarp_ros2::msg::std_msgs::{Header, String as RosString};
use sarp_ros2::msg::tf2_msgs::TFMessage;
use sarp_ros2::msg::vision_msgs::*;
use sarp_ros2::msg::visualization_msgs::{Marker, MarkerArray};
use sarp_ros2::msg::*;
use sarp_ros2::{decode, encode, Attachment, Message};
use std::time::Instant;

fn cases() -> u32 {
    match std::env::var("SARP_FUZZ_CASES") {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("SARP_FUZZ_CASES={v}: expected a whole number")),
        Err(_) => 100_000,
    }
}

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_700_000_000,
            nanosec: 5,
        },
        frame_id: frame.into(),
    }
}

fn pose(x: f64) -> Pose {
    Pose {
        position: Point { x, y: -1.5, z: 0.0 },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.6,
            w: 0.8,
        },
    }
}

fn detections() -> Detection3DArray {
    let det = |k: usize| Detection3D {
        header: header("robot1/camera"),
        results: (0..2)
            .map(|h| ObjectHypothesisWithPose {
                hypothesis: ObjectHypothesis {
                    class_id: ["mug", "cup"][h].into(),
                    score: 0.9 - h as f64 * 0.3,
                },
                pose: PoseWithCovariance {
                    pose: pose(k as f64),
                    covariance: [0.01; 36],
                },
            })
            .collect(),
        bbox: BoundingBox3D {
            center: pose(k as f64),
            size: Vector3 {
                x: 0.1,
                y: 0.1,
                z: 0.12,
            },
        },
        id: format!("obj{k}"),
    };
    Detection3DArray {
        header: header("robot1/camera"),
        detections: (0..2).map(det).collect(),
    }
}

/// A decode call: whether the bytes decoded.
type DecodeFn = Box<dyn Fn(&[u8]) -> bool>;

/// One decoder under test: its name, valid encodings to mutate, and the decode call.
struct Decoder {
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    decode: DecodeFn,
    /// Whether the strict-prefix and trailing-bytes rules hold (CDR payloads, the attachment).
    exact: bool,
}

fn cdr<M: Message + 'static>(seeds: Vec<M>) -> Decoder {
    Decoder {
        name: M::description().name,
        seeds: seeds.iter().map(encode).collect(),
        decode: Box::new(|b| decode::<M>(b).is_ok()),
        exact: true,
    }
}

fn decoders() -> Vec<Decoder> {
    let node = Node {
        domain: 0,
        zid: "aac3178e146ba6f1fc6e6a4085074183".into(),
        node_id: 0,
        enclave: String::new(),
        namespace: "/robot1".into(),
        name: "nav".into(),
    };
    let token = Entity::topic(
        node,
        4,
        EntityKind::Publisher,
        "/robot1/amcl_pose",
        &geometry_msgs::POSE_WITH_COVARIANCE_STAMPED,
        Qos::DEFAULT,
    )
    .token();
    vec![
        cdr(vec![PoseWithCovarianceStamped {
            header: header("map"),
            pose: PoseWithCovariance {
                pose: pose(2.0),
                covariance: [0.5; 36],
            },
        }]),
        cdr(vec![TFMessage {
            transforms: (0..2)
                .map(|k| TransformStamped {
                    header: header("map"),
                    child_frame_id: format!("robot{k}/base_link"),
                    transform: Transform {
                        translation: Vector3 {
                            x: k as f64,
                            y: 2.0,
                            z: 0.0,
                        },
                        rotation: pose(0.0).orientation,
                    },
                })
                .collect(),
        }]),
        cdr(vec![detections(), Detection3DArray::default()]),
        cdr(vec![PoseStamped {
            header: header("map"),
            pose: pose(3.5),
        }]),
        cdr(vec![
            RosString {
                data: "{\"event\":\"assigned\"}".into(),
            },
            RosString::default(),
        ]),
        cdr(vec![MarkerArray {
            markers: vec![Marker {
                header: header("map"),
                ns: "graph".into(),
                r#type: Marker::LINE_LIST,
                points: vec![Point::default(); 3],
                text: "Mug".into(),
                ..Marker::default()
            }],
        }]),
        Decoder {
            name: "attachment",
            seeds: vec![Attachment {
                sequence: 7,
                source_timestamp_ns: 1_700_000_000_000_000_000,
                gid: [3; 16],
            }
            .encode()
            .to_vec()],
            decode: Box::new(|b| Attachment::decode(b).is_ok()),
            exact: true,
        },
        Decoder {
            name: "entity token",
            seeds: vec![token.into_bytes()],
            decode: Box::new(|b| std::str::from_utf8(b).is_ok_and(|s| Entity::parse(s).is_ok())),
            exact: false,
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
    /// The seed and 4 or more bytes after it: must be an error.
    Trailing {
        seed: usize,
        extra: Vec<u8>,
    },
    /// The seed with bytes flipped, overwritten, inserted or removed, or a u32 at a 4-aligned
    /// offset set to a huge count.
    Mutate {
        seed: usize,
        edits: Vec<(u8, usize, u8)>,
    },
}

fn input() -> impl Strategy<Value = Input> {
    let seed = 0usize..4;
    prop_oneof![
        2 => prop::collection::vec(any::<u8>(), 0..256).prop_map(Input::Random),
        2 => (seed.clone(), any::<usize>()).prop_map(|(seed, len)| Input::Truncate { seed, len }),
        1 => (seed.clone(), prop::collection::vec(any::<u8>(), 4..16))
            .prop_map(|(seed, extra)| Input::Trailing { seed, extra }),
        6 => (seed, prop::collection::vec((0u8..5, any::<usize>(), any::<u8>()), 1..6))
            .prop_map(|(seed, edits)| Input::Mutate { seed, edits }),
    ]
}

const HUGE: [u32; 4] = [u32::MAX, 1_000_000, 0x7FFF_FFFF, 65_536];

fn mutate(mut b: Vec<u8>, edits: &[(u8, usize, u8)]) -> Vec<u8> {
    for &(op, at, v) in edits {
        if b.is_empty() {
            b.push(v);
            continue;
        }
        let i = at % b.len();
        match op {
            0 => b[i] ^= 1 << (v % 8),
            1 => b[i] = v,
            2 => b.insert(i, v),
            3 => {
                b.remove(i);
            }
            _ => {
                let i = (4 + i) / 4 * 4;
                if i + 4 <= b.len() {
                    b[i..i + 4].copy_from_slice(&HUGE[v as usize % 4].to_le_bytes());
                }
            }
        }
    }
    b
}

fn run(d: &Decoder, n: u32) {
    let started = Instant::now();
    let mut runner = TestRunner::new(Config {
        cases: n,
        failure_persistence: None,
        ..Config::default()
    });
    for s in &d.seeds {
        assert!((d.decode)(s), "{}: a seed does not decode", d.name);
    }
    let result = runner.run(&input(), |inp| {
        let pick = |seed: usize| d.seeds[seed % d.seeds.len()].clone();
        match inp {
            Input::Random(b) => {
                (d.decode)(&b);
            }
            Input::Truncate { seed, len } => {
                let s = pick(seed);
                let b = &s[..len % s.len()];
                if d.exact && (d.decode)(b) {
                    return Err(TestCaseError::fail(format!(
                        "a {}-byte prefix of a {}-byte payload decoded",
                        b.len(),
                        s.len()
                    )));
                }
            }
            Input::Trailing { seed, extra } => {
                let mut b = pick(seed);
                b.extend_from_slice(&extra);
                if d.exact && (d.decode)(&b) {
                    return Err(TestCaseError::fail("trailing bytes accepted"));
                }
            }
            Input::Mutate { seed, edits } => {
                (d.decode)(&mutate(pick(seed), &edits));
            }
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{}: {e}", d.name);
    }
    eprintln!(
        "{}: {n} inputs in {:.2} s",
        d.name,
        started.elapsed().as_secs_f64()
    );
}

#[test]
fn no_input_panics_a_decoder_and_prefixes_and_trailing_bytes_are_refused() {
    let n = cases();
    for d in decoders() {
        run(&d, n);
    }
}

#[test]
fn every_message_type_decodes_its_default_and_refuses_its_prefixes() {
    // The types no robot sends still decode hostile bytes without panicking.
    fn one<M: Message + Default + 'static>() {
        run(&cdr(vec![M::default()]), 2_000);
    }
    use builtin_interfaces::*;
    use sensor_msgs::*;
    use std_msgs::*;
    use visualization_msgs::*;
    one::<Time>();
    one::<Duration>();
    one::<Header>();
    one::<ColorRGBA>();
    one::<Point>();
    one::<Vector3>();
    one::<Quaternion>();
    one::<Pose>();
    one::<PoseWithCovariance>();
    one::<Transform>();
    one::<TransformStamped>();
    one::<ObjectHypothesis>();
    one::<ObjectHypothesisWithPose>();
    one::<BoundingBox3D>();
    one::<Detection3D>();
    one::<CompressedImage>();
    one::<UVCoordinate>();
    one::<MeshFile>();
    one::<Marker>();
}
