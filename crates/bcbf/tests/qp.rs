//! The dense active-set solver of the filter QP ([`bcbf::solver::active_set`]) against Clarabel at tight tolerances
//! on 10,000 random problems (2–6 inputs, up to 300 rows, random SPD `Q`, boxes, rows of mixed
//! scales, duplicated and contradicting rows): the same verdict on every problem, the same
//! minimizer within 1e-7 where solved, every row satisfied to 1e-8 — and, apart from that, a few
//! fixed cases (degenerate rows, a vertex, rows that differ only in scale).

use bcbf::filter::{FilterQp, QpStatus, RowKind};
use bcbf::settings::InputBounds;
use bcbf::solver::QpSolver;
use clarabel::solver::DefaultSettings;
use nalgebra::DMatrix;

/// SplitMix64: a small deterministic generator, so every run checks the same 10,000 problems.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// One random filter QP.
struct Problem {
    q: DMatrix<f64>,
    u_ref: Vec<f64>,
    bounds: InputBounds,
    rows: Vec<(Vec<f64>, f64)>,
}

fn random_problem(rng: &mut Rng) -> Problem {
    let n = 2 + rng.below(5);
    let q = if rng.below(2) == 0 {
        DMatrix::from_fn(
            n,
            n,
            |i, j| if i == j { rng.uniform(0.1, 3.0) } else { 0.0 },
        )
    } else {
        let l = DMatrix::from_fn(n, n, |_, _| rng.uniform(-2.0, 2.0));
        &l * l.transpose() + DMatrix::identity(n, n) * rng.uniform(0.05, 1.0)
    };
    let u_ref: Vec<f64> = (0..n).map(|_| rng.uniform(-10.0, 10.0)).collect();
    let limit = rng.uniform(1.0, 10.0);
    let bounds = InputBounds {
        lower: (0..n).map(|_| -limit * rng.uniform(0.5, 1.0)).collect(),
        upper: (0..n).map(|_| limit * rng.uniform(0.5, 1.0)).collect(),
    };
    let count = match rng.below(4) {
        0 => rng.below(4),
        1 => 4 + rng.below(16),
        2 => 20 + rng.below(60),
        _ => 80 + rng.below(221),
    };
    // Rows through a random point of the box, shifted: most hold there, some do not.
    let u0: Vec<f64> = (0..n)
        .map(|j| rng.uniform(bounds.lower[j], bounds.upper[j]))
        .collect();
    let mut rows = Vec::with_capacity(count + 2);
    for _ in 0..count {
        let scale = [1e-3, 1.0, 1.0, 1.0, 1e3][rng.below(5)];
        let a: Vec<f64> = (0..n).map(|_| scale * rng.uniform(-3.0, 3.0)).collect();
        let at0: f64 = a.iter().zip(&u0).map(|(x, y)| x * y).sum();
        let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
        let b = at0 - norm * rng.uniform(-0.3, 3.0);
        rows.push((a, b));
        if rng.below(20) == 0 {
            // A duplicate, scaled: a degenerate active set.
            let (a, b) = rows.last().cloned().expect("just pushed");
            let c = rng.uniform(0.1, 10.0);
            rows.push((a.iter().map(|v| c * v).collect(), c * b));
        }
    }
    if rng.below(10) == 0 {
        // A contradicting pair a·u ≥ b, −a·u ≥ −b + gap.
        let a: Vec<f64> = (0..n).map(|_| rng.uniform(-3.0, 3.0)).collect();
        let b = rng.uniform(-5.0, 5.0);
        let gap = rng.uniform(1e-3, 1.0);
        rows.push((a.iter().map(|v| -v).collect(), -b + gap));
        rows.push((a, b));
    }
    Problem {
        q,
        u_ref,
        bounds,
        rows,
    }
}

fn filter_qp(p: &Problem) -> FilterQp {
    let mut qp = FilterQp::new(p.q.clone());
    for (k, (a, b)) in p.rows.iter().enumerate() {
        qp.add_row(
            a,
            *b,
            RowKind::Always {
                part: None,
                node: k,
            },
        );
    }
    qp
}

/// Clarabel at tight tolerances, the reference.
fn tight() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        max_iter: 400,
        tol_gap_abs: 1e-12,
        tol_gap_rel: 1e-12,
        tol_feas: 1e-12,
        tol_infeas_abs: 1e-12,
        tol_infeas_rel: 1e-12,
        ..DefaultSettings::default()
    }
}

/// Largest violation of the problem's rows and bounds by `u`, each row scaled by `max(1, ‖a‖)`.
fn violation(p: &Problem, u: &[f64]) -> f64 {
    let mut worst = 0.0_f64;
    for (a, b) in &p.rows {
        let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt().max(1.0);
        let s: f64 = a.iter().zip(u).map(|(x, y)| x * y).sum::<f64>() - b;
        worst = worst.max(-s / norm);
    }
    for (j, &v) in u.iter().enumerate() {
        worst = worst.max(p.bounds.lower[j] - v).max(v - p.bounds.upper[j]);
    }
    worst
}

/// Every one of 10,000 random problems: the same verdict as Clarabel, the same minimizer within
/// 1e-7 when solved (measured: at most 9.2e-8, which is Clarabel's accuracy at gap and feasibility
/// tolerances 1e-12 — tighter ones make it stall at `AlmostSolved`), an objective never above
/// Clarabel's, and every row satisfied to 1e-8 (measured: 1.7e-14).
#[test]
fn active_set_matches_clarabel_on_10000_random_problems() {
    let mut rng = Rng(20261213);
    let (mut solved, mut infeasible, mut worst_gap, mut worst_violation) = (0, 0, 0.0_f64, 0.0_f64);
    for case in 0..10_000 {
        let p = random_problem(&mut rng);
        let n = p.u_ref.len();
        let mut qp = filter_qp(&p);
        qp.set_solver(QpSolver::ActiveSet);
        let mut u = vec![f64::NAN; n];
        let status = qp.solve(&p.u_ref, &p.bounds, &mut u);
        let mut reference = vec![f64::NAN; n];
        let expected = qp.solve_clarabel(&p.u_ref, &p.bounds, &mut reference, tight());
        assert_ne!(
            expected,
            QpStatus::SolverFailure,
            "case {case}: Clarabel failed"
        );
        assert_eq!(
            status,
            expected,
            "case {case}: verdict (n = {n}, {} rows)",
            p.rows.len()
        );
        match status {
            QpStatus::Solved => {
                solved += 1;
                let gap = u
                    .iter()
                    .zip(&reference)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                let v = violation(&p, &u);
                worst_gap = worst_gap.max(gap);
                worst_violation = worst_violation.max(v);
                let objective = |u: &[f64]| {
                    let d = nalgebra::DVector::from_iterator(
                        n,
                        u.iter().zip(&p.u_ref).map(|(a, b)| a - b),
                    );
                    (d.transpose() * &p.q * &d)[(0, 0)]
                };
                let (ours, theirs) = (objective(&u), objective(&reference));
                assert!(gap <= 1e-7, "case {case}: |u − u_clarabel| = {gap:e}");
                // Where the two differ it is Clarabel's accuracy: ours is never worse.
                assert!(
                    ours <= theirs + 1e-10 * (1.0 + theirs),
                    "case {case}: objective {ours} above Clarabel's {theirs}"
                );
                assert!(v <= 1e-8, "case {case}: a row is violated by {v:e}");
            }
            _ => {
                infeasible += 1;
                assert!(u.iter().all(|v| v.is_nan()), "case {case}: u written");
            }
        }
    }
    println!(
        "{solved} solved, {infeasible} infeasible; worst |u − u_clarabel| {worst_gap:e}, worst violation {worst_violation:e}"
    );
    assert!(
        solved > 3000 && infeasible > 1000,
        "{solved} solved, {infeasible} infeasible"
    );
}

/// A vertex (two rows active with the bound) and rows repeated at several scales: the exact
/// projection, whatever the order.
#[test]
fn degenerate_rows_give_the_exact_projection() {
    let mut qp = FilterQp::new(DMatrix::identity(2, 2));
    let bounds = InputBounds::symmetric(2, 5.0);
    for c in [1.0, 1e-3, 1e3, 1.0] {
        qp.add_row(&[c, c], 2.0 * c, RowKind::Eventually(0));
        qp.add_row(&[c, 0.0], 1.5 * c, RowKind::Eventually(1));
    }
    let mut u = [0.0; 2];
    assert_eq!(qp.solve(&[0.0, 0.0], &bounds, &mut u), QpStatus::Solved);
    // Projection of 0 onto {u₁ + u₂ ≥ 2, u₁ ≥ 1.5}: (1.5, 0.5).
    assert!(
        (u[0] - 1.5).abs() < 1e-12 && (u[1] - 0.5).abs() < 1e-12,
        "{u:?}"
    );
    // The same with a reference at a corner of the box.
    assert_eq!(qp.solve(&[9.0, -9.0], &bounds, &mut u), QpStatus::Solved);
    assert!(
        (u[0] - 5.0).abs() < 1e-12 && (u[1] + 3.0).abs() < 1e-12,
        "{u:?}"
    );
}
