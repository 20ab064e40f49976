//! Command-line checks of a service binary: bad input is named in a clear error, never a
//! panic.

use std::path::Path;
use std::process::Command;

/// What a run of the binary gave.
#[derive(Debug, Clone)]
pub struct Run {
    pub success: bool,
    /// The exit code (`None`: killed by a signal).
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `bin` with `args` and fails the test if it panicked (whatever its exit status).
pub fn run(bin: impl AsRef<Path>, args: &[&str]) -> Run {
    let bin = bin.as_ref();
    let out = Command::new(bin)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", bin.display()));
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !stderr.contains("panicked"),
        "{} {args:?} panicked: {stderr}",
        bin.display()
    );
    Run {
        success: out.status.success(),
        code: out.status.code(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr,
    }
}

/// Runs `bin` with `args`, expects it to fail, and returns its stderr.
pub fn fails(bin: impl AsRef<Path>, args: &[&str]) -> String {
    let bin = bin.as_ref();
    let r = run(bin, args);
    assert!(
        !r.success,
        "{} {args:?} succeeded; stderr: {}",
        bin.display(),
        r.stderr
    );
    r.stderr
}

/// A `--service-config` file with an unknown setting is refused, naming the file and the
/// setting.
pub fn bad_service_config_is_named(bin: impl AsRef<Path>) {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let cfg = dir.path().join("bad.json");
    std::fs::write(&cfg, "{\"no_such_setting\": 1}").expect("writing the bad config");
    let path = cfg.to_str().expect("a UTF-8 temporary path");
    let err = fails(bin, &["--service-config", path, "--no-multicast-scouting"]);
    assert!(
        err.contains("bad.json") && err.contains("no_such_setting"),
        "{err}"
    );
}

/// A malformed `--cfg KEY:VALUE` Zenoh override is refused, naming `--cfg`.
pub fn bad_zenoh_override_is_named(bin: impl AsRef<Path>) {
    let err = fails(bin, &["--cfg", "mode", "--no-multicast-scouting"]);
    assert!(err.contains("--cfg"), "{err}");
}

/// What every service binary with `ServiceArgs` checks: both of the above.
pub fn bad_service_arguments_are_named(bin: impl AsRef<Path>) {
    let bin = bin.as_ref();
    bad_service_config_is_named(bin);
    bad_zenoh_override_is_named(bin);
}
