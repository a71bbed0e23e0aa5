//! A dense dual active-set solver (Goldfarb–Idnani) for the small strictly convex QPs of the safety
//! filter (21):
//!
//! ```text
//! minimize   ½ (u − u_ref)ᵀ Q (u − u_ref)
//! s.t.       aᵣ · u ≥ bᵣ,   r = 1..M
//! ```
//!
//! with `Q` symmetric positive definite, a handful of variables (2–6) and up to a few hundred rows
//! (the input box enters as `2m` rows). The method (D. Goldfarb, A. Idnani, *A numerically stable
//! dual method for solving strictly convex quadratic programs*, Math. Programming 27, 1983) starts at
//! the unconstrained minimizer `u_ref` and adds the most violated row at a time, keeping the active
//! set's multipliers non-negative; the active normals are held in the factorization
//! `J = L⁻ᵀ Q₁`, `R` (`Q = L Lᵀ`, `L⁻¹ N = Q₁ R`) updated by Givens rotations. It ends with the exact
//! minimizer (to rounding) or with a row that no step can satisfy, which proves infeasibility.
//!
//! **Tolerances.** Rows are scaled to unit norm. A row counts as violated when its scaled residual
//! `(a·u − b)/‖a‖` is below `−FEASIBILITY_TOL` (`1e-10`), so a solution satisfies every row to
//! `1e-10 ‖a‖`. A problem is declared infeasible when a violated row's normal lies in the span of the
//! active normals (to `DEPENDENCE_TOL` relative) and no active multiplier can be released: then the
//! dual is unbounded (Goldfarb–Idnani, Theorem 1). A problem whose rows can only be met to within
//! `1e-10` is therefore reported feasible; one that misses by more is infeasible. A row with `‖a‖`
//! below `ZERO_ROW` is `0 ≥ b`: infeasible if `b > FEASIBILITY_TOL`, else dropped.
//!
//! The solver keeps its factor of `Q` and every buffer between solves: after the first solve with
//! the largest number of rows, a solve allocates nothing.

/// Scaled residual below which a row counts as violated.
pub const FEASIBILITY_TOL: f64 = 1e-10;

/// Relative size of the part of a normal outside the active normals' span below which the normal
/// counts as linearly dependent on them.
pub const DEPENDENCE_TOL: f64 = 1e-12;

/// Rows with a coefficient norm below this are treated as `0 · u ≥ b`.
pub const ZERO_ROW: f64 = 1e-14;

/// The outcome of a dense QP solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DenseQpStatus {
    /// Solved; the minimizer is in the output.
    Solved,
    /// No point satisfies the rows.
    Infeasible,
    /// The iteration limit was hit (a numerical breakdown; not seen in validation).
    IterationLimit,
}

/// The solver: `Q`'s factor and the workspace, built once for `n` variables.
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n: usize,
    /// `Q`, row-major.
    q: Vec<f64>,
    /// `J₀ = L⁻ᵀ`, row-major (`Q = L Lᵀ`).
    j0: Vec<f64>,
    /// `J`, row-major `n × n`.
    j: Vec<f64>,
    /// `R`, row-major `n × n`, upper triangular in its first `q` columns.
    r: Vec<f64>,
    /// Scaled rows, row-major `M × n`, and their right-hand sides.
    a: Vec<f64>,
    b: Vec<f64>,
    /// Active rows and their multipliers.
    active: Vec<usize>,
    mult: Vec<f64>,
    /// Whether each row is active.
    is_active: Vec<bool>,
    x: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    step_r: Vec<f64>,
    np: Vec<f64>,
}

impl ActiveSetQp {
    /// A solver for `n` variables with weight `q` (row-major `n × n`, symmetric positive definite).
    /// Returns `None` if `q` is not positive definite.
    pub fn new(n: usize, q: &[f64]) -> Option<Self> {
        assert_eq!(q.len(), n * n, "Q must be n × n");
        let l = cholesky(n, q)?;
        // J₀ = L⁻ᵀ: column i of L⁻¹ solves L y = eᵢ; J₀[(k, i)] = L⁻¹[(i, k)].
        let mut j0 = vec![0.0; n * n];
        for i in 0..n {
            // Row i of L⁻¹ is built by forward substitution on Lᵀ's structure: solve L y = e_c for
            // each column c and store y transposed.
            let mut y = vec![0.0; n];
            for r in 0..n {
                let mut s = if r == i { 1.0 } else { 0.0 };
                for k in 0..r {
                    s -= l[r * n + k] * y[k];
                }
                y[r] = s / l[r * n + r];
            }
            // y = L⁻¹ eᵢ is column i of L⁻¹, i.e. row i of L⁻ᵀ.
            j0[i * n..(i + 1) * n].copy_from_slice(&y);
        }
        Some(ActiveSetQp {
            n,
            q: q.to_vec(),
            j0,
            j: vec![0.0; n * n],
            r: vec![0.0; n * n],
            a: Vec::new(),
            b: Vec::new(),
            active: Vec::with_capacity(n),
            mult: Vec::with_capacity(n),
            is_active: Vec::new(),
            x: vec![0.0; n],
            d: vec![0.0; n],
            z: vec![0.0; n],
            step_r: vec![0.0; n],
            np: vec![0.0; n],
        })
    }

    /// Number of variables.
    pub fn dim(&self) -> usize {
        self.n
    }

    /// The weight `Q`, row-major.
    pub fn weight(&self) -> &[f64] {
        &self.q
    }

    /// Removes all rows (keeping their buffers).
    pub fn clear(&mut self) {
        self.a.clear();
        self.b.clear();
    }

    /// Adds `a · u ≥ b`. Returns `false` if the row is `0 · u ≥ b` with `b > FEASIBILITY_TOL`, which
    /// no `u` satisfies (the row is not stored; the caller reports infeasibility).
    pub fn add_row(&mut self, a: &[f64], b: f64) -> bool {
        debug_assert_eq!(a.len(), self.n);
        let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < ZERO_ROW {
            return b <= FEASIBILITY_TOL;
        }
        self.a.extend(a.iter().map(|v| v / norm));
        self.b.push(b / norm);
        true
    }

    /// Adds the box `lower ≤ u ≤ upper` as `2n` rows.
    pub fn add_bounds(&mut self, lower: &[f64], upper: &[f64]) {
        let n = self.n;
        for (j, (&lo, &hi)) in lower.iter().zip(upper).enumerate() {
            for (sign, b) in [(1.0, lo), (-1.0, -hi)] {
                self.a
                    .extend((0..n).map(|i| if i == j { sign } else { 0.0 }));
                self.b.push(b);
            }
        }
    }

    /// Solves from the unconstrained minimizer `u_ref`, writing the minimizer into `u` when solved
    /// (`u` is left untouched otherwise).
    pub fn solve(&mut self, u_ref: &[f64], u: &mut [f64]) -> DenseQpStatus {
        let (n, rows) = (self.n, self.b.len());
        self.x.copy_from_slice(u_ref);
        self.j.copy_from_slice(&self.j0);
        self.active.clear();
        self.mult.clear();
        self.is_active.clear();
        self.is_active.resize(rows, false);
        let max_iter = 10 * (rows + n) + 10;
        for _ in 0..max_iter {
            // Step 1: the most violated row.
            let Some(p) = self.most_violated() else {
                u.copy_from_slice(&self.x);
                return DenseQpStatus::Solved;
            };
            if !self.satisfy(p, max_iter) {
                return DenseQpStatus::Infeasible;
            }
        }
        DenseQpStatus::IterationLimit
    }

    /// The inactive row with the most negative scaled residual below `−FEASIBILITY_TOL`.
    fn most_violated(&self) -> Option<usize> {
        let n = self.n;
        let mut worst = (None, -FEASIBILITY_TOL);
        for (i, (row, &b)) in self.a.chunks_exact(n).zip(&self.b).enumerate() {
            if self.is_active[i] {
                continue;
            }
            let s = dot(row, &self.x) - b;
            if s < worst.1 {
                worst = (Some(i), s);
            }
        }
        worst.0
    }

    /// Step 2 for row `p`: steps until `p` is satisfied and active. Returns `false` when the dual is
    /// unbounded (the problem is infeasible).
    fn satisfy(&mut self, p: usize, max_iter: usize) -> bool {
        let n = self.n;
        self.np.copy_from_slice(&self.a[p * n..(p + 1) * n]);
        let mut mult_p = 0.0;
        for _ in 0..max_iter {
            let q = self.active.len();
            self.directions();
            // Partial (dual) step: the first active multiplier to reach zero.
            let mut t1 = f64::INFINITY;
            let mut drop = None;
            for k in 0..q {
                if self.step_r[k] > 0.0 {
                    let t = self.mult[k] / self.step_r[k];
                    if t < t1 {
                        t1 = t;
                        drop = Some(k);
                    }
                }
            }
            // Full (primal) step: the step that makes row p hold with equality.
            let dd: f64 = self.d.iter().map(|v| v * v).sum();
            let d2: f64 = self.d[q..].iter().map(|v| v * v).sum();
            let dependent = d2 <= DEPENDENCE_TOL * DEPENDENCE_TOL * dd.max(f64::MIN_POSITIVE);
            let zn = dot(&self.z, &self.np);
            let s_p = dot(&self.np, &self.x) - self.b[p];
            let t2 = if dependent || zn <= 0.0 {
                f64::INFINITY
            } else {
                -s_p / zn
            };
            let t = t1.min(t2);
            if t == f64::INFINITY {
                return false;
            }
            if t2.is_finite() {
                for (x, z) in self.x.iter_mut().zip(&self.z) {
                    *x += t * z;
                }
            }
            for k in 0..q {
                self.mult[k] -= t * self.step_r[k];
            }
            mult_p += t;
            if t2 <= t1 {
                self.add_active(p, mult_p);
                return true;
            }
            self.drop_active(drop.expect("a finite partial step has a row"));
        }
        false
    }

    /// `d = Jᵀ n_p`, the primal direction `z = J₂ d₂` and the dual direction `r = R⁻¹ d₁`.
    fn directions(&mut self) {
        let (n, q) = (self.n, self.active.len());
        for c in 0..n {
            self.d[c] = (0..n).map(|i| self.j[i * n + c] * self.np[i]).sum();
        }
        for i in 0..n {
            self.z[i] = (q..n).map(|c| self.j[i * n + c] * self.d[c]).sum();
        }
        for i in (0..q).rev() {
            let mut s = self.d[i];
            for c in i + 1..q {
                s -= self.r[i * n + c] * self.step_r[c];
            }
            self.step_r[i] = s / self.r[i * n + i];
        }
    }

    /// Adds row `p` (with `d = Jᵀ n_p` current) to the active set: rotates `d[q..]` onto `d[q]` and
    /// appends `d[..=q]` as a column of `R`.
    fn add_active(&mut self, p: usize, mult: f64) {
        let (n, q) = (self.n, self.active.len());
        for c in (q + 1..n).rev() {
            let (cc, ss) = (self.d[c - 1], self.d[c]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            self.d[c] = 0.0;
            let (mut cs, mut sn) = (cc / h, ss / h);
            if cs < 0.0 {
                cs = -cs;
                sn = -sn;
                self.d[c - 1] = -h;
            } else {
                self.d[c - 1] = h;
            }
            let xny = sn / (1.0 + cs);
            for k in 0..n {
                let (t1, t2) = (self.j[k * n + c - 1], self.j[k * n + c]);
                let new = t1 * cs + t2 * sn;
                self.j[k * n + c - 1] = new;
                self.j[k * n + c] = xny * (t1 + new) - t2;
            }
        }
        for i in 0..=q {
            self.r[i * n + q] = self.d[i];
        }
        self.active.push(p);
        self.mult.push(mult);
        self.is_active[p] = true;
    }

    /// Removes the active row at position `l`, restoring `R`'s triangle by Givens rotations that
    /// are applied to `J` as well.
    fn drop_active(&mut self, l: usize) {
        let n = self.n;
        let row = self.active.remove(l);
        self.mult.remove(l);
        self.is_active[row] = false;
        let q = self.active.len();
        // Shift R's columns l+1.. one to the left.
        for c in l..q {
            for i in 0..n {
                self.r[i * n + c] = self.r[i * n + c + 1];
            }
        }
        for c in l..q {
            let (cc, ss) = (self.r[c * n + c], self.r[(c + 1) * n + c]);
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            let (mut cs, mut sn) = (cc / h, ss / h);
            self.r[(c + 1) * n + c] = 0.0;
            if cs < 0.0 {
                self.r[c * n + c] = -h;
                cs = -cs;
                sn = -sn;
            } else {
                self.r[c * n + c] = h;
            }
            let xny = sn / (1.0 + cs);
            for k in c + 1..q {
                let (t1, t2) = (self.r[c * n + k], self.r[(c + 1) * n + k]);
                let new = t1 * cs + t2 * sn;
                self.r[c * n + k] = new;
                self.r[(c + 1) * n + k] = xny * (t1 + new) - t2;
            }
            for k in 0..n {
                let (t1, t2) = (self.j[k * n + c], self.j[k * n + c + 1]);
                let new = t1 * cs + t2 * sn;
                self.j[k * n + c] = new;
                self.j[k * n + c + 1] = xny * (new + t1) - t2;
            }
        }
    }
}

/// The lower Cholesky factor `L` (row-major) of a symmetric matrix, `None` unless positive definite.
fn cholesky(n: usize, a: &[f64]) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if !(s > 0.0 && s.is_finite()) {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
