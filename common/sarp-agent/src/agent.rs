//! The agents compared in the paper's Table I, one [`Agent`] implementation per method. An
//! agent owns the task's belief and turns it into each robot's next action; the [`Task`]
//! around it does the bookkeeping that every method shares (rounds, robots, step limit).
//!
//! [`Task`]: crate::task::Task

use crate::belief::{argmax, Belief, Bias};
use crate::error::AgentError;
use crate::plan::Plan;
use sarp_pomdp::target_search::SearchAction;
use serde::Serialize;

/// The methods of Table I.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Method {
    /// Algorithm 1 as written: context bias on Detected, `b` stays Bayes-only.
    Sarp,
    /// SARP with the bias carried into later Bayes updates (the reading of the paper's
    /// Table II).
    SarpCarryBias,
    /// SARP starting from the context prior of a graph the fleet already holds (beyond the
    /// paper, `docs/design.md` §5): `b0 = (1 - e) normalise(lambda0) + e uniform`.
    SarpPrior,
    /// CORPP: rule-based initial belief, then the uniform POMDP's behaviour.
    Corpp,
    /// The same POMDP and policy, uniform prior, no bias.
    Uniform,
    /// A fixed shortest tour over all waypoints, Bayes updates, report the argmax.
    Predefined,
    /// Buildings: a room-type prior (how often the target's type is placed in each room type
    /// on the training plans, spread over the room's waypoints), then the uniform POMDP's
    /// behaviour. The baseline a scene graph must beat across rooms.
    RoomType,
}

impl Method {
    /// The methods of Table I (one room).
    pub const ALL: [Method; 6] = [
        Method::Sarp,
        Method::SarpCarryBias,
        Method::SarpPrior,
        Method::Corpp,
        Method::Uniform,
        Method::Predefined,
    ];

    /// Every method, the building-only ones included.
    pub const EVERY: [Method; 7] = [
        Method::Sarp,
        Method::SarpCarryBias,
        Method::SarpPrior,
        Method::Corpp,
        Method::Uniform,
        Method::Predefined,
        Method::RoomType,
    ];

    /// Stable name used in CSV, JSON and configuration files.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Sarp => "sarp",
            Method::SarpCarryBias => "sarp_carry_bias",
            Method::SarpPrior => "sarp_prior",
            Method::Corpp => "corpp",
            Method::Uniform => "uniform",
            Method::Predefined => "predefined",
            Method::RoomType => "room_type",
        }
    }

    /// Column title of the printed table.
    pub fn title(self) -> &'static str {
        match self {
            Method::Sarp => "SARP",
            Method::SarpCarryBias => "SARP+carry",
            Method::SarpPrior => "SARP+prior",
            Method::Corpp => "CORPP",
            Method::Uniform => "Uniform",
            Method::Predefined => "Predefined",
            Method::RoomType => "Room type",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::EVERY.into_iter().find(|m| m.as_str() == s)
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::parse(s).ok_or_else(|| {
            let names: Vec<&str> = Self::EVERY.iter().map(|m| m.as_str()).collect();
            format!("unknown method {s:?}; expected one of {}", names.join(", "))
        })
    }
}

/// What an agent needs besides the map: the method and its inputs.
#[derive(Debug, Clone, PartialEq)]
pub enum AgentSpec {
    /// SARP (Algorithm 1); `carry_bias` as in [`Method::SarpCarryBias`].
    Sarp {
        carry_bias: bool,
    },
    /// SARP from a context prior over the waypoints (see [`context_prior_belief`]).
    SarpWithPrior {
        prior: Vec<f64>,
    },
    Uniform,
    /// CORPP with its rule-based prior over the waypoints.
    Corpp {
        prior: Vec<f64>,
    },
    /// The room-type prior over a building's locations ([`Method::RoomType`]).
    RoomType {
        prior: Vec<f64>,
    },
    /// The predefined tour, one route per robot of the task (waypoints after its start).
    Predefined {
        routes: Vec<Vec<usize>>,
    },
}

/// What a method's agent is made of besides the method, computed by the caller where the data
/// is: the predefined tour's routes (one per robot, [`crate::predefined_route`] from its
/// start), and a prior over the locations (CORPP's rules, the room-type table, or SARP's
/// context prior as a belief, [`context_prior_belief`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AgentInputs {
    pub routes: Option<Vec<Vec<usize>>>,
    pub prior: Option<Vec<f64>>,
}

impl AgentInputs {
    /// A prior over the locations, nothing else.
    pub fn with_prior(prior: Vec<f64>) -> Self {
        Self {
            prior: Some(prior),
            routes: None,
        }
    }

    /// The robots' routes, nothing else.
    pub fn with_routes(routes: Vec<Vec<usize>>) -> Self {
        Self {
            routes: Some(routes),
            prior: None,
        }
    }
}

impl AgentSpec {
    /// The agent of `method`: the one mapping from a method to its agent, which the evaluation
    /// and the policy service share. SARP with the context prior but no prior (no graph yet)
    /// starts as SARP does; CORPP and the room type need their prior and the predefined tour
    /// its routes ([`AgentError::MissingInput`]).
    pub fn of(method: Method, inputs: AgentInputs) -> Result<Self, AgentError> {
        let missing = |input| AgentError::MissingInput {
            method: method.as_str(),
            input,
        };
        Ok(match method {
            Method::Sarp => AgentSpec::Sarp { carry_bias: false },
            Method::SarpCarryBias => AgentSpec::Sarp { carry_bias: true },
            Method::SarpPrior => match inputs.prior {
                Some(prior) => AgentSpec::SarpWithPrior { prior },
                None => AgentSpec::Sarp { carry_bias: false },
            },
            Method::Uniform => AgentSpec::Uniform,
            Method::Corpp => AgentSpec::Corpp {
                prior: inputs
                    .prior
                    .ok_or_else(|| missing("its rule-based prior"))?,
            },
            Method::RoomType => AgentSpec::RoomType {
                prior: inputs.prior.ok_or_else(|| missing("its room-type prior"))?,
            },
            Method::Predefined => AgentSpec::Predefined {
                routes: inputs.routes.ok_or_else(|| missing("its robots' routes"))?,
            },
        })
    }

    pub fn method(&self) -> Method {
        match self {
            AgentSpec::Sarp { carry_bias: false } => Method::Sarp,
            AgentSpec::Sarp { carry_bias: true } => Method::SarpCarryBias,
            AgentSpec::SarpWithPrior { .. } => Method::SarpPrior,
            AgentSpec::Uniform => Method::Uniform,
            AgentSpec::Corpp { .. } => Method::Corpp,
            AgentSpec::RoomType { .. } => Method::RoomType,
            AgentSpec::Predefined { .. } => Method::Predefined,
        }
    }
}

/// One method's way of keeping the belief and choosing actions.
pub trait Agent: Send {
    fn method(&self) -> Method;

    /// Whether a detection should bring the context likelihood `lambda`.
    fn wants_context(&self) -> bool {
        false
    }

    /// The outcome of robot `robot`'s `go_j`: it is at `at` and its detector says `detected`;
    /// `lambda` is the context likelihood when the agent wants it and it could be had.
    fn observe(
        &mut self,
        plan: &dyn Plan,
        robot: usize,
        j: usize,
        at: usize,
        detected: bool,
        lambda: Option<&[f64]>,
    ) -> Result<(), AgentError>;

    /// Robot `robot`'s next action from waypoint `at`, chosen on `acting`: the task's `b'`, or
    /// with team coordination `b'` after the robots before it have (hypothetically) looked
    /// where they are going and missed (see `crate::task`). By default the solved policy acts
    /// on it, as every POMDP agent does; a fixed tour overrides it.
    fn decide(
        &mut self,
        plan: &dyn Plan,
        _robot: usize,
        at: usize,
        acting: &[f64],
    ) -> Result<SearchAction, AgentError> {
        plan.act(acting, at)
    }

    /// The task's belief (`b` and the `b'` actions are chosen on).
    fn belief(&self) -> &Belief;

    /// Whether team coordination may redirect this agent's robots (not a fixed tour's).
    fn coordinates(&self) -> bool {
        true
    }
}

/// The agent of a spec on a map of `n` waypoints.
pub fn build_agent(spec: AgentSpec, n: usize) -> Result<Box<dyn Agent>, AgentError> {
    Ok(match spec {
        AgentSpec::Sarp { carry_bias } => Box::new(PomdpAgent {
            method: if carry_bias {
                Method::SarpCarryBias
            } else {
                Method::Sarp
            },
            belief: Belief::uniform(n, carry_bias),
            context: true,
        }),
        AgentSpec::SarpWithPrior { prior } => Box::new(PomdpAgent {
            method: Method::SarpPrior,
            belief: Belief::from_prior(prior, n)?,
            context: true,
        }),
        AgentSpec::Uniform => Box::new(PomdpAgent {
            method: Method::Uniform,
            belief: Belief::uniform(n, false),
            context: false,
        }),
        AgentSpec::Corpp { prior } => Box::new(PriorAgent {
            method: Method::Corpp,
            belief: Belief::from_prior(prior, n)?,
        }),
        AgentSpec::RoomType { prior } => Box::new(PriorAgent {
            method: Method::RoomType,
            belief: Belief::from_prior(prior, n)?,
        }),
        AgentSpec::Predefined { routes } => Box::new(PredefinedAgent {
            pos: vec![0; routes.len()],
            routes,
            belief: Belief::uniform(n, false),
        }),
    })
}

/// The context prior as a starting belief: `(1 - mix) * normalise(lambda0) + mix * uniform`,
/// so that no waypoint is ruled out (`docs/design.md` §5). `lambda0` is `Q`'s posterior from
/// the labels a graph already holds at each waypoint (`sarp_context::context_prior`); an
/// all-zero or non-finite `lambda0` gives the uniform belief.
pub fn context_prior_belief(lambda0: &[f64], mix: f64) -> Vec<f64> {
    let n = lambda0.len();
    if n == 0 {
        return Vec::new();
    }
    let u = 1.0 / n as f64;
    let usable = |x: f64| x.is_finite() && x > 0.0;
    let sum: f64 = lambda0.iter().copied().filter(|&x| usable(x)).sum();
    let mix = mix.clamp(0.0, 1.0);
    lambda0
        .iter()
        .map(|&x| {
            let p = match (sum > 0.0, usable(x)) {
                (true, true) => x / sum,
                (true, false) => 0.0,
                (false, _) => u,
            };
            (1.0 - mix) * p + mix * u
        })
        .collect()
}

/// SARP (with or without carried bias) and the uniform POMDP: Algorithm 1's two beliefs, the
/// offline policy on `b'`. The uniform POMDP is SARP with `lambda = 1` everywhere.
struct PomdpAgent {
    method: Method,
    belief: Belief,
    context: bool,
}

impl Agent for PomdpAgent {
    fn method(&self) -> Method {
        self.method
    }
    fn wants_context(&self) -> bool {
        self.context
    }
    fn observe(
        &mut self,
        plan: &dyn Plan,
        _robot: usize,
        j: usize,
        at: usize,
        detected: bool,
        lambda: Option<&[f64]>,
    ) -> Result<(), AgentError> {
        let ones;
        let bias = if detected {
            // On Detected `b' = eta * lambda .* b`; without context (or without an answer
            // from inference) `lambda = 1`, which still renormalises.
            match lambda.filter(|_| self.context) {
                Some(l) => Bias::Lambda(l),
                None => {
                    ones = vec![1.0; plan.len()];
                    Bias::Lambda(&ones)
                }
            }
        } else {
            Bias::None
        };
        self.belief.update_with(plan, j, at, detected, bias)
    }
    fn belief(&self) -> &Belief {
        &self.belief
    }
}

/// CORPP and the room-type prior: the belief starts from a prior (CORPP's hand-written rules,
/// or the room types' placement frequencies), then Bayes only.
struct PriorAgent {
    method: Method,
    belief: Belief,
}

impl Agent for PriorAgent {
    fn method(&self) -> Method {
        self.method
    }
    fn observe(
        &mut self,
        plan: &dyn Plan,
        _robot: usize,
        j: usize,
        at: usize,
        detected: bool,
        _lambda: Option<&[f64]>,
    ) -> Result<(), AgentError> {
        self.belief.update_with(plan, j, at, detected, Bias::None)
    }
    fn belief(&self) -> &Belief {
        &self.belief
    }
}

/// The predefined tour: each robot follows its route, then reports the belief's argmax.
struct PredefinedAgent {
    routes: Vec<Vec<usize>>,
    pos: Vec<usize>,
    belief: Belief,
}

impl Agent for PredefinedAgent {
    fn method(&self) -> Method {
        Method::Predefined
    }
    fn observe(
        &mut self,
        plan: &dyn Plan,
        _robot: usize,
        j: usize,
        at: usize,
        detected: bool,
        _lambda: Option<&[f64]>,
    ) -> Result<(), AgentError> {
        self.belief.update_with(plan, j, at, detected, Bias::None)
    }
    fn decide(
        &mut self,
        _plan: &dyn Plan,
        robot: usize,
        at: usize,
        _acting: &[f64],
    ) -> Result<SearchAction, AgentError> {
        let robots = self.routes.len();
        let (Some(route), Some(pos)) = (self.routes.get(robot), self.pos.get_mut(robot)) else {
            return Err(AgentError::Robot { robot, robots });
        };
        // A move that failed (p_move) leaves the robot short of the next stop: try again.
        while *pos < route.len() && route[*pos] == at {
            *pos += 1;
        }
        Ok(match route.get(*pos) {
            Some(&j) => SearchAction::Go(j),
            None => SearchAction::Report(argmax(self.belief.acting())),
        })
    }
    fn coordinates(&self) -> bool {
        false
    }
    fn belief(&self) -> &Belief {
        &self.belief
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every method maps to an agent of that method, given what it needs.
    #[test]
    fn every_method_makes_its_own_agent() {
        let inputs = AgentInputs {
            routes: Some(vec![vec![1, 2]]),
            prior: Some(vec![0.5, 0.25, 0.25]),
        };
        for m in Method::EVERY {
            assert_eq!(AgentSpec::of(m, inputs.clone()).unwrap().method(), m);
        }
    }

    /// A method without what it needs is an error that names both; SARP with the context
    /// prior but none yet starts as SARP does.
    #[test]
    fn a_missing_input_is_named() {
        for m in [Method::Corpp, Method::RoomType, Method::Predefined] {
            let err = AgentSpec::of(m, AgentInputs::default()).unwrap_err();
            let text = err.to_string();
            assert!(text.contains(m.as_str()), "{text}");
        }
        assert_eq!(
            AgentSpec::of(Method::SarpPrior, AgentInputs::default()).unwrap(),
            AgentSpec::Sarp { carry_bias: false }
        );
    }
}
