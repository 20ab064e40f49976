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
    let cfg = dir.path().join("settings.json");
    let log = dir.path().join("stderr.txt");
    for (setting, value) in [
        ("method", "corpp"),
        ("coordination", "round_robin"),
        ("first_look", "twice"),
        ("turn_order", "alphabetical"),
    ] {
        std::fs::write(&cfg, format!("{{\"{setting}\": \"{value}\"}}")).expect("writing it");
        // Bounded: a policy that accepted the value would load its data and serve for ever.
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_policy"))
            .args(["--service-config", cfg.to_str().expect("a UTF-8 path")])
            .arg("--no-multicast-scouting")
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&log).expect("a log file"))
            .spawn()
            .expect("the policy starts");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        let status = loop {
            if let Some(status) = child.try_wait().expect("waiting for the policy") {
                break status;
            }
            if std::time::Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                panic!("{setting}: {value:?} was not refused within 60 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        };
        let err = std::fs::read_to_string(&log).expect("its stderr");
        assert!(!status.success(), "{setting}: {value:?} accepted: {err}");
        assert!(!err.contains("panicked"), "{setting}: {err}");
        assert!(
            err.contains(setting) && err.contains(value),
            "{setting}: {value}: {err}"
        );
    }
}
