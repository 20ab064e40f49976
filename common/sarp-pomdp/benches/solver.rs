//! Solver and parser figures next to SARSOP's (README table of the data dir), and for each
//! benchmark model the time at which our lower bound came within 0.5% of SARSOP's final one
//! and reached it (SARSOP's time is in the same line).
//!
//! `cargo bench -p sarp-pomdp --bench solver` runs checkpoints at 1, 10 and 60 s per model;
//! `SARP_BENCH_SCALE=0.1` (or a first argument `--scale 0.1`) shortens every budget by that
//! factor. `--all` (or `SARP_BENCH_ALL=1`) adds every other shipped model with SARSOP's figures.
//! `--target-search-only` skips the benchmark models; `--only NAME` runs only the models whose
//! file name contains NAME (with `--all` for the maze models).
//! `SARP_DATA_DIR` points at the data dir (default `<repo>/../shared/data`).

use sarp_pomdp::cassandra;
use sarp_pomdp::solver::{Budget, SolveOptions, Solver};
use sarp_pomdp::target_search::{TargetSearchModel, TargetSearchParams, WaypointGraph};
use sarp_pomdp::Pomdp;
use std::path::PathBuf;
use std::time::{Duration, Instant};

fn data_dir() -> PathBuf {
    sarp_testkit::data_dir()
}

fn scale() -> f64 {
    let args: Vec<String> = std::env::args().collect();
    if let Some(p) = args.iter().position(|a| a == "--scale") {
        if let Some(v) = args.get(p + 1).and_then(|v| v.parse().ok()) {
            return v;
        }
    }
    std::env::var("SARP_BENCH_SCALE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.0)
}

/// A synthetic scene: waypoints on a `rows x cols` grid 1.5 m apart, 4-neighbour adjacency,
/// shortest-path distances.
fn grid_scene(rows: usize, cols: usize) -> WaypointGraph {
    let n = rows * cols;
    let pos = |i: usize| ((i / cols) as f64 * 1.5, (i % cols) as f64 * 1.5);
    let mut neighbours = vec![Vec::new(); n];
    for i in 0..n {
        let (r, c) = (i / cols, i % cols);
        if r + 1 < rows {
            neighbours[i].push(i + cols);
            neighbours[i + cols].push(i);
        }
        if c + 1 < cols {
            neighbours[i].push(i + 1);
            neighbours[i + 1].push(i);
        }
    }
    let distance = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| {
                    let (a, b) = (pos(i), pos(j));
                    (a.0 - b.0).abs() + (a.1 - b.1).abs()
                })
                .collect()
        })
        .collect();
    WaypointGraph::new(
        (0..n).map(|i| format!("l{i}")).collect(),
        neighbours,
        distance,
    )
    .expect("valid grid")
}

fn run(name: &str, model: &Pomdp, checkpoints: &[f64], sarsop: Option<(f64, f64, f64, usize)>) {
    let t0 = Instant::now();
    run_with(
        name,
        model,
        checkpoints,
        sarsop,
        t0,
        Solver::new(model, SolveOptions::default()),
    )
}

fn run_with(
    name: &str,
    model: &Pomdp,
    checkpoints: &[f64],
    sarsop: Option<(f64, f64, f64, usize)>,
    t0: Instant,
    solver: Result<Solver<'_>, sarp_pomdp::solver::SolveError>,
) {
    let mut solver = match solver {
        Ok(s) => s,
        Err(e) => {
            println!("{name}: {e}");
            return;
        }
    };
    let init = t0.elapsed().as_secs_f64();
    let r = solver.report();
    println!(
        "{name}: |S|={} |A|={} |O|={}  init {init:.2} s  LB {:.4}  UB {:.4}",
        model.num_states(),
        model.num_actions(),
        model.num_observations(),
        r.lower_bound,
        r.upper_bound
    );
    // Time at which the lower bound first came within 0.5% of SARSOP's, and first reached it:
    // the solver runs in short slices (2% of the time so far, at least 20 ms) between looks.
    let target = sarsop.map(|(_, lb, _, _)| lb);
    let mut near: Option<f64> = None;
    let mut reached: Option<f64> = None;
    let mut look = |r: &sarp_pomdp::SolveReport, t: f64| {
        if let Some(lb) = target {
            if near.is_none() && r.lower_bound >= lb - 5e-3 * lb.abs() {
                near = Some(t);
            }
            if reached.is_none() && r.lower_bound >= lb {
                reached = Some(t);
            }
        }
    };
    look(&r, init);
    for &c in checkpoints {
        let mut r = solver.report();
        loop {
            let elapsed = t0.elapsed().as_secs_f64();
            if c <= elapsed || r.converged {
                break;
            }
            let slice = (elapsed * 0.02).max(0.02).min(c - elapsed);
            r = solver.run(Budget {
                time: Some(Duration::from_secs_f64(slice)),
                backups: None,
            });
            look(&r, t0.elapsed().as_secs_f64());
        }
        let wall = t0.elapsed().as_secs_f64();
        println!(
            "  after {c:>6.1} s (wall {wall:6.1}): LB {:>10.4}  UB {:>10.4}  gap {:>8.4}  alphas {:>5}  backups {:>6}  ub points {:>6}{}",
            r.lower_bound,
            r.upper_bound,
            r.upper_bound - r.lower_bound,
            r.alpha_vectors,
            r.backups,
            r.upper_bound_points,
            if r.converged { "  converged" } else { "" }
        );
        if r.converged {
            break;
        }
    }
    let fmt_t = |t: Option<f64>| t.map_or("not reached".to_string(), |t| format!("{t:.2} s"));
    if target.is_some() {
        println!(
            "  time to SARSOP's LB: within 0.5% {}, reached {}",
            fmt_t(near),
            fmt_t(reached)
        );
    }
    let r = solver.report();
    if let Some((secs, lb, ub, alphas)) = sarsop {
        println!(
            "  SARSOP ({secs} s): LB {lb:.4}  UB {ub:.4}  alphas {alphas}  -> our LB / SARSOP LB = {:.4} (our LB - SARSOP LB = {:+.4}), our UB - SARSOP UB = {:+.4}",
            r.lower_bound / lb,
            r.lower_bound - lb,
            r.upper_bound - ub
        );
    }
}

fn main() {
    let k = scale();
    let checkpoints: Vec<f64> = [1.0, 10.0, 60.0].iter().map(|c| c * k).collect();
    println!(
        "budget scale {k} (checkpoints {checkpoints:?} s); machine shared, wall-clock figures\n"
    );
    let dir = data_dir().join("pomdp");

    // Parse time of the biggest model against SARSOP's 11.1 s.
    let path = dir.join("RockSample_7_8.pomdp.gz");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        let m = cassandra::parse_bytes(&bytes).unwrap_or_else(|e| panic!("RockSample_7_8: {e}"));
        best = best.min(t.elapsed().as_secs_f64());
        std::hint::black_box(m);
    }
    println!("parse RockSample_7_8 (gunzip + parse, best of 3): {best:.3} s vs SARSOP 11.1 s -> ratio {:.3}\n", best / 11.1);

    // SARSOP's figures from the README table: (CPU s, LB, UB, alpha vectors).
    let all = std::env::args().any(|a| a == "--all") || std::env::var("SARP_BENCH_ALL").is_ok();
    let mut models = vec![
        ("RockSample_5_5.pomdp", (60.0, 19.2369, 20.5702, 1679)),
        ("RockSample_7_8.pomdp.gz", (120.0, 20.3879, 25.3244, 1969)),
    ];
    if all {
        models.extend([
            ("Tiger.pomdp", (0.0, 19.3711, 19.3721, 5)),
            ("tiger-grid.pomdp", (60.0, 2.25115, 2.53283, 527)),
            ("Hallway.pomdp", (60.0, 0.991656, 1.20726, 259)),
            ("Hallway2.pomdp", (60.0, 0.351237, 0.907369, 141)),
            ("TagAvoid.pomdp", (60.0, -6.23906, -1.78008, 3078)),
            ("RockSample_4_4.pomdp", (0.31, 17.9245, 17.9245, 207)),
            ("RockSample_5_7.pomdp", (120.0, 24.4754, 27.0900, 2502)),
        ]);
    }
    let ts_only = std::env::args().any(|a| a == "--target-search-only");
    if ts_only {
        models.clear();
    }
    // `--only NAME` keeps the models whose file name contains NAME (and skips target search).
    let args: Vec<String> = std::env::args().collect();
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|p| args.get(p + 1).cloned());
    if let Some(o) = &only {
        models.retain(|(f, _)| f.contains(o.as_str()));
    }
    for (file, sarsop) in models {
        let m = cassandra::load(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        run(file, &m, &checkpoints, Some(sarsop));
        println!();
    }
    // Target search on synthetic grids (1.5 m spacing, TPR 0.85, FPR 0.05, model defaults):
    // the paper's model (3 observations) and the variant that observes the robot's waypoint,
    // both with the sweep-controller lower-bound seeds.
    let grids: &[(usize, usize)] = if only.is_some() {
        &[]
    } else {
        &[(2, 3), (2, 5), (4, 4)]
    };
    for &(rows, cols) in grids {
        let g = grid_scene(rows, cols);
        for observe in [false, true] {
            let mut p = TargetSearchParams::new(0.85, 0.05);
            p.observe_robot = observe;
            let m = TargetSearchModel::build(&g, &p).expect("valid model");
            let t0 = Instant::now();
            let name = format!(
                "target search, {} waypoints ({rows}x{cols} grid){}",
                rows * cols,
                if observe { ", robot observed" } else { "" }
            );
            run_with(
                &name,
                m.pomdp(),
                &checkpoints,
                None,
                t0,
                m.solver(SolveOptions::default()),
            );
            println!();
        }
    }
}
