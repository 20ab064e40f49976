//! CORPP's hand-written commonsense rules (the paper's third baseline): "an object of type X is
//! at a receptacle of type Y with probability p", turned into an initial belief over waypoints.
//!
//! # How the rules are derived
//!
//! The rules are written down from AI2-THOR's documented *default compatible receptacles* of
//! each object type (`ai2thor_object_types.json.gz`, column `default_compatible_receptacles`),
//! the kind of table a developer would write rules from, and do not look at any trial:
//!
//! * For an object type X with compatible receptacle types `C(X)`, one rule per `Y in C(X)`:
//!   "X is at a Y with probability `p = RULE_MASS / |C(X)|`" (`RULE_MASS = 0.8`, the paper's
//!   example "a book is likely to be on a desk with 0.8 probability"). The remaining
//!   `1 - RULE_MASS` is the rule "X can be anywhere".
//! * Applied to a floor plan with the robot's map (the receptacles and their waypoints): a
//!   rule's mass is split evenly over the scene's instances of Y that a waypoint sees and goes to
//!   their waypoints; a rule whose Y the floor plan lacks gives its mass to "anywhere"; the
//!   "anywhere" mass is uniform over the waypoints. A type with no rules (or unknown to the
//!   table) gets the uniform belief, i.e. CORPP falls back to the uniform POMDP.
//!
//! After this initial belief CORPP behaves exactly as the uniform POMDP (Bayes updates only).

use crate::error::EvalError;
use sarp_world::{FloorPlan, WaypointMap};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The object-types file name inside the data directory.
pub use sarp_world::OBJECT_TYPES_FILE;

/// Probability mass of all "X at Y" rules of a type together.
pub const RULE_MASS: f64 = 0.8;

#[derive(Deserialize)]
struct RawFile {
    object_types: Vec<RawType>,
}

#[derive(Deserialize)]
struct RawType {
    #[serde(rename = "objectType")]
    object_type: String,
    #[serde(default)]
    default_compatible_receptacles: Vec<String>,
}

/// One rule: "an object of type `object` is at a receptacle of type `receptacle` with `p`".
#[derive(Debug, Clone, PartialEq)]
pub struct Rule {
    pub object: String,
    pub receptacle: String,
    pub p: f64,
}

/// The rule base of every object type.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CorppRules {
    rules: BTreeMap<String, Vec<Rule>>,
}

impl CorppRules {
    /// Reads the object-types file (gzip or plain JSON), as `sarp_world::ObjectTypes` reads it
    /// for its other columns.
    pub fn load(path: &Path) -> Result<Self, EvalError> {
        let text = sarp_world::data_dir::read_text_maybe_gz(path)?;
        Self::from_json(&text).map_err(|message| EvalError::ObjectTypes {
            path: path.to_path_buf(),
            message,
        })
    }

    /// Parses the object-types JSON; the error names line and column.
    pub fn from_json(text: &str) -> Result<Self, String> {
        let raw: RawFile = serde_json::from_str(text)
            .map_err(|e| format!("line {} column {}: {e}", e.line(), e.column()))?;
        let mut rules = BTreeMap::new();
        for t in raw.object_types {
            let mut recs = t.default_compatible_receptacles;
            recs.sort();
            recs.dedup();
            if recs.is_empty() {
                continue;
            }
            let p = RULE_MASS / recs.len() as f64;
            let list = recs
                .into_iter()
                .map(|r| Rule {
                    object: t.object_type.clone(),
                    receptacle: r,
                    p,
                })
                .collect();
            rules.insert(t.object_type, list);
        }
        Ok(Self { rules })
    }

    /// The rules of one object type (empty if it has none).
    pub fn rules_for(&self, object: &str) -> &[Rule] {
        self.rules.get(object).map_or(&[], Vec::as_slice)
    }

    /// CORPP's initial belief over the waypoints for a target type (see the module doc).
    pub fn prior(&self, object: &str, plan: &FloorPlan, waypoints: &WaypointMap) -> Vec<f64> {
        let receptacles: Vec<(&str, Option<usize>)> = plan
            .receptacles
            .iter()
            .map(|r| (r.object_type.as_str(), waypoints.assign(&r.position)))
            .collect();
        self.prior_at(object, &receptacles, waypoints.len())
    }

    /// The same prior over `n` locations from the receptacles' (type, location) pairs, so a
    /// building applies the rules to all its rooms' receptacles at once.
    pub fn prior_at(
        &self,
        object: &str,
        receptacles: &[(&str, Option<usize>)],
        n: usize,
    ) -> Vec<f64> {
        let mut b = vec![0.0; n];
        let mut anywhere = 1.0;
        for rule in self.rules_for(object) {
            let spots: Vec<usize> = receptacles
                .iter()
                .filter(|r| r.0 == rule.receptacle)
                .filter_map(|r| r.1.filter(|&w| w < n))
                .collect();
            if spots.is_empty() {
                continue;
            }
            anywhere -= rule.p;
            for w in &spots {
                b[*w] += rule.p / spots.len() as f64;
            }
        }
        let anywhere = anywhere.max(0.0);
        for v in &mut b {
            *v += anywhere / n as f64;
        }
        let total: f64 = b.iter().sum();
        if total > 0.0 {
            for v in &mut b {
                *v /= total;
            }
        } else {
            b = vec![1.0 / n as f64; n];
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_split_the_mass_over_compatible_receptacles() {
        let r = CorppRules::from_json(
            r#"{"object_types":[{"objectType":"Apple","default_compatible_receptacles":["Fridge","Bowl"]},
                                {"objectType":"Foil","default_compatible_receptacles":[]}]}"#,
        )
        .unwrap();
        let a = r.rules_for("Apple");
        assert_eq!(a.len(), 2);
        assert!((a[0].p - 0.4).abs() < 1e-12 && a[0].receptacle == "Bowl");
        assert!(r.rules_for("Foil").is_empty());
        assert!(r.rules_for("Unknown").is_empty());
    }

    #[test]
    fn a_bad_file_names_line_and_column() {
        let e = CorppRules::from_json("{\n \"object_types\": [1]}").unwrap_err();
        assert!(e.contains("line 2"), "{e}");
    }
}
