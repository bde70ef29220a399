//! The renormalised Gaussian kernel of section II: support 3h, h = k dx.
//!
//! W(r) = σ_D exp(-(r/h)²) for r < 3h and 0 beyond, with σ_D chosen so that W integrates
//! to exactly 1 over its (truncated) support in D dimensions.
use nalgebra::SVector;

/// Support radius in units of h.
pub const SUPPORT_IN_H: f64 = 3.0;

/// Gaussian kernel truncated at 3h and renormalised on its support.
#[derive(Debug, Clone, Copy)]
pub struct GaussianKernel<const D: usize> {
    h: f64,
    inverse_h2: f64,
    normalisation: f64,
}

/// ∫₀³ q^(D-1) exp(-q²) dq by composite Simpson's rule (error far below 1e-14).
fn radial_moment(dimension: usize) -> f64 {
    let intervals = 4000;
    let step = SUPPORT_IN_H / intervals as f64;
    let f = |q: f64| q.powi(dimension as i32 - 1) * (-q * q).exp();
    let mut sum = f(0.0) + f(SUPPORT_IN_H);
    for k in 1..intervals {
        let weight = if k % 2 == 1 { 4.0 } else { 2.0 };
        sum += weight * f(k as f64 * step);
    }
    sum * step / 3.0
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

impl<const D: usize> GaussianKernel<D> {
    /// Kernel with smoothing length `h`.
    pub fn new(h: f64) -> Self {
        assert!(h > 0.0, "smoothing length must be positive");
        let volume = h.powi(D as i32) * unit_sphere_area(D) * radial_moment(D);
        GaussianKernel {
            h,
            inverse_h2: 1.0 / (h * h),
            normalisation: 1.0 / volume,
        }
    }

    pub fn h(&self) -> f64 {
        self.h
    }

    /// 3h: pairs farther apart than this do not interact.
    pub fn support_radius(&self) -> f64 {
        SUPPORT_IN_H * self.h
    }

    /// W(r).
    pub fn value(&self, r: f64) -> f64 {
        if r >= self.support_radius() {
            0.0
        } else {
            self.normalisation * (-r * r * self.inverse_h2).exp()
        }
    }

    /// G(r) = (1/r) dW/dr = -2 W / h², so that ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ.
    pub fn gradient_factor(&self, r: f64) -> f64 {
        -2.0 * self.inverse_h2 * self.value(r)
    }

    /// G from the squared distance r² (no square root; what neighbour searches have).
    pub fn gradient_factor_from_squared(&self, r2: f64) -> f64 {
        let q2 = r2 * self.inverse_h2;
        if q2 >= SUPPORT_IN_H * SUPPORT_IN_H {
            0.0
        } else {
            -2.0 * self.inverse_h2 * self.normalisation * (-q2).exp()
        }
    }

    /// dG/dr = 4 r W / h⁴, needed by Takeda's viscosity, eq. (13).
    pub fn gradient_factor_derivative(&self, r: f64) -> f64 {
        4.0 * r * self.inverse_h2 * self.inverse_h2 * self.value(r)
    }

    /// dG/dr from an already known G(r): dG/dr = -2 r G / h² (no exponential).
    pub fn gradient_factor_derivative_from(&self, r: f64, gradient_factor: f64) -> f64 {
        -2.0 * r * self.inverse_h2 * gradient_factor
    }

    /// ∇ₐW(rₐ - rᵦ) for the separation `r_ab = rₐ - rᵦ`.
    pub fn gradient(&self, r_ab: &SVector<f64, D>) -> SVector<f64, D> {
        r_ab * self.gradient_factor(r_ab.norm())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Midpoint-rule integral of W over a Cartesian grid covering the support.
    fn grid_integral<const D: usize>(kernel: &GaussianKernel<D>, cells: usize) -> f64 {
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
        let k2 = GaussianKernel::<2>::new(0.7);
        assert!((grid_integral(&k2, 600) - 1.0).abs() < 1e-5);
        let k3 = GaussianKernel::<3>::new(1.3);
        assert!((grid_integral(&k3, 120) - 1.0).abs() < 2e-4);
    }

    #[test]
    fn radial_integral_is_exact_to_round_off() {
        // 2D closed form: ∫ W dA = 1 ⇔ σ π h² (1 - e^-9) = 1.
        let h = 0.3;
        let kernel = GaussianKernel::<2>::new(h);
        let expected = 1.0 / (std::f64::consts::PI * h * h * (1.0 - (-9.0f64).exp()));
        assert!((kernel.value(0.0) / expected - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gradient_factor_from_the_squared_distance_is_the_same() {
        let kernel = GaussianKernel::<2>::new(0.4);
        for k in 0..200 {
            let r = 0.007 * k as f64;
            let (direct, squared) = (
                kernel.gradient_factor(r),
                kernel.gradient_factor_from_squared(r * r),
            );
            assert!((direct - squared).abs() <= 1e-14 * direct.abs(), "r = {r}");
        }
        assert_eq!(kernel.gradient_factor_from_squared(1.21 * 1.21), 0.0);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let kernel = GaussianKernel::<3>::new(0.5);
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
        assert_eq!(kernel.value(1.5), 0.0);
    }
}
