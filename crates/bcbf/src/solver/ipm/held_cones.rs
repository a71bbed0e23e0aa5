//! Second-order cones held active in the polish. A cone the point holds active is held on its
//! boundary: linearized at the projection `s̃` of its slack on the boundary, whose tangent plane
//! `n̂ᵀs = 0` passes through the apex, as one more row weighted `1/δ`, with the boundary's curvature
//! `ν/‖s̃‖ · Π(−J)Π` (`ν` its multiplier along the unit normal `n̂`, `Π` the projection on the
//! tangent plane) in the cone's block of the reduced matrix, and the multiplier of the last
//! linearization carried over (so the penalty's error `δ(ν − ν₀)` vanishes as the steps
//! converge). A held cone whose `ν` is the most negative multiplier leaves instead of a row; once
//! no row or cone changes on the refined point, a violated cone joins, and otherwise each held
//! cone whose slack is off the boundary or whose linearization point moved is linearized anew at
//! the slack: Newton's method on the boundary, each step refactoring from the cone's first row.
//! Without this, every program with an active cone (the MPC's terminal and per-stage balls) kept
//! the interior point's solution.

use super::cones::{below_norm, tail_norm, SocScale};
use super::envelope::dot;
use super::iterate::Program;
use super::polish::POLISH_DELTA;
use super::Ipm;

impl Ipm {
    /// Whether the polish holds any cone.
    pub(super) fn any_cone_held(&self) -> bool {
        self.cone_on.iter().any(|&on| on)
    }

    /// The multiplier `ν = ν₀ − n̂ᵀs/δ` of held cone `c` (rows `r0..r0 + dim`) along its normal, for
    /// the slack `s` in `ds`.
    pub(super) fn held_multiplier(&self, c: usize, r0: usize, dim: usize) -> f64 {
        self.cone_nu[c] - dot(&self.w[r0..r0 + dim], &self.ds[r0..r0 + dim]) / POLISH_DELTA
    }

    /// Leaves cone `c` (rows `r0..r0 + dim`) out of the polish: its block of the reduced matrix
    /// is zero (so its rows' `w` are not read) and so is its carried-over multiplier.
    pub(super) fn cone_off(&mut self, c: usize, r0: usize, dim: usize) {
        if std::mem::replace(&mut self.cone_on[c], false) {
            self.cone_shift[r0..r0 + dim]
                .iter_mut()
                .for_each(|v| *v = 0.0);
        }
        self.cone_nu[c] = 0.0;
        self.soc[c] = SocScale::default();
    }

    /// Holds cone `c` (rows `r0..r0 + dim`) active in the polish, linearized at the projection
    /// `s̃ = t (1, x̂)`, `t = (s₀ + ‖x‖)/2`, of the slack `s = (s₀, x)` in `cone_s` (replaced by
    /// `s̃`) on the cone's boundary: the tangent plane there passes through the apex, `n̂ᵀs = 0`
    /// with the unit normal `n̂ = (1, −x̂)/√2`, and the curvature of the boundary enters as the
    /// Hessian `ν/‖s̃‖ · (−J)` (`ν`: the multiplier along `n̂`, from `nu` or else the iterate's
    /// `n̂ᵀy`; `−J` restricted to the tangent plane is the boundary's second fundamental form,
    /// `‖s̃‖` times the curvature). False at the apex, where no normal exists.
    pub(super) fn linearize_cone(
        &mut self,
        c: usize,
        r0: usize,
        dim: usize,
        nu: Option<f64>,
    ) -> bool {
        let s = &mut self.cone_s[r0..r0 + dim];
        let norm = tail_norm(s);
        let t = 0.5 * (s[0] + norm);
        if !(norm > 1e-12 * (1.0 + s[0].abs()) && t > 0.0) {
            return false;
        }
        let n0 = std::f64::consts::FRAC_1_SQRT_2;
        self.w[r0] = n0;
        s[0] = t;
        for i in 1..dim {
            let x = s[i] / norm;
            s[i] = t * x;
            self.w[r0 + i] = -n0 * x;
        }
        let n = &self.w[r0..r0 + dim];
        let nu = nu.unwrap_or_else(|| dot(n, &self.y[r0..r0 + dim]));
        for (v, &n) in self.cone_shift[r0..r0 + dim].iter_mut().zip(n) {
            *v = nu * n;
        }
        self.cone_on[c] = true;
        self.cone_nu[c] = nu;
        self.soc[c] = SocScale {
            eta: 0.0,
            uu: 1.0 / POLISH_DELTA,
            jj: nu.max(0.0) / (std::f64::consts::SQRT_2 * t),
            tangent: true,
        };
        true
    }

    /// The cones' part of a polish round, on its solve (`gdz`): with `joins`, each cone left out
    /// that the point violates joins (linearized at its slack, `ν = 0`, into `cones_changed`), and
    /// every cone's slack `s = b_c − G_c z` goes to `ds`; without, only the held cones' do. Returns
    /// the held cone whose multiplier `ν = ν₀ − n̂ᵀs/δ` is the most negative below `−tol_d`, if
    /// any; `None` when a cone cannot be linearized.
    pub(super) fn cone_changes(
        &mut self,
        prog: &Program<'_>,
        tol_p: f64,
        tol_d: f64,
        joins: bool,
    ) -> Option<Option<(usize, f64)>> {
        let (rows, cones) = (prog.rows, prog.cones);
        let (me, ml) = (cones.eq, cones.nonneg);
        let mut leaving: Option<(usize, f64)> = None;
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let on = self.cone_on[c];
            if on || joins {
                for r in r0..r0 + dim {
                    self.ds[r] = rows.b[me + r] - self.gdz[r];
                }
            }
            let s = &self.ds[r0..r0 + dim];
            if on {
                let nu = self.held_multiplier(c, r0, dim);
                if nu < -tol_d && leaving.is_none_or(|(_, v)| nu < v) {
                    leaving = Some((c, nu));
                }
            } else if joins && below_norm(s[0] + tol_p, &s[1..]) {
                self.cone_s[r0..r0 + dim].copy_from_slice(&self.ds[r0..r0 + dim]);
                if !self.linearize_cone(c, r0, dim, Some(0.0)) {
                    return None;
                }
                self.cones_changed.push(c);
            }
            r0 += dim;
        }
        Some(leaving)
    }

    /// Leaves held cone `c` out of the polish from the next round on.
    pub(super) fn leave_cone(&mut self, prog: &Program<'_>, c: usize) {
        let socs = &prog.cones.socs;
        let r0 = prog.cones.nonneg + socs[..c].iter().sum::<usize>();
        self.cone_off(c, r0, socs[c]);
        self.cones_changed.push(c);
    }

    /// After a polish solve that changes no row or cone (its point refined, in `gdz`; the slacks
    /// `s = b_c − G_c z` in `ds` from [`Ipm::cone_changes`]): each held cone whose slack is off the
    /// boundary or whose linearization point moved is linearized anew at the slack (a Newton step
    /// on the boundary: the tangent plane and the curvature at the new point, the multiplier
    /// `ν = ν₀ − n̂ᵀs/δ` carried over), into `cones_changed`. False when a cone cannot be
    /// linearized.
    pub(super) fn relinearize_cones(&mut self, prog: &Program<'_>, tol_p: f64, tol_d: f64) -> bool {
        let cones = prog.cones;
        let mut r0 = cones.nonneg;
        for (c, &dim) in cones.socs.iter().enumerate() {
            if self.cone_on[c] {
                let s = &self.ds[r0..r0 + dim];
                let margin = s[0] - tail_norm(s);
                let nu = self.held_multiplier(c, r0, dim);
                let moved = (s.iter().zip(&self.cone_s[r0..r0 + dim]))
                    .fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
                let radius = std::f64::consts::SQRT_2 * self.cone_s[r0];
                if margin.abs() > 0.1 * tol_p || nu.max(0.0) * moved / radius > 0.1 * tol_d {
                    self.cone_s[r0..r0 + dim].copy_from_slice(&self.ds[r0..r0 + dim]);
                    if !self.linearize_cone(c, r0, dim, Some(nu)) {
                        return false;
                    }
                    self.cones_changed.push(c);
                }
            }
            r0 += dim;
        }
        true
    }
}
