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
