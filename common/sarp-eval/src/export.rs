//! The target-search POMDP of one floor plan and target class, for `sarp pomdp export`: the
//! same model the evaluation's agents plan with (waypoints, distances, cost unit, measured and
//! quantised detector rates).

use crate::error::EvalError;
use crate::setup::{waypoint_graph, Setup};
use sarp_pomdp::target_search::TargetSearchModel;

/// Builds the model of `target` in `floor_plan` with the robot starting at waypoint `start`,
/// and a human-readable description of where every number came from (for the export's header
/// comment). Errors name an unknown floor plan or a target type the floor plan never has.
pub fn target_search_model_for(
    setup: &Setup,
    floor_plan: &str,
    target: &str,
    start: usize,
) -> Result<(TargetSearchModel, String), EvalError> {
    setup.world.floor_plan(floor_plan)?;
    let known: std::collections::BTreeSet<String> = setup
        .world
        .trials(floor_plan)
        .filter_map(|t| setup.world.scene_of(t).ok())
        .flat_map(|s| {
            s.targets()
                .map(|e| s.entities[e].label.clone())
                .collect::<Vec<_>>()
        })
        .collect();
    if !known.contains(target) {
        return Err(EvalError::UnknownTarget {
            floor_plan: floor_plan.to_string(),
            target: target.to_string(),
            examples: known.into_iter().take(8).collect(),
        });
    }
    let wps = setup.world.waypoints(floor_plan)?;
    if start >= wps.len() {
        return Err(EvalError::Start {
            floor_plan: floor_plan.to_string(),
            start,
            waypoints: wps.len(),
        });
    }
    let graph = waypoint_graph(wps, floor_plan)?;
    let (raw_tpr, raw_fpr) = setup.raw_rates(target);
    let q = setup.quantised_rates(target);
    let params = setup.params(wps, q, start);
    let model = TargetSearchModel::build(&graph, &params).map_err(|source| EvalError::Model {
        floor_plan: floor_plan.to_string(),
        source,
    })?;
    let mut d = format!(
        "SARP target search: {floor_plan}, target {target}, {} waypoints, robot starts at l{start}\n",
        wps.len()
    );
    d.push_str(&format!(
        "detector rates measured on training floor plans: TPR {raw_tpr:.4}, FPR {raw_fpr:.4}; \
         quantised: TPR {:.2}, FPR {:.2}\n",
        params.tpr, params.fpr
    ));
    d.push_str(&format!(
        "go_j cost {} x path metres / {:.3} m (unit distance), look again {}, report +{}/{}, \
         p_move {}, discount {}\n",
        params.move_cost,
        params.unit_distance,
        params.stay_cost,
        params.correct_report,
        params.wrong_report,
        params.p_move,
        params.discount
    ));
    for (i, p) in wps.positions.iter().enumerate() {
        d.push_str(&format!(
            "l{i}: x {:.2} z {:.2}, neighbours {:?}\n",
            p.x,
            p.z,
            wps.neighbours(i)
        ));
    }
    Ok((model, d))
}
