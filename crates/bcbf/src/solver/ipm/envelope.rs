//! The reduced system's `LDLᵀ` factorization in envelope (profile) storage: each row of the
//! permuted matrix holds its entries from its first nonzero column to the diagonal, so the fill of a
//! banded matrix (the stages of an MPC, ordered by [`super::ordering`]) stays inside the band.
//! The factorization's updates are listed once per structure as flat offsets, and a factor whose
//! leading rows are unchanged is recomputed only from the first changed row.

/// An `LDLᵀ` factorization in envelope storage of a symmetric matrix with a fixed ordering.
#[derive(Debug, Default)]
pub(super) struct Envelope {
    /// `perm[new] = old`.
    pub(super) perm: Vec<usize>,
    /// `iperm[old] = new`.
    pub(super) iperm: Vec<usize>,
    /// First column of each (permuted) row's envelope.
    pub(super) first: Vec<usize>,
    /// Start of each row in `val`; the row holds columns `first[i]..=i`.
    pub(super) start: Vec<usize>,
    pub(super) val: Vec<f64>,
    pub(super) d: Vec<f64>,
    /// `1 / d`.
    pub(super) dinv: Vec<f64>,
    /// The sign each pivot must have (+1 for variables, −1 for equality multipliers).
    pub(super) sign: Vec<f64>,
    /// The factorization's updates `val[t] −= val[a..a+len] · val[b..b+len]` as `[a, b, len, t]`,
    /// in order, and where each row's updates start (set by [`Envelope::plan`]).
    ops: Vec<[u32; 4]>,
    ops_ptr: Vec<usize>,
}

impl Envelope {
    /// Offset of entry `(i, j)` (permuted indices) in `val`.
    #[inline]
    fn at(&self, i: usize, j: usize) -> usize {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        debug_assert!(j >= self.first[i]);
        self.start[i] + j - self.first[i]
    }

    /// Offset of the entry of original indices `(a, b)`.
    #[inline]
    pub(super) fn at_orig(&self, a: usize, b: usize) -> usize {
        self.at(self.iperm[a], self.iperm[b])
    }

    /// Lays out the envelope of a matrix of `n` variables and the multipliers after them, with
    /// the adjacency `adj` (by original index), in the ordering `order` (`order[new] = old`), and
    /// lists its factorization's updates.
    pub(super) fn lay_out(&mut self, order: &[usize], adj: &[Vec<usize>], n: usize) {
        let nk = order.len();
        self.perm.clear();
        self.perm.extend_from_slice(order);
        self.iperm.resize(nk, 0);
        for (new, &old) in order.iter().enumerate() {
            self.iperm[old] = new;
        }
        self.first.clear();
        self.first.extend(0..nk);
        for (old, list) in adj.iter().enumerate() {
            let i = self.iperm[old];
            for &u in list {
                let j = self.iperm[u];
                if j < i && j < self.first[i] {
                    self.first[i] = j;
                }
            }
        }
        self.start.clear();
        let mut total = 0;
        for i in 0..nk {
            self.start.push(total);
            total += i - self.first[i] + 1;
        }
        self.val.resize(total, 0.0);
        self.d.resize(nk, 0.0);
        self.dinv.resize(nk, 0.0);
        self.sign.clear();
        self.sign.resize(nk, 0.0);
        for (old, &new) in self.iperm.iter().enumerate() {
            self.sign[new] = if old < n { 1.0 } else { -1.0 };
        }
        self.plan();
    }

    /// Lists the updates of the factorization for the current envelope (once per structure), so
    /// that [`Envelope::factor`] runs through flat offsets instead of recomputing them per entry.
    fn plan(&mut self) {
        self.ops.clear();
        self.ops_ptr.clear();
        for i in 0..self.first.len() {
            self.ops_ptr.push(self.ops.len());
            let (fi, ri) = (self.first[i], self.start[i]);
            for j in fi..i {
                let (fj, rj) = (self.first[j], self.start[j]);
                let k0 = fi.max(fj);
                // Rows whose envelopes do not overlap before column j update nothing.
                if k0 < j {
                    let op = [ri + k0 - fi, rj + k0 - fj, j - k0, ri + j - fi];
                    self.ops.push(op.map(|v| v as u32));
                }
            }
        }
        self.ops_ptr.push(self.ops.len());
    }

    /// Factors rows `from..` in place (all of them from 0), the rows before them holding the
    /// factor of a matrix whose leading rows are those of this one (a left-looking factorization's
    /// row depends only on the matrix's row and the factor's earlier rows); pivots of the wrong
    /// sign or too small are replaced by `±reg`.
    pub(super) fn factor_from(&mut self, from: usize, reg: f64) -> usize {
        let Envelope {
            first,
            start,
            val,
            d: diag_d,
            dinv,
            sign,
            ops,
            ops_ptr,
            ..
        } = self;
        let n = first.len();
        let mut bumped = 0;
        for i in from..n {
            let (fi, ri) = (first[i], start[i]);
            // Rows before i are final (L, unit diagonal implied); row i holds L D until scaled.
            for op in &ops[ops_ptr[i]..ops_ptr[i + 1]] {
                let [a, b, len, t] = op.map(|v| v as usize);
                let update = dot(&val[a..a + len], &val[b..b + len]);
                val[t] -= update;
            }
            let row_i = &mut val[ri..=ri + i - fi];
            let (row, diag) = row_i.split_at_mut(i - fi);
            let mut d = diag[0];
            for (t, &dk) in row.iter_mut().zip(&dinv[fi..i]) {
                let l = *t * dk;
                d -= *t * l;
                *t = l;
            }
            if d * sign[i] <= reg {
                d = sign[i] * reg;
                bumped += 1;
            }
            diag_d[i] = d;
            dinv[i] = 1.0 / d;
        }
        bumped
    }

    /// Solves `LDLᵀ x = b` in place (`x` in original order), with `work` of the same length.
    pub(super) fn solve(&self, x: &mut [f64], work: &mut [f64]) {
        let n = self.first.len();
        for (w, &p) in work.iter_mut().zip(&self.perm) {
            *w = x[p];
        }
        for i in 0..n {
            let (fi, ri) = (self.first[i], self.start[i]);
            let row = &self.val[ri..ri + i - fi];
            let (head, tail) = work[fi..=i].split_at_mut(i - fi);
            tail[0] -= dot(row, head);
        }
        for (w, d) in work.iter_mut().zip(&self.dinv) {
            *w *= d;
        }
        for i in (0..n).rev() {
            let (fi, ri) = (self.first[i], self.start[i]);
            let row = &self.val[ri..ri + i - fi];
            let (head, tail) = work[fi..=i].split_at_mut(i - fi);
            let xi = tail[0];
            for (v, l) in head.iter_mut().zip(row) {
                *v -= l * xi;
            }
        }
        for (w, &p) in work.iter().zip(&self.perm) {
            x[p] = *w;
        }
    }
}

/// `aᵀb` for slices of one length.
#[inline]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
