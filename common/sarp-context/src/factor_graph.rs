//! A discrete factor graph: the common representation behind the SARP Markov network, the UAI
//! files, belief propagation and exact inference.
//!
//! Factors are general (any arity, any cardinalities), so UAI networks with higher-order cliques
//! load unchanged. Tables use the UAI order: the *last* variable of the scope changes fastest.

/// One factor: a scope and a non-negative table over it.
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    pub vars: Vec<usize>,
    pub table: Vec<f64>,
}

/// Evidence: `(variable, observed value)` pairs.
pub type Evidence = [(usize, usize)];

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FactorError {
    #[error("factor {factor}: variable {var} out of range (network has {n} variables)")]
    VarOutOfRange { factor: usize, var: usize, n: usize },
    #[error("factor {factor}: variable {var} appears twice in the scope")]
    RepeatedVar { factor: usize, var: usize },
    #[error("factor {factor}: table has {got} values, the scope needs {want}")]
    TableSize {
        factor: usize,
        got: usize,
        want: usize,
    },
    #[error("factor {factor}: value {index} is {value}, must be finite and >= 0")]
    BadValue {
        factor: usize,
        index: usize,
        value: f64,
    },
    #[error("variable {var}: cardinality must be >= 1")]
    ZeroCardinality { var: usize },
    #[error("factor {factor}: table size overflows")]
    Overflow { factor: usize },
    #[error("evidence: variable {var} out of range (network has {n} variables)")]
    EvidenceVar { var: usize, n: usize },
    #[error("evidence: variable {var} has cardinality {card}, value {value} is out of range")]
    EvidenceValue {
        var: usize,
        value: usize,
        card: usize,
    },
    #[error("evidence: variable {var} is given two different values")]
    EvidenceConflict { var: usize },
}

/// Why inference could not give marginals.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InferenceError {
    #[error(transparent)]
    Factor(#[from] FactorError),
    #[error("the evidence has probability 0 under the network (found at variable {var})")]
    Contradiction { var: usize },
    #[error("exact inference: eliminating variable {var} needs a table of {size} entries (limit {limit})")]
    TooLarge {
        var: usize,
        size: u128,
        limit: usize,
    },
}

/// A factor graph; every factor is checked when added, so inference can trust the tables.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FactorGraph {
    cards: Vec<usize>,
    factors: Vec<Factor>,
}

impl FactorGraph {
    pub fn new(cards: Vec<usize>) -> Result<Self, FactorError> {
        if let Some(var) = cards.iter().position(|&c| c == 0) {
            return Err(FactorError::ZeroCardinality { var });
        }
        Ok(Self {
            cards,
            factors: Vec::new(),
        })
    }

    /// Adds a factor after checking its scope and table. Returns its index.
    pub fn add_factor(&mut self, vars: Vec<usize>, table: Vec<f64>) -> Result<usize, FactorError> {
        let factor = self.factors.len();
        let n = self.cards.len();
        let mut want = 1usize;
        for (i, &var) in vars.iter().enumerate() {
            if var >= n {
                return Err(FactorError::VarOutOfRange { factor, var, n });
            }
            if vars[..i].contains(&var) {
                return Err(FactorError::RepeatedVar { factor, var });
            }
            want = want
                .checked_mul(self.cards[var])
                .ok_or(FactorError::Overflow { factor })?;
        }
        if table.len() != want {
            return Err(FactorError::TableSize {
                factor,
                got: table.len(),
                want,
            });
        }
        if let Some((index, &value)) = table
            .iter()
            .enumerate()
            .find(|(_, v)| !v.is_finite() || **v < 0.0)
        {
            return Err(FactorError::BadValue {
                factor,
                index,
                value,
            });
        }
        self.factors.push(Factor { vars, table });
        Ok(factor)
    }

    pub fn cards(&self) -> &[usize] {
        &self.cards
    }

    pub fn factors(&self) -> &[Factor] {
        &self.factors
    }

    pub fn var_count(&self) -> usize {
        self.cards.len()
    }

    /// Checks evidence and returns it as one optional value per variable.
    pub fn evidence_vector(&self, evidence: &Evidence) -> Result<Vec<Option<usize>>, FactorError> {
        let n = self.cards.len();
        let mut out = vec![None; n];
        for &(var, value) in evidence {
            if var >= n {
                return Err(FactorError::EvidenceVar { var, n });
            }
            if value >= self.cards[var] {
                return Err(FactorError::EvidenceValue {
                    var,
                    value,
                    card: self.cards[var],
                });
            }
            match out[var] {
                Some(v) if v != value => return Err(FactorError::EvidenceConflict { var }),
                _ => out[var] = Some(value),
            }
        }
        Ok(out)
    }

    /// Whether the graph is a forest (no variable-factor cycle), where BP is exact.
    pub fn is_forest(&self) -> bool {
        // Union-find over variables and factors as nodes of the bipartite graph.
        let nv = self.cards.len();
        let mut parent: Vec<usize> = (0..nv + self.factors.len()).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for (f, factor) in self.factors.iter().enumerate() {
            for &v in &factor.vars {
                let (a, b) = (find(&mut parent, nv + f), find(&mut parent, v));
                if a == b {
                    return false;
                }
                parent[a] = b;
            }
        }
        true
    }
}

/// Normalises in place; returns false (leaving the slice untouched) when the sum is not positive.
pub(crate) fn normalise(x: &mut [f64]) -> bool {
    let s: f64 = x.iter().sum();
    if !(s > 0.0 && s.is_finite()) {
        return false;
    }
    let inv = 1.0 / s;
    x.iter_mut().for_each(|v| *v *= inv);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_factors_and_evidence() {
        let mut g = FactorGraph::new(vec![2, 3]).unwrap();
        assert_eq!(
            g.add_factor(vec![0, 1], vec![1.0; 5]),
            Err(FactorError::TableSize {
                factor: 0,
                got: 5,
                want: 6
            })
        );
        assert!(matches!(
            g.add_factor(vec![0, 0], vec![1.0; 4]),
            Err(FactorError::RepeatedVar { .. })
        ));
        assert!(matches!(
            g.add_factor(vec![2], vec![1.0; 2]),
            Err(FactorError::VarOutOfRange { .. })
        ));
        assert!(matches!(
            g.add_factor(vec![0], vec![1.0, f64::NAN]),
            Err(FactorError::BadValue { index: 1, .. })
        ));
        assert!(g.add_factor(vec![0, 1], vec![1.0; 6]).is_ok());
        assert!(g.evidence_vector(&[(1, 2)]).is_ok());
        assert!(g.evidence_vector(&[(1, 3)]).is_err());
        assert!(g.evidence_vector(&[(1, 2), (1, 1)]).is_err());
        assert!(g.is_forest());
        g.add_factor(vec![1, 0], vec![1.0; 6]).unwrap();
        assert!(!g.is_forest());
        assert!(FactorGraph::new(vec![2, 0]).is_err());
    }
}
