//! The cones and their scaling: the Nesterov–Todd scaling `W` of the nonnegative rows and of each
//! second-order cone (`W s = W⁻¹ y = λ`), its products, the largest step that stays in the cones,
//! the corrector's right-hand side (a division in the cones' Jordan algebra), and the moves of a
//! point into the cones' interior for a cold or a warm start.

use super::envelope::dot;
use super::row_form::Cones;
use super::Ipm;

/// Whether `t < ‖x‖₂`, without the square root.
#[inline]
pub(super) fn below_norm(t: f64, x: &[f64]) -> bool {
    t < 0.0 || t * t < dot(x, x)
}

/// Which scaling matrix [`Ipm::apply_w`] applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Scale {
    W2,
    Inv,
    Inv2,
}

/// The scaling of one second-order cone: `W = η [w₀ w₁ᵀ; w₁ I + w₁w₁ᵀ/(1 + w₀)]`, `W² = η²(2wwᵀ − J)`.
///
/// The cone's block of the reduced matrix is `G_cᵀ M G_c`: `M = W² = uu · w̄w̄ᵀ − jj · J`
/// (`uu = 2η²`, `jj = η²`) in the interior point. In a polish that holds the cone active (`tangent`),
/// its linearization at a boundary point `s̃`: `M = uu · n̂n̂ᵀ + jj · Π(−J)Π` with `w̄ = n̂` the unit
/// normal there, `Π = I − n̂n̂ᵀ`, `uu = 1/δ`, `jj = ν/‖s̃‖` ([`Ipm::linearize_cone`]); since
/// `n̂ᵀJn̂ = 0`, `Π(−J)Π = −J + n̂m̂ᵀ + m̂n̂ᵀ` with `m̂ = Jn̂`. Zero for a cone a polish leaves out.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct SocScale {
    pub(super) eta: f64,
    pub(super) uu: f64,
    pub(super) jj: f64,
    pub(super) tangent: bool,
}

impl SocScale {
    /// The Nesterov–Todd scaling of factor `η`.
    pub(super) fn nt(eta: f64) -> Self {
        SocScale {
            eta,
            uu: 2.0 * eta * eta,
            jj: eta * eta,
            tangent: false,
        }
    }
}

impl Ipm {
    /// The scaling of W = I for the second-order cones (w̄ = e).
    pub(super) fn identity_soc_scaling(&mut self, cones: &Cones) {
        let mut r0 = cones.nonneg;
        for &dim in &cones.socs {
            self.w[r0] = 1.0;
            for i in 1..dim {
                self.w[r0 + i] = 0.0;
            }
            r0 += dim;
        }
    }

    /// Nesterov–Todd scalings and λ = W s; `w` holds √(y/s) for nonnegative rows and w̄ per SOC.
    pub(super) fn scale(&mut self, cones: &Cones) -> bool {
        let ml = cones.nonneg;
        for (((w, lam), &s), &y) in (self.w[..ml].iter_mut().zip(&mut self.lam[..ml]))
            .zip(&self.s)
            .zip(&self.y)
        {
            if !(s > 0.0 && y > 0.0) {
                return false;
            }
            *w = (y / s).sqrt();
            *lam = (s * y).sqrt();
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let s = &self.s[r0..r0 + dim];
            let y = &self.y[r0..r0 + dim];
            let sj = jnorm(s);
            let yj = jnorm(y);
            if !(sj > 0.0 && yj > 0.0) {
                return false;
            }
            let sy: f64 = s.iter().zip(y).map(|(a, b)| a * b).sum::<f64>() / (sj * yj);
            let gamma = ((1.0 + sy) / 2.0).sqrt();
            // w̄ = (ȳ + J s̄) / (2γ).
            let w = &mut self.w[r0..r0 + dim];
            w[0] = (y[0] / yj + s[0] / sj) / (2.0 * gamma);
            for i in 1..dim {
                w[i] = (y[i] / yj - s[i] / sj) / (2.0 * gamma);
            }
            let eta = (yj / sj).sqrt();
            self.soc[c] = SocScale::nt(eta);
            let (w, s) = (&self.w[r0..r0 + dim], &self.s[r0..r0 + dim]);
            soc_w(eta, w, s, &mut self.lam[r0..r0 + dim], false);
            r0 += dim;
        }
        true
    }

    /// `out = M x` over the cone rows for `M` one of `W²`, `W⁻¹`, `W⁻²`.
    pub(super) fn apply_w(&self, cones: &Cones, x: &[f64], out: &mut [f64], mode: Scale) {
        let ml = cones.nonneg;
        for r in 0..ml {
            let w = self.w[r];
            out[r] = match mode {
                Scale::W2 => w * w * x[r],
                Scale::Inv => x[r] / w,
                Scale::Inv2 => x[r] / (w * w),
            };
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let w = &self.w[r0..r0 + dim];
            let (xs, os) = (&x[r0..r0 + dim], &mut out[r0..r0 + dim]);
            let SocScale {
                eta,
                uu,
                jj,
                tangent,
            } = self.soc[c];
            match mode {
                Scale::Inv => soc_w(eta, w, xs, os, true),
                Scale::W2 => {
                    // M = uu · wwᵀ − jj · J (W² = η²(2wwᵀ − J) in the interior point), in a
                    // polish + jj (w mᵀ + m wᵀ), m = J w.
                    let wx = dot(w, xs);
                    let (mut a, mut b) = (uu * wx, 0.0);
                    if tangent {
                        let mx = w[0] * xs[0]
                            - w[1..].iter().zip(&xs[1..]).map(|(p, q)| p * q).sum::<f64>();
                        a += jj * mx;
                        b = jj * wx;
                    }
                    os[0] = a * w[0] + b * w[0] - jj * xs[0];
                    for i in 1..dim {
                        os[i] = a * w[i] - b * w[i] + jj * xs[i];
                    }
                }
                Scale::Inv2 => {
                    // W⁻² = η⁻²(2JwwᵀJ − J).
                    let e2 = 1.0 / (eta * eta);
                    let wx: f64 =
                        w[0] * xs[0] - w[1..].iter().zip(&xs[1..]).map(|(a, b)| a * b).sum::<f64>();
                    os[0] = e2 * (2.0 * w[0] * wx - xs[0]);
                    for i in 1..dim {
                        os[i] = e2 * (-2.0 * w[i] * wx + xs[i]);
                    }
                }
            }
            r0 += dim;
        }
    }

    /// The largest step `α ≤ limit` keeping `s + α ds` and `y + α dy` in the cones. A cone that
    /// still holds `x + α dx` at the current bound `α` cannot lower it (the feasible steps of a
    /// convex cone form an interval), so its boundary is computed only when it does not.
    pub(super) fn max_step(&self, cones: &Cones, limit: f64) -> f64 {
        let ml = cones.nonneg;
        let mut alpha = limit;
        for (x, dx) in [(&self.s, &self.ds), (&self.y, &self.dy)] {
            for (&x, &dx) in x[..ml].iter().zip(&dx[..ml]) {
                if x + alpha * dx < 0.0 {
                    alpha = -x / dx;
                }
            }
            let mut r0 = ml;
            for &dim in &cones.socs {
                let (xc, dc) = (&x[r0..r0 + dim], &dx[r0..r0 + dim]);
                r0 += dim;
                let t = xc[0] + alpha * dc[0];
                if t > 0.0 {
                    let rest: f64 = xc[1..]
                        .iter()
                        .zip(&dc[1..])
                        .map(|(&a, &b)| (a + alpha * b) * (a + alpha * b))
                        .sum();
                    if t * t > rest {
                        continue;
                    }
                }
                alpha = alpha.min(soc_step(xc, dc));
            }
        }
        alpha
    }

    /// `t1 = W ds`, `t2 = W⁻¹ dy` (the scaled affine steps).
    pub(super) fn scaled_steps(&mut self, cones: &Cones) {
        let ml = cones.nonneg;
        for (((t1, t2), &w), (&ds, &dy)) in (self.t1[..ml].iter_mut().zip(&mut self.t2[..ml]))
            .zip(&self.w)
            .zip(self.ds.iter().zip(&self.dy))
        {
            *t1 = w * ds;
            *t2 = dy / w;
        }
        let mut r0 = ml;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let eta = self.soc[c].eta;
            let w = &self.w[r0..r0 + dim];
            soc_w(
                eta,
                w,
                &self.ds[r0..r0 + dim],
                &mut self.t1[r0..r0 + dim],
                false,
            );
            soc_w(
                eta,
                w,
                &self.dy[r0..r0 + dim],
                &mut self.t2[r0..r0 + dim],
                true,
            );
            r0 += dim;
        }
    }

    /// `v = −λ + λ \ (σμ e − t1 ∘ t2)`.
    pub(super) fn corrector_rhs(&mut self, cones: &Cones, sigma_mu: f64) {
        let ml = cones.nonneg;
        for ((v, &lam), (&a, &b)) in
            (self.v[..ml].iter_mut().zip(&self.lam)).zip(self.t1.iter().zip(&self.t2))
        {
            *v = -lam + (sigma_mu - a * b) / lam;
        }
        let mut r0 = ml;
        for &dim in &cones.socs {
            let (a, b) = (&self.t1[r0..r0 + dim], &self.t2[r0..r0 + dim]);
            let lam = &self.lam[r0..r0 + dim];
            let v = &mut self.v[r0..r0 + dim];
            // r = σμ e − a ∘ b.
            v[0] = sigma_mu - a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
            for i in 1..dim {
                v[i] = -(a[0] * b[i] + b[0] * a[i]);
            }
            // λ \ r, then − λ.
            let l1: f64 = lam[1..].iter().map(|x| x * x).sum();
            let det = lam[0] * lam[0] - l1;
            let l1r1: f64 = lam[1..].iter().zip(&v[1..]).map(|(x, y)| x * y).sum();
            let v0 = (lam[0] * v[0] - l1r1) / det;
            for i in 1..dim {
                v[i] = (v[i] - v0 * lam[i]) / lam[0] - lam[i];
            }
            v[0] = v0 - lam[0];
            r0 += dim;
        }
    }
}

/// The largest `α ≥ 0` with `x + α dx` in the second-order cone (`x` interior; 1e30 if unbounded).
pub(super) fn soc_step(x: &[f64], dx: &[f64]) -> f64 {
    let j = |a: &[f64], b: &[f64]| {
        a[0] * b[0] - a[1..].iter().zip(&b[1..]).map(|(u, v)| u * v).sum::<f64>()
    };
    let a = j(dx, dx);
    let b = 2.0 * j(x, dx);
    let c = j(x, x).max(0.0);
    // Smallest positive root of a α² + b α + c (c > 0).
    let mut alpha = 1e30_f64;
    if a.abs() <= 1e-300 {
        if b < 0.0 {
            alpha = -c / b;
        }
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc >= 0.0 {
            let sq = disc.sqrt();
            let qq = -0.5 * (b + b.signum() * sq);
            for r in [qq / a, if qq != 0.0 { c / qq } else { f64::INFINITY }] {
                if r > 0.0 && r < alpha {
                    alpha = r;
                }
            }
        }
    }
    // Also the half-cone: x₀ + α dx₀ ≥ 0.
    if dx[0] < 0.0 {
        alpha = alpha.min(-x[0] / dx[0]);
    }
    alpha
}

/// `out = W x` for one SOC with `W = η [w₀ w₁ᵀ; w₁ I + w₁w₁ᵀ/(1 + w₀)]` (or `W⁻¹` when `inverse`).
fn soc_w(eta: f64, w: &[f64], x: &[f64], out: &mut [f64], inverse: bool) {
    let (sgn, scale) = if inverse {
        (-1.0, 1.0 / eta)
    } else {
        (1.0, eta)
    };
    let dim = w.len();
    let d: f64 = (1..dim).map(|i| w[i] * x[i]).sum::<f64>() * sgn;
    out[0] = scale * (w[0] * x[0] + d);
    let c = x[0] + d / (1.0 + w[0]);
    for i in 1..dim {
        out[i] = scale * (x[i] + sgn * w[i] * c);
    }
}

/// `√(x₀² − ‖x₁‖²)`, or 0 outside the cone's interior.
fn jnorm(x: &[f64]) -> f64 {
    let t = tail_norm(x);
    if x[0] <= t {
        return 0.0;
    }
    ((x[0] - t) * (x[0] + t)).sqrt()
}

/// Shifts `x` into the interior of the cones: with `α` the largest over the cones of minus the
/// least eigenvalue, `x + (1 + α) e` when `α ≥ −1e-8` (CVXOPT's rule for its starting point).
pub(super) fn shift_into_cone(x: &mut [f64], cones: &Cones) {
    let ml = cones.nonneg;
    let mut alpha = f64::NEG_INFINITY;
    for &v in &x[..ml] {
        alpha = alpha.max(-v);
    }
    let mut r0 = ml;
    for &dim in &cones.socs {
        let t = tail_norm(&x[r0..r0 + dim]);
        alpha = alpha.max(t - x[r0]);
        r0 += dim;
    }
    if alpha >= -1e-8 {
        let shift = 1.0 + alpha.max(0.0);
        for v in &mut x[..ml] {
            *v += shift;
        }
        let mut r0 = ml;
        for &dim in &cones.socs {
            x[r0] += shift;
            r0 += dim;
        }
    }
}

/// `‖(x₁, …)‖₂`, the norm of a cone vector's tail.
pub(super) fn tail_norm(x: &[f64]) -> f64 {
    x[1..].iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// Moves `x` (a previous solution's slacks or multipliers) into the interior for a warm start:
/// nonnegative entries to at least `shift`, each cone's first entry to at least `shift` above the
/// norm of the rest.
pub(super) fn warm_into_cone(x: &mut [f64], cones: &Cones, shift: f64) {
    let ml = cones.nonneg;
    for v in &mut x[..ml] {
        *v = v.max(shift);
    }
    let mut r0 = ml;
    for &dim in &cones.socs {
        let t = tail_norm(&x[r0..r0 + dim]);
        x[r0] = x[r0].max(t + shift);
        r0 += dim;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn interior(seed: f64) -> [f64; 4] {
        let x = [0.3 * seed, -0.7, 0.2 + seed];
        let t = x.iter().map(|v| v * v).sum::<f64>().sqrt() + 0.5;
        [t, x[0], x[1], x[2]]
    }

    /// The Nesterov–Todd scaling of a second-order cone: `W² s = y`, `W⁻¹ W x = x`, and the
    /// Jordan-product division used by the corrector.
    #[test]
    fn soc_scaling_maps_s_to_y() {
        let (s, y) = (interior(0.4), interior(-1.3));
        let mut ipm = Ipm::default();
        let cones = Cones {
            eq: 0,
            nonneg: 0,
            socs: vec![4],
        };
        ipm.s = s.to_vec();
        ipm.y = y.to_vec();
        ipm.w = vec![0.0; 4];
        ipm.lam = vec![0.0; 4];
        ipm.soc = vec![SocScale::default()];
        assert!(ipm.scale(&cones));
        let mut out = [0.0; 4];
        ipm.apply_w(&cones, &s, &mut out, Scale::W2);
        for (a, b) in out.iter().zip(&y) {
            assert!((a - b).abs() < 1e-12, "{out:?} vs {y:?}");
        }
        let mut back = [0.0; 4];
        ipm.apply_w(&cones, &out, &mut back, Scale::Inv2);
        for (a, b) in back.iter().zip(&s) {
            assert!((a - b).abs() < 1e-12);
        }
        // λ = W s = W⁻¹ y.
        let mut winv_y = [0.0; 4];
        ipm.apply_w(&cones, &y, &mut winv_y, Scale::Inv);
        for (a, b) in winv_y.iter().zip(&ipm.lam) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    /// The step to the cone's boundary.
    #[test]
    fn soc_step_reaches_the_boundary() {
        let x = [2.0, 1.0, 0.0];
        let dx = [-1.0, 0.0, 0.0];
        assert!((soc_step(&x, &dx) - 1.0).abs() < 1e-14);
        let dx = [1.0, 0.0, 0.0];
        assert!(soc_step(&x, &dx) >= 1e29);
    }
}
