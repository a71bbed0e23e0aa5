//! Feedback policies `u = clamp(π_raw(x), lower, upper)` with their exact Jacobians.
//!
//! A model writes the unsaturated law `π_raw` once on dual numbers; [`clamped_policy`] evaluates it
//! with one [`Dual64`] pass per state component, clamps each input to its box and zeroes the Jacobian
//! row of every input that saturates. The policy is smooth wherever `π_raw` is and no input sits
//! exactly on a bound; at a bound the derivative from the inside (the unsaturated law) is replaced
//! by zero, the convention of the double integrator's braking policy.

use super::MAX_DIM;
use nalgebra::DMatrix;
use num_dual::Dual64;

/// `u = clamp(raw(x), lower, upper)` and `∂u/∂x` (`m × n`) into `jac`, with `raw` evaluated on dual
/// numbers (`n` passes). `raw(x, u)` writes the unsaturated input for the state `x`.
///
/// # Panics
/// If `n` or `m` exceeds [`MAX_DIM`].
pub fn clamped_policy(
    x: &[f64],
    lower: &[f64],
    upper: &[f64],
    u: &mut [f64],
    jac: &mut DMatrix<f64>,
    mut raw: impl FnMut(&[Dual64], &mut [Dual64]),
) {
    let (n, m) = (x.len(), u.len());
    assert!(
        n <= MAX_DIM && m <= MAX_DIM,
        "state and input dimensions are at most MAX_DIM"
    );
    debug_assert_eq!(jac.shape(), (m, n));
    let mut xd = [Dual64::from_re(0.0); MAX_DIM];
    let mut out = [Dual64::from_re(0.0); MAX_DIM];
    for seed in 0..n {
        for (i, (&xi, d)) in x.iter().zip(xd.iter_mut()).enumerate() {
            *d = Dual64::new(xi, if i == seed { 1.0 } else { 0.0 });
        }
        raw(&xd[..n], &mut out[..m]);
        for (j, o) in out[..m].iter().enumerate() {
            jac[(j, seed)] = o.eps;
            u[j] = o.re;
        }
    }
    saturate(lower, upper, u, jac);
}

/// Clamps `u` into `[lower, upper]` and zeroes the Jacobian row of each input that saturates (an
/// input exactly on a bound counts as saturated).
pub fn saturate(lower: &[f64], upper: &[f64], u: &mut [f64], jac: &mut DMatrix<f64>) {
    for (j, uj) in u.iter_mut().enumerate() {
        if !(*uj > lower[j] && *uj < upper[j]) {
            *uj = uj.clamp(lower[j], upper[j]);
            jac.row_mut(j).fill(0.0);
        }
    }
}

/// A [`BrakingPolicy`](super::BrakingPolicy) from an unsaturated law written on dual numbers:
/// `law(x, u)` writes `π_raw(x)`; the policy is `clamp(π_raw(x))` with its exact Jacobian
/// ([`clamped_policy`]).
///
/// ```
/// # use bcbf::dynamics::braking_law;
/// // A double integrator on one axis, state [p, v]: brake with u = −3 v.
/// let brake = braking_law(|x, u| u[0] = -x[1] * 3.0);
/// ```
pub fn braking_law<F>(law: F) -> impl super::BrakingPolicy
where
    F: Fn(&[Dual64], &mut [Dual64]) + Send + Sync,
{
    ClampedBraking(law)
}

/// A [`GoalPolicy`](super::GoalPolicy) from an unsaturated law written on dual numbers:
/// `law(x, goal, u)` writes `π_raw(x)` for the goal position `goal`; the policy is
/// `clamp(π_raw(x))` with its exact Jacobian ([`clamped_policy`]).
pub fn goal_law<F>(law: F) -> impl super::GoalPolicy
where
    F: Fn(&[Dual64], &[f64], &mut [Dual64]) + Send + Sync,
{
    ClampedGoal(law)
}

struct ClampedBraking<F>(F);

impl<F: Fn(&[Dual64], &mut [Dual64]) + Send + Sync> super::BrakingPolicy for ClampedBraking<F> {
    fn braking_input(
        &self,
        x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        clamped_policy(x, lower, upper, u, jac, |xd, out| (self.0)(xd, out));
    }
}

struct ClampedGoal<F>(F);

impl<F: Fn(&[Dual64], &[f64], &mut [Dual64]) + Send + Sync> super::GoalPolicy for ClampedGoal<F> {
    fn goal_input(
        &self,
        x: &[f64],
        goal: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        clamped_policy(x, lower, upper, u, jac, |xd, out| (self.0)(xd, goal, out));
    }
}

/// The braking policy of models that are at rest as soon as the input is zero: `u = clamp(0)`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StopAtOnce;

impl super::BrakingPolicy for StopAtOnce {
    fn braking_input(
        &self,
        _x: &[f64],
        lower: &[f64],
        upper: &[f64],
        u: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) {
        u.fill(0.0);
        jac.fill(0.0);
        saturate(lower, upper, u, jac);
    }
}
