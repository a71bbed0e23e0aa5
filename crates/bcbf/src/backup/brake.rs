//! The braking safety backup, docs/method.md: the plant's braking policy `π_brake(x)` rolled out over a
//! fixed horizon, with closed-loop sensitivities. It protects the Always set in intervals where no
//! Eventually backup exists (e.g. after one target is reached and before the next backup starts).

use super::BackupPlan;
use crate::dynamics::Plant;
use crate::sensitivity::RolloutWork;
use crate::settings::InputBounds;

/// The braking backup with its buffers.
#[derive(Debug)]
pub struct BrakeBackup {
    horizon: f64,
    plan: BackupPlan,
    work: RolloutWork,
}

impl BrakeBackup {
    /// A braking backup over `horizon` seconds in `stages` stages.
    pub fn new(horizon: f64, stages: usize, n: usize, m: usize) -> Self {
        BrakeBackup {
            horizon,
            plan: BackupPlan::new(n, m, stages),
            work: RolloutWork::new(n, m),
        }
    }

    /// Rolls the braking policy out from `x` at time `t`.
    ///
    /// # Panics
    /// If the plant has no braking policy ([`SafetyFilter::new`](crate::filter::SafetyFilter::new)
    /// rejects such a plant for a task with an Always part).
    pub fn compute<P: Plant + ?Sized>(
        &mut self,
        plant: &P,
        x: &[f64],
        t: f64,
        bounds: &InputBounds,
    ) -> &BackupPlan {
        let brake = plant
            .braking()
            .expect("the plant has a braking policy (checked by SafetyFilter::new)");
        let stages = self.plan.stages();
        let dt = self.horizon / stages as f64;
        self.plan.start_time = t;
        self.plan.rollout_policy(
            plant,
            x,
            dt,
            |xk, u, jac| brake.braking_input(xk, &bounds.lower, &bounds.upper, u, jac),
            &mut self.work,
        );
        &self.plan
    }

    /// The last rolled-out plan.
    pub fn plan(&self) -> &BackupPlan {
        &self.plan
    }
}
