//! Passes the target triple to the tests: `cargo metadata --filter-platform` (in
//! `dependencies.rs`) needs it, or cargo would want the manifests of every platform's crates.

fn main() {
    let target = std::env::var("TARGET").expect("cargo sets TARGET for build scripts");
    println!("cargo:rustc-env=SARP_TESTS_TARGET={target}");
    println!("cargo:rerun-if-changed=build.rs");
}
