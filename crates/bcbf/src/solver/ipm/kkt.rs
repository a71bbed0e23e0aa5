//! The reduced KKT system. Each Newton system eliminates the cone rows `G` (`dy = W²(G dz − …)`),
//!
//! ```text
//! [ P + GᵀW²G   Aₑᵀ ] [dz ]   [ −r_d − Gᵀ(W² r_p + W v) ]
//! [ Aₑ          0   ] [dyₑ] = [ −r_e                    ]
//! ```
//!
//! a quasi-definite system of `n + mₑ` unknowns, assembled into the envelope from a template (`P`,
//! the static regularization, `Aₑ`) and each cone row's (each cone's clique's) contributions at
//! offsets found once per structure. A small static regularization keeps every pivot's sign; it is
//! removed by iterative refinement on the *full* system `[P Aₑᵀ Gᵀ; Aₑ 0 0; G 0 −W⁻²]`, with the
//! reduced factor as its solver: refining the reduced system alone leaves the error of `dz` to be
//! multiplied by `W²` (up to 1e12 near the solution) in `dy`.

use super::cones::{Scale, SocScale};
use super::row_form::{rows_times, Cones, Rows};
use super::Ipm;

/// Static regularization of the variables' pivots.
const STATIC_REG: f64 = 1e-8;
/// Static regularization of the equality multipliers' pivots.
const STATIC_REG_EQ: f64 = 1e-11;
/// Pivots of the wrong sign or smaller than this are replaced by it.
const DYNAMIC_REG: f64 = 1e-13;
/// Iterative refinement as Clarabel's: at most 10 corrections, stopping at an error of
/// `1e-12 + 1e-13 · scale` or when a correction improves the error by less than 5×.
pub(super) const REFINE_STEPS: usize = 10;
pub(super) const REFINE_ABS: f64 = 1e-12;
pub(super) const REFINE_REL: f64 = 1e-13;
pub(super) const REFINE_RATIO: f64 = 5.0;

impl Ipm {
    /// The envelope offsets of every contribution to the reduced matrix: each nonnegative row's
    /// pairs of entries and each cone's clique (`pairs`, `pair_ptr`, and their largest offsets
    /// `pair_last`), `P`'s and the multipliers' diagonal (`diag_pos`) and `Aₑ`'s entries
    /// (`eq_pos`); sizes the template.
    pub(super) fn locate_contributions(&mut self, n: usize, rows: &Rows, cones: &Cones) {
        let me = cones.eq;
        let env = &self.env;
        self.pairs.clear();
        self.pair_ptr.clear();
        self.pair_ptr.push(0);
        for r in me..me + cones.nonneg {
            let cols = rows.row(r).0;
            for (a, &ca) in cols.iter().enumerate() {
                for &cb in &cols[..=a] {
                    self.pairs.push(env.at_orig(ca, cb));
                }
            }
            self.pair_ptr.push(self.pairs.len());
        }
        for c in 0..cones.socs.len() {
            let cl = &self.clique[self.clique_ptr[c]..self.clique_ptr[c + 1]];
            for (a, &ca) in cl.iter().enumerate() {
                for &cb in &cl[..=a] {
                    self.pairs.push(env.at_orig(ca, cb));
                }
            }
            self.pair_ptr.push(self.pairs.len());
        }
        self.pair_last.clear();
        self.pair_last.extend(
            self.pair_ptr
                .windows(2)
                .map(|w| self.pairs[w[0]..w[1]].iter().copied().max().unwrap_or(0)),
        );
        self.diag_pos.clear();
        self.diag_pos.extend((0..n + me).map(|v| env.at_orig(v, v)));
        self.eq_pos.clear();
        for r in 0..me {
            for &j in rows.row(r).0 {
                self.eq_pos.push(env.at_orig(n + r, j));
            }
        }
        self.template.resize(env.val.len(), 0.0);
    }

    /// Sizes the workspace for the program and loads its constant parts: the reduced matrix's
    /// template (`P`, the regularization, `Aₑ`) and the column-major copies of the rows.
    pub(super) fn load(&mut self, p_diag: &[f64], rows: &Rows, cones: &Cones) {
        let n = p_diag.len();
        let me = cones.eq;
        let mc = rows.len() - me;
        self.resize(n, me, mc, cones.socs.len());
        self.p.clear();
        self.p.extend_from_slice(p_diag);
        self.template.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..n {
            self.template[self.diag_pos[j]] = p_diag[j] + STATIC_REG;
        }
        for r in 0..me {
            self.template[self.diag_pos[n + r]] = -STATIC_REG_EQ;
        }
        let mut k = 0;
        for r in 0..me {
            for &v in rows.row(r).1 {
                self.template[self.eq_pos[k]] += v;
                k += 1;
            }
        }
        self.all_cols.load(rows, 0);
        self.stacked.resize(me + mc, 0.0);
        self.cone_cols.load(rows, me);
    }

    /// Assembles `P + GᵀW²G` (+ regularization) and `Aₑ` and factors it.
    pub(super) fn factor_kkt(&mut self, rows: &Rows, cones: &Cones) -> bool {
        self.counters.factorizations += 1;
        self.assemble::<false>(rows, cones, 0);
        self.env.factor_from(0, DYNAMIC_REG);
        self.env.d.iter().all(|d| d.is_finite())
    }

    /// [`Ipm::factor_kkt`] after the weights of the nonnegative rows in `changed` and the blocks of
    /// the cones in `cones_changed` changed, and nothing else since the last factorization: only
    /// the factor's rows from the first one those rows and cones touch are recomputed (the result
    /// is the same as a whole factorization's).
    pub(super) fn refactor_rows(&mut self, rows: &Rows, cones: &Cones) -> bool {
        let me = cones.eq;
        let cliques = (self.cones_changed.iter())
            .flat_map(|&c| &self.clique[self.clique_ptr[c]..self.clique_ptr[c + 1]]);
        let from = (self.changed.iter())
            .flat_map(|&r| rows.row(me + r).0)
            .chain(cliques)
            .map(|&j| self.env.iperm[j])
            .min();
        let Some(from) = from else {
            return true;
        };
        self.counters.partial_factorizations += 1;
        self.assemble::<true>(rows, cones, self.env.start[from]);
        self.env.factor_from(from, DYNAMIC_REG);
        self.env.d[from..].iter().all(|d| d.is_finite())
    }

    /// The reduced matrix for the current scaling, into the envelope: all of it, or (`PARTIAL`)
    /// its entries from offset `s0` on (the envelope's rows are stored one after the other, so
    /// those are whole rows, and the entries before them are left as they are).
    fn assemble<const PARTIAL: bool>(&mut self, rows: &Rows, cones: &Cones, s0: usize) {
        if PARTIAL {
            self.env.val[s0..].copy_from_slice(&self.template[s0..]);
        } else {
            self.env.val.copy_from_slice(&self.template);
        }
        self.add_row_blocks::<PARTIAL>(rows, cones, s0);
        self.add_cone_blocks::<PARTIAL>(rows, cones, s0);
    }

    /// Adds `w_r² a_r a_rᵀ` of every nonnegative row `r` (see [`Ipm::assemble`] for `PARTIAL`).
    fn add_row_blocks<const PARTIAL: bool>(&mut self, rows: &Rows, cones: &Cones, s0: usize) {
        let me = cones.eq;
        // Local slices: stores into the matrix then need no reload of the other fields.
        let val = &mut self.env.val[..];
        let (pairs, pair_ptr, w) = (&self.pairs[..], &self.pair_ptr[..], &self.w[..]);
        let keep = |p: usize| !PARTIAL || p >= s0;
        for r in 0..cones.nonneg {
            let w2 = w[r] * w[r];
            if w2 == 0.0 || (PARTIAL && self.pair_last[r] < s0) {
                continue;
            }
            let vals = rows.row(me + r).1;
            let mut pos = pairs[pair_ptr[r]..pair_ptr[r + 1]].iter();
            for (a, &va) in vals.iter().enumerate() {
                let wa = w2 * va;
                for (&vb, &p) in vals[..=a].iter().zip(&mut pos) {
                    if keep(p) {
                        val[p] += wa * vb;
                    }
                }
            }
        }
    }

    /// Adds every second-order cone's block `G_cᵀ M G_c` (see [`SocScale`]; [`Ipm::assemble`] for
    /// `PARTIAL`).
    fn add_cone_blocks<const PARTIAL: bool>(&mut self, rows: &Rows, cones: &Cones, s0: usize) {
        let (me, ml) = (cones.eq, cones.nonneg);
        let val = &mut self.env.val[..];
        let (pairs, pair_ptr) = (&self.pairs[..], &self.pair_ptr[..]);
        let keep = |p: usize| !PARTIAL || p >= s0;
        let mut r0 = ml;
        let mut e0 = 0;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let SocScale {
                uu, jj, tangent, ..
            } = self.soc[c];
            let e1 = e0 + rows.ptr[me + r0 + dim] - rows.ptr[me + r0];
            if (uu == 0.0 && jj == 0.0) || (PARTIAL && self.pair_last[ml + c] < s0) {
                (r0, e0) = (r0 + dim, e1);
                continue;
            }
            // Clique matrix G_cᵀ M G_c = uu · uuᵀ − jj · G_cᵀ J G_c, u = G_cᵀ w̄ (and in a
            // polish + jj (u u₂ᵀ + u₂ uᵀ), u₂ = G_cᵀ J w̄).
            let nc = self.clique_ptr[c + 1] - self.clique_ptr[c];
            let (u, u2, dense) = (
                &mut self.u[..nc],
                &mut self.u2[..nc],
                &mut self.dense[..nc * nc],
            );
            let cone_rows = (me + r0, dim);
            clique_products(
                rows,
                cone_rows,
                &self.w[r0..],
                &self.clique_pos[e0..],
                u,
                u2,
                dense,
            );
            let mut pos = pairs[pair_ptr[ml + c]..pair_ptr[ml + c + 1]].iter();
            for a in 0..nc {
                let (ua, row) = (uu * u[a], &dense[a * nc..=a * nc + a]);
                if tangent {
                    let (ja, j2a) = (jj * u[a], jj * u2[a]);
                    for (((&ub, &u2b), &g), &p) in
                        u[..=a].iter().zip(&u2[..=a]).zip(row).zip(&mut pos)
                    {
                        if keep(p) {
                            val[p] += ua * ub + jj * g + ja * u2b + j2a * ub;
                        }
                    }
                    continue;
                }
                for ((&ub, &g), &p) in u[..=a].iter().zip(row).zip(&mut pos) {
                    if keep(p) {
                        val[p] += ua * ub + jj * g;
                    }
                }
            }
            (r0, e0) = (r0 + dim, e1);
        }
    }

    /// Solves the full system `[P Aₑᵀ Gᵀ; Aₑ 0 0; G 0 −W⁻²] (x, xₑ, x_y) = (b₁, b₂, b₃)` for the
    /// right-hand side in `rhs` (first `n + mₑ`) and `b3`, once through the reduced factorization:
    /// the solution goes to `sol` and `ysol`.
    pub(super) fn solve_full_once(&mut self, rows: &Rows, cones: &Cones) {
        let me = cones.eq;
        let n = self.z.len();
        // Reduced rhs: b₁ + GᵀW² b₃.
        let mut t1 = std::mem::take(&mut self.t1);
        self.apply_w(cones, &self.b3, &mut t1, Scale::W2);
        self.sol.copy_from_slice(&self.rhs);
        self.cone_cols.add_t(&t1, 1.0, &mut self.sol[..n]);
        self.env.solve(&mut self.sol, &mut self.work);
        // x_y = W²(G x − b₃).
        rows_times(rows, me, &self.sol, &mut self.gsol);
        for ((t, &g), &b) in t1.iter_mut().zip(&self.gsol).zip(&self.b3) {
            *t = g - b;
        }
        let mut ysol = std::mem::take(&mut self.ysol);
        self.apply_w(cones, &t1, &mut ysol, Scale::W2);
        self.ysol = ysol;
        self.t1 = t1;
    }

    /// Solves the full system with iterative refinement; the solution goes to `dz`, `dye`, `dy`.
    pub(super) fn solve_full(&mut self, rows: &Rows, cones: &Cones, max_refine: usize) {
        let n = self.z.len();
        self.solve_full_once(rows, cones);
        self.dz.copy_from_slice(&self.sol[..n]);
        self.dye.copy_from_slice(&self.sol[n..]);
        self.dy.copy_from_slice(&self.ysol);
        self.gdz.copy_from_slice(&self.gsol);
        if max_refine == 0 {
            return;
        }
        // Keep the right-hand side.
        std::mem::swap(&mut self.rhs0, &mut self.rhs);
        std::mem::swap(&mut self.b30, &mut self.b3);
        let scale = self
            .rhs0
            .iter()
            .chain(&self.b30)
            .fold(0.0_f64, |a, v| a.max(v.abs()));
        let mut previous = f64::INFINITY;
        // Each pass computes the residual and, unless it stops, one correction.
        // `G dz` is kept up to date from the solves' `G x` (`gdz`), so a pass gathers `Aₑ dz`,
        // `Aₑᵀ dyₑ` and `Gᵀ dy` only.
        for _ in 0..max_refine + 1 {
            // Residuals of the full system into rhs and b3.
            let (r1, r2) = self.rhs.split_at_mut(n);
            for (((r, &b), &p), &dz) in r1.iter_mut().zip(&self.rhs0).zip(&self.p).zip(&self.dz) {
                *r = b - p * dz;
            }
            self.stacked[..self.dye.len()].copy_from_slice(&self.dye);
            self.stacked[self.dye.len()..].copy_from_slice(&self.dy);
            self.all_cols.add_t(&self.stacked, -1.0, r1);
            rows_times(rows, 0, &self.dz, r2);
            for (r, &b) in r2.iter_mut().zip(&self.rhs0[n..]) {
                *r = b - *r;
            }
            let mut t2 = std::mem::take(&mut self.t2);
            self.apply_w(cones, &self.dy, &mut t2, Scale::Inv2);
            for (((r, &b), &g), &t) in self.b3.iter_mut().zip(&self.b30).zip(&self.gdz).zip(&t2) {
                *r = b - (g - t);
            }
            self.t2 = t2;
            let err = self.residual_norm();
            if err > previous {
                // The last correction made it worse: undo it.
                self.add_correction(-1.0);
                break;
            }
            if err <= (REFINE_ABS + REFINE_REL * scale).max(self.refine_floor)
                || err > previous / REFINE_RATIO
            {
                break;
            }
            previous = err;
            self.counters.refinements += 1;
            self.solve_full_once(rows, cones);
            self.add_correction(1.0);
        }
    }

    /// Adds `sign` (±1) times the last solve (`sol`, `ysol`, `gsol`) to `dz`, `dye`, `dy`, `gdz`.
    pub(super) fn add_correction(&mut self, sign: f64) {
        let n = self.dz.len();
        for (d, &x) in self.dz.iter_mut().zip(&self.sol[..n]) {
            *d += sign * x;
        }
        for (d, &x) in self.dye.iter_mut().zip(&self.sol[n..]) {
            *d += sign * x;
        }
        for (d, &x) in self.dy.iter_mut().zip(&self.ysol) {
            *d += sign * x;
        }
        for (d, &x) in self.gdz.iter_mut().zip(&self.gsol) {
            *d += sign * x;
        }
    }

    /// The direction for the complementarity right-hand side `v` (in `self.v`): `dz`, `dyₑ`, `ds`, `dy`.
    pub(super) fn direction(&mut self, rows: &Rows, cones: &Cones, max_refine: usize) {
        // b₁ = −r_d, b₂ = −r_e, b₃ = −r_p − W⁻¹v.
        for (b, &r) in self.rhs.iter_mut().zip(self.rd.iter().chain(&self.re)) {
            *b = -r;
        }
        let mut b3 = std::mem::take(&mut self.b3);
        self.apply_w(cones, &self.v, &mut b3, Scale::Inv);
        for (b, rp) in b3.iter_mut().zip(&self.rp) {
            *b = -rp - *b;
        }
        self.b3 = b3;
        self.solve_full(rows, cones, max_refine);
        // ds = −r_p − G dz.
        for ((ds, &rp), &g) in self.ds.iter_mut().zip(&self.rp).zip(&self.gdz) {
            *ds = -rp - g;
        }
    }

    /// `‖(rhs, b3)‖∞`: the size of the full system's residual (or right-hand side) held there.
    pub(super) fn residual_norm(&self) -> f64 {
        self.rhs
            .iter()
            .chain(&self.b3)
            .fold(0.0_f64, |a, v| a.max(v.abs()))
    }
}

/// The products of one cone's rows `r0..r0 + dim` (`cone_rows`) in its clique's columns (the
/// clique positions of its entries from `clique_pos[0]`, the scaling `w̄` from `w[0]`): `u = G_cᵀ w̄`,
/// `u₂ = G_cᵀ J w̄` and the lower triangle of `−G_cᵀ J G_c`, row-major in `dense`
/// (`J = diag(1, −1, …)`).
fn clique_products(
    rows: &Rows,
    (r0, dim): (usize, usize),
    w: &[f64],
    clique_pos: &[usize],
    u: &mut [f64],
    u2: &mut [f64],
    dense: &mut [f64],
) {
    let nc = u.len();
    u.iter_mut().for_each(|v| *v = 0.0);
    u2.iter_mut().for_each(|v| *v = 0.0);
    dense.iter_mut().for_each(|v| *v = 0.0);
    let mut e = 0;
    for i in 0..dim {
        let vals = rows.row(r0 + i).1;
        let wi = w[i];
        let ji = if i == 0 { -1.0 } else { 1.0 };
        let posr = &clique_pos[e..e + vals.len()];
        for (&pa, &va) in posr.iter().zip(vals) {
            u[pa] += wi * va;
            u2[pa] -= ji * wi * va;
            for (&pb, &vb) in posr.iter().zip(vals) {
                if pb <= pa {
                    dense[pa * nc + pb] += ji * va * vb;
                }
            }
        }
        e += vals.len();
    }
}

#[cfg(test)]
mod tests {
    use super::super::polish::POLISH_DELTA;
    use super::*;

    /// A stage-wise program: `K` stages of an input `u_k` and a state `x_k`, dynamics
    /// `x_{k+1} − x_k − u_k = 0`, bounds on every input, a coupling row per stage and one SOC over
    /// three variables in the middle.
    fn stage_program(k: usize) -> (Vec<f64>, Rows, Cones) {
        let n = 2 * k;
        let mut rows = Rows::default();
        rows.clear();
        for s in 0..k - 1 {
            rows.push(
                &mut [(2 * s + 3, 1.0), (2 * s + 1, -1.0), (2 * s, -1.0)],
                0.0,
            );
        }
        let mut nonneg = 0;
        for s in 0..k {
            rows.push(&mut [(2 * s, 1.0)], 1.0);
            rows.push(&mut [(2 * s, -1.0)], 1.0);
            rows.push(&mut [(2 * s, 0.5), (2 * s + 1, -0.25)], 2.0);
            nonneg += 3;
        }
        let m = 2 * (k / 2);
        rows.push(&mut [(m + 1, -1.0)], 3.0);
        rows.push(&mut [(m, -1.0)], 0.0);
        rows.push(&mut [(m + 2, -0.5)], 0.0);
        let cones = Cones {
            eq: k - 1,
            nonneg,
            socs: vec![3],
        };
        let p = (0..n).map(|j| 1e-4 + (j % 3) as f64).collect();
        (p, rows, cones)
    }

    /// Refactoring only from the first row a weight change touches gives the factor a whole
    /// factorization gives, to the bit, wherever the changed rows sit in the ordering, with the
    /// cone's scaling on (an interior-point matrix) or off (a polish's).
    #[test]
    fn partial_refactorization_is_a_whole_one() {
        let k = 12;
        let (p, rows, cones) = stage_program(k);
        let mut ipm = Ipm::default();
        ipm.analyse(p.len(), &rows, &cones);
        ipm.load(&p, &rows, &cones);
        let ml = cones.nonneg;
        let mut checked = 0;
        for eta in [0.0, 1.7] {
            for first in 0..ml {
                for second in [first, (first * 7 + 3) % ml] {
                    let base = |r: usize| {
                        if r % 4 == 1 {
                            0.0
                        } else {
                            1.0 + 0.1 * r as f64
                        }
                    };
                    for r in 0..ml {
                        ipm.w[r] = base(r);
                    }
                    ipm.identity_soc_scaling(&cones);
                    ipm.soc[0] = SocScale::nt(eta);
                    assert!(ipm.factor_kkt(&rows, &cones));
                    let changed = [first, second];
                    for &r in &changed {
                        ipm.w[r] = if base(r) == 0.0 { 1e4 } else { 0.0 };
                    }
                    ipm.changed.clear();
                    ipm.changed.extend(changed);
                    partial_is_whole(
                        &mut ipm,
                        &rows,
                        &cones,
                        &format!("rows {changed:?}, eta {eta}"),
                    );
                    checked += 1;
                }
            }
        }
        assert_eq!(checked, 4 * ml);
        // A cone held in a polish (its linearization and curvature, `tangent`) changed alone.
        let dim = cones.socs[0];
        for jj in [0.0, 0.3, 40.0] {
            for r in 0..ml {
                ipm.w[r] = if r % 3 == 0 { 1e4 } else { 0.0 };
            }
            ipm.identity_soc_scaling(&cones);
            ipm.soc[0] = SocScale::nt(1.3);
            assert!(ipm.factor_kkt(&rows, &cones));
            let n0 = std::f64::consts::FRAC_1_SQRT_2;
            ipm.w[ml] = n0;
            for i in 1..dim {
                ipm.w[ml + i] = -n0 * if i == 1 { 1.0 } else { 0.0 };
            }
            ipm.soc[0] = SocScale {
                eta: 0.0,
                uu: 1.0 / POLISH_DELTA,
                jj,
                tangent: true,
            };
            ipm.changed.clear();
            ipm.cones_changed.clear();
            ipm.cones_changed.push(0);
            partial_is_whole(&mut ipm, &rows, &cones, &format!("cone, jj {jj}"));
        }
    }

    /// Refactors from the changes in `ipm.changed` and `ipm.cones_changed`, then factors whole, and
    /// asserts both give the same factor to the bit.
    fn partial_is_whole(ipm: &mut Ipm, rows: &Rows, cones: &Cones, what: &str) {
        assert!(ipm.refactor_rows(rows, cones));
        let (val, d) = (ipm.env.val.clone(), ipm.env.d.clone());
        ipm.changed.clear();
        ipm.cones_changed.clear();
        assert!(ipm.factor_kkt(rows, cones));
        let same = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same(&val, &ipm.env.val) && same(&d, &ipm.env.d), "{what}");
    }
}
