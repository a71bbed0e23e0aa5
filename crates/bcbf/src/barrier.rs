//! The Always parts as one time-varying safe set `h_G(x, t)` (15), (16), docs/method.md.
//!
//! `h_G(x, t) = −(1/κ) ln Σ_{j active at t} Σ_{μ ∈ ψ_j} exp(−κ h_μ(x))`: inactive parts are left out
//! (they are `+∞`, not `0`), and the parts' own conjunctions are flattened into the same smooth
//! minimum (the smooth minimum is associative in this way). With no active part there is no Always
//! constraint at `t` and [`AlwaysSet::value_grad`] returns `None`.

use crate::spec::{SmoothMin, StateFormula, Task};

/// Tolerance on window ends, so that node times computed as `t + kΔ` do not miss a closed window end
/// by rounding.
pub const WINDOW_EPS: f64 = 1e-9;

/// One Always part as the barrier sees it.
#[derive(Debug, Clone)]
pub struct AlwaysPart {
    /// Index of the part in the task.
    pub part: usize,
    /// Window start `a_j`.
    pub a: f64,
    /// Window end `b_j`.
    pub b: f64,
    /// `ψ_j`.
    pub formula: StateFormula,
}

impl AlwaysPart {
    /// Whether the part is active at `t` (closed window).
    pub fn is_active(&self, t: f64) -> bool {
        self.overlaps(t, t)
    }

    /// Whether the window meets `[t0, t1]`. A backup node `k` carries the part when its window
    /// meets the stage `[t_{k−1}, t_k]` leading to the node, so a window that closes between two
    /// nodes still constrains the node after it (conservative in the stage's interior).
    pub fn overlaps(&self, t0: f64, t1: f64) -> bool {
        self.a - WINDOW_EPS <= t1 && t0 <= self.b + WINDOW_EPS
    }
}

/// `h_G` with `α(h) = γ_G h`.
#[derive(Debug, Clone)]
pub struct AlwaysSet {
    parts: Vec<AlwaysPart>,
    kappa: f64,
    gamma: f64,
    margin: f64,
    scratch: Vec<f64>,
}

impl AlwaysSet {
    /// The Always parts of `task`, for a state of length `n`.
    pub fn new(task: &Task, kappa: f64, gamma: f64, n: usize) -> Self {
        // A part whose formula is `True` constrains nothing; the monitor still evaluates it.
        let parts = task
            .always_indices()
            .filter(|&j| !task.parts()[j].formula.literals().is_empty())
            .map(|j| {
                let p = &task.parts()[j];
                AlwaysPart {
                    part: j,
                    a: p.a,
                    b: p.b,
                    formula: p.formula.clone(),
                }
            })
            .collect();
        AlwaysSet {
            parts,
            kappa,
            gamma,
            margin: 0.0,
            scratch: vec![0.0; n],
        }
    }

    /// The same set with every value lowered by `margin ≥ 0` (`controller.always_margin`): the
    /// backups and the filter then keep `h_G ≥ margin` at their nodes, which covers the chords
    /// of the closed-loop trajectory between nodes and control instants.
    pub fn with_margin(mut self, margin: f64) -> Self {
        self.margin = margin;
        self
    }

    /// The margin of [`AlwaysSet::with_margin`].
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// The Always parts.
    pub fn parts(&self) -> &[AlwaysPart] {
        &self.parts
    }

    /// Total number of predicates over all Always parts.
    pub fn literal_count(&self) -> usize {
        self.parts.iter().map(|p| p.formula.literals().len()).sum()
    }

    /// Whether any part is active at `t`.
    pub fn any_active(&self, t: f64) -> bool {
        self.parts.iter().any(|p| p.is_active(t))
    }

    /// Whether any part is active somewhere in `[t0, t1]`.
    pub fn any_active_within(&self, t0: f64, t1: f64) -> bool {
        self.parts
            .iter()
            .any(|p| p.a - WINDOW_EPS <= t1 && t0 <= p.b + WINDOW_EPS)
    }

    /// `h_G(x, t)` and `∇ₓh_G` into `grad`, or `None` when no part is active at `t`.
    /// `h_G` has no explicit time dependence between switches, so `∂h_G/∂t = 0` there.
    pub fn value_grad(&mut self, x: &[f64], t: f64, grad: &mut [f64]) -> Option<f64> {
        self.value_grad_during(x, t, t, grad)
    }

    /// `h_G` over the parts whose window meets `[t0, t1]` (see [`AlwaysPart::overlaps`]).
    pub fn value_grad_during(
        &mut self,
        x: &[f64],
        t0: f64,
        t1: f64,
        grad: &mut [f64],
    ) -> Option<f64> {
        let mut scratch = std::mem::take(&mut self.scratch);
        let h = self.value_grad_with(x, t0, t1, grad, &mut scratch);
        self.scratch = scratch;
        h
    }

    /// As [`AlwaysSet::value_grad_during`], with caller-provided scratch of the state's length.
    pub fn value_grad_with(
        &self,
        x: &[f64],
        t0: f64,
        t1: f64,
        grad: &mut [f64],
        scratch: &mut [f64],
    ) -> Option<f64> {
        let mut acc = SmoothMin::new(self.kappa);
        for part in self.parts.iter().filter(|p| p.overlaps(t0, t1)) {
            for mu in part.formula.literals() {
                let h = mu.smooth_value_grad(x, self.kappa, scratch);
                acc.push(h, scratch, grad);
            }
        }
        (acc.count() > 0).then(|| acc.finish(grad) - self.margin)
    }

    /// Indices (into [`AlwaysSet::parts`]) of the parts whose window meets `[t0, t1]`, into `out`.
    pub fn active_over(&self, t0: f64, t1: f64, out: &mut Vec<usize>) {
        out.clear();
        out.extend(
            self.parts
                .iter()
                .enumerate()
                .filter(|(_, p)| p.overlaps(t0, t1))
                .map(|(j, _)| j),
        );
    }

    /// The class-K function `α(h) = γ_G h`.
    pub fn alpha(&self, h: f64) -> f64 {
        self.gamma * h
    }
}
