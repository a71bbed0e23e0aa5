//! The planner's time grid and its rollouts through the plant.
//!
//! The grid is the scenario's own: control steps `t_s = s·dt` of length `h_s = min(dt, end − t_s)`,
//! each integrated with `substeps` steps of the plant's discretization, exactly as
//! [`crate::sim::simulate_with`] samples a run. The planner's decisions are grouped into *blocks* of
//! consecutive control steps, one input held over each block. Its *checkpoints* are the start
//! state (checkpoint 0) and the state at the end of every control step (checkpoint `s + 1` ends
//! step `s`); the task's constraints are imposed there, and the monitor judges every substep.

use crate::dynamics::Plant;
use nalgebra::DMatrix;

/// The control steps from the start to the end, grouped into blocks.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    /// `(t_s, h_s)` of every control step, in order.
    pub steps: Vec<(f64, f64)>,
    /// Substeps per control step.
    pub substeps: usize,
    /// Block `b` holds the steps `block_start[b]..block_start[b + 1]`.
    pub block_start: Vec<usize>,
    /// The block of every step.
    pub step_block: Vec<usize>,
}

impl Grid {
    /// The grid from the control instant `start` (a multiple of `dt`) to `end`, with blocks of
    /// `per_block` control steps (the last one may be shorter).
    pub fn new(
        start: f64,
        end: f64,
        dt: f64,
        substeps: usize,
        per_block: usize,
    ) -> Result<Grid, String> {
        let total = crate::sim::step_count(end, dt, crate::sim::MAX_STEPS)
            .map_err(|e| format!("the plan's end time: {e}"))?;
        let first = (start / dt).round();
        if !(start.is_finite() && start >= 0.0) || (first * dt - start).abs() > 1e-9 * dt.max(1.0) {
            return Err(format!(
                "the start time {} is not a control instant (a multiple of controller.dt = {})",
                crate::messages::number(start),
                crate::messages::number(dt)
            ));
        }
        // Float checked: finite, non-negative and a whole number.
        let first = first as usize;
        if first >= total {
            return Err(format!(
                "the start time {} is not before the end time {}",
                crate::messages::number(start),
                crate::messages::number(end)
            ));
        }
        let steps: Vec<(f64, f64)> = (first..total)
            .map(|s| {
                let t = s as f64 * dt;
                (t, dt.min(end - t))
            })
            .collect();
        let per_block = per_block.max(1);
        let mut block_start: Vec<usize> = (0..steps.len()).step_by(per_block).collect();
        block_start.push(steps.len());
        let step_block = (0..steps.len()).map(|s| s / per_block).collect();
        Ok(Grid {
            steps,
            substeps: substeps.max(1),
            block_start,
            step_block,
        })
    }

    /// Number of blocks.
    pub fn blocks(&self) -> usize {
        self.block_start.len() - 1
    }

    /// Number of checkpoints (the start and the end of every step).
    pub fn checkpoints(&self) -> usize {
        self.steps.len() + 1
    }

    /// The time of checkpoint `c`, as the monitor's sample there is timed.
    pub fn time(&self, c: usize) -> f64 {
        if c == 0 {
            self.steps[0].0
        } else {
            let (t, h) = self.steps[c - 1];
            t + h
        }
    }

    /// The block whose input moves the plant into checkpoint `c ≥ 1`.
    pub fn block_of(&self, c: usize) -> usize {
        self.step_block[c - 1]
    }

    /// The checkpoint at the start of block `b`.
    pub fn block_first(&self, b: usize) -> usize {
        self.block_start[b]
    }

    /// The checkpoint at the end of block `b`.
    pub fn block_last(&self, b: usize) -> usize {
        self.block_start[b + 1]
    }

    /// Calls `visit` for every monitor sample of the rollout of `inputs` (one input per
    /// block, `m` values each) from `x0`: the start, then every substep, timed as
    /// [`crate::sim::simulate_with`] times them. `visit` receives the checkpoint index where the
    /// sample is one (`Some(0)` at the start, `Some(s + 1)` at the end of step `s`), the time and
    /// the state.
    pub fn samples(
        &self,
        plant: &dyn Plant,
        x0: &[f64],
        inputs: &[f64],
        mut visit: impl FnMut(Option<usize>, f64, &[f64]),
    ) {
        let (n, m) = (x0.len(), inputs.len() / self.blocks().max(1));
        let mut x = x0.to_vec();
        let mut next = vec![0.0; n];
        visit(Some(0), self.time(0), &x);
        for (s, &(t, h)) in self.steps.iter().enumerate() {
            let b = self.step_block[s];
            let u = &inputs[b * m..(b + 1) * m];
            let sub = h / self.substeps as f64;
            for k in 0..self.substeps {
                plant.step(&x, u, sub, &mut next);
                std::mem::swap(&mut x, &mut next);
                let ts = if k + 1 == self.substeps {
                    t + h
                } else {
                    t + (k + 1) as f64 * sub
                };
                visit((k + 1 == self.substeps).then_some(s + 1), ts, &x);
            }
        }
    }
}

/// A rollout with its sensitivities: the state at every checkpoint, and for every checkpoint
/// `c ≥ 1` in block `b` the Jacobians of that state with respect to the block's start state
/// (`n × n`) and to its input (`n × m`), row-major.
#[derive(Debug, Clone, Default)]
pub(crate) struct Linearization {
    /// Checkpoint states, `n` each.
    pub states: Vec<f64>,
    /// `∂x_c/∂x_b`, `n²` per checkpoint `c ≥ 1` (index `c − 1`).
    pub jac_x: Vec<f64>,
    /// `∂x_c/∂u_b`, `n·m` per checkpoint `c ≥ 1`.
    pub jac_u: Vec<f64>,
    /// Whether the Jacobians are those of a linear plant (then they do not depend on the point
    /// and are computed once).
    linear_ready: bool,
}

impl Linearization {
    /// The state at checkpoint `c`.
    pub fn state(&self, c: usize, n: usize) -> &[f64] {
        &self.states[c * n..(c + 1) * n]
    }

    /// `∂x_c/∂x_b` entry `(i, j)`.
    pub fn dx(&self, c: usize, n: usize, i: usize, j: usize) -> f64 {
        self.jac_x[(c - 1) * n * n + i * n + j]
    }

    /// `∂x_c/∂u_b` entry `(i, j)`.
    pub fn du(&self, c: usize, n: usize, m: usize, i: usize, j: usize) -> f64 {
        self.jac_u[(c - 1) * n * m + i * m + j]
    }

    /// Rolls `inputs` out from `x0` on `grid`, with the Jacobians (exact, through every substep's
    /// [`crate::dynamics::Dynamics::step_jacobians`]).
    pub fn compute(&mut self, plant: &dyn Plant, grid: &Grid, x0: &[f64], inputs: &[f64]) {
        let (n, m) = (plant.state_dim(), plant.input_dim());
        let checkpoints = grid.checkpoints();
        self.states.resize(checkpoints * n, 0.0);
        self.states[..n].copy_from_slice(x0);
        let jacobians = !(plant.is_linear() && self.linear_ready);
        if jacobians {
            self.jac_x.resize((checkpoints - 1) * n * n, 0.0);
            self.jac_u.resize((checkpoints - 1) * n * m, 0.0);
        }
        let mut x = x0.to_vec();
        let mut next = vec![0.0; n];
        let (mut a, mut bm) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
        let (mut phi_x, mut phi_u) = (DMatrix::identity(n, n), DMatrix::zeros(n, m));
        let (mut tmp_x, mut tmp_u) = (DMatrix::zeros(n, n), DMatrix::zeros(n, m));
        for (s, &(_, h)) in grid.steps.iter().enumerate() {
            let b = grid.step_block[s];
            if grid.block_start[b] == s {
                phi_x.fill_with_identity();
                phi_u.fill(0.0);
            }
            let u = &inputs[b * m..(b + 1) * m];
            let sub = h / grid.substeps as f64;
            for _ in 0..grid.substeps {
                if jacobians {
                    plant.step_jacobians(&x, u, sub, &mut a, &mut bm);
                    a.mul_to(&phi_x, &mut tmp_x);
                    std::mem::swap(&mut phi_x, &mut tmp_x);
                    a.mul_to(&phi_u, &mut tmp_u);
                    tmp_u += &bm;
                    std::mem::swap(&mut phi_u, &mut tmp_u);
                }
                plant.step(&x, u, sub, &mut next);
                std::mem::swap(&mut x, &mut next);
            }
            let c = s + 1;
            self.states[c * n..(c + 1) * n].copy_from_slice(&x);
            if jacobians {
                for i in 0..n {
                    for j in 0..n {
                        self.jac_x[s * n * n + i * n + j] = phi_x[(i, j)];
                    }
                    for j in 0..m {
                        self.jac_u[s * n * m + i * m + j] = phi_u[(i, j)];
                    }
                }
            }
        }
        self.linear_ready = plant.is_linear();
    }

    /// Rolls `inputs` out without the Jacobians (the states only).
    pub fn states_only(&mut self, plant: &dyn Plant, grid: &Grid, x0: &[f64], inputs: &[f64]) {
        let n = plant.state_dim();
        self.states.resize(grid.checkpoints() * n, 0.0);
        let states = &mut self.states;
        grid.samples(plant, x0, inputs, |checkpoint, _, x| {
            if let Some(c) = checkpoint {
                states[c * n..(c + 1) * n].copy_from_slice(x);
            }
        });
    }
}
