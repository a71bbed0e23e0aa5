//! The solvers' options (`Settings::solver`, `[controller.solver]`): their defaults are the
//! settings the solvers were validated with, bad values are rejected naming their key, a scenario
//! file's choice reaches the filter's QP and its MPC backups' programs, and an observer installed
//! on a filter sees every convex subproblem the backups solve.

use bcbf::scenario::Scenario;
use bcbf::settings::{Settings, SolverSettings};
use bcbf::solver::{quiet_settings, ConicSolver, ProgramRecorder, QpSolver, SolverCounters};
use clarabel::solver::DefaultSettings;
use std::path::Path;

/// The paper scenario with `overrides`.
fn paper(overrides: &[&str]) -> Result<Scenario, bcbf::scenario::ScenarioError> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper.toml");
    let text = std::fs::read_to_string(path).unwrap();
    Scenario::from_toml(&text, "paper.toml", overrides)
}

/// The counters of every MPC backup of a scenario's closed loop, summed; and the programs an
/// observer saw.
fn closed_loop_counters(scenario: &Scenario) -> (SolverCounters, usize) {
    let mut filter = scenario.filter().unwrap();
    let recorder = ProgramRecorder::new();
    filter.observe_solves(recorder.clone());
    scenario.simulate(&mut filter).unwrap();
    let mut sum = SolverCounters::default();
    for program in filter
        .backups()
        .iter()
        .filter_map(|b| b.as_mpc())
        .map(|b| b.program())
    {
        let c = program.counters();
        sum.ipm_solves += c.ipm_solves;
        sum.handed_over += c.handed_over;
        sum.clarabel_setups += c.clarabel_setups;
        sum.clarabel_reuses += c.clarabel_reuses;
    }
    (sum, recorder.len())
}

/// The defaults are the MPC's conic settings of before the options existed (quiet, 1e-9, 100
/// iterations, Clarabel's defaults otherwise), Clarabel's own defaults for the filter QP, the
/// structured solver with polish and warm start, and the dense active-set QP solver.
#[test]
fn defaults_are_the_validated_solvers() {
    let s = SolverSettings::default();
    assert_eq!(s, Settings::defaults(2).solver);
    assert_eq!((s.conic, s.qp), (ConicSolver::Ipm, QpSolver::ActiveSet));
    assert!(s.polish && s.warm_start);
    // The MPC's settings as they were written out before the options existed.
    let mpc = DefaultSettings::<f64> {
        verbose: false,
        max_iter: 100,
        tol_gap_abs: 1e-9,
        tol_gap_rel: 1e-9,
        tol_feas: 1e-9,
        ..DefaultSettings::default()
    };
    assert_eq!(format!("{:?}", s.conic_settings()), format!("{mpc:?}"));
    assert_eq!(format!("{:?}", quiet_settings()), format!("{mpc:?}"));
    let qp = s.qp_settings();
    let expected = DefaultSettings::<f64> {
        verbose: false,
        ..DefaultSettings::default()
    };
    assert_eq!(format!("{qp:?}"), format!("{expected:?}"));
}

/// Tolerances outside (0, 1) and iteration limits outside 1..=10000 are rejected, naming the key.
#[test]
fn bad_options_are_rejected_naming_the_key() {
    type Change = fn(&mut SolverSettings);
    let cases: [(Change, &str); 5] = [
        (|s| s.tolerance = 0.0, "controller.solver.tolerance"),
        (|s| s.tolerance = f64::NAN, "controller.solver.tolerance"),
        (|s| s.qp_tolerance = 2.0, "controller.solver.qp_tolerance"),
        (|s| s.max_iterations = 0, "controller.solver.max_iterations"),
        (
            |s| s.max_iterations = 20_000,
            "controller.solver.max_iterations",
        ),
    ];
    for (change, field) in cases {
        let mut settings = Settings::defaults(2);
        change(&mut settings.solver);
        let e = settings.validate(2).unwrap_err();
        assert_eq!(e.field, field);
    }
    for (key, value) in [("conic", "osqp"), ("qp", "ipm")] {
        let assignment = format!("controller.solver.{key}={value}");
        let e = paper(&[assignment.as_str()]).unwrap_err().to_string();
        assert!(
            e.contains(&format!("controller.solver.{key}")) && e.contains(value),
            "{e}"
        );
    }
}

/// `[controller.solver]` reaches the filter: its QP's solver, and its MPC backups' conic solver
/// (with Clarabel chosen, no solve goes to the structured solver); the paper run is satisfied
/// either way.
#[test]
fn a_scenario_chooses_its_solvers() {
    let scenario = paper(&["controller.solver.qp=clarabel"]).unwrap();
    assert_eq!(scenario.settings.solver.qp, QpSolver::Clarabel);
    assert_eq!(scenario.filter().unwrap().qp().solver(), QpSolver::Clarabel);
    let default = paper(&[]).unwrap();
    assert_eq!(default.filter().unwrap().qp().solver(), QpSolver::ActiveSet);
    let (ipm, _) = closed_loop_counters(&default);
    assert!(ipm.ipm_solves > 500, "{ipm:?}");
    assert_eq!(ipm.clarabel_setups + ipm.clarabel_reuses, ipm.handed_over);
    let scenario = paper(&["controller.solver.conic=clarabel"]).unwrap();
    assert_eq!(scenario.settings.solver.conic, ConicSolver::Clarabel);
    let (clarabel, _) = closed_loop_counters(&scenario);
    assert_eq!(
        clarabel.ipm_solves + clarabel.handed_over,
        0,
        "{clarabel:?}"
    );
    assert!(clarabel.clarabel_setups + clarabel.clarabel_reuses > 500);
}

/// A recorder installed with `SafetyFilter::observe_solves` sees every convex subproblem the MPC
/// backups solve, once each.
#[test]
fn an_observer_sees_every_solve() {
    let scenario = paper(&[]).unwrap();
    let (c, seen) = closed_loop_counters(&scenario);
    let solves = c.ipm_solves + c.handed_over;
    assert!(solves > 500, "{c:?}");
    assert_eq!(seen, solves);
}
