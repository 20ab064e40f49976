//! SVG figures (plotters): Table I as grouped bars, H-2 as lines against k.

use crate::building::{TeamResult, TeamRow};
use crate::error::EvalError;
use crate::h2::H2Result;
use crate::table1::{row_names, Table1Result};
use plotters::prelude::*;
use std::path::Path;

const COLOURS: [RGBColor; 6] = [
    RGBColor(230, 120, 30),
    RGBColor(200, 60, 60),
    RGBColor(60, 160, 80),
    RGBColor(40, 100, 200),
    RGBColor(120, 120, 120),
    RGBColor(150, 80, 180),
];

fn plot_err(path: &Path) -> impl Fn(String) -> EvalError + '_ {
    move |message| EvalError::Plot {
        path: path.to_path_buf(),
        message,
    }
}

/// Two panels: mean cost and success rate, one bar per method in each room type group.
pub fn table1_svg(t: &Table1Result, path: &Path) -> Result<(), EvalError> {
    let err = plot_err(path);
    let rows: Vec<String> = row_names()
        .into_iter()
        .filter(|r| t.cells.values().any(|c| c.contains_key(r)))
        .collect();
    let root = SVGBackend::new(path, (1100, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((1, 2));
    let max_cost = t
        .cells
        .values()
        .flat_map(|c| c.values().map(|s| s.cost_mean + s.cost_std))
        .fold(1.0, f64::max);
    let nm = t.methods.len().max(1) as f64;
    for (k, panel) in panels.iter().enumerate() {
        let (title, ymax) = if k == 0 {
            ("mean action cost (bar) and std (line)", max_cost * 1.1)
        } else {
            ("success rate (bar) and 95% Wilson interval (line)", 1.05)
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(-0.5f64..rows.len() as f64 - 0.5, 0.0f64..ymax)
            .map_err(|e| err(e.to_string()))?;
        let names = rows.clone();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(rows.len())
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    names.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (mi, m) in t.methods.iter().enumerate() {
            let colour = COLOURS[mi % COLOURS.len()];
            let w = 0.8 / nm;
            let mut bars = Vec::new();
            let mut whiskers = Vec::new();
            for (ri, row) in rows.iter().enumerate() {
                let Some(c) = t.cells.get(m).and_then(|c| c.get(row)) else {
                    continue;
                };
                let x0 = ri as f64 - 0.4 + mi as f64 * w;
                let v = if k == 0 { c.cost_mean } else { c.success_rate };
                bars.push(Rectangle::new(
                    [(x0, 0.0), (x0 + w * 0.9, v)],
                    colour.filled(),
                ));
                let xm = x0 + w * 0.45;
                if k == 0 {
                    whiskers.push(PathElement::new(
                        vec![(xm, (v - c.cost_std).max(0.0)), (xm, v + c.cost_std)],
                        BLACK,
                    ));
                } else if let Some(ci) = c.success_ci {
                    whiskers.push(PathElement::new(vec![(xm, ci.lo), (xm, ci.hi)], BLACK));
                }
            }
            chart
                .draw_series(bars)
                .map_err(|e| err(e.to_string()))?
                .label(m.title())
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 10, y + 5)], colour.filled())
                });
            chart
                .draw_series(whiskers)
                .map_err(|e| err(e.to_string()))?;
        }
        if k == 1 {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Three panels against k: cost, success rate, solve time.
pub fn h2_svg(h: &H2Result, path: &Path) -> Result<(), EvalError> {
    let err = plot_err(path);
    let root = SVGBackend::new(path, (1200, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((1, 3));
    let kmax = h.rows.iter().map(|r| r.k).max().unwrap_or(0) as f64;
    type Getter = fn(&crate::h2::H2Row) -> (f64, f64);
    let specs: [(&str, Getter); 3] = [
        ("mean action cost", |r| {
            (r.uniform.cost_mean, r.sarp.cost_mean)
        }),
        ("success rate", |r| {
            (r.uniform.success_rate, r.sarp.success_rate)
        }),
        ("solve time per policy (s)", |r| {
            (r.uniform_solve_s, r.sarp_solve_s)
        }),
    ];
    for (panel, (title, get)) in panels.iter().zip(specs) {
        let ymax = h
            .rows
            .iter()
            .map(|r| {
                let (a, b) = get(r);
                a.max(b)
            })
            .fold(1e-3, f64::max)
            * 1.15;
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.2f64..kmax + 0.2, 0.0f64..ymax)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("extra objects k")
            .x_labels(h.rows.len().max(2))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (which, colour, name) in [(0, COLOURS[3], "Uniform POMDP"), (1, COLOURS[0], "SARP")] {
            let pts: Vec<(f64, f64)> = h
                .rows
                .iter()
                .map(|r| {
                    let (a, b) = get(r);
                    (r.k as f64, if which == 0 { a } else { b })
                })
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], colour));
            chart
                .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| err(e.to_string()))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Two panels: rounds to the report and total cost against the number of robots, with and
/// without coordination (95% intervals as whiskers).
pub fn team_svg(t: &TeamResult, path: &Path) -> Result<(), EvalError> {
    let err = plot_err(path);
    let root = SVGBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((1, 2));
    let kmax = t.rows.iter().map(|r| r.robots).max().unwrap_or(1) as f64;
    type Getter = fn(&TeamRow) -> (f64, Option<crate::stats::Interval>);
    let specs: [(&str, Getter); 2] = [
        ("rounds to the report", |r| (r.rounds_mean, r.rounds_ci)),
        ("total cost of the team", |r| (r.cost_mean, r.cost_ci)),
    ];
    for (panel, (title, get)) in panels.iter().zip(specs) {
        let ymax = t
            .rows
            .iter()
            .map(|r| {
                let (m, ci) = get(r);
                ci.map_or(m, |c| c.hi.max(m))
            })
            .fold(1e-3, f64::max)
            * 1.15;
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.5f64..kmax + 0.5, 0.0f64..ymax)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("robots K")
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (which, colour, name) in [
            ("sequential", COLOURS[0], "coordinated (sequential)"),
            ("none", COLOURS[3], "no coordination"),
        ] {
            // K = 1 has one row (coordination does not apply); both lines start there.
            let rows: Vec<&TeamRow> = t
                .rows
                .iter()
                .filter(|r| r.coordination == which || r.robots == 1)
                .collect();
            let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.robots as f64, get(r).0)).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], colour));
            chart
                .draw_series(pts.into_iter().map(|p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| err(e.to_string()))?;
            chart
                .draw_series(rows.iter().filter_map(|r| {
                    get(r).1.map(|c| {
                        let x = r.robots as f64;
                        PathElement::new(vec![(x, c.lo), (x, c.hi)], colour)
                    })
                }))
                .map_err(|e| err(e.to_string()))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
