//! The `sarp` command line on bad input: a clear error naming the file or value, exit status 1,
//! never a panic. (Also makes `cargo test --workspace` build the `sarp` binary that the
//! integration tests and CI's pgmpy check run.)

use std::process::Command;

fn sarp(args: &[&str]) -> (i32, String) {
    let r = sarp_testkit::cli::run(env!("CARGO_BIN_EXE_sarp"), args);
    (r.code.unwrap_or(-1), r.stderr)
}

#[test]
fn missing_and_malformed_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let (code, err) = sarp(&["solve", "/nonexistent/model.pomdp"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/model.pomdp"), "{err}");

    let bad = dir.path().join("bad.pomdp");
    std::fs::write(&bad, "discount: 0.95\nvalues: reward\nstates: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 5 0.5\n").unwrap();
    let (code, err) = sarp(&["solve", bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("line"), "a parse error names the line: {err}");

    let uai = dir.path().join("bad.uai");
    std::fs::write(&uai, "MARKOV\n2\n2 2\n1\n2 0 7\n").unwrap();
    let (code, err) = sarp(&["bp", uai.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("line"), "{err}");

    let mcap = dir.path().join("garbage.mcap");
    std::fs::write(&mcap, b"not an mcap file at all").unwrap();
    let (code, err) = sarp(&["mcap", "info", mcap.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("garbage.mcap"), "{err}");
}

/// A bad model option is named at once, before the world is loaded (which takes seconds and
/// needs the data directory).
#[test]
fn a_bad_model_option_is_named_before_anything_loads() {
    for (flag, value) in [("--prior-dataset", "bogus"), ("--dataset", "nope")] {
        let (code, err) = sarp(&[
            "eval",
            "building",
            "--data-dir",
            "/nonexistent/data",
            flag,
            value,
        ]);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains(flag) && err.contains(value), "{err}");
        assert!(!err.contains("loading the world"), "{err}");
    }
}

#[test]
fn usage_errors_exit_2() {
    let (code, _) = sarp(&["no-such-command"]);
    assert_eq!(code, 2);
    let (code, err) = sarp(&["pomdp", "export", "--tpr", "0.9"]);
    assert_eq!(code, 2, "{err}");
}

fn repo_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Every deployment description resolves for each of its hosts, and the systemd units start
/// the launcher with arguments it accepts (checked with `--dry-run`, from the repo root).
#[test]
fn deployment_descriptions_and_systemd_units_are_valid() {
    let root = repo_root();
    let run = |args: &[String]| {
        let out = Command::new(env!("CARGO_BIN_EXE_sarp"))
            .current_dir(&root)
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "sarp {args:?}: {err}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    for d in [
        "deployments/demo.deploy.json5",
        "deployments/soak.deploy.json5",
        "deployments/chaos.deploy.json5",
    ] {
        let all = run(&["launch".into(), d.into(), "--dry-run".into()]);
        assert!(
            all.lines().any(|l| l.starts_with("router (first): ")),
            "{d}: {all}"
        );
    }
    let units = root.join("deployments/systemd");
    let mut checked = 0;
    for entry in std::fs::read_dir(&units).unwrap().flatten() {
        let text = std::fs::read_to_string(entry.path()).unwrap();
        let exec = text
            .lines()
            .find_map(|l| l.strip_prefix("ExecStart="))
            .unwrap_or_else(|| panic!("{}: no ExecStart", entry.path().display()));
        let args: Vec<String> = exec
            .split_whitespace()
            .skip(1)
            .map(|a| {
                a.replace("%i", "r1")
                    .replace("${SARP_ROUTER}", "tcp/10.0.0.2:7447")
            })
            .chain(["--dry-run".to_owned()])
            .collect();
        assert_eq!(args[0], "launch", "{exec}");
        let out = run(&args);
        assert!(
            !out.is_empty(),
            "{}: starts nothing",
            entry.path().display()
        );
        checked += 1;
    }
    assert_eq!(checked, 2);
    // A mistake in the arguments is named.
    let out = Command::new(env!("CARGO_BIN_EXE_sarp"))
        .current_dir(&root)
        .args([
            "launch",
            "deployments/demo.deploy.json5",
            "--host",
            "r9",
            "--dry-run",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--host r9"));
}

#[test]
fn replay_and_router_arguments_are_checked() {
    let root = repo_root();
    let (code, err) = sarp(&["replay", "/nonexistent/run.mcap", "--no-multicast-scouting"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/run.mcap"), "{err}");
    let selftest = root.join("recordings/selftest.mcap");
    let (code, err) = sarp(&[
        "replay",
        selftest.to_str().unwrap(),
        "--speed",
        "0",
        "--no-multicast-scouting",
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("--speed 0"), "{err}");
    let (code, err) = sarp(&["router", "--mode", "peer", "--no-multicast-scouting"]);
    assert_eq!(code, 1);
    assert!(err.contains("--mode peer"), "{err}");
    let (code, err) = sarp(&["router", "--config", "/nonexistent/router.json5"]);
    assert_eq!(code, 1);
    assert!(err.contains("/nonexistent/router.json5"), "{err}");
}

#[test]
fn buildings_are_made_shown_and_bad_files_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("house.json");
    let svg = dir.path().join("house.svg");
    let data = sarp_testkit::data_dir().display().to_string();
    let f = file.to_str().unwrap();
    let r = sarp_testkit::cli::run(
        env!("CARGO_BIN_EXE_sarp"),
        &[
            "building",
            "make",
            "--rooms",
            "4",
            "--seed",
            "2",
            "--out",
            f,
            "--data-dir",
            &data,
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let out = Command::new(env!("CARGO_BIN_EXE_sarp"))
        .args([
            "building",
            "show",
            f,
            "--svg",
            svg.to_str().unwrap(),
            "--data-dir",
            &data,
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    for t in ["kitchen", "living_room", "bedroom", "bathroom", "doors"] {
        assert!(stdout.contains(t), "{t} missing in:\n{stdout}");
    }
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    std::fs::write(
        &file,
        "{\"format\": 7, \"seed\": 1, \"rooms\": [], \"doors\": []}",
    )
    .unwrap();
    let (code, err) = sarp(&["building", "show", f, "--data-dir", &data]);
    assert_eq!(code, 1);
    assert!(
        err.contains("house.json") && err.contains("format 7"),
        "{err}"
    );
}

#[test]
fn the_building_and_team_experiments_write_their_tables() {
    let dir = tempfile::tempdir().unwrap();
    let data = sarp_testkit::data_dir().display().to_string();
    let out = dir.path().join("team");
    let r = sarp_testkit::cli::run(
        env!("CARGO_BIN_EXE_sarp"),
        &[
            "eval",
            "team",
            "--houses",
            "1",
            "--trials",
            "2",
            "--robots",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--data-dir",
            &data,
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // One robot is always run (every ratio is against it), then K = 2 with and without
    // coordination.
    let csv = std::fs::read_to_string(out.join("team.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(rows[0].starts_with("1,sequential,2,"), "{csv}");
    assert!(rows[1].starts_with("2,sequential,2,") && rows[2].starts_with("2,none,2,"));
    // Every row has a field for every column (empty where a value is undefined).
    let header = csv.lines().next().unwrap();
    assert!(
        header.contains("rounds_ratio_lo,rounds_ratio_hi"),
        "{header}"
    );
    let columns = header.split(',').count();
    for row in &rows {
        assert_eq!(row.split(',').count(), columns, "{header}\n{row}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("team.json")).unwrap()).unwrap();
    assert_eq!(json["rows"].as_array().map(Vec::len), Some(3));
    assert!(std::fs::read_to_string(out.join("team.svg"))
        .unwrap()
        .contains("<svg"));
    assert!(std::fs::read_to_string(out.join("team.txt"))
        .unwrap()
        .contains("coordination"));

    let r = Command::new(env!("CARGO_BIN_EXE_sarp"))
        .args([
            "eval",
            "building",
            "--houses",
            "1",
            "--trials",
            "2",
            "--methods",
            "room_type,predefined",
            "--json",
            "--data-dir",
            &data,
        ])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let json: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    let methods: Vec<&str> = json["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row["method"].as_str().unwrap())
        .collect();
    // The uniform POMDP is the reference every row is paired with.
    assert_eq!(methods, ["Uniform", "RoomType", "Predefined"]);

    let (code, err) = sarp(&["eval", "team", "--robots", "0", "--data-dir", &data]);
    assert_eq!(code, 1);
    assert!(err.contains("--robots"), "{err}");
    let (code, err) = sarp(&["eval", "building", "--methods", "nope"]);
    assert_eq!(code, 2);
    assert!(err.contains("nope"), "{err}");
}

/// `sarp search --building` on a made house runs the search over the bus and reports it; a
/// hand-edited house (a door moved) is refused with a message that says why; `--building`
/// and `--scene` conflict.
#[test]
fn search_runs_on_a_made_building_and_refuses_an_edited_one() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("house.json");
    let f = file.to_str().unwrap();
    let data = sarp_testkit::data_dir().display().to_string();
    let r = sarp_testkit::cli::run(
        env!("CARGO_BIN_EXE_sarp"),
        &[
            "building",
            "make",
            "--rooms",
            "4",
            "--seed",
            "7",
            "--out",
            f,
            "--data-dir",
            &data,
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let out = Command::new(env!("CARGO_BIN_EXE_sarp"))
        .args([
            "search",
            "--building",
            f,
            "--robots",
            "2",
            "--seed",
            "3",
            "--method",
            "sarp",
            "--no-multicast-scouting",
            "--fleet",
            &format!("cli-building-{}", std::process::id()),
            "--data-dir",
            &data,
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("in building:4:7: reported location"),
        "{stdout}"
    );
    assert!(stdout.contains("FOUND"), "{stdout}");

    // A hand edit: the first door one metre longer.
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    let d = json["doors"][0]["distance_m"].as_f64().unwrap();
    json["doors"][0]["distance_m"] = serde_json::json!(d + 1.0);
    std::fs::write(&file, serde_json::to_string_pretty(&json).unwrap()).unwrap();
    let (code, err) = sarp(&["search", "--building", f, "--data-dir", &data]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("house.json")
            && err.contains("hand-edited building cannot be sent on the bus"),
        "{err}"
    );

    let (code, err) = sarp(&["search", "--building", f, "--scene", "FloorPlan1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cannot be used with"), "{err}");
}

#[test]
fn bench_reports_every_figure_with_its_ceiling_and_refuses_unknown_benches() {
    let data = sarp_testkit::data_dir().display().to_string();
    // One bench on the bus (the recorder, with its loss check) and one library bench.
    let out = Command::new(env!("CARGO_BIN_EXE_sarp"))
        .current_dir(repo_root())
        .args([
            "bench",
            "--quick",
            "--json",
            "--only",
            "recorder",
            "--only",
            "inference",
            "--data-dir",
            &data,
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let figures = report["figures"].as_array().unwrap();
    let of = |bench: &str| -> Vec<&serde_json::Value> {
        figures.iter().filter(|f| f["bench"] == bench).collect()
    };
    let (recorder, inference) = (of("recorder"), of("inference"));
    assert_eq!((recorder.len(), inference.len()), (3, 3), "{report}");
    for f in figures {
        assert!(f["value"].as_f64().unwrap() > 0.0, "{f}");
        assert!(f["ceiling"].as_f64().unwrap() > 0.0, "{f}");
        assert!(f["ratio"].as_f64().unwrap() > 0.0, "{f}");
        assert!(f["samples"].as_u64().unwrap() > 0, "{f}");
    }
    // Nothing lost on the way to the file: the check is a target the run reports as met.
    let lossless = recorder
        .iter()
        .flat_map(|f| f["targets"].as_array().unwrap())
        .find(|t| t["text"] == "received = written = sent")
        .expect("the recorder's loss check");
    assert_eq!(lossless["met"], true, "{report}");
    for size in ["100 instances", "1000 instances", "10000 instances"] {
        assert!(
            inference
                .iter()
                .any(|f| f["case"].as_str().unwrap().contains(&format!(", {size}"))),
            "{size}: {report}"
        );
    }

    let (code, err) = sarp(&["bench", "--only", "nosuch"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("nosuch") && err.contains("relay") && err.contains("soak"),
        "{err}"
    );
    // The soak's 20 robots hold 1 to 5 tasks of 4: anything else is refused by name.
    for bad in ["0", "6"] {
        let (code, err) = sarp(&["bench", "--only", "soak", "--soak-tasks", bad]);
        assert_eq!(code, 2, "{err}");
        assert!(
            err.contains("--soak-tasks") && err.contains("1..=5"),
            "{err}"
        );
    }
}

/// `sarp certs make` issues into a directory, extends it with the CA it finds there, and
/// refuses what would lock someone out or make certificates no one accepts, naming why.
#[test]
fn certificates_are_made_extended_and_never_silently_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("certs");
    let o = out.to_str().unwrap();
    let r = sarp_testkit::cli::run(env!("CARGO_BIN_EXE_sarp"), &["certs", "make", "--out", o]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    for name in ["ca", "router", "operator", "policy", "r1", "r2"] {
        assert!(out.join(format!("{name}.pem")).exists(), "{name}.pem");
        assert!(out.join(format!("{name}.key")).exists(), "{name}.key");
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(out.join("r1.key"))
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "a private key is the owner's only");
    }
    let ca_before = std::fs::read(out.join("ca.pem")).unwrap();
    let r1_before = std::fs::read(out.join("r1.pem")).unwrap();

    // Again: every identity exists, nothing is replaced.
    let (code, err) = sarp(&["certs", "make", "--out", o]);
    assert_eq!(code, 1);
    assert!(err.contains("r1") && err.contains("--force"), "{err}");
    assert_eq!(std::fs::read(out.join("r1.pem")).unwrap(), r1_before);

    // A new robot: issued by the CA found there, which is kept.
    let r = sarp_testkit::cli::run(
        env!("CARGO_BIN_EXE_sarp"),
        &["certs", "make", "--out", o, "--client", "r3"],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(out.join("r3.pem").exists() && !out.join("router-2.pem").exists());
    assert_eq!(std::fs::read(out.join("ca.pem")).unwrap(), ca_before);

    for (args, says) in [
        (vec!["--client", "r 1"], "\"r 1\""),
        (vec!["--client", "r4", "--client", "r4"], "named twice"),
        (vec!["--client", "ca"], "\"ca\""),
        (
            vec!["--router", "r5", "--host", "not a host"],
            "\"not a host\"",
        ),
        (vec!["--client", "r6", "--days", "0"], "0 days"),
    ] {
        let mut all = vec!["certs", "make", "--out", o];
        all.extend(args.iter().copied());
        let (code, err) = sarp(&all);
        assert_eq!(code, 1, "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }

    // Half a CA is refused, not replaced by a new one.
    std::fs::remove_file(out.join("ca.key")).unwrap();
    let (code, err) = sarp(&["certs", "make", "--out", o, "--client", "r7"]);
    assert_eq!(code, 1);
    assert!(err.contains("only one of ca.pem and ca.key"), "{err}");
    assert!(!out.join("r7.pem").exists());
}

/// `sarp simnet`: seeds run and summed up as JSON; a fault list naming a kind there is not is
/// a usage error that names it and the kinds there are.
#[test]
fn simnet_runs_seeds_and_names_an_unknown_fault() {
    let data = sarp_testkit::data_dir().display().to_string();
    let r = sarp_testkit::cli::run(
        env!("CARGO_BIN_EXE_sarp"),
        &[
            "simnet",
            "--seeds",
            "3",
            "--faults",
            "all",
            "--json",
            "--data-dir",
            &data,
        ],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).expect("JSON");
    assert_eq!(v["seeds"], 3);
    assert_eq!(v["tasks_ended"], 3);
    assert_eq!(v["failures"].as_array().map(Vec::len), Some(0));

    let (code, err) = sarp(&["simnet", "--faults", "delay,bogus"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bogus") && err.contains("clock-jump"), "{err}");
}
