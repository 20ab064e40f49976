//! The crate graph keeps its promises (ARCHITECTURE.md, issue 11), read from `cargo metadata`:
//!
//! * no crate under `services/` but the `sarp` command line depends on `sarp-eval`: the
//!   services run the agent, not the experiments;
//! * the algorithm crates (`sarp-agent`, `sarp-sim`, `sarp-pomdp`, `sarp-context`,
//!   `sarp-world`, `sarp-fusion`) depend, directly or through any other crate, on neither
//!   Zenoh, tokio nor `sarp-bus`: no I/O, no async.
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
        "not workspace members (issue 11 asks for them): {missing:?}"
    );
}
