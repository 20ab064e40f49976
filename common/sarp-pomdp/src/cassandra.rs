//! Reading and writing Cassandra's `.pomdp` text format (pomdp.org `pomdp-file-spec`, as read by
//! pomdp-solve and SARSOP).
//!
//! Supported: `discount`, `values: reward|cost`, `states`/`actions`/`observations` as counts or
//! names, `start:` as a vector, `uniform`, a state name, `start include:`/`start exclude:` lists;
//! `T:`/`O:`/`R:` entries with `*` wildcards as single entries, rows and whole matrices, `identity`
//! and `uniform`; `#` comments. Later entries overwrite earlier ones. Names and integer indices are
//! both accepted wherever a state/action/observation is expected.
//!
//! Fine points (decisions):
//! * Each `T`/`O` row and the start vector must sum to 1 within [`FILE_ROW_TOLERANCE`] (1e-5,
//!   like pomdp-solve and SARSOP: the shipped files carry 6 digits). Rows within it are
//!   renormalised on load so that the in-memory model meets the strict 1e-9 of
//!   [`Pomdp::new`](crate::model::Pomdp::new); rows beyond it are rejected.
//! * Rewards `R: a : s : s' : o` reduce to `R(s, a) = sum_{s',o} T O R` when the file is read.
//! * `.5` is not a number (the spec requires a leading digit); `inf`/`nan` are rejected.
//! * Counts are capped (2^24 per dimension, 2^26 rows, 2^27 stored probabilities) so that a
//!   hostile header such as `states: 99999999999` is an error, not an allocation failure.
//!
//! Speed: the tokenizer walks the byte buffer once and hands out `&str` slices of it; names are
//! looked up in an FNV-hashed map of slices. Nothing is allocated per token.

use crate::model::{renormalise, ModelError, Pomdp, PomdpParts, Table};
use crate::sparse::{Csr, SparseVec};
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::io::{Read, Write};
use std::path::Path;

/// Row-sum tolerance of the file format; rows within it are renormalised on load.
pub const FILE_ROW_TOLERANCE: f64 = 1e-5;
const MAX_COUNT: usize = 1 << 24;
const MAX_ROWS: usize = 1 << 26;
const MAX_NNZ: usize = 1 << 27;

/// Errors from reading a `.pomdp` file.
#[derive(Debug, thiserror::Error)]
pub enum CassandraError {
    /// The file could not be read or decompressed.
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    /// The text does not follow the format.
    #[error("line {line}, column {column}: {message}")]
    Syntax {
        line: usize,
        column: usize,
        message: String,
    },
    /// The text parses but the model is invalid (e.g. a row does not sum to 1).
    #[error("invalid model: {0}")]
    Model(#[from] ModelError),
}

#[derive(Default)]
struct Fnv(u64);
impl Hasher for Fnv {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        let mut h = if self.0 == 0 {
            0xcbf29ce484222325
        } else {
            self.0
        };
        for &b in bytes {
            h ^= b as u64;
            h = h.wrapping_mul(0x100000001b3);
        }
        self.0 = h;
    }
}
type FastMap<K, V> = HashMap<K, V, BuildHasherDefault<Fnv>>;

#[derive(Clone, Copy, Debug)]
struct Tok<'a> {
    text: &'a str,
    line: u32,
    col: u32,
}

impl Tok<'_> {
    fn is_eof(&self) -> bool {
        self.text.is_empty()
    }
}

#[derive(Clone)]
struct Lexer<'a> {
    s: &'a str,
    pos: usize,
    line: u32,
    line_start: usize,
}

impl<'a> Lexer<'a> {
    fn next(&mut self) -> Tok<'a> {
        let b = self.s.as_bytes();
        while self.pos < b.len() {
            match b[self.pos] {
                b'\n' => {
                    self.pos += 1;
                    self.line += 1;
                    self.line_start = self.pos;
                }
                b' ' | b'\t' | b'\r' | 0x0b | 0x0c => self.pos += 1,
                b'#' => {
                    while self.pos < b.len() && b[self.pos] != b'\n' {
                        self.pos += 1;
                    }
                }
                _ => break,
            }
        }
        let line = self.line;
        let col = (self.pos - self.line_start + 1) as u32;
        let start = self.pos;
        if start >= b.len() {
            return Tok {
                text: "",
                line,
                col,
            };
        }
        if b[start] == b':' {
            self.pos += 1;
        } else {
            while self.pos < b.len() {
                match b[self.pos] {
                    b' ' | b'\t' | b'\r' | b'\n' | 0x0b | 0x0c | b':' | b'#' => break,
                    _ => self.pos += 1,
                }
            }
        }
        // Token boundaries are ASCII bytes, so the slice is on char boundaries.
        Tok {
            text: &self.s[start..self.pos],
            line,
            col,
        }
    }

    fn peek(&self) -> Tok<'a> {
        self.clone().next()
    }
}

const KEYWORDS: [&str; 10] = [
    "discount",
    "values",
    "states",
    "actions",
    "observations",
    "start",
    "T",
    "O",
    "R",
    "E",
];

/// A declared set of states, actions or observations.
struct NameSet<'a> {
    count: usize,
    names: Option<Vec<&'a str>>,
    map: FastMap<&'a str, u32>,
}

#[derive(Clone, Copy)]
enum Spec {
    All,
    One(u32),
}

impl Spec {
    fn range(self, n: usize) -> std::ops::Range<usize> {
        match self {
            Spec::All => 0..n,
            Spec::One(i) => i as usize..i as usize + 1,
        }
    }
}

#[derive(Clone, Copy)]
struct ROverride {
    end: Spec,
    obs: Spec,
    value: f64,
}

struct Tables {
    ns: usize,
    no: usize,
    t: Vec<Vec<(u32, f64)>>,
    o: Vec<Vec<(u32, f64)>>,
    r_base: Vec<f64>,
    r_over: Vec<Vec<ROverride>>,
    nnz: usize,
}

fn set_entry(row: &mut Vec<(u32, f64)>, nnz: &mut usize, col: u32, v: f64) {
    match row.binary_search_by_key(&col, |e| e.0) {
        Ok(k) => {
            if v == 0.0 {
                row.remove(k);
                *nnz -= 1;
            } else {
                row[k].1 = v;
            }
        }
        Err(k) => {
            if v != 0.0 {
                row.insert(k, (col, v));
                *nnz += 1;
            }
        }
    }
}

fn set_row(row: &mut Vec<(u32, f64)>, nnz: &mut usize, new: &[(u32, f64)]) {
    *nnz -= row.len();
    row.clear();
    row.extend_from_slice(new);
    *nnz += new.len();
}

struct Parser<'a> {
    lx: Lexer<'a>,
    discount: Option<f64>,
    cost: bool,
    states: Option<NameSet<'a>>,
    actions: Option<NameSet<'a>>,
    observations: Option<NameSet<'a>>,
    start: Option<SparseVec>,
    tables: Option<Tables>,
    buf: Vec<f64>,
    pairs: Vec<(u32, f64)>,
}

fn err<T>(tok: &Tok, message: impl Into<String>) -> Result<T, CassandraError> {
    Err(CassandraError::Syntax {
        line: tok.line as usize,
        column: tok.col as usize,
        message: message.into(),
    })
}

fn describe(tok: &Tok) -> String {
    if tok.is_eof() {
        "end of file".to_string()
    } else {
        format!("'{}'", tok.text)
    }
}

fn parse_number(tok: &Tok) -> Result<f64, CassandraError> {
    let b = tok.text.as_bytes();
    let first_digit = match b.first() {
        Some(b'+') | Some(b'-') => b.get(1),
        other => other,
    };
    if !first_digit.is_some_and(|c| c.is_ascii_digit()) {
        return err(tok, format!("expected a number, found {}", describe(tok)));
    }
    match tok.text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => err(tok, format!("expected a number, found {}", describe(tok))),
    }
}

fn looks_numeric(text: &str) -> bool {
    let b = text.as_bytes();
    let first = match b.first() {
        Some(b'+') | Some(b'-') => b.get(1),
        other => other,
    };
    first.is_some_and(|c| c.is_ascii_digit())
}

impl<'a> Parser<'a> {
    fn expect_colon(&mut self) -> Result<(), CassandraError> {
        let t = self.lx.next();
        if t.text != ":" {
            return err(&t, format!("expected ':', found {}", describe(&t)));
        }
        Ok(())
    }

    /// True when the next tokens begin a new section (`keyword :` or `start include|exclude`).
    fn at_section(&self) -> bool {
        lexer_at_section(&self.lx)
    }

    fn number(&mut self) -> Result<f64, CassandraError> {
        let t = self.lx.next();
        parse_number(&t)
    }

    fn probability(&mut self) -> Result<f64, CassandraError> {
        let t = self.lx.next();
        let v = parse_number(&t)?;
        if !(0.0..=1.0 + FILE_ROW_TOLERANCE).contains(&v) {
            return err(&t, format!("probability {v} outside [0, 1]"));
        }
        Ok(v)
    }

    /// Reads `n` numbers into `self.buf`.
    fn numbers(&mut self, n: usize, probabilities: bool) -> Result<(), CassandraError> {
        self.buf.clear();
        for k in 0..n {
            let t = self.lx.next();
            let v = match parse_number(&t) {
                Ok(v) => v,
                Err(_) => {
                    return err(
                        &t,
                        format!("expected number {} of {n}, found {}", k + 1, describe(&t)),
                    )
                }
            };
            if probabilities && !(0.0..=1.0 + FILE_ROW_TOLERANCE).contains(&v) {
                return err(&t, format!("probability {v} outside [0, 1]"));
            }
            self.buf.push(v);
        }
        Ok(())
    }

    fn name_set(&mut self, kw: &Tok) -> Result<NameSet<'a>, CassandraError> {
        let first = self.lx.peek();
        if first.is_eof() || self.at_section() {
            return err(
                &first,
                format!("'{}:' needs a count or a list of names", kw.text),
            );
        }
        let is_int = first.text.bytes().all(|c| c.is_ascii_digit());
        if is_int {
            let mut l = self.lx.clone();
            l.next();
            let save = std::mem::replace(&mut self.lx, l);
            let single = self.at_section();
            if single {
                let count: usize = match first.text.parse::<usize>() {
                    Ok(c) if c > 0 && c <= MAX_COUNT => c,
                    _ => {
                        return err(
                            &first,
                            format!(
                                "{} count {} must be between 1 and {MAX_COUNT}",
                                kw.text, first.text
                            ),
                        )
                    }
                };
                return Ok(NameSet {
                    count,
                    names: None,
                    map: FastMap::default(),
                });
            }
            self.lx = save;
        }
        let mut names = Vec::new();
        let mut map = FastMap::default();
        while !self.at_section() {
            let t = self.lx.next();
            if t.text == ":" || t.text == "*" {
                return err(
                    &t,
                    format!("unexpected {} in the {} list", describe(&t), kw.text),
                );
            }
            if names.len() >= MAX_COUNT {
                return err(&t, format!("more than {MAX_COUNT} {}", kw.text));
            }
            if map.insert(t.text, names.len() as u32).is_some() {
                return err(&t, format!("duplicate name '{}' in {}", t.text, kw.text));
            }
            names.push(t.text);
        }
        Ok(NameSet {
            count: names.len(),
            names: Some(names),
            map,
        })
    }

    fn resolve(&mut self, which: u8, allow_wild: bool) -> Result<Spec, CassandraError> {
        let t = self.lx.next();
        let (set, kind) = match which {
            b's' => (&self.states, "state"),
            b'a' => (&self.actions, "action"),
            _ => (&self.observations, "observation"),
        };
        let Some(set) = set else {
            return err(&t, format!("{kind}s used before they are declared"));
        };
        if t.text == "*" {
            if allow_wild {
                return Ok(Spec::All);
            }
            return err(&t, "'*' is not allowed here");
        }
        if let Some(&i) = set.map.get(t.text) {
            return Ok(Spec::One(i));
        }
        if t.text.bytes().all(|c| c.is_ascii_digit()) && !t.text.is_empty() {
            if let Ok(i) = t.text.parse::<usize>() {
                if i < set.count {
                    return Ok(Spec::One(i as u32));
                }
                return err(
                    &t,
                    format!("{kind} index {i} out of range (there are {})", set.count),
                );
            }
        }
        err(&t, format!("unknown {kind} {}", describe(&t)))
    }

    fn tables(&mut self, at: &Tok) -> Result<&mut Tables, CassandraError> {
        if self.tables.is_none() {
            let (Some(s), Some(a), Some(o)) = (&self.states, &self.actions, &self.observations)
            else {
                return err(
                    at,
                    "T/O/R entries need 'states:', 'actions:' and 'observations:' first",
                );
            };
            let (ns, na, no) = (s.count, a.count, o.count);
            if ns.saturating_mul(na) > MAX_ROWS {
                return err(
                    at,
                    format!("{ns} states x {na} actions exceeds {MAX_ROWS} rows"),
                );
            }
            self.tables = Some(Tables {
                ns,
                no,
                t: vec![Vec::new(); ns * na],
                o: vec![Vec::new(); ns * na],
                r_base: vec![0.0; ns * na],
                r_over: vec![Vec::new(); ns * na],
                nnz: 0,
            });
        }
        Ok(self.tables.as_mut().expect("tables were just created"))
    }

    fn check_nnz(&self, at: &Tok, extra: usize) -> Result<(), CassandraError> {
        let nnz = self.tables.as_ref().map_or(0, |t| t.nnz);
        if nnz.saturating_add(extra) > MAX_NNZ {
            return err(at, format!("more than {MAX_NNZ} stored probabilities"));
        }
        Ok(())
    }

    fn num_actions(&self) -> usize {
        self.actions.as_ref().map_or(0, |a| a.count)
    }

    /// `T:` and `O:` share their shape: `X: a [: s [: c p]]`; `cols` is |S| for T, |O| for O.
    fn prob_entry(&mut self, kw: Tok<'a>, is_t: bool) -> Result<(), CassandraError> {
        self.expect_colon()?;
        self.tables(&kw)?;
        let na = self.num_actions();
        let a = self.resolve(b'a', true)?;
        let (ns, no) = {
            let t = self.tables.as_ref().expect("tables exist");
            (t.ns, t.no)
        };
        let cols = if is_t { ns } else { no };
        if self.lx.peek().text == ":" {
            self.lx.next();
            let s = self.resolve(b's', true)?;
            if self.lx.peek().text == ":" {
                self.lx.next();
                let c = self.resolve(if is_t { b's' } else { b'o' }, true)?;
                let p = self.probability()?;
                let n_rows = a.range(na).len() * s.range(ns).len();
                if matches!(c, Spec::All) && p != 0.0 {
                    self.check_nnz(&kw, n_rows.saturating_mul(cols))?;
                } else {
                    self.check_nnz(&kw, n_rows)?;
                }
                let tb = self.tables.as_mut().expect("tables exist");
                let rows = if is_t { &mut tb.t } else { &mut tb.o };
                for ai in a.range(na) {
                    for si in s.range(ns) {
                        let row = &mut rows[ai * ns + si];
                        match c {
                            Spec::One(ci) => set_entry(row, &mut tb.nnz, ci, p),
                            Spec::All => {
                                tb.nnz -= row.len();
                                row.clear();
                                if p != 0.0 {
                                    row.extend((0..cols as u32).map(|ci| (ci, p)));
                                }
                                tb.nnz += row.len();
                            }
                        }
                    }
                }
            } else {
                // A row: `uniform` or `cols` numbers.
                let t = self.lx.peek();
                self.pairs.clear();
                if t.text == "uniform" {
                    self.lx.next();
                    let p = 1.0 / cols as f64;
                    self.pairs.extend((0..cols as u32).map(|c| (c, p)));
                } else if t.text == "reset" {
                    return err(&t, "'reset' rows are not supported");
                } else {
                    self.numbers(cols, true)?;
                    self.pairs.extend(
                        self.buf
                            .iter()
                            .enumerate()
                            .filter(|(_, &v)| v != 0.0)
                            .map(|(c, &v)| (c as u32, v)),
                    );
                }
                let n_rows = a.range(na).len() * s.range(ns).len();
                self.check_nnz(&kw, n_rows.saturating_mul(self.pairs.len()))?;
                let tb = self.tables.as_mut().expect("tables exist");
                let rows = if is_t { &mut tb.t } else { &mut tb.o };
                for ai in a.range(na) {
                    for si in s.range(ns) {
                        set_row(&mut rows[ai * ns + si], &mut tb.nnz, &self.pairs);
                    }
                }
            }
        } else {
            // A whole matrix: `identity`, `uniform` or ns x cols numbers.
            let t = self.lx.peek();
            let mut mat: Vec<Vec<(u32, f64)>> = Vec::new();
            if t.text == "identity" {
                self.lx.next();
                if cols != ns {
                    return err(
                        &t,
                        format!("'identity' needs a square matrix, this one is {ns}x{cols}"),
                    );
                }
                mat.extend((0..ns as u32).map(|i| vec![(i, 1.0)]));
            } else if t.text == "uniform" {
                self.lx.next();
                self.check_nnz(
                    &t,
                    ns.saturating_mul(cols).saturating_mul(a.range(na).len()),
                )?;
                let p = 1.0 / cols as f64;
                let row: Vec<(u32, f64)> = (0..cols as u32).map(|c| (c, p)).collect();
                mat.resize(ns, row);
            } else {
                if ns.saturating_mul(cols) > MAX_NNZ {
                    return err(&t, format!("a {ns}x{cols} matrix is too large"));
                }
                for _ in 0..ns {
                    self.numbers(cols, true)?;
                    mat.push(
                        self.buf
                            .iter()
                            .enumerate()
                            .filter(|(_, &v)| v != 0.0)
                            .map(|(c, &v)| (c as u32, v))
                            .collect(),
                    );
                }
            }
            let nnz: usize = mat.iter().map(Vec::len).sum();
            self.check_nnz(&kw, nnz.saturating_mul(a.range(na).len()))?;
            let tb = self.tables.as_mut().expect("tables exist");
            let rows = if is_t { &mut tb.t } else { &mut tb.o };
            for ai in a.range(na) {
                for (si, r) in mat.iter().enumerate() {
                    set_row(&mut rows[ai * ns + si], &mut tb.nnz, r);
                }
            }
        }
        Ok(())
    }

    fn reward_entry(&mut self, kw: Tok<'a>) -> Result<(), CassandraError> {
        self.expect_colon()?;
        self.tables(&kw)?;
        let na = self.num_actions();
        let a = self.resolve(b'a', true)?;
        let t = self.lx.next();
        if t.text != ":" {
            return err(
                &t,
                format!("expected ':' and a start state, found {}", describe(&t)),
            );
        }
        let s = self.resolve(b's', true)?;
        let (ns, no) = {
            let t = self.tables.as_ref().expect("tables exist");
            (t.ns, t.no)
        };
        let mut overrides: Vec<ROverride> = Vec::new();
        let mut base: Option<f64> = None;
        if self.lx.peek().text == ":" {
            self.lx.next();
            let e = self.resolve(b's', true)?;
            if self.lx.peek().text == ":" {
                self.lx.next();
                let o = self.resolve(b'o', true)?;
                let v = self.number()?;
                if matches!((e, o), (Spec::All, Spec::All)) {
                    base = Some(v);
                } else {
                    overrides.push(ROverride {
                        end: e,
                        obs: o,
                        value: v,
                    });
                }
            } else {
                self.numbers(no, false)?;
                overrides.extend(self.buf.iter().enumerate().map(|(oi, &v)| ROverride {
                    end: e,
                    obs: Spec::One(oi as u32),
                    value: v,
                }));
            }
        } else {
            let at = self.lx.peek();
            if ns.saturating_mul(no) > MAX_NNZ {
                return err(&at, format!("a {ns}x{no} reward matrix is too large"));
            }
            for ei in 0..ns {
                self.numbers(no, false)?;
                overrides.extend(self.buf.iter().enumerate().map(|(oi, &v)| ROverride {
                    end: Spec::One(ei as u32),
                    obs: Spec::One(oi as u32),
                    value: v,
                }));
            }
        }
        let n_rows = a.range(na).len() * s.range(ns).len();
        self.check_nnz(&kw, n_rows.saturating_mul(overrides.len()))?;
        let tb = self.tables.as_mut().expect("tables exist");
        for ai in a.range(na) {
            for si in s.range(ns) {
                let k = ai * ns + si;
                if let Some(v) = base {
                    tb.nnz -= tb.r_over[k].len();
                    tb.r_over[k].clear();
                    tb.r_base[k] = v;
                } else {
                    tb.r_over[k].extend_from_slice(&overrides);
                    tb.nnz += overrides.len();
                }
            }
        }
        Ok(())
    }

    fn start_entry(&mut self, kw: Tok<'a>) -> Result<(), CassandraError> {
        let next = self.lx.next();
        let Some(ns) = self.states.as_ref().map(|s| s.count) else {
            return err(&kw, "'start' needs 'states:' first");
        };
        match next.text {
            ":" => {
                let t = self.lx.peek();
                if t.text == "uniform" {
                    self.lx.next();
                    let p = 1.0 / ns as f64;
                    self.start = Some(SparseVec {
                        dim: ns,
                        idx: (0..ns as u32).collect(),
                        val: vec![p; ns],
                    });
                } else if looks_numeric(t.text) && !(ns > 1 && self.single_token_entry()) {
                    self.numbers(ns, true)?;
                    self.start = Some(SparseVec::from_dense(&self.buf));
                } else {
                    let s = self.resolve(b's', false)?;
                    let Spec::One(i) = s else {
                        unreachable_spec(&t)?
                    };
                    self.start = Some(SparseVec::unit(ns, i as usize, 1.0));
                }
            }
            "include" | "exclude" => {
                self.expect_colon()?;
                let mut member = vec![false; ns];
                let mut any = false;
                while !self.at_section() {
                    let Spec::One(i) = self.resolve(b's', false)? else {
                        return err(&next, "wildcard in a start list");
                    };
                    member[i as usize] = true;
                    any = true;
                }
                if !any {
                    return err(
                        &next,
                        format!("'start {}:' needs at least one state", next.text),
                    );
                }
                if next.text == "exclude" {
                    for m in &mut member {
                        *m = !*m;
                    }
                }
                let idx: Vec<u32> = (0..ns as u32).filter(|&i| member[i as usize]).collect();
                if idx.is_empty() {
                    return err(&next, "'start exclude:' excludes every state");
                }
                let p = 1.0 / idx.len() as f64;
                self.start = Some(SparseVec {
                    dim: ns,
                    val: vec![p; idx.len()],
                    idx,
                });
            }
            _ => {
                return err(
                    &next,
                    format!(
                        "expected ':', 'include' or 'exclude' after 'start', found {}",
                        describe(&next)
                    ),
                )
            }
        }
        Ok(())
    }

    /// `start: 3` with more than one state names state 3 (an index), not a one-entry vector.
    fn single_token_entry(&self) -> bool {
        let mut l = self.lx.clone();
        l.next();
        lexer_at_section(&l)
    }

    fn run(mut self) -> Result<Pomdp, CassandraError> {
        loop {
            let kw = self.lx.next();
            if kw.is_eof() {
                break;
            }
            match kw.text {
                "discount" => {
                    self.expect_colon()?;
                    let t = self.lx.next();
                    let d = parse_number(&t)?;
                    if !(d > 0.0 && d <= 1.0) {
                        return err(&t, format!("discount {d} is outside (0, 1]"));
                    }
                    self.discount = Some(d);
                }
                "values" => {
                    self.expect_colon()?;
                    let t = self.lx.next();
                    self.cost = match t.text {
                        "reward" => false,
                        "cost" => true,
                        _ => return err(&t, format!("expected 'reward' or 'cost', found {}", describe(&t))),
                    };
                }
                "states" | "actions" | "observations" => {
                    self.expect_colon()?;
                    if self.tables.is_some() {
                        return err(&kw, format!("'{}:' after T/O/R entries", kw.text));
                    }
                    let set = self.name_set(&kw)?;
                    match kw.text {
                        "states" => {
                            self.states = Some(set);
                            self.start = None;
                        }
                        "actions" => self.actions = Some(set),
                        _ => self.observations = Some(set),
                    }
                }
                "start" => self.start_entry(kw)?,
                "T" => self.prob_entry(kw, true)?,
                "O" => self.prob_entry(kw, false)?,
                "R" => self.reward_entry(kw)?,
                "E" => return err(&kw, "'E:' (zmdp terminal states) is not part of the format"),
                _ => {
                    return err(
                        &kw,
                        format!("unexpected {}: expected discount, values, states, actions, observations, start, T, O or R", describe(&kw)),
                    )
                }
            }
        }
        self.finish()
    }

    fn finish(self) -> Result<Pomdp, CassandraError> {
        let end = self.lx.clone().next();
        let Some(discount) = self.discount else {
            return err(&end, "missing 'discount:'");
        };
        let (Some(states), Some(actions), Some(observations)) =
            (self.states, self.actions, self.observations)
        else {
            return err(&end, "missing 'states:', 'actions:' or 'observations:'");
        };
        let (ns, na, no) = (states.count, actions.count, observations.count);
        let names = |set: &NameSet| -> Vec<String> {
            match &set.names {
                Some(n) => n.iter().map(|s| s.to_string()).collect(),
                None => (0..set.count).map(|i| i.to_string()).collect(),
            }
        };
        let state_names = names(&states);
        let action_names = names(&actions);
        let observation_names = names(&observations);
        let Some(mut tb) = self.tables else {
            return err(&end, "no T:, O: or R: entries");
        };
        let row_err = |table, a: usize, s: usize, sum: f64| {
            CassandraError::Model(ModelError::RowSum {
                table,
                action: a,
                action_name: action_names[a].clone(),
                state: s,
                state_name: state_names[s].clone(),
                sum,
                off: (sum - 1.0).abs(),
                tolerance: FILE_ROW_TOLERANCE,
            })
        };
        let mut transitions = Vec::with_capacity(na);
        let mut obs = Vec::with_capacity(na);
        for a in 0..na {
            let mut rows = Vec::with_capacity(ns);
            for s in 0..ns {
                let mut row = std::mem::take(&mut tb.t[a * ns + s]);
                let mut vals: Vec<f64> = row.iter().map(|e| e.1).collect();
                renormalise(&mut vals, FILE_ROW_TOLERANCE)
                    .map_err(|sum| row_err(Table::Transition, a, s, sum))?;
                for (e, v) in row.iter_mut().zip(vals) {
                    e.1 = v;
                }
                rows.push(row);
            }
            transitions.push(Csr::from_rows(ns, rows));
            let mut rows = Vec::with_capacity(ns);
            for s in 0..ns {
                let mut row = std::mem::take(&mut tb.o[a * ns + s]);
                let mut vals: Vec<f64> = row.iter().map(|e| e.1).collect();
                renormalise(&mut vals, FILE_ROW_TOLERANCE)
                    .map_err(|sum| row_err(Table::Observation, a, s, sum))?;
                for (e, v) in row.iter_mut().zip(vals) {
                    e.1 = v;
                }
                rows.push(row);
            }
            obs.push(Csr::from_rows(no, rows));
        }
        let mut rewards = tb.r_base;
        for a in 0..na {
            for s in 0..ns {
                let over = &tb.r_over[a * ns + s];
                if over.is_empty() {
                    continue;
                }
                let base = rewards[a * ns + s];
                let (tix, tv) = transitions[a].row(s);
                let mut r = 0.0;
                for (&sp, &p) in tix.iter().zip(tv) {
                    let (oix, ov) = obs[a].row(sp as usize);
                    for (&o, &q) in oix.iter().zip(ov) {
                        let hit = over.iter().rev().find(|ov| {
                            matches!(ov.end, Spec::All) || matches!(ov.end, Spec::One(e) if e == sp)
                        } && (matches!(ov.obs, Spec::All) || matches!(ov.obs, Spec::One(x) if x == o)));
                        r += p * q * hit.map_or(base, |h| h.value);
                    }
                }
                rewards[a * ns + s] = r;
            }
        }
        if self.cost {
            for r in &mut rewards {
                *r = -*r;
            }
        }
        let mut initial = match self.start {
            Some(v) => v,
            None => {
                let p = 1.0 / ns as f64;
                SparseVec {
                    dim: ns,
                    idx: (0..ns as u32).collect(),
                    val: vec![p; ns],
                }
            }
        };
        renormalise(&mut initial.val, FILE_ROW_TOLERANCE).map_err(|sum| {
            CassandraError::Model(ModelError::RowSum {
                table: Table::Start,
                action: 0,
                action_name: String::new(),
                state: 0,
                state_name: String::new(),
                sum,
                off: (sum - 1.0).abs(),
                tolerance: FILE_ROW_TOLERANCE,
            })
        })?;
        Ok(Pomdp::new(PomdpParts {
            discount,
            state_names,
            action_names,
            observation_names,
            transitions,
            observations: obs,
            rewards,
            initial,
        })?)
    }
}

/// True when the next tokens begin a new section (`keyword :` or `start include|exclude`).
fn lexer_at_section(lx: &Lexer) -> bool {
    let mut l = lx.clone();
    let t = l.next();
    if t.is_eof() {
        return true;
    }
    if !KEYWORDS.contains(&t.text) {
        return false;
    }
    let n = l.next();
    n.text == ":" || (t.text == "start" && (n.text == "include" || n.text == "exclude"))
}

fn unreachable_spec<T>(t: &Tok) -> Result<T, CassandraError> {
    err(t, "a wildcard is not a start state")
}

/// Parses a model from `.pomdp` text.
pub fn parse(text: &str) -> Result<Pomdp, CassandraError> {
    let p = Parser {
        lx: Lexer {
            s: text,
            pos: 0,
            line: 1,
            line_start: 0,
        },
        discount: None,
        cost: false,
        states: None,
        actions: None,
        observations: None,
        start: None,
        tables: None,
        buf: Vec::new(),
        pairs: Vec::new(),
    };
    p.run()
}

/// Parses raw bytes (plain or gzip-compressed `.pomdp`).
pub fn parse_bytes(bytes: &[u8]) -> Result<Pomdp, CassandraError> {
    let owned;
    let bytes = if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::with_capacity(bytes.len() * 8);
        flate2::read::MultiGzDecoder::new(bytes)
            .read_to_end(&mut out)
            .map_err(|e| CassandraError::Io {
                path: "<gzip stream>".into(),
                error: e,
            })?;
        owned = out;
        &owned[..]
    } else {
        bytes
    };
    match std::str::from_utf8(bytes) {
        Ok(text) => parse(text),
        Err(e) => {
            let at = e.valid_up_to();
            let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1;
            let line_start = bytes[..at]
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(0, |p| p + 1);
            Err(CassandraError::Syntax {
                line,
                column: at - line_start + 1,
                message: "invalid UTF-8".into(),
            })
        }
    }
}

/// Loads a `.pomdp` or `.pomdp.gz` file (gzip is recognised by its magic bytes).
pub fn load(path: impl AsRef<Path>) -> Result<Pomdp, CassandraError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| CassandraError::Io {
        path: path.display().to_string(),
        error: e,
    })?;
    parse_bytes(&bytes)
}

fn is_default_names(names: &[String]) -> bool {
    names.iter().enumerate().all(|(i, n)| *n == i.to_string())
}

/// Writes a model in the `.pomdp` format. Every stored probability and nonzero reward is
/// written as a single entry (`T: a : s : s' p`), with shortest round-trip number formatting, so
/// that reading the text back yields the same model.
#[allow(clippy::needless_range_loop)] // (action, state) indices name the entries
pub fn write<W: Write>(model: &Pomdp, out: W) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(out);
    writeln!(w, "# written by sarp-pomdp")?;
    writeln!(w, "discount: {}", model.discount())?;
    writeln!(w, "values: reward")?;
    for (kw, names) in [
        ("states", model.state_names()),
        ("actions", model.action_names()),
        ("observations", model.observation_names()),
    ] {
        if is_default_names(names) {
            writeln!(w, "{kw}: {}", names.len())?;
        } else {
            write!(w, "{kw}:")?;
            for n in names {
                write!(w, " {n}")?;
            }
            writeln!(w)?;
        }
    }
    write!(w, "start:")?;
    let b0 = model.initial_belief().to_dense();
    for v in b0 {
        write!(w, " {v}")?;
    }
    writeln!(w)?;
    let (sn, an, on) = (
        model.state_names(),
        model.action_names(),
        model.observation_names(),
    );
    for a in 0..model.num_actions() {
        let t = model.transition(a);
        for s in 0..model.num_states() {
            let (ix, vs) = t.row(s);
            for (&c, &v) in ix.iter().zip(vs) {
                writeln!(w, "T: {} : {} : {} {}", an[a], sn[s], sn[c as usize], v)?;
            }
        }
    }
    for a in 0..model.num_actions() {
        let o = model.observation(a);
        for s in 0..model.num_states() {
            let (ix, vs) = o.row(s);
            for (&c, &v) in ix.iter().zip(vs) {
                writeln!(w, "O: {} : {} : {} {}", an[a], sn[s], on[c as usize], v)?;
            }
        }
    }
    for a in 0..model.num_actions() {
        for (s, &r) in model.rewards(a).iter().enumerate() {
            if r != 0.0 {
                writeln!(w, "R: {} : {} : * : * {}", an[a], sn[s], r)?;
            }
        }
    }
    w.flush()
}

/// The `.pomdp` text of a model.
pub fn to_string(model: &Pomdp) -> String {
    let mut buf = Vec::new();
    write(model, &mut buf).expect("writing to a Vec cannot fail");
    String::from_utf8(buf).expect("the writer emits UTF-8")
}
