//! The policy command line: a bad service config or Zenoh flag is named in a clear error,
//! never a panic (the checks every service shares, `sarp_testkit::cli`). Also makes
//! `cargo test --workspace` build the binary that the process tests and `sarp launch` run.

#[test]
fn bad_arguments_are_named() {
    sarp_testkit::cli::bad_service_arguments_are_named(env!("CARGO_BIN_EXE_policy"));
}

/// A named choice in the settings file with a value the policy does not know is refused before
/// anything is loaded, naming the setting and the value (not silently replaced by a default).
#[test]
fn an_unknown_choice_in_the_settings_is_named() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    for (setting, value) in [
        ("method", "corpp"),
        ("coordination", "round_robin"),
        ("first_look", "twice"),
        ("turn_order", "alphabetical"),
    ] {
        let cfg = dir.path().join(format!("{setting}.json"));
        std::fs::write(&cfg, format!("{{\"{setting}\": \"{value}\"}}")).expect("writing it");
        let err = sarp_testkit::cli::fails(
            env!("CARGO_BIN_EXE_policy"),
            &[
                "--service-config",
                cfg.to_str().expect("a UTF-8 path"),
                "--no-multicast-scouting",
            ],
        );
        assert!(
            err.contains(setting) && err.contains(value),
            "{setting}: {value}: {err}"
        );
    }
}
