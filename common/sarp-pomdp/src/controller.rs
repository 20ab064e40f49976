//! Finite-state controllers and their exact evaluation, used to seed the solver's lower bound.
//!
//! A controller node fixes an action and, per observation, the next node. Running it from node
//! `n` in state `s` is a policy, so its value `V_n(s)` is achievable from any belief `b` by
//! starting at `n`: every `V_n` is a valid lower-bound alpha vector. For search problems this
//! is a far better start than blind policies (which either report at once or never stop).

use crate::model::Pomdp;

/// A deterministic finite-state controller.
#[derive(Debug, Clone, PartialEq)]
pub struct FiniteStateController {
    /// Action of each node.
    pub actions: Vec<usize>,
    /// `next[n][o]`: the node after observing `o` in node `n`.
    pub next: Vec<Vec<usize>>,
}

/// Errors of controller evaluation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerError {
    #[error("controller node {node}: {message}")]
    Node { node: usize, message: String },
    #[error("the controller has no nodes")]
    Empty,
    #[error("controller evaluation needs a discount below 1")]
    Discount,
}

impl FiniteStateController {
    /// Checks the controller against a model.
    pub fn validate(&self, model: &Pomdp) -> Result<(), ControllerError> {
        if self.actions.is_empty() {
            return Err(ControllerError::Empty);
        }
        let n = self.actions.len();
        if self.next.len() != n {
            return Err(ControllerError::Node {
                node: n,
                message: "actions and transitions differ in length".into(),
            });
        }
        for (i, (&a, nx)) in self.actions.iter().zip(&self.next).enumerate() {
            if a >= model.num_actions() {
                return Err(ControllerError::Node {
                    node: i,
                    message: format!("action {a} out of range"),
                });
            }
            if nx.len() != model.num_observations() || nx.iter().any(|&j| j >= n) {
                return Err(ControllerError::Node {
                    node: i,
                    message: "bad successor list".into(),
                });
            }
        }
        Ok(())
    }

    /// `V_n(s)` for every node, by iterating the controller's Bellman equation from the
    /// constant `min R / (1 - gamma)`: each iterate is the value of running the controller for a
    /// while and then collecting the worst reward forever, so it is a valid lower bound even if
    /// the iteration is cut short.
    pub fn evaluate(&self, model: &Pomdp) -> Result<Vec<Vec<f64>>, ControllerError> {
        self.validate(model)?;
        let g = model.discount();
        if g >= 1.0 {
            return Err(ControllerError::Discount);
        }
        let ns = model.num_states();
        let rmin = (0..model.num_actions())
            .flat_map(|a| model.rewards(a).iter().cloned())
            .fold(f64::INFINITY, f64::min);
        let mut v = vec![vec![rmin / (1.0 - g); ns]; self.actions.len()];
        let scale = 1.0 + model.max_abs_reward() / (1.0 - g);
        for _ in 0..50_000 {
            let mut change: f64 = 0.0;
            for n in 0..self.actions.len() {
                let a = self.actions[n];
                let (t, om, r) = (model.transition(a), model.observation(a), model.rewards(a));
                for s in 0..ns {
                    let (tix, tv) = t.row(s);
                    let mut acc = 0.0;
                    for (&sp, &p) in tix.iter().zip(tv) {
                        let (oix, ov) = om.row(sp as usize);
                        for (&o, &q) in oix.iter().zip(ov) {
                            acc += p * q * v[self.next[n][o as usize]][sp as usize];
                        }
                    }
                    let nv = r[s] + g * acc;
                    change = change.max((nv - v[n][s]).abs());
                    v[n][s] = nv;
                }
            }
            if change < 1e-10 * scale {
                break;
            }
        }
        Ok(v)
    }
}
