//! ARCHITECTURE.md's key table must list exactly the keys of `keys_table()`, in order.

#[test]
fn architecture_key_table_matches_the_code() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../ARCHITECTURE.md");
    let doc = std::fs::read_to_string(path).expect("ARCHITECTURE.md at the repo root");
    let documented: Vec<&str> = doc
        .lines()
        .filter_map(|l| l.strip_prefix("| `sarp/"))
        .filter_map(|l| l.split('`').next())
        .collect();
    let code: Vec<String> = sarp_wire::keys::keys_table()
        .into_iter()
        .map(|(k, ..)| k.trim_start_matches("sarp/").to_owned())
        .collect();
    assert_eq!(documented, code, "update the key table in ARCHITECTURE.md");
}
