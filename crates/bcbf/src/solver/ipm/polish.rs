//! The polish: the program solved again with the rows and cones the point holds active, on the
//! interior point's factorization, and taken only if it passes the solver's stopping test.
//!
//! The nonnegative rows held active enter as equalities weighted `1/δ` in the reduced matrix, the
//! others are left out, and refinement on the exact system `[P Aₑᵀ G_Aᵀ; Aₑ 0 0; G_A 0 0]`
//! removes the weighting. Each round, every row the point violates joins the active set and the
//! one with the most negative multiplier leaves it (one per round: the MPC's programs are nearly
//! linear in the inputs, so freeing several bounds at once lets the free inputs swing and the next
//! rounds cascade); each round refactors only from the first row its changes touch. The cones the
//! point holds active are held on their boundary ([`super::held_cones`]). The polished point holds
//! complementarity exactly, where an interior point only approaches it: an interior point reaches
//! a bound whose multiplier is near zero (the MPC's last stages' inputs) only as its
//! complementarity vanishes.
//!
//! A hot start's rounds read the rows to change off the round's first solve, which is accurate to
//! the weighting `δ`, and refine only a point that changes no row (then read it again): a round
//! that changes rows needs nothing more accurate, and the point that is tested is always the
//! refined one. A polish after the interior point reads them off the refined point only: its first
//! guess holds many more rows, dependent ones among them, and deciding on the first solve there
//! let accepted points stray from the optimum (BENCHMARKS.md).

use super::cones::{below_norm, tail_norm};
use super::iterate::Program;
use super::kkt::{REFINE_ABS, REFINE_RATIO, REFINE_REL};
use super::row_form::rows_times;
use super::Ipm;

/// The regularization `δ` of the active rows in the polishing system (their weight `1/δ` in the
/// reduced matrix; refinement removes it).
pub(super) const POLISH_DELTA: f64 = 1e-8;
/// Refinement corrections of the polishing solve, at most.
const POLISH_STEPS: usize = 10;
/// Active-set corrections of a polish, at most (each one factorization).
const POLISH_ROUNDS: usize = 10;
/// The most relinearizations of the active cones in one polish (Newton steps on their boundary).
const POLISH_NEWTON: usize = 12;
/// The most rounds of a hot start's polish while it holds a cone. Such hot starts are mostly an
/// SCP's next iteration of a nonlinear plant, whose active set moves with the linearization: most
/// of those that succeed need at most 3 rounds, and the others would run to the limit only to fail
/// (BENCHMARKS.md).
const POLISH_ROUNDS_HOT_CONE: usize = 4;
/// The share of the gap tolerance an active row's multiplier may take when the polished point
/// clips it to zero; a more negative multiplier makes the row leave the active set.
const POLISH_GAP_SHARE: f64 = 0.1;

/// The tolerances of one polish, from the program's and the point's sizes.
#[derive(Debug, Clone, Copy)]
pub(super) struct PolishTolerances {
    /// The duality gap the candidate may have.
    gap_allowed: f64,
    /// The residual the refinement aims at.
    target: f64,
    /// The weight `1/√δ` of an active row in `w`.
    weight: f64,
    /// Primal and dual feasibility, absolute.
    pub(super) primal: f64,
    pub(super) dual: f64,
}

impl Ipm {
    /// Polishes the iterate (see the module documentation); `(pobj, dobj)` are its objectives. The
    /// polished point, with its slacks and multipliers projected on the cones, replaces the primal
    /// and equality-dual iterate if it passes the stopping test (`settings`). Nothing changes when
    /// the factorization fails, a cone's slack reaches its apex, the rounds or Newton steps run
    /// out, or the test fails. The slacks and cone multipliers stay the interior point's, for the
    /// next warm start. `hot`: the first guess is the last polished solution's active set instead
    /// of the iterate's, and the polished slacks and multipliers are kept as well (there is no
    /// interior point of this program). Whether the polished point was taken.
    pub(super) fn polish(&mut self, prog: &Program<'_>, objectives: (f64, f64), hot: bool) -> bool {
        self.counters.polishes += 1;
        let tol = self.polish_tolerances(prog, objectives);
        if !self.first_guess(prog, hot, tol.weight) || !self.polish_rounds(prog, &tol, hot) {
            return false;
        }
        self.project_candidate(prog);
        let accepted = self.candidate_passes(prog);
        if accepted {
            self.take_candidate(prog, hot);
        }
        accepted
    }

    /// The tolerances of a polish of the iterate with objectives `(pobj, dobj)`. The polished
    /// point's dual residual `r_d` enters its duality gap as `zᵀr_d`: the solve refines to the
    /// usual target, or below it as far as the gap tolerance needs.
    fn polish_tolerances(&self, prog: &Program<'_>, (pobj, dobj): (f64, f64)) -> PolishTolerances {
        let Program {
            settings,
            norm_b,
            norm_q,
            ..
        } = *prog;
        let gap_allowed = settings
            .tol_gap_abs
            .max(settings.tol_gap_rel * pobj.abs().min(dobj.abs()).max(1.0));
        let z1: f64 = self.z.iter().map(|v| v.abs()).sum();
        let target =
            (REFINE_ABS + REFINE_REL * norm_b.max(norm_q)).min(0.1 * gap_allowed / (1.0 + z1));
        PolishTolerances {
            gap_allowed,
            target,
            weight: 1.0 / POLISH_DELTA.sqrt(),
            primal: settings.tol_feas * (1.0 + norm_b),
            dual: settings.tol_feas * (1.0 + norm_q),
        }
    }

    /// The first guess of the active set: the rows the iterate holds active (`y > s`), or with
    /// `hot` the last polished solution's; and the cones the iterate holds active (its slack
    /// nearer the boundary than its multiplier is large: `s₀ − ‖s₁‖ < y₀`; both lie on the
    /// boundary at an active cone's optimum, where a free cone's multiplier is zero), linearized
    /// at the slack's projection on the boundary with the multiplier's component along the normal
    /// there; the other cones are left out. False when a cone cannot be linearized.
    fn first_guess(&mut self, prog: &Program<'_>, hot: bool, weight: f64) -> bool {
        let cones = prog.cones;
        let ml = cones.nonneg;
        for r in 0..ml {
            let active = if hot {
                self.active[r]
            } else {
                self.y[r] > self.s[r]
            };
            self.w[r] = if active { weight } else { 0.0 };
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let (s, y) = (&self.s[r0..r0 + dim], &self.y[r0..r0 + dim]);
            let on = below_norm(s[0] - y[0], &s[1..]);
            self.cone_off(c, r0, dim);
            if on {
                self.cone_s[r0..r0 + dim].copy_from_slice(&self.s[r0..r0 + dim]);
                if !self.linearize_cone(c, r0, dim, None) {
                    return false;
                }
            }
            r0 += dim;
        }
        true
    }

    /// The polish's rounds, each a (re)factorization and a solve, until one changes no row or
    /// cone: then its point is in `dz`, `dyₑ`, `dy`, `gdz`. False when a factorization fails, a
    /// cone cannot be linearized, or the rounds or Newton steps run out.
    fn polish_rounds(&mut self, prog: &Program<'_>, tol: &PolishTolerances, hot: bool) -> bool {
        let (rows, cones) = (prog.rows, prog.cones);
        self.changed.clear();
        self.cones_changed.clear();
        let (mut rounds, mut newton) = (0, 0);
        loop {
            let factored = if rounds == 0 && newton == 0 {
                self.factor_kkt(rows, cones)
            } else {
                self.refactor_rows(rows, cones)
            };
            self.changed.clear();
            self.cones_changed.clear();
            if !factored {
                return false;
            }
            // A hot start's rows to change are read off the first solve; after the interior point,
            // and while a cone is held (its linearization is tested on the refined point), off
            // the refined point only.
            let zero = self.polish_start(prog, tol.target);
            let refined = !hot || self.any_cone_held();
            if refined {
                self.polish_refine(prog, tol.target, zero);
            }
            let Some(relinearized) = self.round_changes(prog, tol, refined, zero, &mut newton)
            else {
                return false;
            };
            if !self.changed.is_empty() || (!self.cones_changed.is_empty() && !relinearized) {
                rounds += 1;
                // A hot start holding a cone gives up sooner (see [`POLISH_ROUNDS_HOT_CONE`]).
                let limit = if hot && self.any_cone_held() {
                    POLISH_ROUNDS_HOT_CONE
                } else {
                    POLISH_ROUNDS
                };
                if rounds >= limit {
                    return false;
                }
            } else if self.cones_changed.is_empty() {
                return true;
            }
        }
    }

    /// The changes a round's point asks for, into `changed` and `cones_changed`: the exchange of
    /// rows and held cones ([`Ipm::exchange`]), read off the point as it is or, when that changes
    /// nothing, off the refined point (unless `refined` already); on the refined point without an
    /// exchange, the cones left out that it violates join, and if none does, the held cones are
    /// linearized anew where their slack moved (one Newton step, counted in `newton`). Whether the
    /// changes are such relinearizations; `None` when a cone cannot be linearized or the Newton
    /// steps run out.
    fn round_changes(
        &mut self,
        prog: &Program<'_>,
        tol: &PolishTolerances,
        mut refined: bool,
        zero: f64,
        newton: &mut usize,
    ) -> Option<bool> {
        loop {
            if !self.exchange(prog, tol) {
                return None;
            }
            if !self.changed.is_empty() || !self.cones_changed.is_empty() {
                return Some(false);
            }
            if refined {
                // No row or cone changes: the cones left out that the point violates join;
                // if none does, the held cones' linearizations, on the refined point.
                self.cone_changes(prog, tol.primal, tol.dual, true)?;
                if !self.cones_changed.is_empty() {
                    return Some(false);
                }
                if !self.relinearize_cones(prog, tol.primal, tol.dual) {
                    return None;
                }
                if self.cones_changed.is_empty() {
                    return Some(false);
                }
                *newton += 1;
                return (*newton <= POLISH_NEWTON).then_some(true);
            }
            self.polish_refine(prog, tol.target, zero);
            refined = true;
        }
    }

    /// One exchange of the active set on the round's point: every row left out that the point
    /// violates joins the active rows; of the active rows and held cones with a negative
    /// multiplier, the most negative leaves. A row's multiplier counts as negative below the dual
    /// tolerance, or below what the candidate's gap can absorb when it is clipped to zero (its
    /// row's `b_r y_r`). False when a cone cannot be linearized.
    fn exchange(&mut self, prog: &Program<'_>, tol: &PolishTolerances) -> bool {
        let (rows, cones) = (prog.rows, prog.cones);
        let (me, ml) = (cones.eq, cones.nonneg);
        let mut leaving: Option<(usize, f64)> = None;
        for r in 0..ml {
            let b = rows.b[me + r];
            if self.w[r] == 0.0 {
                if b - self.gdz[r] < -tol.primal {
                    self.w[r] = tol.weight;
                    self.changed.push(r);
                }
            } else {
                let y = self.dy[r];
                if y < -tol
                    .dual
                    .min(POLISH_GAP_SHARE * tol.gap_allowed / (1.0 + b.abs()))
                    && leaving.is_none_or(|(_, v)| y < v)
                {
                    leaving = Some((r, y));
                }
            }
        }
        // A held cone whose multiplier is the most negative of all leaves instead of a row.
        let cones_leaving = if self.any_cone_held() {
            self.cone_changes(prog, tol.primal, tol.dual, false)
        } else {
            Some(None)
        };
        match (leaving, cones_leaving) {
            (_, None) => return false,
            (Some((_, y)), Some(Some((c, nu)))) if nu < y => self.leave_cone(prog, c),
            (_, Some(Some((c, _)))) if leaving.is_none() => self.leave_cone(prog, c),
            (Some((r, _)), _) => {
                self.w[r] = 0.0;
                self.changed.push(r);
            }
            (None, Some(_)) => {}
        }
        true
    }

    /// The candidate from the polished point (`dz`, `dyₑ`, `dy`, `gdz`): slacks `h − G z`,
    /// projected on the cones, into `ds`, and the multipliers projected on the orthant and on the
    /// held cones (a cone left out has a zero multiplier).
    fn project_candidate(&mut self, prog: &Program<'_>) {
        let (rows, cones) = (prog.rows, prog.cones);
        let (me, ml) = (cones.eq, cones.nonneg);
        for (((ds, &g), &b), r) in self
            .ds
            .iter_mut()
            .zip(&self.gdz)
            .zip(&rows.b[me..])
            .zip(0..)
        {
            *ds = b - g;
            if r < ml {
                *ds = ds.max(0.0);
            }
        }
        let mut r0 = ml;
        for &dim in &cones.socs {
            let s = &mut self.ds[r0..r0 + dim];
            s[0] = s[0].max(tail_norm(s));
            r0 += dim;
        }
        for y in &mut self.dy[..ml] {
            *y = y.max(0.0);
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            if self.cone_on[c] {
                let y = &mut self.dy[r0..r0 + dim];
                y[0] = y[0].max(tail_norm(y));
            }
            r0 += dim;
        }
    }

    /// Whether the candidate passes the stopping test, tested in place of the iterate (which is put
    /// back).
    fn candidate_passes(&mut self, prog: &Program<'_>) -> bool {
        self.swap_candidate();
        let m = self.measure(prog);
        let (primal_ok, dual_ok) = m.feasible(prog.settings, prog.norm_b, prog.norm_q);
        let accepted = primal_ok && dual_ok && m.gap_ok(prog.settings);
        self.swap_candidate();
        accepted
    }

    /// Takes the candidate as the solution and its active set as the next hot start's guess.
    fn take_candidate(&mut self, prog: &Program<'_>, hot: bool) {
        let ml = prog.cones.nonneg;
        self.z.copy_from_slice(&self.dz);
        self.ye.copy_from_slice(&self.dye);
        if hot {
            // No interior point of this program exists to keep for the next warm start.
            self.s.copy_from_slice(&self.ds);
            self.y.copy_from_slice(&self.dy);
        }
        for r in 0..ml {
            self.active[r] = self.w[r] > 0.0;
        }
        self.pol_s[..ml].copy_from_slice(&self.ds[..ml]);
        self.pol_y[..ml].copy_from_slice(&self.dy[..ml]);
        self.active_known = true;
        self.counters.polished += 1;
    }

    /// The polishing system's solution for the current weights (`w`, factored), by one solve of
    /// the regularized system (none when zero meets `target`): into `dz`, `dyₑ`, `dy` and
    /// `gdz = G dz`. Returns the residual of zero, for [`Ipm::polish_refine`].
    pub(super) fn polish_start(&mut self, prog: &Program<'_>, target: f64) -> f64 {
        let (q, rows, cones) = (prog.q, prog.rows, prog.cones);
        let me = cones.eq;
        let n = q.len();
        for v in [&mut self.dz, &mut self.dye, &mut self.dy, &mut self.gdz] {
            v.iter_mut().for_each(|x| *x = 0.0);
        }
        // The residual of zero: the right-hand side.
        let (r1, r2) = self.rhs.split_at_mut(n);
        for (r, &q) in r1.iter_mut().zip(q) {
            *r = -q;
        }
        r2.copy_from_slice(&rows.b[..me]);
        let ml = cones.nonneg;
        for ((r, &w), &b) in self.b3[..ml].iter_mut().zip(&self.w).zip(&rows.b[me..]) {
            *r = if w > 0.0 { b } else { 0.0 };
        }
        // A held cone: `y_c = ν n̂ + M (G_c z − (b_c − s̃))`, its carried-over `ν n̂` moved to the
        // right-hand side.
        let held = self.any_cone_held();
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            for r in r0..r0 + dim {
                self.b3[r] = if self.cone_on[c] {
                    rows.b[me + r] - self.cone_s[r]
                } else {
                    0.0
                };
            }
            r0 += dim;
        }
        if held {
            self.cone_cols
                .add_t(&self.cone_shift, -1.0, &mut self.rhs[..n]);
        }
        let err = self.residual_norm();
        if err > target {
            self.solve_full_once(rows, cones);
            self.add_correction(1.0);
        }
        if held {
            for (y, &t) in self.dy[ml..].iter_mut().zip(&self.cone_shift[ml..]) {
                *y += t;
            }
        }
        err
    }

    /// Refines the polishing system's solution on the exact system until its residual is below
    /// `target` or a correction gains less than 5× (`previous`: the residual before the last
    /// correction); at most [`POLISH_STEPS`] corrections.
    pub(super) fn polish_refine(&mut self, prog: &Program<'_>, target: f64, mut previous: f64) {
        let (p_diag, q, rows, cones) = (prog.p_diag, prog.q, prog.rows, prog.cones);
        let me = cones.eq;
        let n = q.len();
        for _ in 0..POLISH_STEPS {
            let (r1, r2) = self.rhs.split_at_mut(n);
            for (((r, &q), &p), &dz) in r1.iter_mut().zip(q).zip(p_diag).zip(&self.dz) {
                *r = -q - p * dz;
            }
            self.stacked[..me].copy_from_slice(&self.dye);
            self.stacked[me..].copy_from_slice(&self.dy);
            self.all_cols.add_t(&self.stacked, -1.0, r1);
            rows_times(rows, 0, &self.dz, r2);
            for (r, &b) in r2.iter_mut().zip(&rows.b) {
                *r = b - *r;
            }
            // A held cone's relation to the point holds by construction: zero there.
            let ml = cones.nonneg;
            let b = &rows.b[me..];
            for (((r, &w), &g), &b) in self.b3[..ml].iter_mut().zip(&self.w).zip(&self.gdz).zip(b) {
                *r = if w > 0.0 { b - g } else { 0.0 };
            }
            self.b3[ml..].iter_mut().for_each(|r| *r = 0.0);
            let err = self.residual_norm();
            if err <= target || err > previous / REFINE_RATIO {
                break;
            }
            previous = err;
            self.solve_full_once(rows, cones);
            self.add_correction(1.0);
        }
    }

    /// Exchanges the iterate `(z, yₑ, s, y)` with `(dz, dyₑ, ds, dy)`.
    pub(super) fn swap_candidate(&mut self) {
        std::mem::swap(&mut self.z, &mut self.dz);
        std::mem::swap(&mut self.ye, &mut self.dye);
        std::mem::swap(&mut self.s, &mut self.ds);
        std::mem::swap(&mut self.y, &mut self.dy);
    }
}
