//! RK4 on dual numbers: one integrator for the one-step map `F_Δ` of a nonlinear plant and for its
//! exact Jacobians, and the [`Rk4`] adapter that turns a [`VectorField`] into [`Dynamics`].
//!
//! A nonlinear model writes its vector field once, generically over the scalar type
//! ([`VectorField`]). With `f64` the classical Runge–Kutta scheme gives `x⁺ = F_Δ(x, u)`; with
//! [`Dual64`] seeded on one component of `(x, u)` the *same* arithmetic gives one column of
//! `∂F_Δ/∂x` or `∂F_Δ/∂u` — forward-mode automatic differentiation of the discrete map, exact to
//! rounding (not the derivative of the ODE solution, but of the scheme the controller actually uses).
//! `n + m` passes give both Jacobians ([`rk4_field_jacobians`]); one pass on a vector dual number
//! with `n + m` directions gives the same numbers about three times faster
//! ([`rk4_field_jacobians_vec`], which the models use: the sines and cosines are evaluated once
//! instead of `n + m` times). Everything runs on fixed-size stack buffers of
//! [`MAX_DIM`] entries: nothing allocates.

use super::{check_count, Dynamics, ParamError, MAX_DIM};
use nalgebra::DMatrix;
use num_dual::{Dual64, DualNum};

/// A control-affine vector field `ẋ = f(x) + g(x) u` written once for any scalar type, so that the
/// same code gives values (`f64`) and exact derivatives (dual numbers).
pub trait VectorField: Send + Sync {
    /// State dimension `n` (at most [`MAX_DIM`]).
    fn state_dim(&self) -> usize;
    /// Input dimension `m` (at most [`MAX_DIM`]).
    fn input_dim(&self) -> usize;
    /// `ẋ = f(x) + g(x) u` into `out` (length `n`); must be affine in `u`.
    fn eval<D: DualNum<Primitive = f64> + Copy>(&self, x: &[D], u: &[D], out: &mut [D]);
    /// Whether the field is affine in `(x, u)` (`f` affine, `g` constant), so that its RK4 map is
    /// too and the MPC needs no trust region. Default `false`.
    fn is_linear(&self) -> bool {
        false
    }
}

/// `substeps` classical Runge–Kutta steps of length `dt / substeps` with `u` held, on any scalar type.
///
/// # Panics
/// If `n` exceeds [`MAX_DIM`] or `substeps` is 0.
pub fn rk4_dual<F: VectorField + ?Sized, D: DualNum<Primitive = f64> + Copy>(
    field: &F,
    x: &[D],
    u: &[D],
    dt: f64,
    substeps: usize,
    out: &mut [D],
) {
    let n = x.len();
    assert!(
        n <= MAX_DIM && substeps > 0,
        "rk4_dual: n ≤ MAX_DIM and substeps ≥ 1"
    );
    debug_assert_eq!(out.len(), n);
    let h = dt / substeps as f64;
    let zero = D::zero();
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = (
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
    );
    out.copy_from_slice(x);
    for _ in 0..substeps {
        field.eval(out, u, &mut k1[..n]);
        axpy_into(&mut tmp[..n], out, 0.5 * h, &k1[..n]);
        field.eval(&tmp[..n], u, &mut k2[..n]);
        axpy_into(&mut tmp[..n], out, 0.5 * h, &k2[..n]);
        field.eval(&tmp[..n], u, &mut k3[..n]);
        axpy_into(&mut tmp[..n], out, h, &k3[..n]);
        field.eval(&tmp[..n], u, &mut k4[..n]);
        for i in 0..n {
            out[i] += (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * (h / 6.0);
        }
    }
}

fn axpy_into<D: DualNum<Primitive = f64> + Copy>(out: &mut [D], x: &[D], a: f64, y: &[D]) {
    out.iter_mut()
        .zip(x.iter().zip(y))
        .for_each(|(o, (&xi, &yi))| *o = xi + yi * a);
}

/// Seeds `x` and `u` as dual numbers with the derivative direction on component `seed` of `(x, u)`
/// (`seed < n` is a state, otherwise input `seed − n`).
fn seeded(x: &[f64], u: &[f64], seed: usize) -> ([Dual64; MAX_DIM], [Dual64; MAX_DIM]) {
    let n = x.len();
    let (mut xd, mut ud) = (
        [Dual64::from_re(0.0); MAX_DIM],
        [Dual64::from_re(0.0); MAX_DIM],
    );
    for (i, &xi) in x.iter().enumerate() {
        xd[i] = Dual64::new(xi, if i == seed { 1.0 } else { 0.0 });
    }
    for (j, &uj) in u.iter().enumerate() {
        ud[j] = Dual64::new(uj, if n + j == seed { 1.0 } else { 0.0 });
    }
    (xd, ud)
}

/// Calls `map(x, u, out)` on dual numbers once per component of `(x, u)` and writes the columns of
/// `∂map/∂x` into `a` (`n × n`) and `∂map/∂u` into `b` (`n × m`).
fn dual_jacobians(
    x: &[f64],
    u: &[f64],
    a: &mut DMatrix<f64>,
    b: &mut DMatrix<f64>,
    mut map: impl FnMut(&[Dual64], &[Dual64], &mut [Dual64]),
) {
    let (n, m) = (x.len(), u.len());
    assert!(
        n <= MAX_DIM && m <= MAX_DIM,
        "state and input dimensions are at most MAX_DIM"
    );
    debug_assert_eq!(a.shape(), (n, n));
    debug_assert_eq!(b.shape(), (n, m));
    let mut out = [Dual64::from_re(0.0); MAX_DIM];
    for seed in 0..n + m {
        let (xd, ud) = seeded(x, u, seed);
        map(&xd[..n], &ud[..m], &mut out[..n]);
        for (i, o) in out[..n].iter().enumerate() {
            if seed < n {
                a[(i, seed)] = o.eps;
            } else {
                b[(i, seed - n)] = o.eps;
            }
        }
    }
}

/// The RK4 one-step map `F_Δ(x, u)` on `f64` (see [`rk4_dual`]).
pub fn rk4_field_step<F: VectorField + ?Sized>(
    field: &F,
    x: &[f64],
    u: &[f64],
    dt: f64,
    substeps: usize,
    out: &mut [f64],
) {
    rk4_dual(field, x, u, dt, substeps, out);
}

/// `∂F_Δ/∂Δ` of the RK4 map [`rk4_field_step`] at `(x, u)` into `out`: the same scheme run once
/// on [`Dual64`] with the derivative direction on the step length (each substep lasts `Δ/substeps`),
/// exact to rounding. Nothing allocates.
///
/// # Panics
/// If `n` or `m` exceeds [`MAX_DIM`] or `substeps` is 0.
pub fn rk4_field_step_length_derivative<F: VectorField + ?Sized>(
    field: &F,
    x: &[f64],
    u: &[f64],
    dt: f64,
    substeps: usize,
    out: &mut [f64],
) {
    let (n, m) = (x.len(), u.len());
    assert!(
        n <= MAX_DIM && m <= MAX_DIM && substeps > 0,
        "rk4_field_step_length_derivative: n, m ≤ MAX_DIM and substeps ≥ 1"
    );
    let h = Dual64::new(dt / substeps as f64, 1.0 / substeps as f64);
    let zero = Dual64::from_re(0.0);
    let mut ud = [zero; MAX_DIM];
    for (d, &v) in ud.iter_mut().zip(u) {
        *d = Dual64::from_re(v);
    }
    let (mut y, mut k1, mut k2, mut k3, mut k4, mut tmp) = (
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
        [zero; MAX_DIM],
    );
    for (d, &v) in y.iter_mut().zip(x) {
        *d = Dual64::from_re(v);
    }
    let ud = &ud[..m];
    let half = h * 0.5;
    for _ in 0..substeps {
        field.eval(&y[..n], ud, &mut k1[..n]);
        for i in 0..n {
            tmp[i] = y[i] + k1[i] * half;
        }
        field.eval(&tmp[..n], ud, &mut k2[..n]);
        for i in 0..n {
            tmp[i] = y[i] + k2[i] * half;
        }
        field.eval(&tmp[..n], ud, &mut k3[..n]);
        for i in 0..n {
            tmp[i] = y[i] + k3[i] * h;
        }
        field.eval(&tmp[..n], ud, &mut k4[..n]);
        for i in 0..n {
            y[i] += (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]) * (h / 6.0);
        }
    }
    for (o, d) in out.iter_mut().zip(&y[..n]) {
        *o = d.eps;
    }
}

/// The exact Jacobians `A = ∂F_Δ/∂x` and `B = ∂F_Δ/∂u` of the RK4 map [`rk4_field_step`], by
/// `n + m` forward passes on [`Dual64`].
pub fn rk4_field_jacobians<F: VectorField + ?Sized>(
    field: &F,
    x: &[f64],
    u: &[f64],
    dt: f64,
    substeps: usize,
    a: &mut DMatrix<f64>,
    b: &mut DMatrix<f64>,
) {
    dual_jacobians(x, u, a, b, |xd, ud, out| {
        rk4_dual(field, xd, ud, dt, substeps, out)
    });
}

/// The continuous-time Jacobians `∂(f + g u)/∂x` (`n × n`) and `∂(f + g u)/∂u = g(x)` (`n × m`).
pub fn field_jacobians<F: VectorField + ?Sized>(
    field: &F,
    x: &[f64],
    u: &[f64],
    a: &mut DMatrix<f64>,
    b: &mut DMatrix<f64>,
) {
    dual_jacobians(x, u, a, b, |xd, ud, out| field.eval(xd, ud, out));
}

/// The drift `f(x)`: the field at `u = 0`.
pub fn field_drift<F: VectorField + ?Sized>(field: &F, x: &[f64], out: &mut [f64]) {
    let m = field.input_dim();
    assert!(m <= MAX_DIM, "input dimension is at most MAX_DIM");
    field.eval(x, &[0.0; MAX_DIM][..m], out);
}

/// The input matrix `g(x) = ∂(f + g u)/∂u` (`n × m`), exact by `m` dual passes (the field is affine
/// in `u`, so the derivative does not depend on the `u` it is taken at).
pub fn field_input_matrix<F: VectorField + ?Sized>(field: &F, x: &[f64], out: &mut DMatrix<f64>) {
    let (n, m) = (x.len(), field.input_dim());
    assert!(
        n <= MAX_DIM && m <= MAX_DIM,
        "state and input dimensions are at most MAX_DIM"
    );
    debug_assert_eq!(out.shape(), (n, m));
    let mut f = [Dual64::from_re(0.0); MAX_DIM];
    let mut xd = [Dual64::from_re(0.0); MAX_DIM];
    x.iter()
        .zip(xd.iter_mut())
        .for_each(|(&xi, d)| *d = Dual64::from_re(xi));
    for j in 0..m {
        let mut ud = [Dual64::from_re(0.0); MAX_DIM];
        ud[j] = Dual64::new(0.0, 1.0);
        field.eval(&xd[..n], &ud[..m], &mut f[..n]);
        for (i, fi) in f[..n].iter().enumerate() {
            out[(i, j)] = fi.eps;
        }
    }
}

/// [`rk4_field_jacobians`] in one forward pass on a vector dual number (`DualSVec64<NM>`, on the
/// stack) with `NM = n + m` directions.
///
/// # Panics
/// If `NM ≠ n + m`.
pub fn rk4_field_jacobians_vec<F: VectorField + ?Sized, const NM: usize>(
    field: &F,
    x: &[f64],
    u: &[f64],
    dt: f64,
    substeps: usize,
    a: &mut DMatrix<f64>,
    b: &mut DMatrix<f64>,
) {
    use num_dual::DualSVec64;
    let (n, m) = (x.len(), u.len());
    assert!(n + m == NM && n <= MAX_DIM && m <= MAX_DIM, "NM = n + m");
    let zero = DualSVec64::<NM>::from_re(0.0);
    let (mut xd, mut ud, mut out) = ([zero; MAX_DIM], [zero; MAX_DIM], [zero; MAX_DIM]);
    for (i, &xi) in x.iter().enumerate() {
        xd[i] = DualSVec64::from_re(xi).derivative(i);
    }
    for (j, &uj) in u.iter().enumerate() {
        ud[j] = DualSVec64::from_re(uj).derivative(n + j);
    }
    rk4_dual(field, &xd[..n], &ud[..m], dt, substeps, &mut out[..n]);
    for (i, o) in out[..n].iter().enumerate() {
        match &o.eps.0 {
            Some(eps) => {
                for k in 0..n {
                    a[(i, k)] = eps[k];
                }
                for j in 0..m {
                    b[(i, j)] = eps[n + j];
                }
            }
            None => {
                a.row_mut(i).fill(0.0);
                b.row_mut(i).fill(0.0);
            }
        }
    }
}

/// The [`Dynamics`] of a [`VectorField`]: its step is `substeps` classical Runge–Kutta steps of
/// length `Δ / substeps` with `u` held ([`rk4_field_step`]), and every derivative is that same
/// scheme run on dual numbers, exact to rounding: `∂F_Δ/∂x` and `∂F_Δ/∂u` in one pass on a vector
/// dual number with `n + m` directions ([`rk4_field_jacobians_vec`], for `n + m ≤ 16`; `n + m`
/// passes on [`Dual64`] beyond), `∂F_Δ/∂Δ` in one pass ([`rk4_field_step_length_derivative`]),
/// and `f`, `g` and the continuous Jacobians from the field itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Rk4<F> {
    field: F,
    substeps: usize,
}

impl<F: VectorField> Rk4<F> {
    /// RK4 with `substeps` substeps per step (1 to 1000; the error names `substeps`). The field's
    /// dimensions must be 1 to [`MAX_DIM`] (the error names `states` or `inputs`).
    pub fn new(field: F, substeps: usize) -> Result<Rk4<F>, ParamError> {
        check_count("substeps", substeps)?;
        for (key, dim) in [("states", field.state_dim()), ("inputs", field.input_dim())] {
            if !(1..=MAX_DIM).contains(&dim) {
                return Err(ParamError::new(
                    key,
                    format!("the vector field has {dim} {key}; 1 to {MAX_DIM} are supported"),
                ));
            }
        }
        Ok(Rk4 { field, substeps })
    }

    /// The vector field.
    pub fn field(&self) -> &F {
        &self.field
    }

    /// RK4 substeps per step.
    pub fn substeps(&self) -> usize {
        self.substeps
    }
}

/// Calls `rk4_field_jacobians_vec::<_, NM>` for the `NM = n + m` at hand, from 2 to 16.
macro_rules! jacobians_by_directions {
    ($field:expr, $x:expr, $u:expr, $dt:expr, $substeps:expr, $a:expr, $b:expr; $($nm:literal)*) => {
        match $x.len() + $u.len() {
            $($nm => rk4_field_jacobians_vec::<_, $nm>($field, $x, $u, $dt, $substeps, $a, $b),)*
            _ => rk4_field_jacobians($field, $x, $u, $dt, $substeps, $a, $b),
        }
    };
}

impl<F: VectorField> Dynamics for Rk4<F> {
    fn drift(&self, x: &[f64], out: &mut [f64]) {
        field_drift(&self.field, x, out);
    }
    fn input_matrix(&self, x: &[f64], out: &mut DMatrix<f64>) {
        field_input_matrix(&self.field, x, out);
    }
    fn vector_field(&self, x: &[f64], u: &[f64], out: &mut [f64]) {
        self.field.eval(x, u, out);
    }
    fn vector_field_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) -> bool {
        field_jacobians(&self.field, x, u, a, b);
        true
    }
    fn step(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        rk4_field_step(&self.field, x, u, dt, self.substeps, out);
    }
    fn step_length_derivative(&self, x: &[f64], u: &[f64], dt: f64, out: &mut [f64]) {
        rk4_field_step_length_derivative(&self.field, x, u, dt, self.substeps, out);
    }
    fn step_jacobians(
        &self,
        x: &[f64],
        u: &[f64],
        dt: f64,
        a: &mut DMatrix<f64>,
        b: &mut DMatrix<f64>,
    ) {
        jacobians_by_directions!(&self.field, x, u, dt, self.substeps, a, b;
            2 3 4 5 6 7 8 9 10 11 12 13 14 15 16);
    }
    fn dims(&self) -> Option<(usize, usize)> {
        Some((self.field.state_dim(), self.field.input_dim()))
    }
    fn is_linear(&self) -> bool {
        self.field.is_linear()
    }
}
