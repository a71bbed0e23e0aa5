//! The adapter to the structured interior-point solver: a [`ConicProgram`]'s rows converted to the
//! solver's row form — by scattering their values into the last conversion's layout when the rows
//! list the same columns in the same order (the MPC's, step after step), else anew — and solved.

use super::ipm::{Cones, Ipm, IpmSettings, IpmStatus, Rows};
use super::program::{ConicProgram, ConicSolution};
use super::rows::Affine;
use clarabel::solver::{DefaultSettings, SolverStatus};

/// The structured solver, its row-form data and its counters.
#[derive(Debug, Default)]
pub(super) struct IpmWork {
    pub(super) solver: Ipm,
    rows: Rows,
    cones: Cones,
    terms: Vec<(usize, f64)>,
    /// The columns of every row's terms as the last converted program listed them (row `r`'s at
    /// `raw_ptr[r]..raw_ptr[r + 1]`), and each term's place in `rows.vals`: a program whose rows
    /// list the same columns in the same order (the MPC's, step after step) is converted by
    /// scattering its values into the same row form, without sorting its terms again.
    raw_ptr: Vec<usize>,
    raw_cols: Vec<usize>,
    place: Vec<usize>,
    /// Solves finished by the structured solver, and those handed to Clarabel.
    pub(super) finished: usize,
    pub(super) handed_over: usize,
}

impl IpmWork {
    /// Whether the rows of `parts` (in order) list the columns of the last converted program's
    /// rows, with the same cones.
    fn same_layout(
        &self,
        parts: [&[Affine]; 3],
        (eq, nonneg, mut socs): (usize, usize, impl Iterator<Item = usize>),
    ) -> bool {
        if self.cones.eq != eq
            || self.cones.nonneg != nonneg
            || !self.cones.socs.iter().all(|&d| socs.next() == Some(d))
            || socs.next().is_some()
            || self.raw_ptr.len() != parts.iter().map(|p| p.len()).sum::<usize>() + 1
        {
            return false;
        }
        let mut r = 0;
        for part in parts {
            for e in part {
                let raw = &self.raw_cols[self.raw_ptr[r]..self.raw_ptr[r + 1]];
                r += 1;
                if raw.len() != e.terms.len() || raw.iter().zip(&e.terms).any(|(&j, t)| j != t.0) {
                    return false;
                }
            }
        }
        true
    }

    /// Converts the rows of `parts` (in order; `cones`: the zero-cone and nonnegative rows'
    /// numbers and the second-order cones' dimensions) to row form: by scattering into the last
    /// layout when [`IpmWork::same_layout`], else anew, recording the layout.
    fn convert<S: Iterator<Item = usize> + Clone>(
        &mut self,
        parts: [&[Affine]; 3],
        cones: (usize, usize, S),
    ) {
        if self.same_layout(parts, cones.clone()) {
            self.rows.vals.iter_mut().for_each(|v| *v = 0.0);
            let (mut r, mut t) = (0, 0);
            for part in parts {
                for e in part {
                    // s = b − A z = constant + terms · z.
                    for &(_, v) in &e.terms {
                        self.rows.vals[self.place[t]] -= v;
                        t += 1;
                    }
                    self.rows.b[r] = e.constant;
                    r += 1;
                }
            }
            return;
        }
        self.rows.clear();
        self.raw_ptr.clear();
        self.raw_ptr.push(0);
        self.raw_cols.clear();
        self.place.clear();
        for e in parts.into_iter().flatten() {
            self.terms.clear();
            self.terms.extend(e.terms.iter().map(|&(j, v)| (j, -v)));
            let start = self.rows.cols.len();
            self.rows.push(&mut self.terms, e.constant);
            let cols = &self.rows.cols[start..];
            for &(j, _) in &e.terms {
                self.raw_cols.push(j);
                let at = cols
                    .binary_search(&j)
                    .expect("a term's column is in its row");
                self.place.push(start + at);
            }
            self.raw_ptr.push(self.raw_cols.len());
        }
        self.cones.eq = cones.0;
        self.cones.nonneg = cones.1;
        self.cones.socs.clear();
        self.cones.socs.extend(cones.2);
    }
}

impl ConicProgram {
    /// The structured solver's settings from the tolerances and iteration limit of `settings`
    /// and this program's warm start and polish.
    pub(super) fn ipm_settings(&self, settings: &DefaultSettings<f64>) -> IpmSettings {
        IpmSettings {
            max_iter: settings.max_iter,
            tol_feas: settings.tol_feas,
            tol_gap_abs: settings.tol_gap_abs,
            tol_gap_rel: settings.tol_gap_rel,
            tol_infeas_abs: settings.tol_infeas_abs,
            warm_start: self.warm_start,
            polish: !self.no_polish,
        }
    }

    /// Solves with the structured solver; `None` when it could not decide.
    pub fn solve_ipm(&mut self, settings: &DefaultSettings<f64>) -> Option<ConicSolution> {
        let ipm_settings = self.ipm_settings(settings);
        let mut z = Vec::new();
        let (status, iterations) = self.solve_ipm_into(&ipm_settings, &mut z)?;
        Some(ConicSolution {
            status,
            z,
            iterations,
        })
    }

    /// The structured solver's solve into `z`; `None` when it could not decide.
    pub(super) fn solve_ipm_into(
        &mut self,
        settings: &IpmSettings,
        z: &mut Vec<f64>,
    ) -> Option<(SolverStatus, u32)> {
        let w = &mut self.ipm;
        let ends = &self.socs.ends;
        let socs = (0..ends.len()).map(|c| ends[c] - if c == 0 { 0 } else { ends[c - 1] });
        w.convert(
            [&self.eq, &self.ineq, &self.socs.rows],
            (self.eq.len(), self.ineq.len(), socs),
        );
        let result = w
            .solver
            .solve(&self.p_diag, &self.q, &w.rows, &w.cones, settings);
        let status = match result.status {
            IpmStatus::Solved => SolverStatus::Solved,
            IpmStatus::PrimalInfeasible => SolverStatus::PrimalInfeasible,
            IpmStatus::MaxIterations | IpmStatus::NumericalError => return None,
        };
        z.clear();
        z.extend_from_slice(w.solver.z());
        Some((status, result.iterations))
    }
}
