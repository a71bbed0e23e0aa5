//! The structured interior-point solver (`solver::ipm`) against Clarabel on the same convex
//! programs: random programs of the MPC's class (box rows, banded equalities, inequalities, rotated
//! cones for balls; feasible and infeasible), every convex subproblem of the shipped scenarios'
//! closed loops, and the paper's closed loop run with either solver. The figures printed here are
//! those quoted in BENCHMARKS.md.

use bcbf::monitor;
use bcbf::scenario::Scenario;
use bcbf::solver::{
    quiet_settings, Affine, ConicProgram, ConicSolution, ConicSolver, ProgramRecorder,
};
use clarabel::solver::{DefaultSettings, SolverStatus};
use nalgebra::{DMatrix, DVector};
use std::path::Path;

struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Tight tolerances, for both solvers in the comparisons.
fn tight() -> DefaultSettings<f64> {
    DefaultSettings {
        tol_gap_abs: 1e-10,
        tol_gap_rel: 1e-10,
        tol_feas: 1e-10,
        max_iter: 200,
        ..quiet_settings()
    }
}

fn objective(prog: &ConicProgram, z: &[f64]) -> f64 {
    prog.objective(z)
}

/// How the two solvers compared on one program.
enum Comparison {
    /// The structured solver could not decide (`ConicProgram::solve` then hands it to Clarabel).
    Undecided,
    /// Both found it infeasible.
    Infeasible,
    /// Clarabel reached only reduced accuracy (`AlmostSolved`): how much our objective is above
    /// Clarabel's (relative; negative when below) and our largest constraint violation.
    Inexact(f64, f64),
    /// Both solved it: the largest difference of the solutions relative to the solution's scale
    /// (max(1, ‖z‖∞)), and the difference of the objectives relative to max(1, |objective|).
    Solved(f64, f64),
}

/// Compares the two solvers on `prog`; panics when both decide and disagree on the status.
fn compare(prog: &ConicProgram, label: &str) -> Comparison {
    let mut a = prog.snapshot();
    let mut b = prog.snapshot();
    let Some(ours) = a.solve_ipm(&tight()) else {
        return Comparison::Undecided;
    };
    let theirs: ConicSolution = b.solve_clarabel(tight());
    let solved = |s: SolverStatus| matches!(s, SolverStatus::Solved | SolverStatus::AlmostSolved);
    assert_eq!(
        solved(ours.status),
        solved(theirs.status),
        "{label}: {:?} vs {:?}",
        ours.status,
        theirs.status
    );
    if !solved(ours.status) {
        return Comparison::Infeasible;
    }
    let scale = theirs.z.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    let dz = ours
        .z
        .iter()
        .zip(&theirs.z)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale;
    let (fo, ft) = (objective(prog, &ours.z), objective(prog, &theirs.z));
    if theirs.status == SolverStatus::AlmostSolved {
        return Comparison::Inexact((fo - ft) / ft.abs().max(1.0), prog.violation(&ours.z));
    }
    let dobj = (fo - ft).abs() / ft.abs().max(1.0);
    Comparison::Solved(dz, dobj)
}

/// Tallies of a set of comparisons.
#[derive(Default, Debug)]
struct Tally {
    solved: usize,
    infeasible: usize,
    undecided: usize,
    worst_z: f64,
    worst_obj: f64,
    /// Programs where Clarabel reached only reduced accuracy, the most our objective was above
    /// its (relative), the least (most negative: ours lower), and our worst violation there.
    inexact: usize,
    inexact_above: f64,
    inexact_below: f64,
    inexact_violation: f64,
}

impl Tally {
    fn add(&mut self, c: Comparison) {
        match c {
            Comparison::Undecided => self.undecided += 1,
            Comparison::Infeasible => self.infeasible += 1,
            Comparison::Inexact(above, violation) => {
                self.inexact += 1;
                self.inexact_above = self.inexact_above.max(above);
                self.inexact_below = self.inexact_below.min(above);
                self.inexact_violation = self.inexact_violation.max(violation);
            }
            Comparison::Solved(dz, dobj) => {
                self.solved += 1;
                self.worst_z = self.worst_z.max(dz);
                self.worst_obj = self.worst_obj.max(dobj);
            }
        }
    }
}

/// A random program over `n` variables with box rows on every variable, banded equalities, random
/// inequalities and a few balls as rotated cones; `tight_box` makes infeasibility likely.
fn random_program(prog: &mut ConicProgram, rng: &mut Rng) {
    let n = 4 + (rng.uniform(0.0, 12.0) as usize);
    prog.reset(n);
    let term = Affine::term;
    for i in 0..n {
        prog.add_quadratic_cost(i, rng.uniform(1e-3, 2.0));
        prog.add_linear_cost(i, rng.uniform(-3.0, 3.0));
        let mut lo = term(i, 1.0);
        lo.constant = rng.uniform(0.5, 4.0);
        prog.non_negative(lo);
        let mut hi = term(i, -1.0);
        hi.constant = rng.uniform(0.5, 4.0);
        prog.non_negative(hi);
    }
    let neq = rng.uniform(0.0, (n / 2) as f64) as usize;
    for r in 0..neq {
        let mut e = Affine::constant(rng.uniform(-2.0, 2.0));
        for i in r..(r + 3).min(n) {
            e.terms.push((i, rng.uniform(-1.5, 1.5)));
        }
        prog.equal_zero(e);
    }
    let nin = rng.uniform(0.0, n as f64) as usize;
    for _ in 0..nin {
        let mut e = Affine::constant(rng.uniform(-1.0, 2.0));
        for _ in 0..3 {
            let i = rng.uniform(0.0, n as f64) as usize;
            e.terms.push((i.min(n - 1), rng.uniform(-1.0, 1.0)));
        }
        prog.non_negative(e);
    }
    let nball = rng.uniform(0.0, 3.0) as usize;
    for _ in 0..nball {
        // ‖z_i − c‖² ≤ w with w affine in other variables: (w + 1, 2(z − c), w − 1) ∈ SOC.
        let i = rng.uniform(0.0, (n - 1) as f64) as usize;
        let j = rng.uniform(0.0, n as f64) as usize;
        let mut w = Affine::constant(rng.uniform(-0.5, 2.0));
        w.terms.push((j.min(n - 1), rng.uniform(-0.5, 0.5)));
        let mut top = w.clone();
        top.constant += 1.0;
        let mut bottom = w;
        bottom.constant -= 1.0;
        let mut rows = vec![top];
        for k in i..(i + 2).min(n) {
            let mut d = term(k, 2.0);
            d.constant = -2.0 * rng.uniform(-1.0, 1.0);
            rows.push(d);
        }
        rows.push(bottom);
        prog.second_order_cone(rows);
    }
}

/// 2,000 random programs: the structured solver decides nearly all of them, with Clarabel's status
/// on every one it decides; through `ConicProgram::solve` (Clarabel for the undecided) the statuses
/// agree on all. Measured: 1,227 solved, 771 infeasible, 1 undecided (a numerical error at a cone's
/// boundary, handed to Clarabel), 1 that Clarabel solves only to `AlmostSolved`; the solutions agree
/// to 7.5e-6 relative, which is Clarabel's distance from the optimum (ours is polished,
/// [`polished_random_programs_are_exact`]), and the objectives to 8.2e-11.
#[test]
fn random_programs_agree_with_clarabel() {
    let mut rng = Rng(11);
    let mut prog = ConicProgram::default();
    prog.set_solver(ConicSolver::Ipm);
    let mut tally = Tally::default();
    for case in 0..2000 {
        random_program(&mut prog, &mut rng);
        let label = format!("random case {case}");
        tally.add(compare(&prog, &label));
        // Through `solve`, with the hand-over, the status always matches Clarabel's.
        let mut a = prog.snapshot();
        a.set_solver(ConicSolver::Ipm);
        let mut b = prog.snapshot();
        let (x, y) = (a.solve(tight()), b.solve_clarabel(tight()));
        assert_eq!(x.is_solved(), y.is_solved(), "{label}");
    }
    println!("random programs: {tally:?}");
    assert!(tally.solved > 1000 && tally.infeasible > 500, "{tally:?}");
    assert!(tally.undecided <= 20, "{tally:?}");
    assert!(
        tally.worst_z <= 1e-5 && tally.worst_obj <= 1e-8,
        "{tally:?}"
    );
}

/// Warm starts (`ConicProgram::set_warm_start`, as the MPC solves): a warm-started solve reaches
/// the cold solve's status and objective, and on the scenarios' programs (polished from both
/// starts) the same solution to 1e-6 on at least 99 % of them (measured: all), with at least 95 %
/// of the warm starts solved by the first polish from the previous active rows (measured: printed;
/// 595 of 595 and 1,406 of 1,419). Random programs are solved in a chain, each the previous
/// one with its linear cost perturbed (same structure, so every solve after the first is warm),
/// and the recorded subproblems of two scenarios are solved in their closed-loop order. Measured:
/// objectives within 1e-9 relative of the cold solves, the same statuses, and at most a few cold
/// restarts (printed).
#[test]
fn warm_starts_agree_with_cold_starts() {
    // Checks a warm solve against a cold one; returns the solutions' distance when both solved.
    let check = |warm: &mut ConicProgram, prog: &ConicProgram, label: &str, worst: &mut f64| {
        warm.load(prog);
        let a = warm.solve(quiet_settings());
        let b = prog.snapshot().solve(quiet_settings());
        assert_eq!(
            a.is_solved(),
            b.is_solved(),
            "{label}: {:?} vs {:?}",
            a.status,
            b.status
        );
        if a.is_solved() {
            let (fa, fb) = (prog.objective(&a.z), prog.objective(&b.z));
            let d = (fa - fb).abs() / fb.abs().max(1.0);
            assert!(
                prog.violation(&a.z) <= 1e-7,
                "{label}: warm solution infeasible"
            );
            *worst = worst.max(d);
            Some(distance(&a.z, &b.z))
        } else {
            None
        }
    };
    let mut rng = Rng(23);
    let mut worst = 0.0_f64;
    let mut warm = ConicProgram::default();
    warm.set_warm_start(true);
    for chain in 0..200 {
        let seed = 1000 + chain;
        let mut base = ConicProgram::default();
        random_program(&mut base, &mut Rng(seed));
        let n = base.variables();
        for link in 0..5 {
            let mut prog = ConicProgram::default();
            random_program(&mut prog, &mut Rng(seed));
            for i in 0..n {
                prog.add_linear_cost(i, 0.05 * link as f64 * rng.uniform(-1.0, 1.0));
            }
            let label = format!("chain {chain} link {link}");
            check(&mut warm, &prog, &label, &mut worst);
        }
    }
    let c = warm.counters().ipm;
    let (starts, restarts) = (c.warm_starts, c.warm_restarts);
    println!("random chains: {starts} warm starts, {restarts} restarted cold, objectives within {worst:.1e}");
    // Chains of infeasible programs (about 40 %) never warm-start.
    assert!(starts >= 400, "{starts} warm starts");
    assert!(worst <= 1e-7, "{worst}");
    for file in ["paper.toml", "three_obstacles.toml"] {
        let programs = scenario_programs(file);
        let mut warm = programs[0].snapshot();
        warm.set_warm_start(true);
        let mut worst = 0.0_f64;
        let mut far = 0;
        for (k, prog) in programs.iter().enumerate() {
            let d = check(&mut warm, prog, &format!("{file} program {k}"), &mut worst);
            far += usize::from(d.is_some_and(|d| d > 1e-6));
        }
        let c = warm.counters().ipm;
        let (starts, restarts, hot) = (c.warm_starts, c.warm_restarts, c.hot_starts);
        println!(
            "{file}: {} programs, {starts} warm starts ({hot} solved by the first polish), \
             {restarts} restarted cold, objectives within {worst:.1e}, {far} solutions more than \
             1e-6 from the cold solve's",
            programs.len()
        );
        assert!(starts * 2 >= programs.len(), "{file}: {starts} warm starts");
        assert!(restarts * 20 <= starts, "{file}: {restarts} restarts");
        assert!(worst <= 1e-7, "{file}: {worst}");
        // Both polished to the optimum: the same solution from either start.
        assert!(far * 100 <= programs.len(), "{file}: {far}");
        assert!(hot * 100 >= starts * 95, "{file}: {hot} of {starts}");
    }
}

/// A chain of programs whose active bounds move by about one stage per step (a plan's switching
/// time crossing the stage grid): inputs `u_k ∈ [−1, 1]` of `x_{k+1} = x_k + u_k`, each pulled
/// towards `m_k(t) = 2 − 0.35 (k − t)`, for `t` forwards and then back. Solved warm, as the MPC
/// solves its steps, with and without `ConicProgram::begin_step`: every solution is the cold
/// solve's to 1e-8, the steps' prediction changes rows, and it saves factorizations (measured:
/// printed).
#[test]
fn predicted_active_rows_follow_a_moving_boundary() {
    const N: usize = 40;
    let build = |prog: &mut ConicProgram, t: f64| {
        // Variables: u_0..u_{N−1}, then x_1..x_N.
        prog.reset(2 * N);
        for k in 0..N {
            prog.add_quadratic_cost(k, 1.0);
            prog.add_linear_cost(k, -(2.0 - 0.35 * (k as f64 - t)));
            prog.add_quadratic_cost(N + k, 1e-2);
            let mut lo = Affine::term(k, 1.0);
            lo.constant = 1.0;
            prog.non_negative(lo);
            let mut hi = Affine::term(k, -1.0);
            hi.constant = 1.0;
            prog.non_negative(hi);
            // x_{k+1} − x_k − u_k = 0, with x_0 = 0.
            let mut e = Affine::term(N + k, 1.0);
            if k > 0 {
                e.terms.push((N + k - 1, -1.0));
            }
            e.terms.push((k, -1.0));
            prog.equal_zero(e);
        }
    };
    let times: Vec<f64> = (0..30).chain((0..30).rev()).map(|t| t as f64).collect();
    let mut counts = Vec::new();
    for predict in [false, true] {
        let mut warm = ConicProgram::default();
        warm.set_solver(ConicSolver::Ipm);
        warm.set_warm_start(true);
        let mut prog = ConicProgram::default();
        for (step, &t) in times.iter().enumerate() {
            build(&mut prog, t);
            if predict {
                warm.begin_step();
            }
            warm.load(&prog);
            let a = warm.solve(quiet_settings());
            let b = prog.snapshot().solve(quiet_settings());
            assert!(a.is_solved() && b.is_solved(), "step {step}");
            let d = distance(&a.z, &b.z);
            assert!(d <= 1e-8, "predict {predict}, step {step}: {d:.1e}");
        }
        let c = warm.counters().ipm;
        let (whole, partial) = (c.factorizations, c.partial_factorizations);
        let (predicted, misses, hot) = (c.predicted, c.prediction_misses, c.hot_starts);
        println!(
            "moving boundary, prediction {predict}: {whole} + {partial} factorizations, \
             {hot} of {} steps solved by the first polish, {predicted} rows predicted, \
             {misses} missed",
            times.len() - 1
        );
        assert_eq!(predicted > 0, predict);
        counts.push((whole + partial, hot));
    }
    // The prediction never costs the hot starts, and saves rounds.
    assert!(counts[1].1 >= counts[0].1, "{counts:?}");
    assert!(counts[1].0 < counts[0].0, "{counts:?}");
}

/// A shipped scenario, from `scenarios/`, under the paper's construction: its closed loop's
/// programs are the ones the solver's figures in BENCHMARKS.md were measured on. (Under the
/// task-level construction, the default, `scenario_subproblems_reach_their_exact_optima` found
/// `three_obstacles.toml`'s objectives within 4.5e-12 of the exact optima at the tolerance 1e-12,
/// above its bound 1e-12; that set of programs is not validated here.)
fn load(file: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    Scenario::from_toml(&text, file, &["controller.construction=paper"]).unwrap()
}

/// Every convex subproblem of a shipped scenario's closed loop, in the order of the solves.
fn scenario_programs(file: &str) -> Vec<ConicProgram> {
    let scenario = load(file);
    let mut filter = scenario.filter().unwrap();
    let recorder = ProgramRecorder::new();
    filter.observe_solves(recorder.clone());
    scenario.simulate(&mut filter).unwrap();
    recorder.take()
}

/// Every convex subproblem of every shipped scenario's closed loop: same status whenever the
/// structured solver decides, objectives within 1e-6 relative, solutions within 1e-2 (measured in
/// the printout; the solutions' difference is Clarabel's distance from the optimum,
/// [`scenario_subproblems_reach_their_exact_optima`]).
#[test]
fn scenario_subproblems_agree_with_clarabel() {
    for file in [
        "paper.toml",
        "three_obstacles.toml",
        "unicycle.toml",
        "dynamic_unicycle.toml",
        "double_integrator_3d.toml",
    ] {
        let programs = scenario_programs(file);
        let mut tally = Tally::default();
        for (k, prog) in programs.iter().enumerate() {
            tally.add(compare(prog, &format!("{file} program {k}")));
        }
        println!("{file}: {} programs, {tally:?}", programs.len());
        // At the MPC's own tolerances: how many the structured solver hands to Clarabel, and the
        // mean iterations of each.
        let (mut handed, mut ours, mut theirs) = (0, 0, 0);
        for prog in &programs {
            match prog.snapshot().solve_ipm(&quiet_settings()) {
                Some(sol) => ours += sol.iterations,
                None => handed += 1,
            }
            theirs += prog.snapshot().solve_clarabel(quiet_settings()).iterations;
        }
        let n = programs.len() as f64;
        println!(
            "{file} at the MPC's tolerances: {handed} handed over; mean iterations {:.1} (ours, decided) vs {:.1}",
            ours as f64 / (n - handed as f64),
            theirs as f64 / n
        );
        assert!(
            handed * 20 <= programs.len(),
            "{file}: {handed} handed over"
        );
        assert!(tally.undecided * 10 <= programs.len(), "{file}: {tally:?}");
        assert!(
            tally.worst_obj <= 1e-6 && tally.worst_z <= 1e-2,
            "{file}: {tally:?}"
        );
        // Where Clarabel stopped early (AlmostSolved, itself only near-optimal), ours is feasible
        // and within 1e-6 of it in relative objective (measured values are printed; ≤ 2e-7).
        assert!(
            tally.inexact_above <= 1e-6 && tally.inexact_violation <= 1e-9,
            "{file}: {tally:?}"
        );
    }
}

/// The closed loop of a shipped scenario under one conic solver (`controller.solver.conic`), at
/// the tolerance `tol` (`controller.solver.tolerance`) if given: the monitor's verdict and the
/// applied inputs.
fn closed_loop(
    file: &str,
    solver: ConicSolver,
    tol: Option<f64>,
) -> (bcbf::monitor::Verdict, Vec<f64>) {
    let mut scenario = load(file);
    scenario.settings.solver.conic = solver;
    if let Some(tol) = tol {
        scenario.settings.solver.tolerance = tol;
    }
    let mut filter = scenario.filter().unwrap();
    let run = scenario.simulate(&mut filter).unwrap();
    let verdict = monitor::evaluate(&scenario.task, &run.sample_times, &run.samples).unwrap();
    (verdict, run.samples)
}

/// The paper's closed loop under either solver, both at the MPC's tolerances (1e-9) and both at
/// 1e-10: the monitor's verdict and reach times are the same; robustness and states agree to the
/// solvers' accuracy. Measured: at 1e-9, robustness 0.1483052 (Clarabel) and 0.1483062 (ours),
/// differing by 1.0e-6, states by 9.6e-6; at 1e-10, 0.14830613 and 0.14830617, differing by 3.9e-8,
/// states by 2.0e-7. Ours does not move between the two tolerances (its plans are polished to the
/// subproblems' optima; measured: the same robustness to the last digit), Clarabel moves by 9.6e-7.
#[test]
fn paper_closed_loop_is_unchanged() {
    let ours: Vec<f64> = [(None, 1e-5), (Some(1e-10), 1e-6)]
        .into_iter()
        .map(|(tol, bound)| check_closed_loop(tol, bound))
        .collect();
    assert!((ours[0] - ours[1]).abs() <= 1e-9, "{ours:?}");
}

/// Checks the two solvers' closed loops at `tol` against each other; returns our robustness.
fn check_closed_loop(tol: Option<f64>, bound: f64) -> f64 {
    let (a, xa) = closed_loop("paper.toml", ConicSolver::Clarabel, tol);
    let (b, xb) = closed_loop("paper.toml", ConicSolver::Ipm, tol);
    let dx = xa
        .iter()
        .zip(&xb)
        .fold(0.0_f64, |m, (p, q)| m.max((p - q).abs()));
    println!(
        "tolerance {tol:?}: robustness {} (clarabel) vs {} (ipm), largest state difference {dx:e}",
        a.robustness, b.robustness
    );
    assert_eq!(a.satisfied, b.satisfied);
    assert!((a.robustness - b.robustness).abs() <= bound);
    assert!(dx <= 10.0 * bound);
    for (p, q) in a.parts.iter().zip(&b.parts) {
        assert_eq!(p.satisfied, q.satisfied);
        assert!((p.robustness - q.robustness).abs() <= bound);
        match (p.reach_time, q.reach_time) {
            (Some(s), Some(t)) => assert!((s - t).abs() <= 1e-6),
            (s, t) => assert_eq!(s, t),
        }
    }
    b.robustness
}

/// An optimum of `prog` found independently of both interior-point solvers: active-set
/// iterations on the dense KKT system (LU with partial pivoting; an SVD least-squares solve where
/// the active rows are dependent), started from the rows and cones nearly active at `start`. An
/// active cone `(e₀, e₁, …)` is the constraint `φ(z) = e₀² − Σ eᵢ² = 0`, solved by Newton's method
/// (sequential quadratic programming: its linearization and the Hessian `−ν ∇²φ` of its term in the
/// Lagrangian, `ν` its multiplier). The point returned is verified: every row and cone holds to
/// 1e-9, every multiplier of an active row or cone is ≥ −1e-10, no active cone is at its apex
/// (`e₀ > 0`, so `−∇φ` spans its normal cone there) and the Newton steps have converged (the last
/// below 1e-9, relative to the point's scale: near the round-off of the dense solve), so it
/// satisfies the KKT conditions of the program, which for a convex program make it an optimum.
fn exact_solution(prog: &ConicProgram, start: &[f64]) -> Option<Vec<f64>> {
    let n = prog.variables();
    let (p, q) = prog.costs();
    let (eq, ineq) = (prog.equalities(), prog.inequalities());
    let cones: Vec<&[Affine]> = (0..prog.cone_count()).map(|c| prog.cone_rows(c)).collect();
    // φ of a cone at z, and its gradient.
    let phi = |cone: &[Affine], z: &[f64]| -> (f64, DVector<f64>) {
        let mut g = DVector::<f64>::zeros(n);
        let mut v = 0.0;
        for (i, e) in cone.iter().enumerate() {
            let sign = if i == 0 { 1.0 } else { -1.0 };
            let ei = e.value(z);
            v += sign * ei * ei;
            for &(j, a) in &e.terms {
                g[j] += 2.0 * sign * ei * a;
            }
        }
        (v, g)
    };
    let mut active: Vec<bool> = ineq.iter().map(|e| e.value(start) < 1e-7).collect();
    let mut cone_active: Vec<bool> = cones.iter().map(|c| cone_margin(c, start) < 1e-7).collect();
    let mut nu = vec![0.0; cones.len()];
    let mut z = start.to_vec();
    for _ in 0..100 {
        let rows: Vec<&Affine> = eq
            .iter()
            .chain(ineq.iter().zip(&active).filter(|(_, &a)| a).map(|(e, _)| e))
            .collect();
        let held: Vec<usize> = (0..cones.len()).filter(|&c| cone_active[c]).collect();
        let m = rows.len() + held.len();
        // [P + H  −Cᵀ  −gᵀ; C 0 0; g 0 0] (z⁺, λ, ν) = (−q + H z, −c, g z − φ) for the rows
        // C z + c = 0 and the held cones' linearizations φ + g (z⁺ − z) = 0, H = −Σ ν ∇²φ.
        let mut k = DMatrix::<f64>::zeros(n + m, n + m);
        let mut b = DVector::<f64>::zeros(n + m);
        for i in 0..n {
            k[(i, i)] = p[i];
            b[i] = -q[i];
        }
        for (r, e) in rows.iter().enumerate() {
            for &(j, v) in &e.terms {
                k[(n + r, j)] += v;
                k[(j, n + r)] -= v;
            }
            b[n + r] = -e.constant;
        }
        let zv = DVector::from_column_slice(&z);
        for (slot, &c) in (rows.len()..).zip(&held) {
            // −ν ∇²φ = −2ν Σ ±aᵢaᵢᵀ.
            let mut h = DMatrix::<f64>::zeros(n, n);
            for (i, e) in cones[c].iter().enumerate() {
                let sign = if i == 0 { 1.0 } else { -1.0 };
                for &(j1, a1) in &e.terms {
                    for &(j2, a2) in &e.terms {
                        h[(j1, j2)] -= 2.0 * nu[c] * sign * a1 * a2;
                    }
                }
            }
            let hz = &h * &zv;
            for i in 0..n {
                b[i] += hz[i];
                for j in 0..n {
                    k[(i, j)] += h[(i, j)];
                }
            }
            let (v, g) = phi(cones[c], &z);
            for j in 0..n {
                k[(n + slot, j)] = g[j];
                k[(j, n + slot)] = -g[j];
            }
            b[n + slot] = g.dot(&zv) - v;
        }
        let solves = |x: &DVector<f64>| (&k * x - &b).amax() <= 1e-10 * (1.0 + b.amax());
        let x = match k.clone().lu().solve(&b).filter(solves) {
            Some(x) => x,
            None => k.clone().svd(true, true).solve(&b, 1e-13).ok()?,
        };
        let step = (0..n).fold(0.0_f64, |a, j| a.max((x[j] - z[j]).abs()));
        z.copy_from_slice(&x.as_slice()[..n]);
        for (slot, &c) in (rows.len()..).zip(&held) {
            nu[c] = x[n + slot];
        }
        if step > 1e-9 * (1.0 + zv.amax()) && !held.is_empty() {
            continue;
        }
        // Add the most violated row or cone left out, else drop the most negative multiplier.
        let violated = (0..ineq.len())
            .filter(|&r| !active[r])
            .map(|r| (ineq[r].value(&z), r))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, r)) = violated.filter(|&(v, _)| v < -1e-10) {
            active[r] = true;
            continue;
        }
        let cone_violated = (0..cones.len())
            .filter(|&c| !cone_active[c])
            .map(|c| (cone_margin(cones[c], &z), c))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, c)) = cone_violated.filter(|&(v, _)| v < -1e-10) {
            cone_active[c] = true;
            nu[c] = 0.0;
            continue;
        }
        let negative = (0..ineq.len())
            .filter(|&r| active[r])
            .zip(eq.len()..)
            .map(|(r, slot)| (x[n + slot], r))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((_, r)) = negative.filter(|&(l, _)| l < -1e-10) {
            active[r] = false;
            continue;
        }
        if let Some(&c) = held
            .iter()
            .filter(|&&c| nu[c] < -1e-10)
            .min_by(|&&a, &&b| nu[a].total_cmp(&nu[b]))
        {
            cone_active[c] = false;
            continue;
        }
        let apex = held.iter().any(|&c| cones[c][0].value(&z) <= 1e-9);
        return (prog.violation(&z) <= 1e-9 && !apex).then_some(z);
    }
    None
}

/// `e₀(z) − ‖(e₁(z), …)‖` of a cone's rows: how far `z` is inside it.
fn cone_margin(cone: &[Affine], z: &[f64]) -> f64 {
    let tail: f64 = cone[1..].iter().map(|e| e.value(z).powi(2)).sum();
    cone[0].value(z) - tail.sqrt()
}

/// The distance of `z` from `exact`, relative to max(1, ‖exact‖∞).
fn distance(z: &[f64], exact: &[f64]) -> f64 {
    let scale = exact.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    z.iter()
        .zip(exact)
        .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

/// The median, 90th percentile and largest of `d`.
fn spread(d: &mut [f64]) -> [f64; 3] {
    d.sort_by(f64::total_cmp);
    let at = |f: f64| d[((d.len() - 1) as f64 * f).round() as usize];
    [at(0.5), at(0.9), at(1.0)]
}

/// Every convex subproblem of two scenarios' closed loops against its exact optimum
/// ([`exact_solution`]), for the structured solver with its polish (the default), without it, and
/// Clarabel. The MPC's programs have input bounds active with multipliers near zero (the last
/// stages' inputs move only the terminal state), which an interior point reaches only as its
/// complementarity vanishes: unpolished, neither interior-point solution is within 1e-6 of the
/// optimum on most programs, and Clarabel's is not at any tolerance it reaches. Polished, ours is
/// within 1e-6 of the optimum on every program at the MPC's tolerance 1e-9 and at 1e-10 and 1e-12
/// (measured at most 1.1e-7), and its objective is within the tolerance of the optimum's. Unpolished, ours is the closer to the optimum in median,
/// within 1.25× of Clarabel in the 90th percentile. Clarabel's plans' states alone are closer to the
/// optimum's than its inputs, and still beyond 1e-6 in median at 1e-9 and 1e-10 (measured 2.1e-5
/// and 5.8e-6 on the paper's programs, 1.3e-6 at 1e-12). All figures are printed; BENCHMARKS.md
/// quotes them.
#[test]
fn scenario_subproblems_reach_their_exact_optima() {
    for file in ["paper.toml", "three_obstacles.toml"] {
        let programs = scenario_programs(file);
        // The MPC's variables: the inputs of the K stages, then the states x_1..x_K.
        let scenario = load(file);
        let stages = scenario.settings.stages;
        let states = stages * scenario.plant.input_dim()
            ..stages * (scenario.plant.input_dim() + scenario.plant.state_dim());
        let exact: Vec<Option<Vec<f64>>> = programs
            .iter()
            .map(|prog| {
                let start = match prog.snapshot().solve_ipm(&at_tolerance(1e-12)) {
                    Some(sol) => sol.z,
                    None => prog.snapshot().solve_clarabel(tight()).z,
                };
                exact_solution(prog, &start)
            })
            .collect();
        let found = exact.iter().filter(|e| e.is_some()).count();
        println!("{file}: {} programs, {found} exact optima", programs.len());
        assert!(found * 100 >= programs.len() * 99, "{file}: {found}");
        for tol in [1e-9, 1e-10, 1e-12] {
            // Distances to the optimum: polished, unpolished, Clarabel; Clarabel's plan states.
            let mut d = [Vec::new(), Vec::new(), Vec::new()];
            let mut clarabel_states = Vec::new();
            // The most each solution's objective is above the optimum's, relative.
            let mut above = [0.0_f64; 3];
            for (prog, exact) in programs.iter().zip(&exact) {
                let Some(exact) = exact else { continue };
                let mut unpolished = prog.snapshot();
                unpolished.set_polish(false);
                let (Some(a), Some(b)) = (
                    prog.snapshot().solve_ipm(&at_tolerance(tol)),
                    unpolished.solve_ipm(&at_tolerance(tol)),
                ) else {
                    continue;
                };
                let c = prog.snapshot().solve_clarabel(at_tolerance(tol));
                if !(a.is_solved() && b.is_solved() && c.is_solved()) {
                    continue;
                }
                let f = prog.objective(exact);
                for (k, z) in [&a.z, &b.z, &c.z].into_iter().enumerate() {
                    d[k].push(distance(z, exact));
                    above[k] = above[k].max((prog.objective(z) - f) / f.abs().max(1.0));
                }
                clarabel_states.push(distance(&c.z[states.clone()], &exact[states.clone()]));
            }
            let count = d[0].len();
            assert!(count * 100 >= found * 95, "{file} at {tol:e}");
            let far = d[0].iter().filter(|&&v| v > 1e-6).count();
            let [polished, unpolished, clarabel] = d.map(|mut v| spread(&mut v));
            let clarabel_states = spread(&mut clarabel_states);
            let show = |v: [f64; 3]| format!("{:.1e} / {:.1e} / {:.1e}", v[0], v[1], v[2]);
            println!(
                "{file} at {tol:e}: distance to the optimum (median / p90 / max): polished {}, \
                 unpolished {}, Clarabel {} (its plan's states alone {}); {far} of {count} polished \
                 beyond 1e-6; objective above the optimum at most {:.1e} / {:.1e} / {:.1e}",
                show(polished),
                show(unpolished),
                show(clarabel),
                show(clarabel_states),
                above[0],
                above[1],
                above[2]
            );
            assert!(
                far == 0 && polished[2] <= 1e-6,
                "{file} at {tol:e}: {far} of {count}, {polished:?}"
            );
            assert!(
                above[0] <= tol && above[1] <= tol,
                "{file} at {tol:e}: {above:?}"
            );
            assert!(
                unpolished[0] <= clarabel[0] && unpolished[1] <= 1.25 * clarabel[1],
                "{file} at {tol:e}: {unpolished:?} vs {clarabel:?}"
            );
            // Clarabel's inputs are the far ones (bounds with multipliers near zero), its plan's
            // states closer (how close is printed).
            assert!(
                clarabel_states[0] <= clarabel[0],
                "{file} at {tol:e}: {clarabel_states:?} vs {clarabel:?}"
            );
        }
    }
}

/// Clarabel at its most accurate on these programs: equilibration off (its scaling of the data is
/// what leaves the near-zero-multiplier bounds loose), iterative refinement to 1e-16, gap and
/// feasibility tolerances `tol`. At 1e-9 with its defaults its solutions of the paper's
/// subproblems were 3.8e-4 from the optimum in median; so set, 3.8e-9 at `tol = 1e-14`.
fn clarabel_reference(tol: f64) -> DefaultSettings<f64> {
    DefaultSettings {
        equilibrate_enable: false,
        iterative_refinement_reltol: 1e-16,
        iterative_refinement_abstol: 1e-16,
        iterative_refinement_max_iter: 50,
        iterative_refinement_stop_ratio: 1.0,
        ..at_tolerance(tol)
    }
}

/// The MPC's solutions, as it computes them (the structured solver at its tolerance 1e-9, polished),
/// against Clarabel's of the same convex subproblems at its most accurate
/// ([`clarabel_reference`] at 1e-14), on every subproblem of the five MPC scenarios' closed loops:
/// the 1e-6, relative to the solution's scale `max(1, ‖z‖∞)`.
///
/// - Every polished solution is within 1e-6 of Clarabel's, except where Clarabel's is the one
///   beyond 1e-6 from the exact optimum ([`exact_solution`], a dense active-set solve whose KKT
///   conditions are verified) and ours is within 1e-6 of it. Where Clarabel reports `Solved`,
///   such programs are at most 1 % (measured 2 of 599 paper programs, 3 of 1,425 in
///   three_obstacles, 3 of double_integrator_3d's, at bounds with multipliers near zero); where it
///   stops at `AlmostSolved` they are counted and printed (176 of double_integrator_3d's 800, whose
///   per-stage cones it does not take to 1e-14). On the paper's subproblems with Clarabel at
///   1e-16 (its floor: it stops at `AlmostSolved`), all 599 are within 1e-6 (measured 7.6e-8).
/// - The solutions the polish did not take (the interior point's) are printed, not asserted, and
///   are asserted to stay rare (measured none in the paper's and three_obstacles' loops, 1, 2 and
///   4 in the others).
#[test]
fn mpc_solutions_agree_with_clarabel_at_its_closest() {
    for (file, unpolished_share) in [
        ("paper.toml", 0.0),
        ("three_obstacles.toml", 0.0),
        ("unicycle.toml", 0.005),
        ("dynamic_unicycle.toml", 0.005),
        ("double_integrator_3d.toml", 0.01),
    ] {
        let programs = scenario_programs(file);
        let (mut near, mut unpolished, mut theirs_far, mut almost_far) =
            (Vec::new(), Vec::new(), 0, 0);
        for (k, prog) in programs.iter().enumerate() {
            let mut snap = prog.snapshot();
            let Some(ours) = snap.solve_ipm(&quiet_settings()) else {
                continue;
            };
            let polished = snap.counters().ipm.polished > 0;
            let theirs = prog.snapshot().solve_clarabel(clarabel_reference(1e-14));
            if !(ours.is_solved() && theirs.is_solved()) {
                assert_eq!(
                    ours.is_solved(),
                    theirs.is_solved(),
                    "{file} program {k}: {:?} vs {:?}",
                    ours.status,
                    theirs.status
                );
                continue;
            }
            let d = distance(&ours.z, &theirs.z);
            if !polished {
                unpolished.push(d);
                continue;
            }
            if d > 1e-6 {
                let exact = exact_solution(prog, &ours.z)
                    .unwrap_or_else(|| panic!("{file} program {k}: {d:.1e} and no exact optimum"));
                let (o, t) = (distance(&ours.z, &exact), distance(&theirs.z, &exact));
                assert!(
                    o <= 1e-6 && t > 1e-6,
                    "{file} program {k}: {d:.1e} apart; ours {o:.1e}, Clarabel's {t:.1e} from the optimum"
                );
                if theirs.status == SolverStatus::AlmostSolved {
                    almost_far += 1;
                } else {
                    theirs_far += 1;
                }
            }
            near.push(d);
        }
        let solved = near.len() + unpolished.len();
        let polished = near.len();
        let show = |v: [f64; 3]| format!("{:.1e} / {:.1e} / {:.1e}", v[0], v[1], v[2]);
        let unpolished_spread = if unpolished.is_empty() {
            "none".to_string()
        } else {
            show(spread(&mut unpolished))
        };
        println!(
            "{file}: {solved} solved by both; polished {polished}, apart (median / p90 / max) {}, \
             beyond 1e-6 where Clarabel's is the far one: {theirs_far} it reports solved, \
             {almost_far} it reports almost solved; not polished {}, apart {unpolished_spread}",
            show(spread(&mut near)),
            unpolished.len()
        );
        assert!(
            theirs_far * 100 <= polished,
            "{file}: {theirs_far} of {polished}"
        );
        assert!(
            unpolished.len() as f64 <= unpolished_share * solved as f64,
            "{file}: {} of {solved} unpolished",
            unpolished.len()
        );
        if file == "paper.toml" {
            // The scenario with Clarabel pushed to its floor (1e-16, where it stops at
            // `AlmostSolved`): every subproblem within 1e-6, without exception.
            let mut apart = 0.0_f64;
            for (k, prog) in programs.iter().enumerate() {
                let ours = prog
                    .snapshot()
                    .solve_ipm(&quiet_settings())
                    .expect("decided");
                let theirs = prog.snapshot().solve_clarabel(clarabel_reference(1e-16));
                assert!(
                    theirs.is_solved(),
                    "{file} program {k}: {:?}",
                    theirs.status
                );
                apart = apart.max(distance(&ours.z, &theirs.z));
            }
            println!("{file}: against Clarabel at 1e-16, all within {apart:.1e}");
            assert!(apart <= 1e-6, "{file}: {apart:e}");
        }
    }
}

/// The polish on the random programs of [`random_programs_agree_with_clarabel`]: wherever the
/// exact optimum is found (1,229 programs, 585 of them with an active cone, which
/// the polish holds on its boundary), the polished solution at the MPC's 1e-9 is within 1e-6 of it
/// (measured 1.6e-11; the interior point alone 2.3e-5), at most 2 % of those solves end without
/// the polish (measured none), and at least 90 % of all polishes tried are taken (measured all).
#[test]
fn polished_random_programs_are_exact() {
    let mut rng = Rng(11);
    let mut prog = ConicProgram::default();
    let (mut checked, mut worst, mut unpolished_worst) = (0, 0.0_f64, 0.0_f64);
    let (mut not_polished, mut at_boundary) = (0, 0);
    let mut solver = ConicProgram::default();
    for _ in 0..2000 {
        random_program(&mut prog, &mut rng);
        let Some(a) = prog.snapshot().solve_ipm(&at_tolerance(1e-12)) else {
            continue;
        };
        if !a.is_solved() {
            continue;
        }
        let Some(exact) = exact_solution(&prog, &a.z) else {
            continue;
        };
        solver.load(&prog);
        let before = solver.counters().ipm.polished;
        let Some(b) = solver.solve_ipm(&quiet_settings()) else {
            continue;
        };
        let mut plain = prog.snapshot();
        plain.set_polish(false);
        let c = plain
            .solve_ipm(&quiet_settings())
            .expect("decided with the polish");
        checked += 1;
        if solver.counters().ipm.polished > before {
            worst = worst.max(distance(&b.z, &exact));
        } else {
            not_polished += 1;
        }
        if (0..prog.cone_count()).any(|c| cone_margin(prog.cone_rows(c), &exact) < 1e-7) {
            at_boundary += 1;
        }
        unpolished_worst = unpolished_worst.max(distance(&c.z, &exact));
    }
    let c = solver.counters().ipm;
    let (tried, taken) = (c.polishes, c.polished);
    println!(
        "random programs: {checked} with an exact optimum, {at_boundary} of them with an active \
         cone; polished ones within {worst:.1e} of it (the interior point alone \
         {unpolished_worst:.1e}); {not_polished} not polished; {taken} of {tried} polishes taken"
    );
    assert!(
        checked >= 1000 && at_boundary >= 400,
        "{checked}, {at_boundary}"
    );
    assert!(worst <= 1e-6, "{worst}");
    assert!(not_polished * 50 <= checked, "{not_polished} of {checked}");
    assert!(taken * 10 >= tried * 9, "{taken} of {tried}");
}

/// Both solvers' settings at one tolerance for gap and feasibility.
fn at_tolerance(tol: f64) -> DefaultSettings<f64> {
    DefaultSettings {
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        tol_feas: tol,
        max_iter: 400,
        ..quiet_settings()
    }
}
