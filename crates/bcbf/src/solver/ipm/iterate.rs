//! The interior-point iterations: the start (a hot start's polish, a warm start's shifted point or
//! the cold least-squares point), the stopping test with Clarabel's criteria, the primal
//! infeasibility certificate, and Mehrotra's predictor–corrector step.

use super::cones::{shift_into_cone, warm_into_cone, SocScale};
use super::kkt::REFINE_STEPS;
use super::row_form::{rows_times, Cones, Rows};
use super::{Ipm, IpmResult, IpmSettings, IpmStatus};

/// ε of the primal infeasibility certificate.
const CERTIFICATE_TOLERANCE: f64 = 1e-6;
/// The fraction of the step to the cones' boundary that a cold-started solve takes.
const STEP_FRACTION: f64 = 0.99;
/// The fraction of the step to the cones' boundary that a warm-started solve takes: a warm start
/// begins close to the solution, where longer steps pay (BENCHMARKS.md; cold solves took more
/// iterations with 0.995).
const WARM_STEP_FRACTION: f64 = 0.995;
/// The corrector's refinement also stops at a residual of this fraction of `min(μ, ‖residuals‖∞)`
/// (an inexact Newton step; BENCHMARKS.md: faster steps, the closed loop unchanged to 1e-10).
const INEXACT_NEWTON: f64 = 0.01;
/// A polish is first tried when the iterate meets the tolerances this many times larger.
const POLISH_LOOSE: f64 = 1e3;

/// One program's data as [`Ipm::solve`] received it, with the norms its stopping test scales by.
#[derive(Clone, Copy)]
pub(super) struct Program<'a> {
    pub(super) p_diag: &'a [f64],
    pub(super) q: &'a [f64],
    pub(super) rows: &'a Rows,
    pub(super) cones: &'a Cones,
    pub(super) settings: &'a IpmSettings,
    /// `‖b‖∞` and `‖q‖∞`.
    pub(super) norm_b: f64,
    pub(super) norm_q: f64,
}

/// The objectives, sizes and residual norms of an iterate ([`Ipm::measure`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct Measure {
    pobj: f64,
    dobj: f64,
    /// `bᵀy` over all rows.
    by: f64,
    /// `sᵀy`.
    sy: f64,
    nz: f64,
    ns: f64,
    ny: f64,
    res_p: f64,
    res_d: f64,
}

impl Measure {
    /// Primal and dual feasibility to `tol_feas`, relative to the data and iterate sizes.
    pub(super) fn feasible(
        &self,
        settings: &IpmSettings,
        norm_b: f64,
        norm_q: f64,
    ) -> (bool, bool) {
        (
            self.res_p <= settings.tol_feas * (1.0 + norm_b + self.nz + self.ns),
            self.res_d <= settings.tol_feas * (1.0 + norm_q + self.nz + self.ny),
        )
    }

    /// The duality gap to the absolute or the relative tolerance.
    pub(super) fn gap_ok(&self, settings: &IpmSettings) -> bool {
        let gap = (self.pobj - self.dobj).abs();
        gap <= settings.tol_gap_abs
            || gap <= settings.tol_gap_rel * self.pobj.abs().min(self.dobj.abs()).max(1.0)
    }

    /// The stopping test with every tolerance [`POLISH_LOOSE`] times larger.
    fn loosely_solved(&self, settings: &IpmSettings, norm_b: f64, norm_q: f64) -> bool {
        let loose = IpmSettings {
            tol_feas: POLISH_LOOSE * settings.tol_feas,
            tol_gap_abs: POLISH_LOOSE * settings.tol_gap_abs,
            tol_gap_rel: POLISH_LOOSE * settings.tol_gap_rel,
            ..*settings
        };
        let (p, d) = self.feasible(&loose, norm_b, norm_q);
        p && d && self.gap_ok(&loose)
    }
}

impl Ipm {
    /// [`Ipm::solve`] from the cold initial point, or from the current iterates (`warm`), on a
    /// program [`Ipm::load`] has loaded.
    pub(super) fn solve_from(&mut self, prog: &Program<'_>, warm: bool) -> IpmResult {
        let pending = std::mem::replace(&mut self.prediction.pending, false);
        let hot = warm && prog.settings.polish && std::mem::replace(&mut self.active_known, false);
        if hot && self.hot_start(prog, pending) {
            self.counters.hot_starts += 1;
            return IpmResult {
                status: IpmStatus::Solved,
                iterations: 0,
            };
        }
        self.active_known = false;
        if warm {
            // The previous solution, its slacks and multipliers moved into the interior.
            warm_into_cone(&mut self.s, prog.cones, self.shift);
            warm_into_cone(&mut self.y, prog.cones, self.shift);
        } else if !self.cold_start(prog) {
            return self.fail(IpmStatus::NumericalError, 0);
        }
        self.iterate(prog, warm)
    }

    /// The polish from the previous solution's active rows (changed by the step's prediction when
    /// one is `pending`, and if that fails, from the previous solution's own rows): when they are
    /// still the right ones, one polish solves the program. Whether it did.
    fn hot_start(&mut self, prog: &Program<'_>, pending: bool) -> bool {
        let (pobj, dobj, _) = self.objectives(prog);
        let mut solved = self.polish(prog, (pobj, dobj), true);
        if !solved && pending {
            // The step's prediction missed: the previous solution's own rows.
            self.counters.prediction_misses += 1;
            self.undo_prediction(prog.cones.nonneg);
            solved = self.polish(prog, (pobj, dobj), true);
        }
        solved
    }

    /// The cold initial point: the least-squares solve with `W = I`, shifted into the cones.
    /// False when the factorization fails.
    fn cold_start(&mut self, prog: &Program<'_>) -> bool {
        let (q, rows, cones) = (prog.q, prog.rows, prog.cones);
        let n = q.len();
        let me = cones.eq;
        let mc = rows.len() - me;
        self.w.iter_mut().for_each(|v| *v = 1.0);
        for sc in self.soc.iter_mut() {
            *sc = SocScale::nt(1.0);
        }
        self.identity_soc_scaling(cones);
        if !self.factor_kkt(rows, cones) {
            return false;
        }
        // [P Aₑᵀ Gᵀ; Aₑ 0 0; G 0 −I] (z, yₑ, y) = (−q, bₑ, h): y = Gz − h, s = −y.
        for j in 0..n {
            self.rhs[j] = -q[j];
        }
        for r in 0..me {
            self.rhs[n + r] = rows.b[r];
        }
        self.b3.copy_from_slice(&rows.b[me..]);
        self.solve_full(rows, cones, REFINE_STEPS);
        self.z.copy_from_slice(&self.dz);
        self.ye.copy_from_slice(&self.dye);
        for r in 0..mc {
            self.y[r] = self.dy[r];
            self.s[r] = -self.dy[r];
        }
        shift_into_cone(&mut self.s, cones);
        shift_into_cone(&mut self.y, cones);
        true
    }

    /// The iterations from the current point until the stopping test, the certificate of
    /// infeasibility or the iteration limit (with the polish tried once the iterate meets the
    /// tolerances [`POLISH_LOOSE`] times looser, and again when it meets them).
    fn iterate(&mut self, prog: &Program<'_>, warm: bool) -> IpmResult {
        let Program {
            settings,
            norm_b,
            norm_q,
            ..
        } = *prog;
        let mut iter = 0;
        // Whether a polish has been tried before the iterate met the tolerances.
        let mut polish_tried = false;
        loop {
            let mut m = self.measure(prog);
            let (primal_ok, dual_ok) = m.feasible(settings, norm_b, norm_q);
            if primal_ok && dual_ok && m.gap_ok(settings) {
                if settings.polish {
                    self.polish(prog, (m.pobj, m.dobj), false);
                }
                return IpmResult {
                    status: IpmStatus::Solved,
                    iterations: iter,
                };
            }
            if settings.polish && !polish_tried && m.loosely_solved(settings, norm_b, norm_q) {
                polish_tried = true;
                if self.polish(prog, (m.pobj, m.dobj), false) {
                    return IpmResult {
                        status: IpmStatus::Solved,
                        iterations: iter,
                    };
                }
                // The polish used the residual vectors.
                m = self.measure(prog);
            }
            if !(primal_ok && dual_ok) && self.certifies_infeasibility(prog, m.by) {
                return IpmResult {
                    status: IpmStatus::PrimalInfeasible,
                    iterations: iter,
                };
            }
            if iter >= settings.max_iter {
                return IpmResult {
                    status: IpmStatus::MaxIterations,
                    iterations: iter,
                };
            }
            iter += 1;
            if !self.newton_step(prog, &m, warm) {
                return self.fail(IpmStatus::NumericalError, iter);
            }
        }
    }

    /// Whether the multipliers certify primal infeasibility: `bᵀy < −ε_abs` and
    /// `‖Aᵀy‖₂ < −ε bᵀy` (y is in the dual cone by construction), so that ŷ = y / (−bᵀy) has
    /// bᵀŷ = −1 and ‖Aᵀŷ‖ < ε: no point with ‖z‖₂ < 1/ε is feasible. The ratio is scale-free
    /// (unlike Clarabel's, which is posed on its homogeneous embedding); dual infeasibility is not
    /// detected (the iterates then diverge until the iteration limit). `by`: `bᵀy`, with the
    /// residual `r_d` of the same iterate in `rd`.
    fn certifies_infeasibility(&self, prog: &Program<'_>, by: f64) -> bool {
        if by >= -prog.settings.tol_infeas_abs {
            return false;
        }
        let (p_diag, q) = (prog.p_diag, prog.q);
        // Aᵀy = r_d − Pz − q.
        let aty = (0..q.len())
            .map(|j| (self.rd[j] - p_diag[j] * self.z[j] - q[j]).powi(2))
            .sum::<f64>()
            .sqrt();
        aty < -CERTIFICATE_TOLERANCE * by
    }

    /// One predictor–corrector step from the iterate measured by `m` (its residuals in `rd`,
    /// `re`, `rp`). False on a numerical failure (scaling, factorization, step).
    fn newton_step(&mut self, prog: &Program<'_>, m: &Measure, warm: bool) -> bool {
        let (rows, cones) = (prog.rows, prog.cones);
        let nu = (cones.nonneg + cones.socs.len()) as f64;
        let mu = m.sy / nu.max(1.0);
        // Scaling and the Newton matrix.
        if !self.scale(cones) || !self.factor_kkt(rows, cones) {
            return false;
        }
        // Predictor: v = −λ.
        for (v, &l) in self.v.iter_mut().zip(&self.lam) {
            *v = -l;
        }
        // The predictor only sets σ and the second-order term of the corrector's right-hand
        // side, so it is not refined; the corrector, the step taken, is.
        self.direction(rows, cones, 0);
        let alpha_a = self.max_step(cones, 1.0);
        let sy_a: f64 = (self.s.iter().zip(&self.ds))
            .zip(self.y.iter().zip(&self.dy))
            .map(|((&s, &ds), (&y, &dy))| (s + alpha_a * ds) * (y + alpha_a * dy))
            .sum();
        let sigma = (sy_a / m.sy).clamp(0.0, 1.0).powi(3);
        // Corrector: λ ∘ v = −(λ∘λ + (W ds_a)∘(W⁻¹ dy_a) − σμ e).
        self.scaled_steps(cones);
        self.corrector_rhs(cones, sigma * mu);
        // An inexact Newton step: refinement stops once the system's residual is a small
        // fraction of the iterate's own residuals and complementarity, which the step then
        // reduces as if it were exact; near the solution this is the absolute rule again.
        self.refine_floor = INEXACT_NEWTON * mu.min(m.res_p.max(m.res_d));
        self.direction(rows, cones, REFINE_STEPS);
        self.refine_floor = 0.0;
        // A bound of 2 > 1 / STEP_FRACTION: any larger step is cut to 1 anyway.
        let fraction = if warm {
            WARM_STEP_FRACTION
        } else {
            STEP_FRACTION
        };
        let alpha = (fraction * self.max_step(cones, 2.0)).min(1.0);
        if alpha.is_nan() || alpha <= 0.0 || !alpha.is_finite() {
            return false;
        }
        for (x, dx) in [
            (&mut self.z, &self.dz),
            (&mut self.ye, &self.dye),
            (&mut self.s, &self.ds),
            (&mut self.y, &self.dy),
        ] {
            for (x, &d) in x.iter_mut().zip(dx) {
                *x += alpha * d;
            }
        }
        self.z.iter().all(|v| v.is_finite())
    }

    /// The primal and dual objectives of the iterate and `bᵀy` (the part of [`Ipm::measure`] a
    /// hot start's polish needs, without the residuals).
    pub(super) fn objectives(&self, prog: &Program<'_>) -> (f64, f64, f64) {
        let (p_diag, q, rows) = (prog.p_diag, prog.q, prog.rows);
        let xpx: f64 = (0..q.len())
            .map(|j| p_diag[j] * self.z[j] * self.z[j])
            .sum();
        let qx: f64 = q.iter().zip(&self.z).map(|(a, b)| a * b).sum();
        let me = prog.cones.eq;
        let by: f64 = (0..me).map(|r| rows.b[r] * self.ye[r]).sum::<f64>()
            + self
                .y
                .iter()
                .zip(&rows.b[me..])
                .map(|(y, b)| y * b)
                .sum::<f64>();
        (0.5 * xpx + qx, -0.5 * xpx - by, by)
    }

    /// The residuals `r_d`, `r_e`, `r_p` of the iterate (into `rd`, `re`, `rp`) and its measures.
    pub(super) fn measure(&mut self, prog: &Program<'_>) -> Measure {
        let (p_diag, q, rows, cones) = (prog.p_diag, prog.q, prog.rows, prog.cones);
        let me = cones.eq;
        for (((rd, &p), &z), &q) in self.rd.iter_mut().zip(p_diag).zip(&self.z).zip(q) {
            *rd = p * z + q;
        }
        self.stacked[..me].copy_from_slice(&self.ye);
        self.stacked[me..].copy_from_slice(&self.y);
        self.all_cols.add_t(&self.stacked, 1.0, &mut self.rd);
        rows_times(rows, 0, &self.z, &mut self.re);
        for (re, &b) in self.re.iter_mut().zip(&rows.b) {
            *re -= b;
        }
        rows_times(rows, me, &self.z, &mut self.rp);
        for ((rp, &s), &b) in self.rp.iter_mut().zip(&self.s).zip(&rows.b[me..]) {
            *rp += s - b;
        }
        let (pobj, dobj, by) = self.objectives(prog);
        let inf = |v: &[f64]| v.iter().fold(0.0_f64, |a, x| a.max(x.abs()));
        Measure {
            pobj,
            dobj,
            by,
            sy: self.s.iter().zip(&self.y).map(|(a, b)| a * b).sum(),
            nz: inf(&self.z),
            ns: inf(&self.s),
            ny: inf(&self.y).max(inf(&self.ye)),
            res_p: inf(&self.re).max(inf(&self.rp)),
            res_d: inf(&self.rd),
        }
    }

    fn fail(&self, status: IpmStatus, iterations: u32) -> IpmResult {
        IpmResult { status, iterations }
    }
}
