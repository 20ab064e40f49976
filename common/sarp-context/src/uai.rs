//! The UAI inference-competition formats, so networks and evidence can be exchanged with other
//! tools (pgmpy, libDAI, merlin, ...).
//!
//! Network (`.uai`): a type line (`MARKOV`; `BAYES` is read too, its CPTs being factors like any
//! other), the number of variables, their cardinalities, the number of cliques, then for each
//! clique its size and variable indices, then for each clique in the same order a function
//! table: the number of entries followed by the values, with the *last* variable of the clique
//! changing fastest. Whitespace and line breaks are free; the reader tracks lines only to say
//! where an error is.
//!
//! Evidence (`.evid`): `N v1 x1 ... vN xN`; the older form with a leading sample count,
//! `1 N v1 x1 ...`, is read too (the two are told apart by their token counts, odd vs even).
//! An empty file means no evidence.

use std::fmt::Write as _;

use crate::factor_graph::{Evidence, FactorGraph};

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct UaiError {
    pub line: usize,
    pub message: String,
}

struct Tokens<'a> {
    toks: Vec<(&'a str, usize)>,
    pos: usize,
    last_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str) -> Self {
        let toks: Vec<(&str, usize)> = text
            .lines()
            .enumerate()
            .flat_map(|(i, l)| l.split_whitespace().map(move |t| (t, i + 1)))
            .collect();
        let last_line = text.lines().count().max(1);
        Self {
            toks,
            pos: 0,
            last_line,
        }
    }
    fn remaining(&self) -> usize {
        self.toks.len() - self.pos
    }
    fn line(&self) -> usize {
        self.toks.get(self.pos).map_or(self.last_line, |t| t.1)
    }
    fn err(&self, message: String) -> UaiError {
        UaiError {
            line: self.line(),
            message,
        }
    }
    fn next(&mut self, what: &str) -> Result<(&'a str, usize), UaiError> {
        let t = self
            .toks
            .get(self.pos)
            .copied()
            .ok_or_else(|| self.err(format!("unexpected end of file, expected {what}")))?;
        self.pos += 1;
        Ok(t)
    }
    fn usize(&mut self, what: &str) -> Result<usize, UaiError> {
        let (t, line) = self.next(what)?;
        t.parse().map_err(|_| UaiError {
            line,
            message: format!("expected {what} (a non-negative integer), found `{t}`"),
        })
    }
    fn f64(&mut self, what: &str) -> Result<f64, UaiError> {
        let (t, line) = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
            _ => Err(UaiError {
                line,
                message: format!("expected {what} (a finite number >= 0), found `{t}`"),
            }),
        }
    }
}

/// Parses a UAI network.
pub fn read_uai(text: &str) -> Result<FactorGraph, UaiError> {
    let mut t = Tokens::new(text);
    let (kind, line) = t.next("the network type")?;
    if !kind.eq_ignore_ascii_case("MARKOV") && !kind.eq_ignore_ascii_case("BAYES") {
        return Err(UaiError {
            line,
            message: format!("network type must be MARKOV or BAYES, found `{kind}`"),
        });
    }
    let n = t.usize("the number of variables")?;
    if n > t.remaining() {
        return Err(t.err(format!("{n} variables declared but the file is too short")));
    }
    let mut cards = Vec::with_capacity(n);
    for i in 0..n {
        let c = t.usize(&format!("the cardinality of variable {i}"))?;
        if c == 0 {
            return Err(UaiError {
                line: t.toks[t.pos - 1].1,
                message: format!("variable {i} has cardinality 0"),
            });
        }
        cards.push(c);
    }
    let nf = t.usize("the number of cliques")?;
    if nf > t.remaining() {
        return Err(t.err(format!("{nf} cliques declared but the file is too short")));
    }
    let mut scopes = Vec::with_capacity(nf);
    for f in 0..nf {
        let k = t.usize(&format!("the size of clique {f}"))?;
        if k > t.remaining() {
            return Err(t.err(format!("clique {f} has size {k} but the file is too short")));
        }
        let mut vars = Vec::with_capacity(k);
        for _ in 0..k {
            let line = t.line();
            let v = t.usize(&format!("a variable of clique {f}"))?;
            if v >= n {
                return Err(UaiError {
                    line,
                    message: format!("clique {f}: variable {v} out of range (0..{n})"),
                });
            }
            if vars.contains(&v) {
                return Err(UaiError {
                    line,
                    message: format!("clique {f}: variable {v} appears twice"),
                });
            }
            vars.push(v);
        }
        scopes.push(vars);
    }
    let mut graph = FactorGraph::new(cards.clone()).map_err(|e| t.err(e.to_string()))?;
    for (f, vars) in scopes.into_iter().enumerate() {
        let line = t.line();
        let count = t.usize(&format!("the entry count of table {f}"))?;
        let want = vars
            .iter()
            .try_fold(1usize, |acc, &v| acc.checked_mul(cards[v]));
        if want != Some(count) {
            return Err(UaiError {
                line,
                message: format!(
                    "table {f} has {count} entries, its clique needs {}",
                    want.map_or("too many".to_owned(), |w| w.to_string())
                ),
            });
        }
        if count > t.remaining() {
            return Err(t.err(format!(
                "table {f}: {count} entries but the file is too short"
            )));
        }
        let mut table = Vec::with_capacity(count);
        for i in 0..count {
            table.push(t.f64(&format!("entry {i} of table {f}"))?);
        }
        graph.add_factor(vars, table).map_err(|e| UaiError {
            line,
            message: e.to_string(),
        })?;
    }
    if t.remaining() > 0 {
        return Err(t.err(format!(
            "unexpected `{}` after the last table",
            t.toks[t.pos].0
        )));
    }
    Ok(graph)
}

/// Writes a graph as a `MARKOV` file that [`read_uai`] (and other UAI readers) load back.
pub fn write_uai(graph: &FactorGraph) -> String {
    let mut s = String::new();
    let cards = graph.cards();
    let _ = writeln!(s, "MARKOV\n{}", cards.len());
    let _ = writeln!(s, "{}", join(cards.iter()));
    let _ = writeln!(s, "{}", graph.factors().len());
    for f in graph.factors() {
        let _ = writeln!(s, "{} {}", f.vars.len(), join(f.vars.iter()));
    }
    for f in graph.factors() {
        // `{:?}` prints the shortest string that parses back to the same f64.
        let vals: Vec<String> = f.table.iter().map(|v| format!("{v:?}")).collect();
        let _ = writeln!(s, "\n{}\n{}", f.table.len(), vals.join(" "));
    }
    s
}

fn join<T: ToString>(it: impl Iterator<Item = T>) -> String {
    it.map(|x| x.to_string()).collect::<Vec<_>>().join(" ")
}

/// Parses an evidence file against `graph` (indices and values are range-checked).
pub fn read_evidence(text: &str, graph: &FactorGraph) -> Result<Vec<(usize, usize)>, UaiError> {
    let mut t = Tokens::new(text);
    let total = t.remaining();
    if total == 0 {
        return Ok(Vec::new());
    }
    let first = t.usize("the number of observed variables")?;
    let n = if total == 1 + 2 * first {
        first
    } else if first == 1 && total >= 2 {
        let n = t.usize("the number of observed variables")?;
        if total != 2 + 2 * n {
            return Err(t.err(format!(
                "{n} observed variables need {} numbers after the sample count, found {}",
                1 + 2 * n,
                total - 1
            )));
        }
        n
    } else {
        return Err(UaiError {
            line: t.toks[0].1,
            message: format!(
                "{first} observed variables need {} numbers in all, found {total}",
                1 + 2 * first
            ),
        });
    };
    let mut ev = Vec::with_capacity(n);
    for _ in 0..n {
        let line = t.line();
        let v = t.usize("an observed variable")?;
        let x = t.usize("an observed value")?;
        ev.push((v, x));
        graph.evidence_vector(&ev).map_err(|e| UaiError {
            line,
            message: e.to_string(),
        })?;
    }
    Ok(ev)
}

/// Writes evidence in the one-line form `N v1 x1 ...`.
pub fn write_evidence(evidence: &Evidence) -> String {
    let mut s = evidence.len().to_string();
    for (v, x) in evidence {
        let _ = write!(s, " {v} {x}");
    }
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = "MARKOV\n3\n2 2 3\n3\n1 0\n2 0 1\n2 1 2\n\n2\n 0.436 0.564\n\n4\n 0.128 0.872\n 0.920 0.080\n\n6\n 0.210 0.333 0.457\n 0.811 0.000 0.189\n";

    #[test]
    fn reads_and_round_trips() {
        let g = read_uai(SMALL).unwrap();
        assert_eq!(g.cards(), &[2, 2, 3]);
        assert_eq!(g.factors().len(), 3);
        assert_eq!(g.factors()[2].vars, vec![1, 2]);
        assert_eq!(g.factors()[2].table[4], 0.0);
        let again = read_uai(&write_uai(&g)).unwrap();
        assert_eq!(again, g);
    }

    #[test]
    fn errors_name_the_line() {
        let bad = SMALL.replace("0.920", "x");
        assert_eq!(read_uai(&bad).unwrap_err().line, 14);
        let bad = SMALL.replace("2 1 2", "2 1 7");
        let e = read_uai(&bad).unwrap_err();
        assert_eq!(e.line, 7);
        assert!(e.message.contains("out of range"), "{e}");
        let bad = SMALL.replace("\n6\n", "\n5\n");
        assert_eq!(read_uai(&bad).unwrap_err().line, 16);
        assert!(read_uai("MARKOV\n2\n2").is_err());
        assert!(read_uai("").is_err());
        assert!(read_uai(&format!("{SMALL} 1")).is_err());
        assert!(read_uai("MARKOV 99999999999999 2").is_err());
    }

    #[test]
    fn evidence_both_forms() {
        let g = read_uai(SMALL).unwrap();
        assert_eq!(
            read_evidence("2 0 1 2 2\n", &g).unwrap(),
            vec![(0, 1), (2, 2)]
        );
        assert_eq!(
            read_evidence("1\n2 0 1 2 2\n", &g).unwrap(),
            vec![(0, 1), (2, 2)]
        );
        assert_eq!(read_evidence("1 1 0", &g).unwrap(), vec![(1, 0)]);
        assert_eq!(read_evidence("1 1 1 0", &g).unwrap(), vec![(1, 0)]);
        assert_eq!(read_evidence("0", &g).unwrap(), vec![]);
        assert_eq!(read_evidence("", &g).unwrap(), vec![]);
        assert!(read_evidence("1 2 3", &g).is_err());
        assert!(read_evidence("1 5 0", &g).is_err());
        assert_eq!(read_evidence("2 0 1\n2 x", &g).unwrap_err().line, 2);
        let ev = vec![(0, 1), (2, 0)];
        assert_eq!(read_evidence(&write_evidence(&ev), &g).unwrap(), ev);
    }
}
