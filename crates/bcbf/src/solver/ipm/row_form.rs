//! The program in the solver's row form: row `r` is `a_r · z + s_r = b_r`, the rows grouped by
//! cone ([`Cones`]), and a column-major copy of a block of rows for the transposed products.

/// A program in row form: row `r` is `a_r · z + s_r = b_r`.
#[derive(Debug, Default, Clone)]
pub struct Rows {
    /// Start of each row in `cols`/`vals` (`rows + 1` entries).
    pub ptr: Vec<usize>,
    /// Column of each entry, strictly increasing within a row.
    pub cols: Vec<usize>,
    /// Value of each entry.
    pub vals: Vec<f64>,
    /// Right-hand side.
    pub b: Vec<f64>,
}

impl Rows {
    /// Clears, keeping allocations.
    pub fn clear(&mut self) {
        self.ptr.clear();
        self.ptr.push(0);
        self.cols.clear();
        self.vals.clear();
        self.b.clear();
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.b.len()
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.b.is_empty()
    }

    /// Appends a row from `(column, value)` pairs (repeated columns add up; the pairs are sorted in
    /// place) and its right-hand side.
    pub fn push(&mut self, terms: &mut [(usize, f64)], b: f64) {
        terms.sort_unstable_by_key(|t| t.0);
        let start = self.cols.len();
        for &(j, v) in terms.iter() {
            if self.cols.len() > start && *self.cols.last().expect("non-empty") == j {
                *self.vals.last_mut().expect("non-empty") += v;
            } else {
                self.cols.push(j);
                self.vals.push(v);
            }
        }
        self.ptr.push(self.cols.len());
        self.b.push(b);
    }

    pub(super) fn row(&self, r: usize) -> (&[usize], &[f64]) {
        let (a, e) = (self.ptr[r], self.ptr[r + 1]);
        (&self.cols[a..e], &self.vals[a..e])
    }
}

/// The cones: `eq` zero-cone rows, then `nonneg` nonnegative rows, then second-order cones of the
/// given dimensions (`(t, x)` with `t ≥ ‖x‖`).
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Cones {
    /// Zero-cone rows.
    pub eq: usize,
    /// Nonnegative rows.
    pub nonneg: usize,
    /// Second-order cone dimensions.
    pub socs: Vec<usize>,
}

/// A column-major copy of a block of consecutive rows, so that products `Mᵀx` are gathers (one
/// sum per column) rather than scatters over the rows.
#[derive(Debug, Default)]
pub(super) struct Columns {
    /// Start of each column in `row`/`val` (`n + 1` entries).
    ptr: Vec<usize>,
    /// Row of each entry, relative to the block's first row.
    row: Vec<usize>,
    /// Value of each entry.
    val: Vec<f64>,
    /// Position in `val` of each entry of the block, in row order.
    pos: Vec<usize>,
}

impl Columns {
    /// Lays out the columns of rows `r0..r1` of a program with `n` variables.
    pub(super) fn build(&mut self, n: usize, rows: &Rows, r0: usize, r1: usize) {
        let (e0, e1) = (rows.ptr[r0], rows.ptr[r1]);
        self.ptr.clear();
        self.ptr.resize(n + 1, 0);
        for &j in &rows.cols[e0..e1] {
            self.ptr[j + 1] += 1;
        }
        for j in 0..n {
            self.ptr[j + 1] += self.ptr[j];
        }
        let mut next = self.ptr[..n].to_vec();
        self.row.clear();
        self.row.resize(e1 - e0, 0);
        self.pos.clear();
        for r in r0..r1 {
            for &j in rows.row(r).0 {
                self.row[next[j]] = r - r0;
                self.pos.push(next[j]);
                next[j] += 1;
            }
        }
        self.val.resize(e1 - e0, 0.0);
    }

    /// Copies the values of rows `r0..` (the block it was built for).
    pub(super) fn load(&mut self, rows: &Rows, r0: usize) {
        let vals = &rows.vals[rows.ptr[r0]..];
        for (&p, &v) in self.pos.iter().zip(vals) {
            self.val[p] = v;
        }
    }

    /// `out += sign · Mᵀx` (`sign` ±1).
    pub(super) fn add_t(&self, x: &[f64], sign: f64, out: &mut [f64]) {
        for (o, w) in out.iter_mut().zip(self.ptr.windows(2)) {
            let (rows, vals) = (&self.row[w[0]..w[1]], &self.val[w[0]..w[1]]);
            let sum: f64 = rows.iter().zip(vals).map(|(&r, &v)| v * x[r]).sum();
            *o += sign * sum;
        }
    }
}

/// `out[k] = a_{r0 + k} · x` for the rows `r0..r0 + out.len()`.
pub(super) fn rows_times(rows: &Rows, r0: usize, x: &[f64], out: &mut [f64]) {
    let ptr = &rows.ptr[r0..r0 + out.len() + 1];
    for (o, w) in out.iter_mut().zip(ptr.windows(2)) {
        let (cols, vals) = (&rows.cols[w[0]..w[1]], &rows.vals[w[0]..w[1]]);
        *o = cols.iter().zip(vals).map(|(&j, &v)| v * x[j]).sum();
    }
}
