//! The Cassandra format on synthetic inputs: features, tolerances, malformed input, fuzzing.
mod common;

use proptest::prelude::*;
use sarp_pomdp::cassandra::{self, CassandraError};
use sarp_pomdp::{ModelError, Table};

const FEATURES: &str = "
# every feature of the format
discount : 0.9   # a comment after a value
values: cost
states: 3
actions: stay move
observations: o0 o1
start include: 0 2
T: stay
identity
T: move : 0
0.0 1.0 0
T: move : 1 : * 0.25
T: move : 1 : 1 0.5
T: move : 2
uniform
O: * : * : o0 0.0
O: * : * : o1 1.0
O: move : 0
0.3 0.7
R: * : * : * : * 2
R: move : 0 : 1 : o1 10
";

#[test]
fn every_feature_parses_to_the_expected_numbers() {
    let m = cassandra::parse(FEATURES).unwrap();
    assert_eq!(m.discount(), 0.9);
    assert_eq!(m.state_names(), ["0", "1", "2"]);
    assert_eq!(m.initial_belief().to_dense(), vec![0.5, 0.0, 0.5]);
    let (stay, mv) = (0, 1);
    assert_eq!(m.transition(stay).get(1, 1), 1.0);
    assert_eq!(m.transition(mv).get(0, 1), 1.0);
    assert_eq!(m.transition(mv).row(1).1, [0.25, 0.5, 0.25]);
    assert!((m.transition(mv).get(2, 0) - 1.0 / 3.0).abs() < 1e-15);
    assert_eq!(m.observation(mv).get(0, 0), 0.3);
    assert_eq!(m.observation(stay).get(0, 1), 1.0);
    // cost: rewards negated; R(0, move) = E over s'=1 (prob 1), o1 (prob 1 at s'=1) -> 10.
    assert_eq!(m.reward(0, mv), -10.0);
    assert_eq!(m.reward(1, mv), -2.0);
    assert_eq!(m.reward(2, stay), -2.0);
    let back = cassandra::parse(&cassandra::to_string(&m)).unwrap();
    assert_eq!(back, m);
}

#[test]
fn start_forms() {
    let base = "discount: 0.5 values: reward states: a b c actions: x observations: z T: x identity O: x uniform ";
    let p = |s: &str| {
        cassandra::parse(&format!("{base}{s}"))
            .unwrap()
            .initial_belief()
            .to_dense()
    };
    assert_eq!(p("start: b"), vec![0.0, 1.0, 0.0]);
    assert_eq!(p("start: 2"), vec![0.0, 0.0, 1.0]);
    assert_eq!(p("start: uniform").iter().sum::<f64>(), 1.0);
    assert_eq!(p("start exclude: a"), vec![0.0, 0.5, 0.5]);
    assert_eq!(p("start: 0.2 0.3 0.5"), vec![0.2, 0.3, 0.5]);
    assert_eq!(p(""), vec![1.0 / 3.0; 3]);
}

fn tiger_text() -> String {
    std::fs::read_to_string(common::model_path("Tiger.pomdp")).unwrap()
}

#[test]
fn rows_within_file_tolerance_are_renormalised_and_beyond_it_rejected() {
    let ok = tiger_text().replace("0.85 0.15\n0.15 0.85", "0.85 0.150004\n0.15 0.85");
    let m = cassandra::parse(&ok).unwrap();
    let (_, v) = m.observation(0).row(0);
    assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let bad = tiger_text().replace("0.85 0.15\n0.15 0.85", "0.85 0.15\n0.15 0.86");
    match cassandra::parse(&bad) {
        Err(CassandraError::Model(ModelError::RowSum {
            table: Table::Observation,
            action: 0,
            state: 1,
            off,
            ..
        })) => {
            assert!((off - 0.01).abs() < 1e-9)
        }
        other => panic!("expected a row-sum error, got {other:?}"),
    }
}

fn syntax_at(text: &str) -> (usize, usize, String) {
    match cassandra::parse(text) {
        Err(CassandraError::Syntax {
            line,
            column,
            message,
        }) => (line, column, message),
        other => panic!("expected a syntax error for {text:?}, got {other:?}"),
    }
}

#[test]
fn malformed_input_is_an_error_with_position() {
    let t = tiger_text();
    let (l, c, msg) =
        syntax_at(&t.replace("R:listen : * : * : * -1", "R:listen : * : * : wolf -1"));
    assert!(msg.contains("unknown observation 'wolf'"), "{msg}");
    assert_eq!(
        t.lines().nth(l - 1).map(|s| s.starts_with("R:listen")),
        Some(true)
    );
    assert_eq!(c, 20);
    let (_, _, msg) = syntax_at("discount: 0.95\nstates: 99999999999\n");
    assert!(msg.contains("count"), "{msg}");
    let (l, _, msg) = syntax_at("discount:\n");
    assert_eq!(l, 2);
    assert!(msg.contains("number, found end of file"), "{msg}");
    let (_, _, msg) = syntax_at("discount: .5\n");
    assert!(msg.contains("number"), "{msg}");
    let (_, _, msg) = syntax_at(&t.replace("0.85 0.15\n0.15 0.85", "0.85 0.15\n0.15"));
    assert!(msg.contains("number 2 of 2"), "{msg}");
    let (_, _, msg) = syntax_at(&t.replace("discount: 0.95", "discount: 1.5"));
    assert!(msg.contains("discount"), "{msg}");
    let (_, _, msg) = syntax_at(&t.replace("T:listen", "T:listen : 7"));
    assert!(
        msg.contains("out of range") || msg.contains("unknown"),
        "{msg}"
    );
    let (_, _, msg) = syntax_at(&t.replace("discount: 0.95", ""));
    assert!(msg.contains("discount"), "{msg}");
    assert!(matches!(
        cassandra::parse_bytes(b"discount: 0.9 \xff"),
        Err(CassandraError::Syntax {
            line: 1,
            column: 15,
            ..
        })
    ));
    assert!(matches!(
        cassandra::parse_bytes(&[0x1f, 0x8b, 1, 2, 3]),
        Err(CassandraError::Io { .. })
    ));
    // Truncated file: the rows it never reached are empty, a row-sum error naming them.
    let cut = &t[..t.find("T:open-left").unwrap()];
    let e = cassandra::parse(cut).unwrap_err();
    assert!(
        matches!(
            e,
            CassandraError::Model(ModelError::RowSum {
                table: Table::Observation,
                action: 0,
                sum: 0.0,
                ..
            })
        ),
        "{e}"
    );
    assert!(e.to_string().contains("'listen'"), "{e}");
    assert!(matches!(
        cassandra::parse("T: a : b"),
        Err(CassandraError::Syntax { .. })
    ));
    assert!(cassandra::parse("").is_err());
}

/// Random edits of a model's tokens.
#[derive(Debug, Clone)]
enum Edit {
    Delete(usize),
    Duplicate(usize),
    Number(usize, f64),
    Cut(usize),
}

fn edit_strategy() -> impl Strategy<Value = Vec<Edit>> {
    let e = prop_oneof![
        any::<usize>().prop_map(Edit::Delete),
        any::<usize>().prop_map(Edit::Duplicate),
        (
            any::<usize>(),
            prop_oneof![
                Just(0.0),
                Just(1.0),
                Just(-1.0),
                Just(1e300),
                -10.0..10.0f64
            ]
        )
            .prop_map(|(i, x)| Edit::Number(i, x)),
        any::<usize>().prop_map(Edit::Cut),
    ];
    proptest::collection::vec(e, 1..6)
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut toks: Vec<String> = text
        .split_inclusive(char::is_whitespace)
        .map(str::to_string)
        .collect();
    for e in edits {
        if toks.is_empty() {
            break;
        }
        let n = toks.len();
        match *e {
            Edit::Delete(i) => {
                toks.remove(i % n);
            }
            Edit::Duplicate(i) => {
                let t = toks[i % n].clone();
                toks.insert(i % n, t);
            }
            Edit::Number(i, x) => {
                let nums: Vec<usize> = (0..n)
                    .filter(|&k| toks[k].trim().parse::<f64>().is_ok())
                    .collect();
                if !nums.is_empty() {
                    toks[nums[i % nums.len()]] = format!("{x} ");
                }
            }
            Edit::Cut(i) => toks.truncate(i % n),
        }
    }
    toks.concat()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    #[test]
    fn random_edits_never_panic(edits in edit_strategy(), grid in any::<bool>()) {
        let base = if grid {
            std::fs::read_to_string(common::model_path("tiger-grid.pomdp")).unwrap()
        } else {
            tiger_text()
        };
        let text = apply(&base, &edits);
        if let Ok(m) = cassandra::parse(&text) {
            // Whatever parses also writes and reads back identically.
            let back = cassandra::parse(&cassandra::to_string(&m)).unwrap();
            prop_assert!(back == m);
        }
    }
}
