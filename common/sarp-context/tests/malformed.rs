//! Malformed inputs give errors with a line number, never a panic.

use proptest::prelude::*;
use sarp_context::synthetic::random_graph;
use sarp_context::{read_evidence, read_jsonl, read_uai, write_uai, DatasetError};

fn valid_uai() -> String {
    write_uai(&random_graph(6, 3, 2, 1.0, 3))
}

fn line_count(s: &str) -> usize {
    s.lines().count().max(1)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn uai_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        if let Err(e) = read_uai(&text) {
            prop_assert!(e.line >= 1 && e.line <= line_count(&text));
        }
    }

    #[test]
    fn uai_random_edits(pos in 0usize..10_000, len in 0usize..6, insert in "[0-9 .\\-\\nxe]{0,6}") {
        let base = valid_uai();
        let start = pos % base.len();
        let end = (start + len).min(base.len());
        let text = format!("{}{}{}", &base[..start], insert, &base[end..]);
        if let Err(e) = read_uai(&text) {
            prop_assert!(e.line >= 1 && e.line <= line_count(&text));
        }
    }

    #[test]
    fn evidence_random_text(text in "[0-9 \\n\\-x]{0,40}") {
        let g = random_graph(6, 3, 0, 1.0, 3);
        if let Err(e) = read_evidence(&text, &g) {
            prop_assert!(e.line >= 1 && e.line <= line_count(&text));
        }
    }

    #[test]
    fn jsonl_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let lines = bytes.split(|&b| b == b'\n').count();
        match read_jsonl(&bytes[..]) {
            Ok(_) => {}
            Err(DatasetError::Parse { line, .. }) => prop_assert!(line >= 1 && line <= lines),
            Err(e) => prop_assert!(false, "unexpected error kind {e}"),
        }
    }

    #[test]
    fn jsonl_random_edits(pos in 0usize..10_000, len in 0usize..4, insert in "[\\[\\]{}\",:a-z0-9\\n ]{0,4}") {
        let base = "{\"labels\":[\"Apple\",\"CounterTop\"],\"triplets\":[[\"Apple\",\"on\",\"CounterTop\"]]}\n{\"labels\":[\"Mug\"],\"scene\":\"FloorPlan1\"}\n";
        let start = pos % base.len();
        let end = (start + len).min(base.len());
        let text = format!("{}{}{}", &base[..start], insert, &base[end..]);
        let lines = text.split('\n').count();
        match read_jsonl(text.as_bytes()) {
            Ok(_) => {}
            Err(DatasetError::Parse { line, .. }) => prop_assert!(line >= 1 && line <= lines),
            Err(e) => prop_assert!(false, "unexpected error kind {e}"),
        }
    }
}
