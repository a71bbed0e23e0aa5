//! Properties of the safety filter (21), docs/method.md: the QP's answer is the exact minimizer (checked
//! against a brute-force 2-D solver), infeasibility is reported only when no feasible point exists,
//! and `SafetyFilter::step` returns inputs that satisfy every row (21a)/(21b) rebuilt independently
//! from the public backup plans.

use bcbf::backup::{BackupKind, BackupPlan, BackupStatus};
use bcbf::barrier::AlwaysSet;
use bcbf::dynamics::{DoubleIntegrator, Dynamics, Plant};
use bcbf::filter::{FilterQp, QpStatus, RowKind, SafetyFilter, StepReport};
use bcbf::sensitivity::{rollout_open_loop, RolloutWork};
use bcbf::settings::{AlwaysRows, Construction, InputBounds, Settings};
use bcbf::sim::{Reference, Sinusoid};
use bcbf::spec::{Predicate, Task};
use nalgebra::{DMatrix, Matrix2, Vector2};
use proptest::prelude::*;

// ---------------------------------------------------------------------------------------------
// A brute-force solver of 2-D QPs `min (u − r)ᵀQ(u − r)` s.t. `c·u ≥ d` (rows and bounds together).
// The minimizer of a strictly convex QP is the unconstrained minimizer, or the minimizer on one
// constraint line, or a vertex (two lines): enumerating all of them and keeping the best feasible
// candidate is exact in 2-D.
// ---------------------------------------------------------------------------------------------

type Row = (Vector2<f64>, f64);

fn all_constraints(rows: &[Row], bounds: &InputBounds) -> Vec<Row> {
    let mut c = rows.to_vec();
    for j in 0..2 {
        let e = if j == 0 { Vector2::x() } else { Vector2::y() };
        c.push((e, bounds.lower[j]));
        c.push((-e, -bounds.upper[j]));
    }
    c
}

fn satisfies(cons: &[Row], u: &Vector2<f64>, tol: f64) -> bool {
    cons.iter()
        .all(|(c, d)| c.dot(u) >= d - tol * (1.0 + d.abs() + c.norm()))
}

fn objective(q: &Matrix2<f64>, r: &Vector2<f64>, u: &Vector2<f64>) -> f64 {
    (u - r).dot(&(q * (u - r)))
}

/// Intersections of every non-parallel pair of constraint lines.
fn vertices(cons: &[Row]) -> Vec<Vector2<f64>> {
    let mut out = Vec::new();
    for i in 0..cons.len() {
        for j in i + 1..cons.len() {
            let m = Matrix2::from_rows(&[cons[i].0.transpose(), cons[j].0.transpose()]);
            if m.determinant().abs() < 1e-10 * (1.0 + m.norm_squared()) {
                continue;
            }
            if let Some(inv) = m.try_inverse() {
                out.push(inv * Vector2::new(cons[i].1, cons[j].1));
            }
        }
    }
    out
}

/// The exact minimizer, or `None` if no candidate is feasible.
fn brute_force(
    q: &Matrix2<f64>,
    r: &Vector2<f64>,
    rows: &[Row],
    bounds: &InputBounds,
) -> Option<Vector2<f64>> {
    let cons = all_constraints(rows, bounds);
    let qinv = q.try_inverse().unwrap();
    let mut cands = vec![*r];
    for (c, d) in &cons {
        let w = qinv * c;
        let denom = c.dot(&w);
        if denom > 1e-14 {
            cands.push(r + w * ((d - c.dot(r)) / denom));
        }
    }
    cands.extend(vertices(&cons));
    cands
        .into_iter()
        .filter(|u| satisfies(&cons, u, 1e-10))
        .min_by(|a, b| objective(q, r, a).total_cmp(&objective(q, r, b)))
}

/// Whether `{c·u ≥ d + shift‖c‖}` is non-empty (bounded by the box, so it has a vertex if so).
fn feasible(rows: &[Row], bounds: &InputBounds, shift: f64) -> bool {
    let cons: Vec<Row> = all_constraints(rows, bounds)
        .into_iter()
        .map(|(c, d)| (c, d + shift * c.norm()))
        .collect();
    vertices(&cons).iter().any(|v| satisfies(&cons, v, 1e-12))
}

/// Whether `u` is the minimizer `best` to the interior-point solver's accuracy: Clarabel stops at a
/// duality gap of about 1e-8 of the objective's scale (`rᵀQr` enters it), which places `u` within
/// about the square root of that, ~1e-4, of the exact minimizer (e.g. a reference 1e-4 inside a
/// bound comes back ~2e-4 off it). The objective is the sharp test; the distance a loose one.
fn near_optimal(q: &Matrix2<f64>, r: &Vector2<f64>, u: &Vector2<f64>, best: &Vector2<f64>) -> bool {
    let (jb, ju) = (objective(q, r, best), objective(q, r, u));
    let scale = 1.0 + jb + r.dot(&(q * r));
    ju <= jb + 1e-7 * scale && (u - best).norm() <= 1e-3 * (1.0 + best.norm())
}

fn qp_from(q: &Matrix2<f64>, rows: &[Row]) -> FilterQp {
    let mut qp = FilterQp::new(DMatrix::from_column_slice(2, 2, q.as_slice()));
    for (k, (a, b)) in rows.iter().enumerate() {
        qp.add_row(
            a.as_slice(),
            *b,
            RowKind::Always {
                part: None,
                node: k,
            },
        );
    }
    qp
}

/// Checks one random QP: Solved ⇒ feasible to 1e-7 and equal to the brute-force minimizer;
/// Infeasible ⇒ brute force finds no feasible point; clearly (in)feasible problems get the
/// matching status.
fn check_random_qp(
    q: &Matrix2<f64>,
    r: &Vector2<f64>,
    rows: &[Row],
) -> Result<QpStatus, TestCaseError> {
    let bounds = InputBounds::symmetric(2, 5.0);
    let mut qp = qp_from(q, rows);
    prop_assert_eq!(qp.rows(), rows.len());
    let mut u = [f64::NAN; 2];
    let status = qp.solve(r.as_slice(), &bounds, &mut u);
    let clearly_feasible = feasible(rows, &bounds, 1e-5);
    let clearly_infeasible = !feasible(rows, &bounds, -1e-5);
    match status {
        QpStatus::Solved => {
            let uv = Vector2::new(u[0], u[1]);
            for (c, d) in all_constraints(rows, &bounds) {
                prop_assert!(c.dot(&uv) >= d - 1e-7, "row {c:?}·u = {} < {d}", c.dot(&uv));
            }
            let best = brute_force(q, r, rows, &bounds);
            prop_assert!(
                best.is_some(),
                "Solved but brute force finds no feasible point"
            );
            let best = best.unwrap();
            prop_assert!(
                near_optimal(q, r, &uv, &best),
                "u = {uv:?}, optimum {best:?}"
            );
        }
        QpStatus::Infeasible => {
            prop_assert!(u[0].is_nan() && u[1].is_nan(), "u written on infeasibility");
            prop_assert!(
                !feasible(rows, &bounds, -1e-9),
                "Infeasible, but brute force finds a point"
            );
        }
        QpStatus::SolverFailure => prop_assert!(false, "solver failure on a small QP"),
    }
    if clearly_feasible {
        prop_assert_eq!(status, QpStatus::Solved);
    }
    if clearly_infeasible {
        prop_assert_eq!(status, QpStatus::Infeasible);
    }
    Ok(status)
}

fn spd() -> impl Strategy<Value = Matrix2<f64>> {
    (prop::array::uniform4(-2.0..2.0f64), 0.05..1.0f64).prop_map(|(l, eps)| {
        let l = Matrix2::new(l[0], l[1], l[2], l[3]);
        l * l.transpose() + Matrix2::identity() * eps
    })
}

fn vec2(bound: f64) -> impl Strategy<Value = Vector2<f64>> {
    (-bound..bound, -bound..bound).prop_map(|(a, b)| Vector2::new(a, b))
}

fn rows(max: usize) -> impl Strategy<Value = Vec<Row>> {
    prop::collection::vec((vec2(3.0), -10.0..12.0f64), 0..max)
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(64) })]

    /// Random small QPs (m = 2, a handful of rows, bounds ±5, random SPD Q): the status and the
    /// minimizer agree with an exact brute-force solution.
    #[test]
    fn random_qps_match_brute_force(q in spd(), r in vec2(8.0), rs in rows(6)) {
        check_random_qp(&q, &r, &rs)?;
    }

    /// Random QPs with a contradicting pair `a·u ≥ b₁`, `−a·u ≥ b₂` (`b₁ + b₂ > 0`) among other rows
    /// are Infeasible, never a panic.
    #[test]
    fn contradicting_rows_are_infeasible(
        q in spd(), r in vec2(8.0), rs in rows(4),
        a in vec2(3.0), b1 in -5.0..5.0f64, gap in 0.01..3.0f64,
    ) {
        prop_assume!(a.norm() > 0.1);
        let mut all = rs.clone();
        all.push((a, b1));
        all.push((-a, -b1 + gap));
        let status = check_random_qp(&q, &r, &all)?;
        prop_assert_eq!(status, QpStatus::Infeasible);
    }

    /// Without rows the answer is the Q-weighted projection of `u_ref` onto the box (for diagonal Q:
    /// the clamp), to the interior-point solver's accuracy.
    #[test]
    fn no_rows_gives_projection_of_reference(d in (0.1..3.0f64, 0.1..3.0f64), r in vec2(9.0)) {
        let q = Matrix2::new(d.0, 0.0, 0.0, d.1);
        let bounds = InputBounds::symmetric(2, 5.0);
        let mut u = [0.0; 2];
        prop_assert_eq!(qp_from(&q, &[]).solve(r.as_slice(), &bounds, &mut u), QpStatus::Solved);
        let clamp = Vector2::new(r[0].clamp(-5.0, 5.0), r[1].clamp(-5.0, 5.0));
        prop_assert!(near_optimal(&q, &r, &Vector2::new(u[0], u[1]), &clamp), "u = {u:?}, clamp {clamp:?}");
    }
}

/// Deterministic contradictions: `u₁ ≥ 1 ∧ u₁ ≤ 0`, a row beyond the bounds, and a zero row
/// `0·u ≥ 1` are all Infeasible and leave `u` untouched.
#[test]
fn contradictions_are_infeasible_never_panic() {
    let bounds = InputBounds::symmetric(2, 5.0);
    let cases: Vec<Vec<Row>> = vec![
        vec![
            (Vector2::new(1.0, 0.0), 1.0),
            (Vector2::new(-1.0, 0.0), 0.0),
        ],
        vec![(Vector2::new(1.0, 1.0), 10.5)],
        vec![(Vector2::new(0.0, 1.0), 6.0)],
        vec![(Vector2::new(0.0, 0.0), 1.0)],
    ];
    for rows in cases {
        let mut qp = qp_from(&Matrix2::identity(), &rows);
        let mut u = [7.0, 7.0];
        let status = qp.solve(&[0.0, 0.0], &bounds, &mut u);
        assert_eq!(status, QpStatus::Infeasible, "rows {rows:?}");
        assert_eq!(u, [7.0, 7.0]);
        assert_eq!(status.name(), "infeasible");
    }
    // A trivially satisfied zero row changes nothing.
    let mut qp = qp_from(&Matrix2::identity(), &[(Vector2::zeros(), -1.0)]);
    let mut u = [0.0; 2];
    assert_eq!(qp.solve(&[1.0, -2.0], &bounds, &mut u), QpStatus::Solved);
    assert!((u[0] - 1.0).abs() < 1e-7 && (u[1] + 2.0).abs() < 1e-7);
}

/// `row`, `rows` and `clear` expose exactly what was added.
#[test]
fn rows_are_stored_as_added() {
    let mut qp = FilterQp::new(DMatrix::identity(2, 2));
    qp.add_row(&[1.0, 2.0], 3.0, RowKind::Eventually(4));
    qp.add_row(
        &[-1.0, 0.5],
        -2.0,
        RowKind::Always {
            part: Some(1),
            node: 7,
        },
    );
    assert_eq!(qp.rows(), 2);
    assert_eq!(qp.row(0), (&[1.0, 2.0][..], 3.0, RowKind::Eventually(4)));
    assert_eq!(
        qp.row(1),
        (
            &[-1.0, 0.5][..],
            -2.0,
            RowKind::Always {
                part: Some(1),
                node: 7
            }
        )
    );
    qp.clear();
    assert_eq!(qp.rows(), 0);
}

// ---------------------------------------------------------------------------------------------
// SafetyFilter::step on the paper task.
// ---------------------------------------------------------------------------------------------

fn paper_task(plant: &DoubleIntegrator) -> Task {
    let p = ["px", "py"];
    Task::builder(plant.state_names())
        .always(0.0, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .eventually(3.2, 6.0, Predicate::ball_inside(&p, &[6.0, 5.0], 1.0))
        .build()
        .unwrap()
}

fn paper_filter(plant: &DoubleIntegrator, settings: Settings) -> SafetyFilter {
    SafetyFilter::new(
        plant,
        paper_task(plant),
        settings,
        InputBounds::symmetric(2, 5.0),
    )
    .unwrap()
}

/// `gᵀ w` for `w = S_kᵀ ∇h` (the input coefficients of a row) and `w · f` (its drift part).
fn row_from(s: &DMatrix<f64>, grad: &[f64], f: &[f64], g: &DMatrix<f64>) -> (Vector2<f64>, f64) {
    let w: Vec<f64> = (0..4)
        .map(|j| (0..4).map(|i| s[(i, j)] * grad[i]).sum())
        .collect();
    let a = Vector2::new(
        (0..4).map(|i| g[(i, 0)] * w[i]).sum(),
        (0..4).map(|i| g[(i, 1)] * w[i]).sum(),
    );
    (a, w.iter().zip(f).map(|(a, b)| a * b).sum())
}

/// A rebuilt row: its origin (`RowKind` with the plan's real node index), `a` and `b` of `a·u ≥ b`.
type KindRow = (RowKind, Vector2<f64>, f64);

/// `∂x_k/∂Δ` of a plan for the rebuilt rows. An open-loop plan (an MPC plan, or a shifted previous
/// plan): central differences of re-rolling its inputs with stage length `Δ ± δ`, independently of
/// the plan's own `stage_sensitivities`; its nodes are quadratic in `Δ`, so the difference is exact
/// up to rounding for any `δ`, and a large one keeps rounding small. A feedback plan towards `goal`:
/// the plan's own `D_k`, checked here against Richardson-extrapolated central differences of the
/// closed-loop rollout (polynomials of high degree in `Δ`, not exact) to `10⁻⁵` relative, wherever
/// the closed loop is smooth within `δ` (the extrapolations at `δ` and `δ/10` agree; a saturation
/// switching within `δ` is a kink, where they do not). The closed-loop difference is not precise
/// enough to rebuild rows to `10⁻⁹`; `tests/feedback.rs` checks `D_k` on more models.
fn stage_derivative(
    plant: &DoubleIntegrator,
    plan: &BackupPlan,
    node: usize,
    goal: Option<&[f64]>,
) -> Vec<f64> {
    let k = plan.stages();
    let dt = plan.stage_dt;
    let bounds = InputBounds::symmetric(2, 5.0);
    let roll = |h: f64| {
        let mut states = vec![0.0; (k + 1) * 4];
        let mut sens = vec![DMatrix::zeros(4, 4); k + 1];
        let mut work = RolloutWork::new(4, 2);
        match goal {
            None => rollout_open_loop(
                plant,
                plan.state(0),
                &plan.inputs,
                h,
                &mut states,
                &mut sens,
                &mut work,
            ),
            Some(goal) => {
                states[..4].copy_from_slice(plan.state(0));
                let (mut u, mut jac) = (vec![0.0; 2], DMatrix::zeros(2, 4));
                for s in 0..k {
                    let xs = states[s * 4..(s + 1) * 4].to_vec();
                    plant.goal().unwrap().goal_input(
                        &xs,
                        goal,
                        &bounds.lower,
                        &bounds.upper,
                        &mut u,
                        &mut jac,
                    );
                    plant.step(&xs, &u, h, &mut states[(s + 1) * 4..(s + 2) * 4]);
                }
            }
        }
        states[node * 4..(node + 1) * 4].to_vec()
    };
    let central = |delta: f64| -> Vec<f64> {
        let (hi, lo) = (roll(dt + delta), roll(dt - delta));
        hi.iter()
            .zip(&lo)
            .map(|(a, b)| (a - b) / (2.0 * delta))
            .collect()
    };
    if goal.is_none() {
        return central(1e-3 * dt);
    }
    let richardson = |delta: f64| -> Vec<f64> {
        let (coarse, fine) = (central(delta), central(0.5 * delta));
        fine.iter()
            .zip(&coarse)
            .map(|(f, c)| (4.0 * f - c) / 3.0)
            .collect()
    };
    // At least 1e-7 in absolute terms (rounding), at most a tenth of Δ.
    let delta = dt * (1e-7 / dt).clamp(1e-3, 0.1);
    let (coarse, fine) = (richardson(delta), richardson(0.1 * delta));
    let close = |a: &[f64], b: &[f64], tol: f64| {
        a.iter()
            .zip(b)
            .all(|(x, y)| (x - y).abs() <= tol * (1.0 + x.abs()))
    };
    let own = plan.stage_sensitivity(node).to_vec();
    if close(&coarse, &fine, 1e-6) {
        assert!(
            close(&own, &coarse, 1e-5),
            "D_{node} = {own:?}, closed-loop finite difference {coarse:?}"
        );
    }
    own
}

/// Rebuilds the rows (21a) and (21b) of the last step from the filter's public plans, following
/// docs/method.md: `∇h_ψ(x_K)ᵀ(S_K(f + g u) + ε dx_K/dt|_horizon) ≥ −γ_F h_ψ(x_K)` and
/// `∇h_G(x_k)ᵀ (S_k (f + g u) + ε dx_k/dt|_horizon) ≥ −γ_G h_G(x_k, ·)`, where a contracting horizon
/// `Δ = (b − t)/K` moves node k by `−(1/K) ∂x_k/∂Δ` (here by finite differences), with `h_G` over the
/// Always parts whose window meets the stage `[t_{k−1}, t_k]` (`AlwaysPart::overlaps`); rows without
/// input authority are dropped.
fn rebuild_rows(
    plant: &DoubleIntegrator,
    filter: &SafetyFilter,
    report: &StepReport,
    t: f64,
    x: &[f64],
) -> Vec<KindRow> {
    let st = filter.settings();
    // The task-level construction keeps h_G ≥ always_margin (docs/method.md).
    let margin = match st.construction {
        Construction::Task => st.always_margin,
        Construction::Paper => 0.0,
    };
    let mut always =
        AlwaysSet::new(filter.task(), st.kappa, st.gamma_always, 4).with_margin(margin);
    let (mut f, mut g) = (vec![0.0; 4], DMatrix::zeros(4, 2));
    plant.drift(x, &mut f);
    plant.input_matrix(x, &mut g);
    let (mut grad, mut scratch) = (vec![0.0; 4], vec![0.0; 4]);
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut rows = Vec::new();
    let push = |kind: RowKind, a: Vector2<f64>, b: f64, rows: &mut Vec<KindRow>| {
        if a.norm() > 1e-10 {
            rows.push((kind, a, b));
        }
    };
    let last = |k: usize| match st.always_rows {
        AlwaysRows::AllStages => k,
        AlwaysRows::StageZero => 0,
    };
    let mut plans = Vec::new();
    for b in filter.backups() {
        if let (true, Some(plan)) = (filter.is_running(b, t), b.plan()) {
            // A feedback plan is the closed-loop rollout unless it is the shifted previous plan.
            let shifted = report
                .backups
                .iter()
                .any(|(p, s)| *p == b.part && *s == BackupStatus::ShiftedPrevious);
            let goal = b.as_feedback().filter(|_| !shifted).map(|f| f.goal());
            let xk = plan.terminal();
            let h = b
                .target()
                .smooth_value(xk, st.kappa, &mut grad, &mut scratch);
            let (a, wf) = row_from(&plan.sensitivities[plan.stages()], &grad, &f, &g);
            let mut rhs = -st.gamma_eventually * h - wf;
            let contracting = plan.contracting;
            assert_eq!(
                contracting,
                b.schedule.epsilon_contracting(t)
                    || report
                        .backups
                        .iter()
                        .any(|(p, s)| *p == b.part && s.name() == "recovery")
            );
            if contracting && plan.grid.aligned {
                // A node at a fixed absolute time: dx_K/dt = S_K (ẋ − f − g π_0).
                let pi0 = Vector2::new(plan.input(0)[0], plan.input(0)[1]);
                rhs = -st.gamma_eventually * h + a.dot(&pi0);
            } else if contracting {
                let d = stage_derivative(plant, plan, plan.stages(), goal);
                rhs += dot(&grad, &d) / plan.stages() as f64;
            }
            push(RowKind::Eventually(b.part), a, rhs, &mut rows);
            plans.push((Some(b.part), plan, contracting, goal));
        }
    }
    if report.brake {
        plans.push((None, filter.brake_plan(), false, None));
    }
    for &(part, plan, contracting, goal) in &plans {
        for node in 0..=last(plan.stages()) {
            if !plan.is_distinct_node(node) {
                continue; // it repeats the terminal node of an aligned grid
            }
            // Node k carries the Always parts whose window meets the stage [t_{k−1}, t_k] before it.
            let (from, to) = (plan.node_time(node.saturating_sub(1)), plan.node_time(node));
            if let Some(h) = always.value_grad_during(plan.state(node), from, to, &mut grad) {
                let (a, wf) = row_from(&plan.sensitivities[node], &grad, &f, &g);
                let mut rhs = -always.alpha(h) - wf;
                if contracting && plan.grid.aligned {
                    if node > 0 {
                        let pi0 = Vector2::new(plan.input(0)[0], plan.input(0)[1]);
                        rhs = -always.alpha(h) + a.dot(&pi0);
                    }
                } else if contracting {
                    rhs += dot(&grad, &stage_derivative(plant, plan, node, goal))
                        / plan.stages() as f64;
                }
                push(RowKind::Always { part, node }, a, rhs, &mut rows);
            }
        }
    }
    rows
}

/// The backup a row belongs to, ignoring the node index.
fn origin(kind: RowKind) -> (bool, Option<usize>) {
    match kind {
        RowKind::Eventually(p) => (true, Some(p)),
        RowKind::Always { part, .. } => (false, part),
    }
}

/// The filter's own QP rows of the last step, as `(kind, a, b)`.
fn filter_rows(filter: &SafetyFilter) -> Vec<KindRow> {
    let qp = filter.qp();
    (0..qp.rows())
        .map(|r| {
            let (a, b, kind) = qp.row(r);
            (kind, Vector2::new(a[0], a[1]), b)
        })
        .collect()
}

/// Whether two rows are the same constraint to rounding.
fn same_row(x: &KindRow, y: &KindRow) -> bool {
    let scale = 1.0 + x.1.norm() + x.2.abs();
    origin(x.0) == origin(y.0)
        && (x.1 - y.1).norm() <= 1e-9 * scale
        && (x.2 - y.2).abs() <= 1e-9 * scale
}

/// Checks one step: bounds always hold; the filter's QP rows are exactly the rows rebuilt from the
/// plans (as a multiset, per backup); when Solved, `u` satisfies every row and is the brute-force
/// minimizer of that QP.
fn check_step(
    plant: &DoubleIntegrator,
    filter: &mut SafetyFilter,
    t: f64,
    x: &[f64],
    u_ref: &[f64],
) -> (Vec<f64>, StepReport) {
    let mut u = vec![0.0; 2];
    let report = filter.step(plant, t, x, u_ref, &mut u);
    assert!(
        u.iter().all(|v| v.is_finite() && v.abs() <= 5.0),
        "t = {t}: u = {u:?}"
    );
    let rebuilt = rebuild_rows(plant, filter, &report, t, x);
    let own = filter_rows(filter);
    assert_eq!(report.rows, own.len(), "t = {t}: reported row count");
    assert_eq!(own.len(), rebuilt.len(), "t = {t}: row count");
    let mut used = vec![false; rebuilt.len()];
    for row in &own {
        let hit = (0..rebuilt.len()).find(|&i| !used[i] && same_row(&rebuilt[i], row));
        assert!(
            hit.is_some(),
            "t = {t}: filter row {row:?} matches no rebuilt row; rebuilt {:?}",
            rebuilt
                .iter()
                .filter(|r| origin(r.0) == origin(row.0))
                .collect::<Vec<_>>()
        );
        used[hit.unwrap()] = true;
    }
    if report.qp == QpStatus::Solved {
        let uv = Vector2::new(u[0], u[1]);
        for (kind, a, b) in &own {
            let lhs = a.dot(&uv);
            assert!(
                lhs >= b - 1e-7 * (1.0 + b.abs() + a.norm()),
                "t = {t}: {kind:?} row {a:?}·u = {lhs} < {b}"
            );
        }
        let q = Matrix2::from_column_slice(filter.settings().q.as_slice());
        let r = Vector2::new(u_ref[0], u_ref[1]);
        let rows: Vec<Row> = own.iter().map(|(_, a, b)| (*a, *b)).collect();
        let best =
            brute_force(&q, &r, &rows, filter.bounds()).expect("Solved but no feasible point");
        assert!(
            near_optimal(&q, &r, &uv, &best),
            "t = {t}: u = {uv:?}, optimum {best:?}"
        );
    }
    (u, report)
}

/// An Always window that opens in the middle of the backup horizon: the filter's rows are still the
/// rebuilt ones (only nodes whose stage meets the window carry a row) and Solved steps satisfy them.
#[test]
fn window_opening_mid_horizon_rows_hold() {
    let plant = DoubleIntegrator::planar();
    let p = ["px", "py"];
    let task = Task::builder(plant.state_names())
        .always(1.5, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .build()
        .unwrap();
    let settings = filter_only();
    let mut filter =
        SafetyFilter::new(&plant, task, settings, InputBounds::symmetric(2, 5.0)).unwrap();
    let reference = Sinusoid::paper();
    let (mut x, mut next, mut u_ref) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 2]);
    for step in 0..200 {
        let t = step as f64 * 0.01;
        reference.eval(t, &x, &mut u_ref);
        let (u, report) = check_step(&plant, &mut filter, t, &x, &u_ref);
        if step == 0 {
            // Nodes 15..=20 of the 20-stage, 2 s plan meet [1.5, 6]: six Always rows plus (21a).
            assert_eq!(report.rows, 7);
        }
        plant.step(&x, &u, 0.01, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
}

/// Row kinds name the backup node a (21b) row comes from, also when an Always window opens in
/// the middle of the backup horizon (so the first nodes carry no row).
#[test]
fn always_row_kinds_name_the_plan_node() {
    let plant = DoubleIntegrator::planar();
    let p = ["px", "py"];
    let task = Task::builder(plant.state_names())
        .always(1.5, 6.0, Predicate::ball_outside(&p, &[5.0, 2.0], 1.5))
        .eventually(0.2, 3.0, Predicate::ball_inside(&p, &[2.0, 4.0], 1.0))
        .build()
        .unwrap();
    let mut filter =
        SafetyFilter::new(&plant, task, filter_only(), InputBounds::symmetric(2, 5.0)).unwrap();
    let x = [0.0; 4];
    let mut u = [0.0; 2];
    let report = filter.step(&plant, 0.0, &x, &[2.5, 3.5], &mut u);
    let rebuilt = rebuild_rows(&plant, &filter, &report, 0.0, &x);
    let own = filter_rows(&filter);
    assert!(own.iter().any(|r| matches!(r.0, RowKind::Always { .. })));
    for row in &own {
        assert!(
            rebuilt.iter().any(|r| r.0 == row.0 && same_row(r, row)),
            "filter row {row:?} is not the rebuilt row of the node it names"
        );
    }
}

/// Along the closed loop of the paper scenario (both Eventually windows and the hand-off), every
/// Solved step satisfies every row (21a)/(21b) and is the exact QP minimizer.
#[test]
fn filter_steps_satisfy_every_row_along_the_paper_run() {
    let plant = DoubleIntegrator::planar();
    let settings = filter_only();
    let dt = settings.dt;
    let mut filter = paper_filter(&plant, settings);
    let reference = Sinusoid::paper();
    let (mut x, mut next, mut u_ref) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 2]);
    let mut solved = 0;
    let steps = 600;
    for step in 0..steps {
        let t = step as f64 * dt;
        reference.eval(t, &x, &mut u_ref);
        let (u, report) = check_step(&plant, &mut filter, t, &x, &u_ref);
        solved += usize::from(report.qp == QpStatus::Solved);
        plant.step(&x, &u, dt, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
    assert!(solved > steps / 2, "only {solved} of {steps} QPs solved");
}

/// The same closed loop with feedback backups for both Eventually parts
/// (`controller.feedback_parts = [2, 3]`): the filter's rows are the rows rebuilt from the
/// closed-loop plans (their `D_k` by closed-loop finite differences), every Solved step satisfies
/// them and is the exact QP minimizer, and both targets are reached.
#[test]
fn feedback_backup_rows_hold_along_the_paper_run() {
    let plant = DoubleIntegrator::planar();
    let settings = Settings {
        feedback_parts: vec![2, 3],
        ..filter_only()
    };
    let dt = settings.dt;
    let mut filter = paper_filter(&plant, settings);
    let kinds: Vec<BackupKind> = filter.backups().iter().map(|b| b.kind()).collect();
    assert_eq!(kinds, [BackupKind::Feedback, BackupKind::Feedback]);
    let reference = Sinusoid::paper();
    let (mut x, mut next, mut u_ref) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 2]);
    let (mut solved, mut contracting_rows) = (0, 0);
    let steps = 600;
    for step in 0..steps {
        let t = step as f64 * dt;
        reference.eval(t, &x, &mut u_ref);
        let (u, report) = check_step(&plant, &mut filter, t, &x, &u_ref);
        solved += usize::from(report.qp == QpStatus::Solved);
        contracting_rows += filter
            .backups()
            .iter()
            .filter(|b| filter.is_running(b, t) && b.plan().is_some_and(|p| p.contracting))
            .count();
        plant.step(&x, &u, dt, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
    assert!(solved > steps / 2, "only {solved} of {steps} QPs solved");
    assert!(
        contracting_rows > 0,
        "no contracting feedback plan was checked"
    );
    assert_eq!(filter.reached(), [false, true, true]);
}

/// With Remark 4 (`StageZero`), the filter's rows are the k = 0 rows only; they still hold.
#[test]
fn stage_zero_rows_hold() {
    let plant = DoubleIntegrator::planar();
    let mut settings = filter_only();
    settings.always_rows = AlwaysRows::StageZero;
    let mut filter = paper_filter(&plant, settings);
    let reference = Sinusoid::paper();
    let (mut x, mut next, mut u_ref) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 2]);
    for step in 0..150 {
        let t = step as f64 * 0.01;
        reference.eval(t, &x, &mut u_ref);
        let (u, _) = check_step(&plant, &mut filter, t, &x, &u_ref);
        plant.step(&x, &u, 0.01, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::with_cases(16) })]

    /// A fresh filter at random collision-free states and times: inputs within bounds, every row of
    /// a Solved QP holds, and the input is the QP's exact minimizer.
    #[test]
    fn fresh_filter_steps_satisfy_every_row(
        px in -1.0..7.0f64, py in -1.0..6.0f64, vx in -2.0..2.0f64, vy in -2.0..2.0f64,
        t in 0.0..6.0f64, r in vec2(8.0),
    ) {
        let x = [px, py, vx, vy];
        prop_assume!((px - 5.0).hypot(py - 2.0) > 1.6);
        let plant = DoubleIntegrator::planar();
        let mut filter = paper_filter(&plant, filter_only());
        check_step(&plant, &mut filter, t, &x, r.as_slice());
    }

    /// The same with feedback backups for both Eventually parts.
    #[test]
    fn fresh_feedback_filter_steps_satisfy_every_row(
        px in -1.0..7.0f64, py in -1.0..6.0f64, vx in -2.0..2.0f64, vy in -2.0..2.0f64,
        t in 0.0..6.0f64, r in vec2(8.0),
    ) {
        let x = [px, py, vx, vy];
        prop_assume!((px - 5.0).hypot(py - 2.0) > 1.6);
        let plant = DoubleIntegrator::planar();
        let settings = Settings { feedback_parts: vec![2, 3], ..filter_only() };
        let mut filter = paper_filter(&plant, settings);
        check_step(&plant, &mut filter, t, &x, r.as_slice());
    }
}

/// The defaults without the remaining-task supervisor: these tests check the filter's own rows
/// and steps (tests/supervisor.rs checks the supervisor).
fn filter_only() -> Settings {
    Settings {
        supervisor: bcbf::settings::SupervisorMode::None,
        ..Settings::defaults(2)
    }
}
