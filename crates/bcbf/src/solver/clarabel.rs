//! The Clarabel adapter: a [`ConicProgram`] converted to Clarabel's sparse form and solved by a
//! solver kept from the previous solve when the structure is the same. Clarabel solves the
//! programs the structured solver cannot decide, and all of them when it is chosen
//! ([`ConicSolver::Clarabel`](super::ConicSolver::Clarabel)).

use super::program::{ConicProgram, ConicSolution};
use super::rows::Affine;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// The Clarabel solver of the last solve and the structure it was built for: a program with the
/// same cones and the same sparsity of `A` and `P` is solved by updating the data of this solver
/// (Clarabel's data-update API, presolve off, structural zeros kept), which skips the set-up
/// (equilibration is kept from the set-up, the KKT system's ordering and symbolic factorization
/// are reused).
#[derive(Default)]
pub(super) struct SolverCache {
    solver: Option<DefaultSolver<f64>>,
    cones: Vec<SupportedConeT<f64>>,
    a_colptr: Vec<usize>,
    a_rowval: Vec<usize>,
    p_colptr: Vec<usize>,
    p_rowval: Vec<usize>,
    /// Solves that reused the solver, and set-ups.
    pub(super) reused: usize,
    pub(super) built: usize,
}

impl std::fmt::Debug for SolverCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SolverCache")
            .field("built", &self.built)
            .field("reused", &self.reused)
            .finish()
    }
}

impl SolverCache {
    /// Whether the cached solver was built for this structure.
    fn matches(
        &self,
        cones: &[SupportedConeT<f64>],
        a: &CscMatrix<f64>,
        p: &CscMatrix<f64>,
    ) -> bool {
        self.solver.is_some()
            && self.cones == cones
            && self.a_colptr == a.colptr
            && self.a_rowval == a.rowval
            && self.p_colptr == p.colptr
            && self.p_rowval == p.rowval
    }

    /// A solver for this program: the cached one with its data updated when the structure matches,
    /// else a new one (`None` if Clarabel rejects the data). (`Vec`s because Clarabel's update
    /// traits are implemented for sized types only.)
    #[allow(clippy::ptr_arg)]
    fn solver(
        &mut self,
        p: &CscMatrix<f64>,
        q: &Vec<f64>,
        a: &CscMatrix<f64>,
        b: &Vec<f64>,
        cones: &[SupportedConeT<f64>],
        mut settings: DefaultSettings<f64>,
    ) -> Option<&mut DefaultSolver<f64>> {
        if self.matches(cones, a, p) {
            let solver = self.solver.as_mut().expect("checked by matches");
            if solver.update_data(&p.nzval, q, &a.nzval, b).is_ok() {
                self.reused += 1;
                return self.solver.as_mut();
            }
        }
        settings.presolve_enable = false;
        settings.input_sparse_dropzeros = false;
        self.solver = DefaultSolver::new(p, q, a, b, cones, settings).ok();
        self.built += 1;
        self.cones.clear();
        self.cones.extend_from_slice(cones);
        self.a_colptr.clone_from(&a.colptr);
        self.a_rowval.clone_from(&a.rowval);
        self.p_colptr.clone_from(&p.colptr);
        self.p_rowval.clone_from(&p.rowval);
        self.solver.as_mut()
    }
}

impl ConicProgram {
    /// Solves with Clarabel, reusing the previous solve's solver when the structure is the same.
    pub fn solve_clarabel(&mut self, settings: DefaultSettings<f64>) -> ConicSolution {
        let m = self.rows();
        let (mut ii, mut jj, mut vv, mut b) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::with_capacity(m));
        let mut cones = Vec::new();
        let mut row = 0;
        let mut push_row = |e: &Affine, b: &mut Vec<f64>| {
            for &(j, v) in &e.terms {
                ii.push(row);
                jj.push(j);
                vv.push(-v); // s = b − A z = constant + terms · z
            }
            b.push(e.constant);
            row += 1;
        };
        self.eq.iter().for_each(|e| push_row(e, &mut b));
        if !self.eq.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(self.eq.len()));
        }
        self.ineq.iter().for_each(|e| push_row(e, &mut b));
        if !self.ineq.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(self.ineq.len()));
        }
        for cone in self.socs.iter() {
            cone.iter().for_each(|e| push_row(e, &mut b));
            cones.push(SupportedConeT::SecondOrderConeT(cone.len()));
        }
        let a = CscMatrix::new_from_triplets(m, self.n, ii, jj, vv);
        let diag: Vec<usize> = (0..self.n).collect();
        let p =
            CscMatrix::new_from_triplets(self.n, self.n, diag.clone(), diag, self.p_diag.clone());
        match self.cache.solver(&p, &self.q, &a, &b, &cones, settings) {
            Some(solver) => {
                solver.solve();
                let s = &solver.solution;
                ConicSolution {
                    status: s.status,
                    z: s.x.clone(),
                    iterations: s.iterations,
                }
            }
            None => ConicSolution {
                status: SolverStatus::NumericalError,
                z: vec![0.0; self.n],
                iterations: 0,
            },
        }
    }
}
