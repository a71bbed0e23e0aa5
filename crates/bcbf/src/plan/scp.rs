//! Sequential convex programming over the whole horizon (docs/plan.md).
//!
//! Decisions: one input `u_b` per block and the state `x_{b+1}` at the end of every block
//! (multiple shooting), plus one slack per Always part and block and one per Eventually part.
//! Every subproblem is a [`ConicProgram`] built around the current plan's rollout:
//!
//! ```text
//! minimize   w Σ_b ‖(u_b − ū_mid)/ū_half‖² / B  +  W Σ σ
//! s.t.       x_{b+1} = x̄_{b+1} + Φx (x_b − x̄_b) + Φu (u_b − ū_b)       (exact for linear plants)
//!            u_b ∈ U,  |u_b − ū_b| ≤ ρ (u_max − u_min)                  (trust region, nonlinear)
//!            h_μ(x_c) ≥ e_μ − σ   every literal μ of an Always part at every checkpoint c of
//!                                 its window, σ the part's slack in c's block
//!            h_μ(x_τ) ≥ e_μ − σ   every literal μ of an Eventually part at its reach checkpoint τ
//! ```
//!
//! where a checkpoint's state is the block's linearized rollout `x̄_c + Φx_c (x_b − x̄_b) +
//! Φu_c (u_b − ū_b)` and each predicate row is modelled as in `rows.rs`. A step is taken when the
//! merit `cost + W · shortfall` of the *true* rollout decreases, else the trust region shrinks.

use super::grid::{Grid, Linearization};
use super::rows::{curvature, margin, predicate_rows, Curvature};
use crate::dynamics::Plant;
use crate::settings::InputBounds;
use crate::solver::{Affine, ConicProgram};
use crate::spec::{Shape, Side, StateFormula, Temporal};
use clarabel::solver::DefaultSettings;
use std::time::Instant;

/// Weight of the input regularization (over the whole plan, inputs scaled to their half-range).
const REGULARIZATION: f64 = 1.0;
/// Weight per unit of slack: an exact penalty far above the regularization's multipliers.
const SLACK_WEIGHT: f64 = 1e3;
/// The first trust-region radius for nonlinear plants and expression predicates, as a fraction of
/// each input's range, and the largest it grows back to.
const TRUST_START: f64 = 0.25;
const TRUST_MAX: f64 = 1.0;
/// The states' trust region per unit of the inputs' (in the states' own units).
const STATE_TRUST: f64 = 2.0;
/// Below this radius the iterations stop.
const TRUST_MIN: f64 = 1e-3;
/// A plan counts as meeting its constraints when every checked `h_μ` is at least this fraction of
/// its margin `e_μ` (the rows hold to the solver's tolerance, far below the margin).
const FEASIBLE_FRACTION: f64 = 0.5;

/// One part the planner plans for.
#[derive(Debug, Clone)]
pub(crate) struct PlanPart<'a> {
    pub op: Temporal,
    pub formula: &'a StateFormula,
    /// Always: the checkpoints it is imposed at; Eventually: the candidate reach checkpoints.
    pub checkpoints: Vec<usize>,
    /// Eventually: the chosen reach checkpoint.
    pub reach: usize,
}

/// A hint for the first subproblem after the relaxed phase: the ball `literal` of Always part
/// `part` is linearized at the point `centre + side · radius · normal` wherever the plan is inside
/// it, so that the plan passes it on that side.
#[derive(Debug, Clone)]
pub(crate) struct SideHint {
    pub part: usize,
    pub literal: usize,
    pub normal: Vec<f64>,
    pub side: f64,
}

/// The SCP's state: the problem, the current plan and its linearization, the program.
pub(crate) struct Scp<'a> {
    pub plant: &'a dyn Plant,
    pub grid: &'a Grid,
    pub x0: &'a [f64],
    pub bounds: &'a InputBounds,
    pub parts: Vec<PlanPart<'a>>,
    pub program: ConicProgram,
    pub conic: DefaultSettings<f64>,
    /// The current plan's inputs (one per block) and its rollout.
    pub inputs: Vec<f64>,
    pub lin: Linearization,
    trial: Linearization,
    candidate: Vec<f64>,
    z: Vec<f64>,
    grad: Vec<f64>,
    /// The clearance margin δ (state units).
    pub delta: f64,
    /// Side hints for the next subproblem.
    pub hints: Vec<SideHint>,
    /// Convex solves so far.
    pub solves: usize,
    /// Whether a trust region is needed (nonlinear plant or expression predicates).
    needs_trust: bool,
}

impl<'a> Scp<'a> {
    pub fn new(
        plant: &'a dyn Plant,
        grid: &'a Grid,
        x0: &'a [f64],
        bounds: &'a InputBounds,
        parts: Vec<PlanPart<'a>>,
        solver: &crate::settings::SolverSettings,
    ) -> Self {
        let expression = parts.iter().any(|p| {
            p.formula
                .literals()
                .iter()
                .any(|mu| matches!(mu.shape(), Shape::Expression { .. }))
        });
        // The scenario's conic solver and tolerances (`[controller.solver]`).
        let mut program = ConicProgram::default();
        program.configure(solver);
        let conic = solver.conic_settings();
        Scp {
            plant,
            grid,
            x0,
            bounds,
            parts,
            program,
            conic,
            inputs: Vec::new(),
            lin: Linearization::default(),
            trial: Linearization::default(),
            candidate: Vec::new(),
            z: Vec::new(),
            grad: vec![0.0; x0.len()],
            delta: 0.01,
            hints: Vec::new(),
            solves: 0,
            needs_trust: expression || !plant.is_linear(),
        }
    }

    fn m(&self) -> usize {
        self.plant.input_dim()
    }

    fn n(&self) -> usize {
        self.plant.state_dim()
    }

    /// Sets the current plan to `inputs` and linearizes around its rollout.
    pub fn set_inputs(&mut self, inputs: &[f64]) {
        self.inputs.clear();
        self.inputs.extend_from_slice(inputs);
        self.lin
            .compute(self.plant, self.grid, self.x0, &self.inputs);
    }

    /// The regularization cost of `inputs`.
    fn cost(&self, inputs: &[f64]) -> f64 {
        let m = self.m();
        let blocks = self.grid.blocks() as f64;
        inputs
            .chunks(m)
            .map(|u| {
                (0..m)
                    .map(|j| {
                        let (lo, hi) = (self.bounds.lower[j], self.bounds.upper[j]);
                        ((u[j] - 0.5 * (lo + hi)) / (0.5 * (hi - lo))).powi(2)
                    })
                    .sum::<f64>()
            })
            .sum::<f64>()
            * REGULARIZATION
            / blocks
    }

    /// The shortfall of `states` (checkpoint states): per Always part and block the largest
    /// `fraction · e_μ − h_μ` over its checkpoints there and its literals, per Eventually part the
    /// largest at its reach checkpoint, each counted when positive. `relaxed` leaves out the
    /// linearized (non-convex) literals of Always parts.
    pub fn shortfall(&self, states: &[f64], relaxed: bool, fraction: f64) -> f64 {
        let n = self.n();
        let mut total = 0.0;
        for part in &self.parts {
            let worst = |c: usize| {
                let x = &states[c * n..(c + 1) * n];
                part.formula
                    .literals()
                    .iter()
                    .filter(|mu| {
                        !(relaxed
                            && part.op == Temporal::Always
                            && curvature(mu) == Curvature::Linearized)
                    })
                    .map(|mu| fraction * margin(mu, self.delta) - mu.value(x))
                    .fold(0.0_f64, f64::max)
            };
            match part.op {
                Temporal::Eventually => total += worst(part.reach),
                Temporal::Always => {
                    let mut block = usize::MAX;
                    let mut block_worst = 0.0_f64;
                    for &c in &part.checkpoints {
                        let b = if c == 0 {
                            usize::MAX - 1
                        } else {
                            self.grid.block_of(c)
                        };
                        if b != block {
                            total += block_worst;
                            block_worst = 0.0;
                            block = b;
                        }
                        block_worst = block_worst.max(worst(c));
                    }
                    total += block_worst;
                }
            }
        }
        total
    }

    /// Whether the current plan meets every planned constraint (to [`FEASIBLE_FRACTION`] of its
    /// margin).
    pub fn feasible(&self, relaxed: bool) -> bool {
        self.shortfall(&self.lin.states, relaxed, FEASIBLE_FRACTION) <= 0.0
    }

    fn merit(&self, inputs: &[f64], states: &[f64], relaxed: bool) -> f64 {
        self.cost(inputs) + SLACK_WEIGHT * self.shortfall(states, relaxed, 1.0)
    }

    /// Variable index of `u_b`.
    fn var_u(&self, b: usize) -> usize {
        b * (self.m() + self.n())
    }

    /// Variable index of `x_b`, `b ≥ 1`.
    fn var_x(&self, b: usize) -> usize {
        (b - 1) * (self.m() + self.n()) + self.m()
    }

    /// Component `i` of checkpoint `c`'s state as an affine expression of the variables.
    fn state_affine(&self, c: usize, i: usize) -> Affine {
        let (n, m) = (self.n(), self.m());
        if c == 0 {
            return Affine::constant(self.x0[i]);
        }
        let b = self.grid.block_of(c);
        if c == self.grid.block_last(b) {
            return Affine::term(self.var_x(b + 1) + i, 1.0);
        }
        let lin = &self.lin;
        let xb = lin.state(self.grid.block_first(b), n);
        let ub = &self.inputs[b * m..(b + 1) * m];
        let mut e = Affine::constant(lin.state(c, n)[i]);
        if b > 0 {
            for (j, &xbj) in xb.iter().enumerate() {
                let d = lin.dx(c, n, i, j);
                if d != 0.0 {
                    e.terms.push((self.var_x(b) + j, d));
                    e.constant -= d * xbj;
                }
            }
        }
        for (j, &ubj) in ub.iter().enumerate() {
            let d = lin.du(c, n, m, i, j);
            if d != 0.0 {
                e.terms.push((self.var_u(b) + j, d));
                e.constant -= d * ubj;
            }
        }
        e
    }

    /// The point where literal `literal` of part `part` is linearized at checkpoint `c`: the
    /// plan's state there, or, under a side hint and inside the ball, the hinted tangent point.
    fn linearization_point(&self, part: usize, literal: usize, c: usize) -> Vec<f64> {
        let n = self.n();
        let mut at = self.lin.state(c, n).to_vec();
        let mu = &self.parts[part].formula.literals()[literal];
        if let Some(hint) = self
            .hints
            .iter()
            .find(|h| h.part == part && h.literal == literal)
        {
            if let Shape::Ball { center, radius } = mu.shape() {
                if mu.value(&at) < 0.0 {
                    for (k, &i) in mu.indices().iter().enumerate() {
                        at[i] = center[k] + hint.side * radius * hint.normal[k];
                    }
                }
            }
        }
        at
    }

    /// Builds the subproblem around the current plan (without the linearized Always literals when
    /// `relaxed`, with the trust region `rho` when finite).
    fn build(&mut self, relaxed: bool, rho: f64) {
        let (n, m) = (self.n(), self.m());
        let blocks = self.grid.blocks();
        let mut prog = std::mem::take(&mut self.program);
        prog.reset(blocks * (m + n));
        // Objective: the input regularization.
        for b in 0..blocks {
            for j in 0..m {
                let (lo, hi) = (self.bounds.lower[j], self.bounds.upper[j]);
                let half = 0.5 * (hi - lo);
                let w = 2.0 * REGULARIZATION / (half * half * blocks as f64);
                prog.add_quadratic_cost(self.var_u(b) + j, w);
                prog.add_linear_cost(self.var_u(b) + j, -w * 0.5 * (lo + hi));
            }
        }
        // Dynamics: x_{b+1} equals the linearized rollout at the block's last checkpoint.
        for b in 0..blocks {
            let c = self.grid.block_last(b);
            let xb = self.lin.state(self.grid.block_first(b), n).to_vec();
            for i in 0..n {
                let row = prog.new_equal_zero();
                row.terms.push((self.var_x(b + 1) + i, 1.0));
                let mut constant = self.lin.state(c, n)[i];
                if b > 0 {
                    for (j, &xbj) in xb.iter().enumerate() {
                        let d = self.lin.dx(c, n, i, j);
                        if d != 0.0 {
                            row.terms.push((self.var_x(b) + j, -d));
                            constant -= d * xbj;
                        }
                    }
                }
                for j in 0..m {
                    let d = self.lin.du(c, n, m, i, j);
                    if d != 0.0 {
                        row.terms.push((self.var_u(b) + j, -d));
                        constant -= d * self.inputs[b * m + j];
                    }
                }
                row.constant = -constant;
            }
        }
        // Input bounds and the trust region.
        for b in 0..blocks {
            for j in 0..m {
                let u = self.var_u(b) + j;
                let (lo, hi) = (self.bounds.lower[j], self.bounds.upper[j]);
                let (mut lower, mut upper) = (lo, hi);
                if rho.is_finite() {
                    let centre = self.inputs[b * m + j];
                    lower = lower.max(centre - rho * (hi - lo));
                    upper = upper.min(centre + rho * (hi - lo));
                }
                let row = prog.new_non_negative();
                row.terms.push((u, 1.0));
                row.constant = -lower;
                let row = prog.new_non_negative();
                row.terms.push((u, -1.0));
                row.constant = upper;
            }
        }
        // The nonlinear trust region on the states: |x_b − x̄_b| ≤ ρ · STATE_TRUST per component,
        // which keeps the predicted trajectory where the linearization holds (an unstable plant
        // amplifies small input changes along the horizon).
        if rho.is_finite() && !self.plant.is_linear() {
            for b in 1..=blocks {
                let c = self.grid.block_last(b - 1);
                for i in 0..n {
                    let centre = self.lin.state(c, n)[i];
                    let radius = rho * STATE_TRUST;
                    let row = prog.new_non_negative();
                    row.terms.push((self.var_x(b) + i, 1.0));
                    row.constant = radius - centre;
                    let row = prog.new_non_negative();
                    row.terms.push((self.var_x(b) + i, -1.0));
                    row.constant = radius + centre;
                }
            }
        }
        // The task's rows.
        let mut grad = std::mem::take(&mut self.grad);
        for p in 0..self.parts.len() {
            let part = &self.parts[p];
            let checkpoints: Vec<usize> = match part.op {
                Temporal::Always => part
                    .checkpoints
                    .iter()
                    .copied()
                    .filter(|&c| c > 0)
                    .collect(),
                Temporal::Eventually if part.reach > 0 => vec![part.reach],
                Temporal::Eventually => Vec::new(),
            };
            let mut slack: Option<(usize, usize)> = None;
            for c in checkpoints {
                let b = self.grid.block_of(c);
                let s = match slack {
                    Some((block, s)) if block == b || part.op == Temporal::Eventually => s,
                    _ => {
                        let s = prog.add_variable(SLACK_WEIGHT);
                        prog.non_negative(Affine::term(s, 1.0));
                        slack = Some((b, s));
                        s
                    }
                };
                for (l, mu) in part.formula.literals().iter().enumerate() {
                    let linearized = curvature(mu) == Curvature::Linearized;
                    if relaxed && part.op == Temporal::Always && linearized {
                        continue;
                    }
                    let at = if linearized {
                        self.linearization_point(p, l, c)
                    } else {
                        Vec::new()
                    };
                    let state = |i: usize| self.state_affine(c, i);
                    let e = margin(mu, self.delta);
                    predicate_rows(&mut prog, mu, &state, e, Some(s), &at, &mut grad);
                }
            }
        }
        self.grad = grad;
        self.program = prog;
    }

    /// Solves the subproblem; the clamped inputs of its solution go to `self.candidate`.
    fn solve(&mut self) -> bool {
        self.solves += 1;
        let solved = self
            .program
            .solve_into(&self.conic, &mut self.z)
            .is_solved();
        if !solved || self.z.iter().any(|v| !v.is_finite()) {
            return false;
        }
        let (m, blocks) = (self.m(), self.grid.blocks());
        self.candidate.clear();
        for b in 0..blocks {
            let at = self.var_u(b);
            self.candidate.extend_from_slice(&self.z[at..at + m]);
            let len = self.candidate.len();
            self.bounds.clamp(&mut self.candidate[len - m..]);
        }
        true
    }

    /// Iterates from the current plan until it meets its constraints (`true`), stalls, or runs out
    /// of `iterations` or time.
    pub fn iterate(&mut self, relaxed: bool, iterations: usize, deadline: Option<Instant>) -> bool {
        let mut rho = if self.needs_trust {
            TRUST_START
        } else {
            f64::INFINITY
        };
        let mut merit = self.merit(&self.inputs, &self.lin.states, relaxed);
        let mut stalled = 0;
        for _ in 0..iterations {
            if self.feasible(relaxed) {
                return true;
            }
            if deadline.is_some_and(|d| Instant::now() > d) {
                break;
            }
            self.build(relaxed, rho);
            let solved = self.solve();
            let hinted = !self.hints.is_empty();
            self.hints.clear();
            if !solved {
                rho = if rho.is_finite() {
                    0.5 * rho
                } else {
                    TRUST_START
                };
                if rho < TRUST_MIN {
                    break;
                }
                continue;
            }
            self.trial
                .states_only(self.plant, self.grid, self.x0, &self.candidate);
            let trial = self.merit(&self.candidate, &self.trial.states, relaxed);
            if trial < merit || hinted {
                let gain = merit - trial;
                let candidate = std::mem::take(&mut self.candidate);
                self.set_inputs(&candidate);
                self.candidate = candidate;
                stalled = if gain <= 1e-9 * (1.0 + merit.abs()) {
                    stalled + 1
                } else {
                    0
                };
                merit = trial;
                if rho.is_finite() {
                    rho = (2.0 * rho).min(TRUST_MAX);
                }
                if stalled >= 3 {
                    break;
                }
            } else {
                rho = if rho.is_finite() {
                    0.5 * rho
                } else {
                    TRUST_START
                };
                if rho < TRUST_MIN {
                    break;
                }
            }
        }
        self.feasible(relaxed)
    }

    /// The side hints the current plan suggests: for every ball to be avoided (over two
    /// components) that the plan enters, the unit normal of its chord through the ball.
    pub fn crossings(&self) -> Vec<SideHint> {
        let n = self.n();
        let mut hints = Vec::new();
        for (p, part) in self.parts.iter().enumerate() {
            if part.op != Temporal::Always {
                continue;
            }
            for (l, mu) in part.formula.literals().iter().enumerate() {
                let (Shape::Ball { .. }, Side::Outside, [i, j]) =
                    (mu.shape(), mu.side(), mu.indices())
                else {
                    continue;
                };
                let inside: Vec<usize> = part
                    .checkpoints
                    .iter()
                    .copied()
                    .filter(|&c| mu.value(self.lin.state(c, n)) < 0.0)
                    .collect();
                let (Some(&first), Some(&last)) = (inside.first(), inside.last()) else {
                    continue;
                };
                let (a, b) = (self.lin.state(first, n), self.lin.state(last, n));
                let d = [b[*i] - a[*i], b[*j] - a[*j]];
                let norm = (d[0] * d[0] + d[1] * d[1]).sqrt();
                if norm < 1e-9 {
                    continue;
                }
                hints.push(SideHint {
                    part: p,
                    literal: l,
                    normal: vec![-d[1] / norm, d[0] / norm],
                    side: 1.0,
                });
            }
        }
        hints
    }
}
