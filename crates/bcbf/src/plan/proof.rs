//! Proofs that no input trajectory within the bounds can meet a task: the only grounds on which the
//! planner says `infeasible` (docs/plan.md).
//!
//! - **An Always part violated at the start.** When the start time lies in an Always part's window,
//!   the monitor judges the start state itself, which no input can change.
//! - **A reachability bound.** For the models whose reachable set has a closed-form outer bound, a
//!   box over some state components that contains every state reachable at any time of an
//!   Eventually part's window: when one predicate of the part's formula holds nowhere in that box,
//!   the part cannot hold. The bounds (with `τ` the time since the start, `x₀` the start state and
//!   `[lo, up]` the input bounds):
//!   - double integrator (each input `uᵢ` the acceleration of axis `i`):
//!     `pᵢ(τ) ∈ [pᵢ₀ + vᵢ₀τ + ½loᵢτ², pᵢ₀ + vᵢ₀τ + ½upᵢτ²]` and `vᵢ(τ) ∈ [vᵢ₀ + loᵢτ, vᵢ₀ + upᵢτ]`,
//!     because `pᵢ(τ) − pᵢ₀ − vᵢ₀τ = ∫₀^τ (τ − s) uᵢ(s) ds` with `τ − s ≥ 0`;
//!   - single integrator: `pᵢ(τ) ∈ [pᵢ₀ + loᵢτ, pᵢ₀ + upᵢτ]`;
//!   - unicycle (speed `v ∈ [lo_v, up_v]`): `‖p(τ) − p₀‖ ≤ v_max τ` with
//!     `v_max = max(|lo_v|, |up_v|)`, and `θ(τ) ∈ [θ₀ + lo_ω τ, θ₀ + up_ω τ]`;
//!   - dynamic unicycle (`v̇ = a ∈ [lo_a, up_a]`): `v(τ) ∈ [v₀ + lo_a τ, v₀ + up_a τ]`,
//!     `‖p(τ) − p₀‖ ≤ |v₀|τ + ½a_max τ²` with `a_max = max(|lo_a|, |up_a|)`, and θ as for the
//!     unicycle.
//!
//!   The box is the hull of these intervals over the window `[a, b]` (each a quadratic or linear
//!   function of `τ`, whose extremes over an interval are exact); a distance bound `‖p − p₀‖ ≤ ρ`
//!   also excludes a ball target whose centre is farther than `ρ + r` from `p₀`. A predicate holds
//!   nowhere in the box when it is a ball to be inside whose centre is farther than its radius from
//!   the box, a box to be inside that misses the box in some component, or a half-plane that the
//!   box lies strictly outside of.

use crate::dynamics::Plant;
use crate::spec::{Part, Predicate, Shape, Side, Temporal};

/// A proof that the task is infeasible.
#[derive(Debug, Clone, PartialEq)]
pub struct Infeasibility {
    /// The part that cannot hold (index into the task's parts).
    pub part: usize,
    /// Which ground: `"initial_state"` or `"reachability"`.
    pub kind: &'static str,
    /// The bound and the comparison, in words and numbers.
    pub message: String,
}

impl std::fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// An outer bound of the reachable states over a window: an interval per state component
/// (infinite where nothing is known) and, where known, a ball `‖p − p₀‖ ≤ ρ` of the position.
#[derive(Debug, Clone)]
struct ReachBox {
    lower: Vec<f64>,
    upper: Vec<f64>,
    disc: Option<(Vec<f64>, f64)>,
    /// The model's bound, in words, for the message.
    law: &'static str,
}

/// The model families with a reachability bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Family {
    DoubleIntegrator,
    SingleIntegrator,
    Unicycle,
    DynamicUnicycle,
}

fn family(kind: &str) -> Option<Family> {
    match kind {
        "double_integrator_1d" | "double_integrator_2d" | "double_integrator_3d" => {
            Some(Family::DoubleIntegrator)
        }
        "single_integrator_2d" => Some(Family::SingleIntegrator),
        "unicycle" => Some(Family::Unicycle),
        "dynamic_unicycle" => Some(Family::DynamicUnicycle),
        _ => None,
    }
}

/// The extremes over `τ ∈ [t0, t1]` of `c0 + c1 τ + ½ c2 τ²`.
fn quadratic_range(c0: f64, c1: f64, c2: f64, t0: f64, t1: f64) -> (f64, f64) {
    let f = |t: f64| c0 + c1 * t + 0.5 * c2 * t * t;
    let mut lo = f(t0).min(f(t1));
    let mut hi = f(t0).max(f(t1));
    if c2 != 0.0 {
        let vertex = -c1 / c2;
        if vertex > t0 && vertex < t1 {
            lo = lo.min(f(vertex));
            hi = hi.max(f(vertex));
        }
    }
    (lo, hi)
}

/// Whether the plant's input matrix at `x0` is `[0; I]` from the inputs to the velocities, and its
/// drift the velocities into the positions (the double integrator as this bound assumes it).
fn is_double_integrator(plant: &dyn Plant, x0: &[f64]) -> bool {
    let (n, m) = (plant.state_dim(), plant.input_dim());
    let (Some(vel), pos) = (plant.velocity(), plant.position()) else {
        return false;
    };
    if vel.len() != m || pos.len() != m || 2 * m != n {
        return false;
    }
    let mut g = nalgebra::DMatrix::zeros(n, m);
    plant.input_matrix(x0, &mut g);
    let mut f = vec![0.0; n];
    plant.drift(x0, &mut f);
    (0..m).all(|j| {
        (0..n).all(|i| g[(i, j)] == if i == vel[j] { 1.0 } else { 0.0 })
            && f[pos[j]] == x0[vel[j]]
            && f[vel[j]] == 0.0
    })
}

impl ReachBox {
    /// The bound over `τ ∈ [t0, t1]` for the model `kind`, if it has one.
    fn new(
        kind: &str,
        plant: &dyn Plant,
        x0: &[f64],
        (lo, up): (&[f64], &[f64]),
        (t0, t1): (f64, f64),
    ) -> Option<ReachBox> {
        let n = x0.len();
        let mut b = ReachBox {
            lower: vec![f64::NEG_INFINITY; n],
            upper: vec![f64::INFINITY; n],
            disc: None,
            law: "",
        };
        let pos = plant.position();
        match family(kind)? {
            Family::DoubleIntegrator => {
                if !is_double_integrator(plant, x0) {
                    return None;
                }
                let vel = plant.velocity()?;
                for j in 0..pos.len() {
                    let (p, v) = (pos[j], vel[j]);
                    let (l, _) = quadratic_range(x0[p], x0[v], lo[j], t0, t1);
                    let (_, u) = quadratic_range(x0[p], x0[v], up[j], t0, t1);
                    (b.lower[p], b.upper[p]) = (l, u);
                    let (l, _) = quadratic_range(x0[v], lo[j], 0.0, t0, t1);
                    let (_, u) = quadratic_range(x0[v], up[j], 0.0, t0, t1);
                    (b.lower[v], b.upper[v]) = (l, u);
                }
                b.law = "p_i(t) - p_i(0) - v_i(0) t lies in [lo_i t^2/2, up_i t^2/2] and v_i(t) - v_i(0) in [lo_i t, up_i t]";
            }
            Family::SingleIntegrator => {
                if pos.len() != plant.input_dim() {
                    return None;
                }
                for (j, &p) in pos.iter().enumerate() {
                    let (l, _) = quadratic_range(x0[p], lo[j], 0.0, t0, t1);
                    let (_, u) = quadratic_range(x0[p], up[j], 0.0, t0, t1);
                    (b.lower[p], b.upper[p]) = (l, u);
                }
                b.law = "p_i(t) - p_i(0) lies in [lo_i t, up_i t]";
            }
            Family::Unicycle | Family::DynamicUnicycle => {
                // x = [px, py, theta(, v)], u = [v or a, omega].
                let dynamic = family(kind) == Some(Family::DynamicUnicycle);
                let reach = if dynamic {
                    let a_max = lo[0].abs().max(up[0].abs());
                    let (l, _) = quadratic_range(x0[3], lo[0], 0.0, t0, t1);
                    let (_, u) = quadratic_range(x0[3], up[0], 0.0, t0, t1);
                    (b.lower[3], b.upper[3]) = (l, u);
                    b.law =
                        "|p(t) - p(0)| <= |v(0)| t + a_max t^2/2 with a_max = max(|lo_a|, |up_a|)";
                    x0[3].abs() * t1 + 0.5 * a_max * t1 * t1
                } else {
                    b.law = "|p(t) - p(0)| <= v_max t with v_max = max(|lo_v|, |up_v|)";
                    lo[0].abs().max(up[0].abs()) * t1
                };
                let (l, _) = quadratic_range(x0[2], lo[1], 0.0, t0, t1);
                let (_, u) = quadratic_range(x0[2], up[1], 0.0, t0, t1);
                (b.lower[2], b.upper[2]) = (l, u);
                for &p in pos {
                    (b.lower[p], b.upper[p]) = (x0[p] - reach, x0[p] + reach);
                }
                b.disc = Some((pos.iter().map(|&p| x0[p]).collect(), reach));
            }
        }
        Some(b)
    }

    /// Why `mu` holds nowhere in this bound, if it does not.
    fn excludes(&self, mu: &Predicate, pos: &[usize]) -> Option<String> {
        let idx = mu.indices();
        let interval = |i: usize| (self.lower[i], self.upper[i]);
        match (mu.shape(), mu.side()) {
            (Shape::Ball { center, radius }, Side::Inside) => {
                let d2: f64 = idx
                    .iter()
                    .zip(center)
                    .map(|(&i, &c)| {
                        let (l, u) = interval(i);
                        (l - c).max(0.0).max(c - u).powi(2)
                    })
                    .sum();
                if d2.sqrt() > *radius {
                    return Some(format!(
                        "the ball's centre is {:.4} from that box, more than its radius {}",
                        d2.sqrt(),
                        radius
                    ));
                }
                if let Some((p0, rho)) = &self.disc {
                    if idx == pos {
                        let d: f64 = p0
                            .iter()
                            .zip(center)
                            .map(|(a, c)| (a - c).powi(2))
                            .sum::<f64>()
                            .sqrt();
                        if d > rho + radius {
                            return Some(format!(
                                "the ball's centre is {d:.4} from the start, more than the reach {rho:.4} plus its radius {radius}"
                            ));
                        }
                    }
                }
                None
            }
            (Shape::Box { lower, upper }, Side::Inside) => {
                idx.iter().enumerate().find_map(|(k, &i)| {
                    let (l, u) = interval(i);
                    (u < lower[k] || l > upper[k]).then(|| {
                        format!(
                            "component {} reaches only [{l:.4}, {u:.4}], which misses the box's [{}, {}]",
                            mu.components()[k],
                            lower[k],
                            upper[k]
                        )
                    })
                })
            }
            (Shape::HalfPlane { normal, offset }, side) => {
                // Inside: n·q ≤ offset needs min n·q ≤ offset; outside: max n·q ≥ offset.
                let (mut min, mut max) = (0.0, 0.0);
                for (k, &i) in idx.iter().enumerate() {
                    let (l, u) = interval(i);
                    let (a, b) = (normal[k] * l, normal[k] * u);
                    min += if normal[k] == 0.0 { 0.0 } else { a.min(b) };
                    max += if normal[k] == 0.0 { 0.0 } else { a.max(b) };
                }
                match side {
                    Side::Inside if min > *offset => Some(format!(
                        "n·q is at least {min:.4} on that box, above the offset {offset}"
                    )),
                    Side::Outside if max < *offset => Some(format!(
                        "n·q is at most {max:.4} on that box, below the offset {offset}"
                    )),
                    _ => None,
                }
            }
            _ => None,
        }
    }

    fn describe(&self, names: &[String]) -> String {
        let comps: Vec<String> = (0..self.lower.len())
            .filter(|&i| self.lower[i].is_finite() && self.upper[i].is_finite())
            .map(|i| {
                format!(
                    "{} in [{:.4}, {:.4}]",
                    names[i], self.lower[i], self.upper[i]
                )
            })
            .collect();
        comps.join(", ")
    }
}

/// The first part that cannot hold from `x0` at `start`, by the grounds of the module docs.
/// `skip[k]` marks parts left out (already met, or not planned for).
pub(crate) fn prove(
    kind: &str,
    plant: &dyn Plant,
    parts: &[Part],
    skip: &[bool],
    (start, x0): (f64, &[f64]),
    (lo, up): (&[f64], &[f64]),
) -> Option<Infeasibility> {
    const TIME_EPS: f64 = 1e-9;
    for (k, part) in parts.iter().enumerate() {
        if skip[k] || part.op != Temporal::Always {
            continue;
        }
        let h = part.formula.value(x0);
        if part.a - TIME_EPS <= start && start <= part.b + TIME_EPS && h < 0.0 {
            return Some(Infeasibility {
                part: k,
                kind: "initial_state",
                message: format!(
                    "part {} {part} is violated by the start state at t = {start}: h = {h:.6} < 0, and no input changes the state at its window's start",
                    k + 1
                ),
            });
        }
    }
    for (k, part) in parts.iter().enumerate() {
        if skip[k] || part.op != Temporal::Eventually || part.b < start {
            continue;
        }
        let window = ((part.a - start).max(0.0), part.b - start);
        let Some(reach) = ReachBox::new(kind, plant, x0, (lo, up), window) else {
            continue;
        };
        for mu in part.formula.literals() {
            if let Some(why) = reach.excludes(mu, plant.position()) {
                return Some(Infeasibility {
                    part: k,
                    kind: "reachability",
                    message: format!(
                        "part {} {part} cannot hold: reachability bound ({}): over t in [{}, {}] every reachable state has {}; its predicate {mu} holds nowhere there: {why}",
                        k + 1,
                        reach.law,
                        part.a.max(start),
                        part.b,
                        reach.describe(plant.state_names()),
                    ),
                });
            }
        }
    }
    None
}
