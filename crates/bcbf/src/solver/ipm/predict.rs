//! The step's prediction of the active rows. The first solve of a control step
//! ([`Ipm::begin_step`], called by the MPC) starts its hot start from a prediction instead of the
//! previous solution's rows: each nonnegative row's trend over the solutions that ended the last
//! two steps is extrapolated (a free row joins when `2s_t − s_{t−1} < 0`, an active one leaves
//! when `y_t + 0.75 (y_t − y_{t−1}) < 0`: freeing a bound wrongly costs more than keeping it). A
//! plan's switching times cross about `dt · K / H` stage boundaries per step, so the changes grow
//! with `K`, and the trend of the rows next to a switching time foresees many of them. If the
//! polish from the predicted rows fails, the previous solution's rows are tried before the
//! interior point. Only step to step: between an SCP's iterations of one step the rows move with
//! the linearization, not with time, and extrapolating them there cost more rounds than it saved
//! (BENCHMARKS.md).

use super::Ipm;

/// A step's prediction frees an active row when its multiplier's trend over the last step, taken
/// this far (in steps), crosses zero (a free row joins when its slack's, taken one step, does).
/// Less than a step because a bound freed wrongly costs more than one kept wrongly (the freed
/// inputs swing, see [`super::polish`]; BENCHMARKS.md).
const PREDICT_LEAVE: f64 = 0.75;

/// The state of the prediction between solves.
#[derive(Debug, Default)]
pub(super) struct Prediction {
    /// The slacks and multipliers of the nonnegative rows of the solution that ended the previous
    /// step, if known.
    anchor_s: Vec<f64>,
    anchor_y: Vec<f64>,
    anchor_known: bool,
    /// The active rows before the prediction, while the next solve has not tried it.
    unpredicted: Vec<bool>,
    /// Whether the active rows hold a prediction the next solve has not tried.
    pub(super) pending: bool,
}

impl Prediction {
    /// Forgets the anchor and any pending prediction (a new structure).
    pub(super) fn forget(&mut self) {
        self.anchor_known = false;
        self.pending = false;
    }

    /// Sizes the buffers for `mc` cone rows.
    pub(super) fn resize(&mut self, mc: usize) {
        self.unpredicted.resize(mc, false);
        self.anchor_s.resize(mc, 0.0);
        self.anchor_y.resize(mc, 0.0);
    }
}

impl Ipm {
    /// Marks the next solve as the first of a new control step: its first guess of the active
    /// rows is extrapolated from the solutions that ended the last two steps.
    pub fn begin_step(&mut self) {
        let pred = &mut self.prediction;
        if !self.active_known {
            pred.anchor_known = false;
            return;
        }
        let ml = self.structure.cones.nonneg;
        pred.pending = false;
        if pred.anchor_known {
            pred.unpredicted[..ml].copy_from_slice(&self.active[..ml]);
            for r in 0..ml {
                let guess = if self.active[r] {
                    let (y, y0) = (self.pol_y[r], pred.anchor_y[r]);
                    y + PREDICT_LEAVE * (y - y0) >= 0.0
                } else {
                    2.0 * self.pol_s[r] - pred.anchor_s[r] < 0.0
                };
                if guess != self.active[r] {
                    self.active[r] = guess;
                    self.counters.predicted += 1;
                    pred.pending = true;
                }
            }
        }
        pred.anchor_s[..ml].copy_from_slice(&self.pol_s[..ml]);
        pred.anchor_y[..ml].copy_from_slice(&self.pol_y[..ml]);
        pred.anchor_known = true;
    }

    /// Puts back the active rows of the previous solution (of the `ml` nonnegative rows) after its
    /// prediction missed.
    pub(super) fn undo_prediction(&mut self, ml: usize) {
        self.active[..ml].copy_from_slice(&self.prediction.unpredicted[..ml]);
    }
}
