//! Table I of the paper: per room type, the held-out floor plans, N trials per floor plan with a
//! random target each, and per method the mean action cost (std) and success rate, plus an
//! overall row.
//!
//! Beside the paper's table: the 95% interval of every mean cost (Student's t) and success
//! rate (Wilson score), every method paired against the uniform POMDP on the same trials (cost
//! difference, cost ratio, success difference, each with its 95% interval), and the failures
//! broken down by cause ([`crate::stats`] says how each is computed).
//!
//! Trials run in parallel (rayon), but every trial's randomness derives from
//! (seed, floor plan, trial index) and policies are solved with a deterministic budget, so the
//! result does not depend on the number of threads or on scheduling.

use crate::error::EvalError;
use crate::setup::Setup;
use crate::stats::{failures, paired, summarise, Failures, Interval, Paired, Summary};
use crate::trial::{run_trial, Method, TrialOutcome, TrialSpec};
use rayon::prelude::*;
use sarp_sim::{sample_trial, TrialDraw};
use sarp_world::{eval_floor_plans, RoomType};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Table1Config {
    /// Held-out floor plans per room type (at most 5, the split's size).
    pub scenes_per_type: usize,
    pub trials_per_scene: usize,
    pub seed: u64,
    pub methods: Vec<Method>,
    /// Explicit floor plans instead of the held-out ones (`None`: the split's).
    pub floor_plans: Option<Vec<String>>,
    /// Worker threads of a pool for this run (`None`: rayon's current pool). The result does
    /// not depend on it.
    pub threads: Option<usize>,
}

impl Default for Table1Config {
    fn default() -> Self {
        Self {
            scenes_per_type: 5,
            trials_per_scene: 100,
            seed: 2022,
            methods: Method::ALL.to_vec(),
            floor_plans: None,
            threads: None,
        }
    }
}

/// One trial of every method.
#[derive(Debug, Clone, Serialize)]
pub struct TrialRecord {
    pub room_type: &'static str,
    pub index: u64,
    pub spec: TrialSpec,
    pub outcomes: Vec<TrialOutcome>,
}

/// The table and the trials behind it.
#[derive(Debug, Clone, Serialize)]
pub struct Table1Result {
    pub seed: u64,
    pub floor_plans: Vec<String>,
    pub trials_per_scene: usize,
    pub methods: Vec<Method>,
    /// `cells[method][room type or "overall"]`.
    pub cells: BTreeMap<Method, BTreeMap<String, Summary>>,
    pub trials: Vec<TrialRecord>,
    /// Offline solves done for this run and their total time (s).
    pub solves: usize,
    pub solve_seconds: f64,
}

/// The rows of the table, in the paper's order, then "overall".
pub fn row_names() -> Vec<String> {
    ROW_TYPES
        .iter()
        .map(|r| r.as_str().to_string())
        .chain(std::iter::once("overall".to_string()))
        .collect()
}

/// The room types of Table I's rows, in order (then "overall").
const ROW_TYPES: [RoomType; 4] = [
    RoomType::Kitchen,
    RoomType::LivingRoom,
    RoomType::Bathroom,
    RoomType::Bedroom,
];

/// Table I's cells from its trials: per method (`methods[k]` is every record's `outcomes[k]`)
/// and row of [`row_names`] with trials, the [`summarise`]d outcomes.
pub fn summarise_cells(
    methods: &[Method],
    trials: &[TrialRecord],
) -> BTreeMap<Method, BTreeMap<String, Summary>> {
    let mut cells = BTreeMap::new();
    for (k, &m) in methods.iter().enumerate() {
        let mut per_row = BTreeMap::new();
        for row in row_names() {
            let outs: Vec<&TrialOutcome> = trials
                .iter()
                .filter(|r| row == "overall" || r.room_type == row)
                .filter_map(|r| r.outcomes.get(k))
                .collect();
            if !outs.is_empty() {
                per_row.insert(row, summarise(&outs));
            }
        }
        cells.insert(m, per_row);
    }
    cells
}

/// Runs Table I. `progress(done, total)` is called after each trial (from worker threads).
pub fn run_table1(
    setup: &Setup,
    config: &Table1Config,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Table1Result, EvalError> {
    match config.threads {
        Some(0) => Err(EvalError::ZeroThreads),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|source| EvalError::ThreadPool { threads: n, source })?
            .install(|| run_in_pool(setup, config, progress)),
        None => run_in_pool(setup, config, progress),
    }
}

fn run_in_pool(
    setup: &Setup,
    config: &Table1Config,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Table1Result, EvalError> {
    if config.methods.is_empty() {
        return Err(EvalError::NoMethods);
    }
    let plans: Vec<String> = match &config.floor_plans {
        Some(p) => p.clone(),
        None => {
            let all = eval_floor_plans();
            let mut out = Vec::new();
            for rt in RoomType::ALL {
                let of_type: Vec<&String> = all
                    .iter()
                    .filter(|p| setup.world.floor_plan(p).is_ok_and(|f| f.room_type == rt))
                    .collect();
                out.extend(of_type.into_iter().take(config.scenes_per_type).cloned());
            }
            out
        }
    };
    for p in &plans {
        setup.world.floor_plan(p)?;
    }
    let before = setup.solve_stats();
    let jobs: Vec<(usize, u64)> = (0..plans.len())
        .flat_map(|s| (0..config.trials_per_scene as u64).map(move |i| (s, i)))
        .collect();
    let total = jobs.len();
    let done = AtomicUsize::new(0);
    let records: Vec<TrialRecord> = jobs
        .par_iter()
        .map(|&(s, i)| -> Result<TrialRecord, EvalError> {
            let plan = &plans[s];
            let spec = sample_trial(&setup.world, plan, TrialDraw::default(), config.seed, i)?;
            let outcomes = config
                .methods
                .iter()
                .map(|&m| run_trial(setup, &spec, m))
                .collect::<Result<Vec<_>, _>>()?;
            let room_type = setup.world.floor_plan(plan)?.room_type.as_str();
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            Ok(TrialRecord {
                room_type,
                index: i,
                spec,
                outcomes,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let cells = summarise_cells(&config.methods, &records);
    let after = setup.solve_stats();
    Ok(Table1Result {
        seed: config.seed,
        floor_plans: plans,
        trials_per_scene: config.trials_per_scene,
        methods: config.methods.clone(),
        cells,
        trials: records,
        solves: after.solves - before.solves,
        solve_seconds: after.seconds - before.seconds,
    })
}

/// One row of the paired comparison: a method against the uniform POMDP on one room type (or
/// "overall") over the same trials.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedRow {
    pub method: Method,
    pub room_type: String,
    pub paired: Paired,
}

/// The baseline of [`Table1Result::paired`].
pub const PAIRED_BASELINE: Method = Method::Uniform;

fn fmt_opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.4}")).unwrap_or_default()
}

fn csv_ci(ci: Option<Interval>) -> String {
    format!(
        "{},{}",
        fmt_opt(ci.map(|c| c.lo)),
        fmt_opt(ci.map(|c| c.hi))
    )
}

/// `[lo, hi]` with `prec` decimals (signed when `signed`), `-` when unknown.
fn text_ci(ci: Option<Interval>, prec: usize, signed: bool) -> String {
    match ci {
        Some(c) if signed => format!("[{:+.p$}, {:+.p$}]", c.lo, c.hi, p = prec),
        Some(c) => format!("[{:.p$}, {:.p$}]", c.lo, c.hi, p = prec),
        None => "-".to_string(),
    }
}

impl Table1Result {
    /// The table as the paper prints it: one row per room type, cost (std) and success per
    /// method; then the 95% intervals of every cell, the paired comparison against the uniform
    /// POMDP (when it ran) and the failure breakdown.
    pub fn to_text(&self) -> String {
        let mut s = self.grid_head(22, &format!(" | {:>13} {:>8}", "cost (std)", "success"));
        s.push_str(&self.grid_rows(|cell| match cell {
            Some(c) => format!(
                " | {:>13} {:>8.2}",
                format!("{:.1} ({:.1})", c.cost_mean, c.cost_std),
                c.success_rate
            ),
            None => format!(" | {:>13} {:>8}", "-", "-"),
        }));
        s.push_str(&self.ci_text());
        s.push_str(&self.oracle_text());
        s.push_str(&self.paired_text());
        s.push_str(&self.failures_text());
        s
    }

    fn ci_text(&self) -> String {
        let mut s = String::from(
            "\n95% confidence intervals (mean cost: Student's t; success rate: Wilson score)\n",
        );
        let sub = format!(" | {:>16} {:>14}", "cost 95% CI", "success 95% CI");
        s.push_str(&self.grid_head(31, &sub));
        s.push_str(&self.grid_rows(|cell| match cell {
            Some(c) => format!(
                " | {:>16} {:>14}",
                text_ci(c.cost_ci, 1, false),
                text_ci(c.success_ci, 2, false)
            ),
            None => format!(" | {:>16} {:>14}", "-", "-"),
        }));
        s
    }

    /// Every cell against the oracle: the method's cost over the oracle's (with the ratio's 95%
    /// interval) and SPL.
    fn oracle_text(&self) -> String {
        let mut s = String::from(
            "\nAgainst the oracle (the shortest path to the target, one look, the report): cost over the oracle's [95% CI], SPL\n",
        );
        let sub = format!(" | {:>22} {:>5}", "cost/oracle 95% CI", "SPL");
        s.push_str(&self.grid_head(28, &sub));
        s.push_str(
            &self.grid_rows(|cell| match cell.and_then(|c| c.vs_oracle) {
                Some(o) => format!(
                    " | {:>22} {:>5.3}",
                    format!(
                        "x{:.2} {}",
                        o.cost_ratio,
                        text_ci(o.cost_ratio_ci, 2, false)
                    ),
                    o.spl_mean
                ),
                None => format!(" | {:>22} {:>5}", "-", "-"),
            }),
        );
        s
    }

    /// `table1_oracle.csv`, the rows of [`Self::to_csv`] in the same order against the oracle:
    /// `method,room_type,trials,oracle_cost_mean,cost_over_oracle,cost_over_oracle_ci_lo,
    /// cost_over_oracle_ci_hi,spl_mean,spl_ci_lo,spl_ci_hi` (an unknown value is empty).
    pub fn to_oracle_csv(&self) -> String {
        let mut s = String::from(
            "method,room_type,trials,oracle_cost_mean,cost_over_oracle,cost_over_oracle_ci_lo,cost_over_oracle_ci_hi,spl_mean,spl_ci_lo,spl_ci_hi\n",
        );
        for (m, row, c) in self.cells_in_order() {
            let Some(o) = c.vs_oracle else { continue };
            s.push_str(&format!(
                "{},{},{},{:.4},{:.4},{},{:.4},{}\n",
                m.as_str(),
                row,
                o.trials,
                o.oracle_cost_mean,
                o.cost_ratio,
                csv_ci(o.cost_ratio_ci),
                o.spl_mean,
                csv_ci(o.spl_ci)
            ));
        }
        s
    }

    /// The text grid's two header lines: each method's title centred in `width`, then the
    /// column heads `sub` (one " | ..." cell) under every method.
    fn grid_head(&self, width: usize, sub: &str) -> String {
        let mut s = format!("{:<12}", "");
        for m in &self.methods {
            s.push_str(&format!(" | {:^width$}", m.title()));
        }
        s.push('\n');
        s.push_str(&format!("{:<12}", "room type"));
        for _ in &self.methods {
            s.push_str(sub);
        }
        s.push('\n');
        s
    }

    /// The text grid's rows: per row of [`row_names`] with a trial for any method, its name
    /// and each method's `cell` (given `None` where the method has no trial in the row).
    fn grid_rows(&self, cell: impl Fn(Option<&Summary>) -> String) -> String {
        let mut s = String::new();
        for row in row_names() {
            let cells: Vec<Option<&Summary>> = self
                .methods
                .iter()
                .map(|m| self.cells.get(m).and_then(|c| c.get(&row)))
                .collect();
            if cells.iter().any(Option::is_some) {
                s.push_str(&format!("{row:<12}"));
                for c in cells {
                    s.push_str(&cell(c));
                }
                s.push('\n');
            }
        }
        s
    }

    fn paired_text(&self) -> String {
        let rows = self.paired();
        if rows.is_empty() {
            return String::new();
        }
        let mut s = String::from(
            "\npaired against the uniform POMDP (same trials; 95% CIs: cost diff Student's t, \
             cost ratio delta method, success diff normal approximation)\n",
        );
        s.push_str(&format!(
            "{:<12} {:<12} {:>6} {:>24} {:>22} {:>26}\n",
            "method",
            "room type",
            "trials",
            "cost diff [95% CI]",
            "cost ratio [95% CI]",
            "success diff [95% CI]"
        ));
        for r in &rows {
            let p = &r.paired;
            let ratio = match p.cost_ratio {
                Some(x) => format!("x{x:.2} {}", text_ci(p.cost_ratio_ci, 2, false)),
                None => "-".to_string(),
            };
            s.push_str(&format!(
                "{:<12} {:<12} {:>6} {:>24} {:>22} {:>26}\n",
                r.method.title(),
                r.room_type,
                p.trials,
                format!(
                    "{:+.2} {}",
                    p.cost_diff_mean,
                    text_ci(p.cost_diff_ci, 2, true)
                ),
                ratio,
                format!(
                    "{:+.3} {}",
                    p.success_diff,
                    text_ci(p.success_diff_ci, 3, true)
                ),
            ));
        }
        s
    }

    fn failures_text(&self) -> String {
        let mut s = String::from(
            "\nfailures, overall (never detected: reported without the target, which no go step \
             detected; wrong after detection: reported without the target after a detection; \
             step limit: no report)\n",
        );
        s.push_str(&format!(
            "{:<12} {:>6} {:>8} {:>14} {:>21} {:>10}\n",
            "method", "trials", "failures", "never detected", "wrong after detection", "step limit"
        ));
        for (m, f) in self.failures() {
            s.push_str(&format!(
                "{:<12} {:>6} {:>8} {:>14} {:>21} {:>10}\n",
                m.title(),
                f.trials,
                f.failures,
                f.never_detected,
                f.wrong_after_detection,
                f.step_limit
            ));
        }
        s
    }

    /// The outcomes of method `k` (index into `methods`) on the trials of `row` (a room type
    /// or "overall").
    /// Every cell that has trials, by method, then row in [`row_names`] order: the rows of the
    /// CSV files.
    fn cells_in_order(&self) -> impl Iterator<Item = (Method, String, &Summary)> {
        self.cells.iter().flat_map(|(&m, rows)| {
            row_names()
                .into_iter()
                .filter_map(move |row| rows.get(&row).map(|c| (m, row, c)))
        })
    }

    fn outcomes_of<'a>(&'a self, k: usize, row: &'a str) -> impl Iterator<Item = &'a TrialOutcome> {
        self.trials
            .iter()
            .filter(move |r| row == "overall" || r.room_type == row)
            .filter_map(move |r| r.outcomes.get(k))
    }

    /// Every method other than the uniform POMDP against it, per row of [`row_names`] that has
    /// trials, in `methods` order: the paired cost difference, the ratio of mean costs and the
    /// difference of success rates with their 95% intervals ([`crate::stats::paired`]). Empty
    /// when the uniform POMDP did not run.
    pub fn paired(&self) -> Vec<PairedRow> {
        let Some(base) = self.methods.iter().position(|&m| m == PAIRED_BASELINE) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (k, &m) in self.methods.iter().enumerate() {
            if k == base {
                continue;
            }
            for row in row_names() {
                let pairs: Vec<(&TrialOutcome, &TrialOutcome)> = self
                    .trials
                    .iter()
                    .filter(|r| row == "overall" || r.room_type == row)
                    .filter_map(|r| Some((r.outcomes.get(k)?, r.outcomes.get(base)?)))
                    .collect();
                if !pairs.is_empty() {
                    out.push(PairedRow {
                        method: m,
                        room_type: row,
                        paired: paired(&pairs),
                    });
                }
            }
        }
        out
    }

    /// Every method's failures over all trials, by cause ([`crate::stats::failures`]), in
    /// `methods` order.
    pub fn failures(&self) -> Vec<(Method, Failures)> {
        self.methods
            .iter()
            .enumerate()
            .map(|(k, &m)| {
                let outs: Vec<&TrialOutcome> = self.outcomes_of(k, "overall").collect();
                (m, failures(&outs))
            })
            .collect()
    }

    /// `method,room_type,trials,cost_mean,cost_std,success_rate,distance_m_mean,step_limit_hits`.
    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "method,room_type,trials,cost_mean,cost_std,success_rate,distance_m_mean,step_limit_hits\n",
        );
        for (m, row, c) in self.cells_in_order() {
            s.push_str(&format!(
                "{},{},{},{:.4},{:.4},{:.4},{:.4},{}\n",
                m.as_str(),
                row,
                c.trials,
                c.cost_mean,
                c.cost_std,
                c.success_rate,
                c.distance_m_mean,
                c.step_limit_hits
            ));
        }
        s
    }

    /// `table1_ci.csv`, the rows of [`Self::to_csv`] in the same order with the 95% intervals:
    /// `method,room_type,trials,cost_mean,cost_ci_lo,cost_ci_hi,success_rate,success_ci_lo,
    /// success_ci_hi` (cost: Student's t; success: Wilson score; an unknown bound is empty).
    pub fn to_ci_csv(&self) -> String {
        let mut s = String::from(
            "method,room_type,trials,cost_mean,cost_ci_lo,cost_ci_hi,success_rate,success_ci_lo,success_ci_hi\n",
        );
        for (m, row, c) in self.cells_in_order() {
            s.push_str(&format!(
                "{},{},{},{:.4},{},{:.4},{}\n",
                m.as_str(),
                row,
                c.trials,
                c.cost_mean,
                csv_ci(c.cost_ci),
                c.success_rate,
                csv_ci(c.success_ci)
            ));
        }
        s
    }

    /// `table1_paired.csv`, the rows of [`Self::paired`]:
    /// `method,baseline,room_type,trials,cost_diff_mean,cost_diff_ci_lo,cost_diff_ci_hi,
    /// cost_ratio,cost_ratio_ci_lo,cost_ratio_ci_hi,success_diff,success_diff_ci_lo,
    /// success_diff_ci_hi` (an unknown value is empty; only the header without the uniform
    /// POMDP).
    pub fn to_paired_csv(&self) -> String {
        let mut s = String::from(
            "method,baseline,room_type,trials,cost_diff_mean,cost_diff_ci_lo,cost_diff_ci_hi,\
             cost_ratio,cost_ratio_ci_lo,cost_ratio_ci_hi,success_diff,success_diff_ci_lo,\
             success_diff_ci_hi\n",
        );
        for r in self.paired() {
            let p = &r.paired;
            s.push_str(&format!(
                "{},{},{},{},{:.4},{},{},{},{:.4},{}\n",
                r.method.as_str(),
                PAIRED_BASELINE.as_str(),
                r.room_type,
                p.trials,
                p.cost_diff_mean,
                csv_ci(p.cost_diff_ci),
                fmt_opt(p.cost_ratio),
                csv_ci(p.cost_ratio_ci),
                p.success_diff,
                csv_ci(p.success_diff_ci)
            ));
        }
        s
    }

    /// `table1_failures.csv`, the rows of [`Self::failures`]:
    /// `method,trials,failures,never_detected,wrong_after_detection,step_limit`.
    pub fn to_failures_csv(&self) -> String {
        let mut s = String::from(
            "method,trials,failures,never_detected,wrong_after_detection,step_limit\n",
        );
        for (m, f) in self.failures() {
            s.push_str(&format!(
                "{},{},{},{},{},{}\n",
                m.as_str(),
                f.trials,
                f.failures,
                f.never_detected,
                f.wrong_after_detection,
                f.step_limit
            ));
        }
        s
    }

    /// `{"methods": {method: {room_type: {cost_mean, cost_std, success_rate, trials, cost_ci,
    /// success_ci, ...}}}, "paired_vs_uniform": {method: {room_type: {trials, cost_diff_mean,
    /// cost_diff_ci, cost_ratio, cost_ratio_ci, success_diff, success_diff_ci}}}, "failures":
    /// {method: {trials, failures, never_detected, wrong_after_detection, step_limit}}, "seed",
    /// "floor_plans", "trials_per_scene", "solves", "solve_seconds"}`. An interval is
    /// `{"lo", "hi"}`, an unknown one `null`; `paired_vs_uniform` is empty without the uniform
    /// POMDP.
    pub fn to_json(&self) -> serde_json::Value {
        let methods: serde_json::Map<String, serde_json::Value> = self
            .cells
            .iter()
            .map(|(m, rows)| {
                let rows: serde_json::Map<String, serde_json::Value> = rows
                    .iter()
                    .map(|(r, c)| (r.clone(), serde_json::to_value(c).unwrap_or_default()))
                    .collect();
                (m.as_str().to_string(), serde_json::Value::Object(rows))
            })
            .collect();
        let mut paired_json = serde_json::Map::new();
        for r in self.paired() {
            let entry = paired_json
                .entry(r.method.as_str().to_string())
                .or_insert_with(|| serde_json::Value::Object(serde_json::Map::new()));
            if let serde_json::Value::Object(rows) = entry {
                rows.insert(
                    r.room_type,
                    serde_json::to_value(r.paired).unwrap_or_default(),
                );
            }
        }
        let failures_json: serde_json::Map<String, serde_json::Value> = self
            .failures()
            .into_iter()
            .map(|(m, f)| {
                (
                    m.as_str().to_string(),
                    serde_json::to_value(f).unwrap_or_default(),
                )
            })
            .collect();
        serde_json::json!({
            "methods": methods,
            "paired_vs_uniform": paired_json,
            "failures": failures_json,
            "seed": self.seed,
            "floor_plans": self.floor_plans,
            "trials_per_scene": self.trials_per_scene,
            "solves": self.solves,
            "solve_seconds": self.solve_seconds,
        })
    }

    /// Writes `table1.txt`, `table1.csv`, `table1_ci.csv`, `table1_oracle.csv`, `table1_paired.csv`,
    /// `table1_failures.csv`, `table1.json`, `table1_trials.jsonl` and `table1.svg` into `dir`.
    pub fn write_all(&self, dir: &std::path::Path) -> Result<(), EvalError> {
        let out = crate::results_dir::ResultsDir::create(dir)?;
        let write = |name: &str, text: String| out.write(name, text);
        write("table1.txt", self.to_text())?;
        write("table1.csv", self.to_csv())?;
        write("table1_ci.csv", self.to_ci_csv())?;
        write("table1_oracle.csv", self.to_oracle_csv())?;
        write("table1_paired.csv", self.to_paired_csv())?;
        write("table1_failures.csv", self.to_failures_csv())?;
        write(
            "table1.json",
            serde_json::to_string_pretty(&self.to_json()).unwrap_or_default(),
        )?;
        let mut lines = String::new();
        for t in &self.trials {
            lines.push_str(&serde_json::to_string(t).unwrap_or_default());
            lines.push('\n');
        }
        write("table1_trials.jsonl", lines)?;
        crate::plot::table1_svg(self, &out.path("table1.svg"))
    }
}
