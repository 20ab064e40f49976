//! The crate graph keeps its promises (ARCHITECTURE.md), read from `cargo metadata`:
//!
//! * no crate under `services/` but the `sarp` command line depends on `sarp-eval`: the
//!   services run the agent, not the experiments;
//! * the algorithm crates (`sarp-agent`, `sarp-sim`, `sarp-pomdp`, `sarp-context`,
//!   `sarp-world`, `sarp-fusion`) depend, directly or through any other crate, on neither
//!   Zenoh, tokio nor `sarp-bus`: no I/O, no async;
//! * the other library crates keep their lines of ARCHITECTURE.md's crate invariants:
//!   `sarp-wire` and `sarp-ros2` have no workspace dependency and no I/O crate; `sarp-store`, `sarp-mcap`,
//!   `sarp-certs` and `sarp-eval` reach neither Zenoh, tokio nor `sarp-bus`; `sarp-testkit`
//!   has no workspace dependency;
//! * `sarp-bus` is the only crate that touches Zenoh: no service depends on `zenoh` itself but
//!   the `sarp` command line (its benchmarks time raw Zenoh as the reference).
//!
//! Normal and build dependencies count, for this platform; dev-dependencies (what a crate's own
//! tests use) do not.

use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Crates that decide or simulate, with no I/O and no async.
const PURE: [&str; 6] = [
    "sarp-agent",
    "sarp-sim",
    "sarp-pomdp",
    "sarp-context",
    "sarp-world",
    "sarp-fusion",
];

/// What the pure crates may not reach.
fn forbidden_in_pure(name: &str) -> bool {
    name == "zenoh" || name.starts_with("zenoh-") || name == "tokio" || name == "sarp-bus"
}

/// The resolved graph: package id -> (name, manifest path), and the normal and build edges.
struct Graph {
    packages: BTreeMap<String, (String, PathBuf)>,
    edges: BTreeMap<String, Vec<String>>,
    workspace: BTreeSet<String>,
}

impl Graph {
    fn load() -> Self {
        let root = sarp_tests::repo_root();
        let out = Command::new(env!("CARGO"))
            .current_dir(&root)
            .args(["metadata", "--format-version", "1", "--filter-platform"])
            .arg(env!("SARP_TESTS_TARGET"))
            .output()
            .expect("cargo metadata runs");
        assert!(
            out.status.success(),
            "cargo metadata failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let meta: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
        let str_of = |v: &Value| v.as_str().expect("a string").to_owned();
        let packages = meta["packages"]
            .as_array()
            .expect("packages")
            .iter()
            .map(|p| {
                (
                    str_of(&p["id"]),
                    (
                        str_of(&p["name"]),
                        PathBuf::from(str_of(&p["manifest_path"])),
                    ),
                )
            })
            .collect();
        let workspace = meta["workspace_members"]
            .as_array()
            .expect("workspace_members")
            .iter()
            .map(str_of)
            .collect();
        let mut edges = BTreeMap::new();
        for node in meta["resolve"]["nodes"]
            .as_array()
            .expect("a resolve graph")
        {
            let deps = node["deps"]
                .as_array()
                .expect("deps")
                .iter()
                .filter(|d| {
                    d["dep_kinds"]
                        .as_array()
                        .expect("dep_kinds")
                        .iter()
                        .any(|k| {
                            // null: a normal dependency.
                            k["kind"].is_null() || k["kind"].as_str() == Some("build")
                        })
                })
                .map(|d| str_of(&d["pkg"]))
                .collect();
            edges.insert(str_of(&node["id"]), deps);
        }
        Self {
            packages,
            edges,
            workspace,
        }
    }

    fn name(&self, id: &str) -> &str {
        &self.packages[id].0
    }

    /// The workspace member called `name`, if there is one.
    fn member(&self, name: &str) -> Option<&String> {
        self.workspace.iter().find(|id| self.name(id) == name)
    }

    /// Every package `from` reaches, with the chain of names that leads there.
    fn reachable(&self, from: &str) -> BTreeMap<String, Vec<String>> {
        let mut paths: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let mut queue = VecDeque::from([from.to_owned()]);
        paths.insert(from.to_owned(), vec![self.name(from).to_owned()]);
        while let Some(id) = queue.pop_front() {
            for dep in self.edges.get(&id).into_iter().flatten() {
                if !paths.contains_key(dep) {
                    let mut path = paths[&id].clone();
                    path.push(self.name(dep).to_owned());
                    paths.insert(dep.clone(), path);
                    queue.push_back(dep.clone());
                }
            }
        }
        paths.remove(from);
        paths
    }

    /// The chains from `from` to every package whose name `bad` accepts.
    fn offending(&self, from: &str, bad: impl Fn(&str) -> bool) -> Vec<String> {
        self.reachable(from)
            .into_iter()
            .filter(|(id, _)| bad(self.name(id)))
            .map(|(_, path)| path.join(" -> "))
            .collect()
    }
}

fn under(path: &Path, dir: &Path) -> bool {
    path.starts_with(dir)
}

#[test]
fn only_the_command_line_among_the_services_uses_the_evaluation() {
    let graph = Graph::load();
    // The check can see what it looks for: the command line runs the evaluation.
    let cli = graph.member("sarp").expect("sarp is a workspace member");
    assert!(
        !graph.offending(cli, |n| n == "sarp-eval").is_empty(),
        "the sarp command line no longer reaches sarp-eval"
    );
    let services = sarp_tests::repo_root().join("services");
    let mut checked = 0;
    let mut bad = Vec::new();
    for id in &graph.workspace {
        let (name, manifest) = &graph.packages[id];
        if !under(manifest, &services) || name == "sarp" {
            continue;
        }
        checked += 1;
        bad.extend(graph.offending(id, |n| n == "sarp-eval"));
    }
    assert!(
        checked >= 8,
        "found only {checked} service crates under {}",
        services.display()
    );
    assert!(
        bad.is_empty(),
        "services that depend on sarp-eval:\n  {}",
        bad.join("\n  ")
    );
}

#[test]
fn the_algorithm_crates_do_no_io_and_no_async() {
    let graph = Graph::load();
    // The check can see what it looks for: the bus crate reaches Zenoh and tokio.
    let bus = graph
        .member("sarp-bus")
        .expect("sarp-bus is a workspace member");
    let reached: BTreeSet<&str> = graph
        .reachable(bus)
        .keys()
        .map(|id| graph.name(id))
        .collect();
    assert!(
        reached.contains("zenoh") && reached.contains("tokio"),
        "sarp-bus reaches {reached:?}"
    );

    let missing: Vec<&str> = PURE
        .iter()
        .copied()
        .filter(|n| graph.member(n).is_none())
        .collect();
    let mut bad = Vec::new();
    for name in PURE {
        if let Some(id) = graph.member(name) {
            bad.extend(graph.offending(id, forbidden_in_pure));
        }
    }
    assert!(
        bad.is_empty(),
        "algorithm crates that reach Zenoh, tokio or sarp-bus:\n  {}",
        bad.join("\n  ")
    );
    assert!(
        missing.is_empty(),
        "not workspace members (ARCHITECTURE.md names them): {missing:?}"
    );
}

/// A library crate, what it may not reach (in words), and the test of a package's name.
type Promise = (&'static str, &'static str, fn(&str) -> bool);

/// Each library crate and what it may not reach (ARCHITECTURE.md, "Crate invariants").
fn library_promises() -> Vec<Promise> {
    fn workspace_crate(n: &str) -> bool {
        n.starts_with("sarp-") || n.starts_with("zenoh") || n == "tokio"
    }
    vec![
        (
            "sarp-wire",
            "a workspace crate, Zenoh or tokio",
            workspace_crate,
        ),
        (
            "sarp-ros2",
            "a workspace crate, Zenoh or tokio",
            workspace_crate,
        ),
        ("sarp-store", "Zenoh, tokio or sarp-bus", forbidden_in_pure),
        ("sarp-mcap", "Zenoh, tokio or sarp-bus", forbidden_in_pure),
        ("sarp-certs", "Zenoh, tokio or sarp-bus", forbidden_in_pure),
        ("sarp-eval", "Zenoh, tokio or sarp-bus", forbidden_in_pure),
        ("sarp-testkit", "a workspace crate", |n| {
            n.starts_with("sarp-")
        }),
    ]
}

#[test]
fn every_library_crate_keeps_its_promise() {
    let graph = Graph::load();
    // The check can see what it looks for: sarp-store reaches sarp-wire, a workspace crate.
    let store = graph
        .member("sarp-store")
        .expect("sarp-store is a workspace member");
    assert!(!graph.offending(store, |n| n == "sarp-wire").is_empty());
    let mut bad = Vec::new();
    for (name, what, forbidden) in library_promises() {
        let id = graph
            .member(name)
            .unwrap_or_else(|| panic!("{name} is not a workspace member"));
        for chain in graph.offending(id, forbidden) {
            bad.push(format!("{name} reaches {what}: {chain}"));
        }
    }
    assert!(bad.is_empty(), "broken promises:\n  {}", bad.join("\n  "));
}

#[test]
fn only_the_bus_crate_touches_zenoh() {
    let graph = Graph::load();
    let direct = |id: &String| {
        graph
            .edges
            .get(id)
            .into_iter()
            .flatten()
            .any(|d| graph.name(d) == "zenoh")
    };
    let bus = graph
        .member("sarp-bus")
        .expect("sarp-bus is a workspace member");
    assert!(direct(bus), "sarp-bus no longer depends on zenoh");
    let services = sarp_tests::repo_root().join("services");
    let mut checked = 0;
    let bad: Vec<&str> = graph
        .workspace
        .iter()
        .filter(|id| under(&graph.packages[*id].1, &services))
        .inspect(|_| checked += 1)
        .filter(|id| graph.name(id) != "sarp" && direct(id))
        .map(|id| graph.name(id))
        .collect();
    assert!(checked >= 8, "found only {checked} service crates");
    assert!(
        bad.is_empty(),
        "services that depend on zenoh itself instead of sarp-bus: {bad:?}"
    );
}
