//! The MPC backup on a nonlinear plant (the kinematic unicycle), docs/method.md "Nonlinear
//! plants": every plan it returns is the true RK4 rollout of its own inputs, inside the input
//! bounds, and — unless it is a recovery plan — reaches the target and keeps the obstacle at every
//! node on that true rollout; each solve reports its iteration count within the budget.

use bcbf::backup::{BackupStatus, MpcBackup, Schedule};
use bcbf::barrier::AlwaysSet;
use bcbf::dynamics::{Dynamics, Plant, Unicycle, UnicycleParams};
use bcbf::sensitivity::{rollout_open_loop, RolloutWork};
use bcbf::settings::{InputBounds, Settings};
use bcbf::spec::{Predicate, Task};
use nalgebra::DMatrix;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]

    #[test]
    fn unicycle_plans_are_true_rollouts_that_reach_and_avoid(
        px in -0.5..0.5f64,
        py in -0.5..0.5f64,
        theta in -3.1..3.1f64,
        t in 0.0..0.8f64,
    ) {
        let plant = Unicycle::model(UnicycleParams::default()).unwrap();
        let p = ["px", "py"];
        let task = Task::builder(plant.state_names())
            .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
            .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
            .build()
            .unwrap();
        let settings = Settings::defaults(2);
        let always = AlwaysSet::new(&task, settings.kappa, settings.gamma_always, 3);
        let part = &task.parts()[1];
        let schedule = Schedule::new(part.a, part.b, settings.lead, settings.horizon);
        let mut backup = MpcBackup::new(1, part.formula.clone(), schedule, &settings, 3, 2);
        let bounds = InputBounds { lower: vec![-2.0, -3.0], upper: vec![2.0, 3.0] };
        let mut x = vec![px, py, theta];
        let mut work = RolloutWork::new(3, 2);
        // A few control steps: the first solve is cold, the later ones warm.
        for step in 0..4 {
            let now = t + step as f64 * 0.01;
            let status = backup.solve(&plant, &x, now, &always, &bounds);
            match status {
                BackupStatus::Solved { iterations } | BackupStatus::NotConverged { iterations }
                | BackupStatus::Recovery { iterations } => {
                    prop_assert!(iterations >= 1 && iterations <= settings.scp_iterations);
                }
                _ => {}
            }
            let Some(plan) = backup.plan() else { continue };
            let k = plan.stages();
            let mut states = vec![0.0; (k + 1) * 3];
            let mut sens = vec![DMatrix::zeros(3, 3); k + 1];
            rollout_open_loop(&plant, &x, &plan.inputs, plan.stage_dt, &mut states, &mut sens, &mut work);
            for (a, b) in states.iter().zip(&plan.states) {
                prop_assert!((a - b).abs() <= 1e-9, "plan is not the rollout of its inputs");
            }
            for stage in plan.inputs.chunks(2) {
                for ((u, lo), hi) in stage.iter().zip(&bounds.lower).zip(&bounds.upper) {
                    prop_assert!(*u >= lo - 1e-12 && *u <= hi + 1e-12);
                }
            }
            if matches!(status, BackupStatus::Solved { .. } | BackupStatus::NotConverged { .. }) {
                let node = |i: usize| &plan.states[i * 3..i * 3 + 2];
                let target = 1.0 - (node(k)[0] - 2.0).powi(2) - (node(k)[1] - 4.0).powi(2);
                prop_assert!(target >= -1e-6, "terminal h = {target}");
                for i in 1..=k {
                    let h = (node(i)[0] - 5.0).powi(2) + (node(i)[1] - 2.0).powi(2) - 2.25;
                    prop_assert!(h >= -1e-6, "node {i}: obstacle h = {h}");
                }
            }
            // Apply the plan's first input for one control period.
            let mut next = vec![0.0; 3];
            plant.step(&x, &plan.inputs[..2], 0.01, &mut next);
            x = next;
        }
    }
}
