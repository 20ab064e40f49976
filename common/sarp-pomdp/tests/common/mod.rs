//! Locating the shared data directory (README, "Data"): `SARP_DATA_DIR` or `<repo>/../shared/data`.
#![allow(dead_code)]

use std::path::PathBuf;

pub fn data_dir() -> PathBuf {
    sarp_testkit::data_dir()
}

pub fn model_path(name: &str) -> PathBuf {
    let p = data_dir().join("pomdp").join(name);
    assert!(
        p.exists(),
        "missing model {} (set SARP_DATA_DIR)",
        p.display()
    );
    p
}

pub fn load(name: &str) -> sarp_pomdp::Pomdp {
    sarp_pomdp::cassandra::load(model_path(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}
