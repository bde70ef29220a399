//! The SPH kernel W(r, h): its shape ([`KernelKind`], `sph.kernel`) and smoothing length
//! h = k·Δp. Each shape is a piece of its own in this folder, with its normalisation in
//! every dimension and its support; [`Kernel`] is what the sums use, whatever the shape:
//! W(r), G(r) = (1/r) dW/dr (so that ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ) and dG/dr.
//!
//! A new shape is a file here and a variant of [`KernelKind`] with its arm in each method
//! of [`Kernel`].
mod gaussian;

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// The kernel's shape (`sph.kernel`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    /// The paper's Gaussian, truncated at 3h and renormalised on its support
    /// ([`gaussian`]).
    #[default]
    Gaussian,
}

impl KernelKind {
    /// The support radius in units of h: pairs farther apart than this do not interact.
    pub fn support_in_h(self) -> f64 {
        match self {
            KernelKind::Gaussian => gaussian::SUPPORT_IN_H,
        }
    }

    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            KernelKind::Gaussian => "gaussian",
        }
    }
}

/// A kernel of one shape and smoothing length, in D dimensions.
#[derive(Debug, Clone, Copy)]
pub struct Kernel<const D: usize> {
    kind: KernelKind,
    h: f64,
    inverse_h2: f64,
    /// σ_D/h^D: W(0) for the Gaussian, the factor of the shape's profile.
    normalisation: f64,
    support: f64,
}

impl<const D: usize> Kernel<D> {
    /// The kernel of `kind` with smoothing length `h`.
    pub fn new(kind: KernelKind, h: f64) -> Self {
        assert!(h > 0.0, "smoothing length must be positive");
        let normalisation = match kind {
            KernelKind::Gaussian => gaussian::normalisation(D, h),
        };
        Kernel {
            kind,
            h,
            inverse_h2: 1.0 / (h * h),
            normalisation,
            support: kind.support_in_h() * h,
        }
    }

    pub fn kind(&self) -> KernelKind {
        self.kind
    }

    pub fn h(&self) -> f64 {
        self.h
    }

    /// Pairs farther apart than this do not interact.
    pub fn support_radius(&self) -> f64 {
        self.support
    }

    /// W(r).
    pub fn value(&self, r: f64) -> f64 {
        if r >= self.support {
            return 0.0;
        }
        match self.kind {
            KernelKind::Gaussian => self.normalisation * gaussian::profile(r * r * self.inverse_h2),
        }
    }

    /// W of a pair from what the neighbour lists hold of it, its squared distance `r2`
    /// and its G (for the Gaussian W = -h² G/2, without an exponential).
    #[inline(always)]
    pub fn value_of_pair(&self, r2: f64, gradient_factor: f64) -> f64 {
        match self.kind {
            KernelKind::Gaussian => {
                let _ = r2;
                -0.5 * self.h * self.h * gradient_factor
            }
        }
    }

    /// G(r) = (1/r) dW/dr, so that ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ.
    pub fn gradient_factor(&self, r: f64) -> f64 {
        match self.kind {
            KernelKind::Gaussian => -2.0 * self.inverse_h2 * self.value(r),
        }
    }

    /// G from the squared distance r² (no square root; what neighbour searches have).
    pub fn gradient_factor_from_squared(&self, r2: f64) -> f64 {
        let q2 = r2 * self.inverse_h2;
        let support_in_h = self.kind.support_in_h();
        if q2 >= support_in_h * support_in_h {
            return 0.0;
        }
        match self.kind {
            KernelKind::Gaussian => self.gaussian_gradient_scale() * gaussian::profile(q2),
        }
    }

    /// G of each squared distance of `squared` into `factors` (0 beyond the support):
    /// [`Kernel::gradient_factor_from_squared`] to 2 ulp, by a loop with no call and no
    /// branch, which the compiler vectorises (a call to `exp` per pair would keep the
    /// pair passes scalar).
    #[inline(always)]
    pub fn gradient_factors_from_squared(&self, squared: &[f64], factors: &mut [f64]) {
        let support_in_h = self.kind.support_in_h();
        let support2 = support_in_h * support_in_h;
        match self.kind {
            KernelKind::Gaussian => {
                let scale = self.gaussian_gradient_scale();
                for (factor, &r2) in factors.iter_mut().zip(squared) {
                    let q2 = r2 * self.inverse_h2;
                    let value = scale * gaussian::profile_in_support(q2);
                    *factor = if q2 < support2 { value } else { 0.0 };
                }
            }
        }
    }

    /// The Gaussian's G over its profile: -2σ_D/h^(D+2).
    #[inline(always)]
    fn gaussian_gradient_scale(&self) -> f64 {
        -2.0 * self.inverse_h2 * self.normalisation
    }

    /// dG/dr, needed by Takeda's viscosity, eq. (13).
    pub fn gradient_factor_derivative(&self, r: f64) -> f64 {
        match self.kind {
            // G = -2W/h², so dG/dr = -2 (dW/dr)/h² = 4 r W/h⁴.
            KernelKind::Gaussian => 4.0 * r * self.inverse_h2 * self.inverse_h2 * self.value(r),
        }
    }

    /// dG/dr from an already known G(r) (for the Gaussian without an exponential).
    pub fn gradient_factor_derivative_from(&self, r: f64, gradient_factor: f64) -> f64 {
        match self.kind {
            // dG/dr = 4 r W/h⁴ = -2 r G/h².
            KernelKind::Gaussian => -2.0 * r * self.inverse_h2 * gradient_factor,
        }
    }

    /// (1/r) dG/dr from an already known G(r), for terms that need r dG/dr = r² (1/r) dG/dr
    /// or (1/r) dG/dr itself (for the Gaussian without an exponential or a square root).
    #[inline(always)]
    pub fn gradient_factor_derivative_over_r(&self, gradient_factor: f64) -> f64 {
        match self.kind {
            // dG/dr = -2 r G/h².
            KernelKind::Gaussian => -2.0 * self.inverse_h2 * gradient_factor,
        }
    }

    /// ∇ₐW(rₐ - rᵦ) for the separation `r_ab = rₐ - rᵦ`.
    pub fn gradient(&self, r_ab: &SVector<f64, D>) -> SVector<f64, D> {
        r_ab * self.gradient_factor(r_ab.norm())
    }
}

/// Surface area of the unit sphere in D dimensions (D = 1, 2, 3).
fn unit_sphere_area(dimension: usize) -> f64 {
    match dimension {
        1 => 2.0,
        2 => 2.0 * std::f64::consts::PI,
        3 => 4.0 * std::f64::consts::PI,
        _ => panic!("kernel supports 1 to 3 dimensions, not {dimension}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Midpoint-rule integral of W over a Cartesian grid covering the support.
    fn grid_integral<const D: usize>(kernel: &Kernel<D>, cells: usize) -> f64 {
        let extent = kernel.support_radius();
        let step = 2.0 * extent / cells as f64;
        let total = cells.pow(D as u32);
        let mut sum = 0.0;
        for flat in 0..total {
            let mut rest = flat;
            let mut x = SVector::<f64, D>::zeros();
            for axis in 0..D {
                x[axis] = -extent + (rest % cells) as f64 * step + 0.5 * step;
                rest /= cells;
            }
            sum += kernel.value(x.norm());
        }
        sum * step.powi(D as i32)
    }

    #[test]
    fn integrates_to_one_in_2d_and_3d() {
        // The midpoint rule of a smooth, fast-decaying function is exact to far below
        // round-off; what is left is the cells the support's edge cuts, at most W(3h) times
        // the edge's measure times a cell's width: 0.06 e^{-9} = 7e-6 in 2D (cells of
        // h/100), 36 · 0.05 e^{-9}/√π = 1.3e-4 in 3D (cells of h/20). Measured: 1.9e-7
        // and 5.2e-7, the cut cells' errors of either sign mostly cancelling.
        let k2 = Kernel::<2>::new(KernelKind::Gaussian, 0.7);
        assert!((grid_integral(&k2, 600) - 1.0).abs() < 1e-5);
        let k3 = Kernel::<3>::new(KernelKind::Gaussian, 1.3);
        assert!((grid_integral(&k3, 120) - 1.0).abs() < 2e-4);
    }

    #[test]
    fn radial_integral_is_exact_to_round_off() {
        // 2D closed form: ∫ W dA = 1 ⇔ σ π h² (1 - e^-9) = 1.
        let h = 0.3;
        let kernel = Kernel::<2>::new(KernelKind::Gaussian, h);
        let expected = 1.0 / (std::f64::consts::PI * h * h * (1.0 - (-9.0f64).exp()));
        assert!((kernel.value(0.0) / expected - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gradient_factor_from_the_squared_distance_is_the_same() {
        let kernel = Kernel::<2>::new(KernelKind::Gaussian, 0.4);
        for k in 0..200 {
            let r = 0.007 * k as f64;
            let (direct, squared) = (
                kernel.gradient_factor(r),
                kernel.gradient_factor_from_squared(r * r),
            );
            assert!((direct - squared).abs() <= 1e-14 * direct.abs(), "r = {r}");
        }
        assert_eq!(kernel.gradient_factor_from_squared(1.21 * 1.21), 0.0);
        // And the batch of them, to 2 ulp, 0 beyond the support.
        let squared: Vec<f64> = (0..200).map(|k| (0.007 * k as f64).powi(2)).collect();
        let mut batch = vec![1.0; squared.len()];
        kernel.gradient_factors_from_squared(&squared, &mut batch);
        for (&r2, &g) in squared.iter().zip(&batch) {
            let one = kernel.gradient_factor_from_squared(r2);
            assert!((g - one).abs() <= 4.5e-16 * one.abs(), "r² = {r2}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let kernel = Kernel::<3>::new(KernelKind::Gaussian, 0.5);
        let x = SVector::<f64, 3>::new(0.31, -0.42, 0.2);
        let grad = kernel.gradient(&x);
        let eps = 1e-6;
        for axis in 0..3 {
            let mut plus = x;
            let mut minus = x;
            plus[axis] += eps;
            minus[axis] -= eps;
            let fd = (kernel.value(plus.norm()) - kernel.value(minus.norm())) / (2.0 * eps);
            assert!(
                (fd - grad[axis]).abs() < 1e-6 * grad.norm().max(1.0),
                "axis {axis}"
            );
        }
        let r = 0.6;
        let fd = (kernel.gradient_factor(r + eps) - kernel.gradient_factor(r - eps)) / (2.0 * eps);
        assert!((fd - kernel.gradient_factor_derivative(r)).abs() < 1e-6);
        let from_g = kernel.gradient_factor_derivative_from(r, kernel.gradient_factor(r));
        assert!((from_g - kernel.gradient_factor_derivative(r)).abs() < 1e-12);
        let over_r = r * kernel.gradient_factor_derivative_over_r(kernel.gradient_factor(r));
        assert!((over_r - kernel.gradient_factor_derivative(r)).abs() < 1e-12);
        assert_eq!(kernel.value(1.5), 0.0);
    }
}
