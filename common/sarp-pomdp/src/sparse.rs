//! Sparse vectors and compressed-row matrices.
//!
//! Beliefs in the benchmark and target-search models touch a handful of states out of thousands,
//! and transition/observation rows have one to a few nonzeros, so every hot loop (Bayes update,
//! point-based backup, sawtooth interpolation) walks index/value arrays instead of dense rows.

use serde::{Deserialize, Serialize};

/// A sparse vector: strictly increasing indices with their (nonzero) values.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SparseVec {
    /// Dimension of the vector (number of states for a belief).
    pub dim: usize,
    /// Strictly increasing indices of the stored entries.
    pub idx: Vec<u32>,
    /// Values, one per index.
    pub val: Vec<f64>,
}

impl SparseVec {
    /// An empty vector of the given dimension.
    pub fn zeros(dim: usize) -> Self {
        SparseVec {
            dim,
            idx: Vec::new(),
            val: Vec::new(),
        }
    }

    /// A vector with a single entry `value` at `index`.
    pub fn unit(dim: usize, index: usize, value: f64) -> Self {
        SparseVec {
            dim,
            idx: vec![index as u32],
            val: vec![value],
        }
    }

    /// Keeps the nonzero entries of a dense slice.
    pub fn from_dense(dense: &[f64]) -> Self {
        let mut v = SparseVec::zeros(dense.len());
        for (i, &x) in dense.iter().enumerate() {
            if x != 0.0 {
                v.idx.push(i as u32);
                v.val.push(x);
            }
        }
        v
    }

    /// The dense form.
    pub fn to_dense(&self) -> Vec<f64> {
        let mut d = vec![0.0; self.dim];
        for (&i, &x) in self.idx.iter().zip(&self.val) {
            d[i as usize] = x;
        }
        d
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.idx.len()
    }

    /// The value at `index` (binary search).
    pub fn get(&self, index: usize) -> f64 {
        match self.idx.binary_search(&(index as u32)) {
            Ok(k) => self.val[k],
            Err(_) => 0.0,
        }
    }

    /// Sum of the entries.
    pub fn sum(&self) -> f64 {
        self.val.iter().sum()
    }

    /// Dot product with a dense vector: the cost is the number of stored entries.
    #[inline]
    pub fn dot(&self, dense: &[f64]) -> f64 {
        let mut acc = 0.0;
        for (&i, &x) in self.idx.iter().zip(&self.val) {
            acc += x * dense[i as usize];
        }
        acc
    }

    /// Multiplies every entry by `factor`.
    pub fn scale(&mut self, factor: f64) {
        for x in &mut self.val {
            *x *= factor;
        }
    }

    /// Iterates over (index, value).
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.idx
            .iter()
            .zip(&self.val)
            .map(|(&i, &x)| (i as usize, x))
    }
}

/// A compressed-sparse-row matrix of f64.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Csr {
    rows: usize,
    cols: usize,
    ptr: Vec<usize>,
    idx: Vec<u32>,
    val: Vec<f64>,
}

impl Csr {
    /// Builds from rows of (column, value) pairs; each row must have strictly increasing columns
    /// (the caller guarantees this, the model validation checks ranges).
    pub fn from_rows(cols: usize, rows: Vec<Vec<(u32, f64)>>) -> Self {
        let nnz = rows.iter().map(Vec::len).sum();
        let mut m = Csr {
            rows: rows.len(),
            cols,
            ptr: Vec::with_capacity(rows.len() + 1),
            idx: Vec::with_capacity(nnz),
            val: Vec::with_capacity(nnz),
        };
        m.ptr.push(0);
        for row in rows {
            for (c, v) in row {
                m.idx.push(c);
                m.val.push(v);
            }
            m.ptr.push(m.idx.len());
        }
        m
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.idx.len()
    }

    /// Columns and values of row `r`.
    #[inline]
    pub fn row(&self, r: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.ptr[r], self.ptr[r + 1]);
        (&self.idx[a..b], &self.val[a..b])
    }

    /// The entry at (r, c), zero when not stored.
    pub fn get(&self, r: usize, c: usize) -> f64 {
        let (ix, vs) = self.row(r);
        match ix.binary_search(&(c as u32)) {
            Ok(k) => vs[k],
            Err(_) => 0.0,
        }
    }

    /// `out = M x` for a dense `x`.
    #[inline]
    pub fn mul_dense(&self, x: &[f64], out: &mut [f64]) {
        for (r, o) in out.iter_mut().enumerate().take(self.rows) {
            let (ix, vs) = self.row(r);
            let mut acc = 0.0;
            for (&c, &v) in ix.iter().zip(vs) {
                acc += v * x[c as usize];
            }
            *o = acc;
        }
    }
}
