//! The SPH kernel W(r, h): its shape ([`KernelKind`], `sph.kernel`) and smoothing length
//! h = k·Δp. Each shape is a piece of its own in this folder, a [`Shape`]: its profile
//! w(q) of q = r/h, the profile's derivatives and its support; the normalisation σ_D that
//! makes W = σ_D/h^D w(r/h) integrate to 1 follows from them in every dimension.
//! [`Kernel`] is what the sums use, whatever the shape: W(r), G(r) = (1/r) dW/dr (so that
//! ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ) and dG/dr.
//!
//! A new shape is a file here, a variant of [`KernelKind`] and its line in `with_shape!`.
mod gaussian;
mod quintic_spline;
mod wendland;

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
    /// Wendland's C2 kernel, support 2h ([`wendland`]).
    WendlandC2,
    /// Wendland's C4 kernel, support 2h ([`wendland`]).
    WendlandC4,
    /// The quintic spline of Morris, Fox and Zhu, support 3h ([`quintic_spline`]).
    QuinticSpline,
}

/// `$body` with `$shape` the [`Shape`] of `$kind`: the one list of the shapes' types.
macro_rules! with_shape {
    ($kind:expr, $shape:ident => $body:expr) => {
        match $kind {
            KernelKind::Gaussian => {
                type $shape = gaussian::Gaussian;
                $body
            }
            KernelKind::WendlandC2 => {
                type $shape = wendland::WendlandC2;
                $body
            }
            KernelKind::WendlandC4 => {
                type $shape = wendland::WendlandC4;
                $body
            }
            KernelKind::QuinticSpline => {
                type $shape = quintic_spline::QuinticSpline;
                $body
            }
        }
    };
}

/// A kernel's shape as functions of q² = (r/h)² (what neighbour searches have, without a
/// square root), for q inside the support:
/// w(q), g = (1/q) dw/dq and (1/q) dg/dq, so that W = σ/h^D w, G = σ/h^(D+2) g and
/// (1/r) dG/dr = σ/h^(D+4) (1/q) dg/dq.
pub trait Shape {
    /// The support radius in units of h.
    const SUPPORT_IN_H: f64;
    /// c with w = c g, for a shape whose profile is a multiple of its g (W of a pair from
    /// its G, with no second evaluation).
    const VALUE_OVER_GRADIENT: Option<f64> = None;
    /// c with (1/q) dg/dq = c g, likewise.
    const GRADIENT_DERIVATIVE_OVER_GRADIENT: Option<f64> = None;

    /// w(q).
    fn value(q2: f64) -> f64;
    /// g(q) = (1/q) dw/dq.
    fn gradient(q2: f64) -> f64;
    /// (1/q) dg/dq.
    fn gradient_derivative(q2: f64) -> f64;
    /// g(q) for q inside the support by plain arithmetic, which a loop over a row's
    /// neighbours vectorises; any finite value beyond it.
    #[inline(always)]
    fn gradient_in_support(q2: f64) -> f64 {
        Self::gradient(q2)
    }
}

impl KernelKind {
    /// Every shape, in the order of the enum.
    pub const ALL: [KernelKind; 4] = [
        KernelKind::Gaussian,
        KernelKind::WendlandC2,
        KernelKind::WendlandC4,
        KernelKind::QuinticSpline,
    ];

    /// The support radius in units of h: pairs farther apart than this do not interact.
    pub fn support_in_h(self) -> f64 {
        with_shape!(self, S => S::SUPPORT_IN_H)
    }

    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            KernelKind::Gaussian => "gaussian",
            KernelKind::WendlandC2 => "wendland_c2",
            KernelKind::WendlandC4 => "wendland_c4",
            KernelKind::QuinticSpline => "quintic_spline",
        }
    }

    /// σ_D: 1 over ∫ w(|x|) dx over the support in `dimension` dimensions.
    pub fn normalisation(self, dimension: usize) -> f64 {
        1.0 / (unit_sphere_area(dimension) * self.radial_moment(dimension))
    }

    /// σ_D/h^D, W's factor at smoothing length h.
    fn scaled_normalisation(self, dimension: usize, h: f64) -> f64 {
        1.0 / (h.powi(dimension as i32)
            * unit_sphere_area(dimension)
            * self.radial_moment(dimension))
    }

    /// ∫₀ˢ q^(D-1) w(q) dq over the support s by composite Simpson's rule (4000
    /// intervals; the profiles are at least C4 inside the support, the splines' knots
    /// included, so the error is far below 1e-14).
    fn radial_moment(self, dimension: usize) -> f64 {
        with_shape!(self, S => {
            let intervals = 4000;
            let step = S::SUPPORT_IN_H / intervals as f64;
            let f = |q: f64| q.powi(dimension as i32 - 1) * S::value(q * q);
            let mut sum = f(0.0) + f(S::SUPPORT_IN_H);
            for k in 1..intervals {
                let weight = if k % 2 == 1 { 4.0 } else { 2.0 };
                sum += weight * f(k as f64 * step);
            }
            sum * step / 3.0
        })
    }
}

/// A kernel of one shape and smoothing length, in D dimensions.
#[derive(Debug, Clone, Copy)]
pub struct Kernel<const D: usize> {
    kind: KernelKind,
    h: f64,
    inverse_h2: f64,
    /// σ_D/h^D, the factor of the shape's profile: W = σ_D/h^D w(q).
    normalisation: f64,
    support: f64,
    /// (support/h)².
    support_in_h2: f64,
}

impl<const D: usize> Kernel<D> {
    /// The kernel of `kind` with smoothing length `h`.
    pub fn new(kind: KernelKind, h: f64) -> Self {
        assert!(h > 0.0, "smoothing length must be positive");
        let support_in_h = kind.support_in_h();
        Kernel {
            kind,
            h,
            inverse_h2: 1.0 / (h * h),
            normalisation: kind.scaled_normalisation(D, h),
            support: support_in_h * h,
            support_in_h2: support_in_h * support_in_h,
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

    /// G's factor over its profile g: σ_D/h^(D+2).
    #[inline(always)]
    fn gradient_scale(&self) -> f64 {
        self.inverse_h2 * self.normalisation
    }

    /// W(r).
    pub fn value(&self, r: f64) -> f64 {
        let q2 = r * r * self.inverse_h2;
        if r >= self.support {
            return 0.0;
        }
        with_shape!(self.kind, S => self.normalisation * S::value(q2))
    }

    /// W of a pair from what the neighbour lists hold of it, its squared distance `r2`
    /// and its G (for the Gaussian W = -h² G/2, without an exponential).
    #[inline(always)]
    pub fn value_of_pair(&self, r2: f64, gradient_factor: f64) -> f64 {
        with_shape!(self.kind, S => match S::VALUE_OVER_GRADIENT {
            Some(ratio) => ratio * self.h * self.h * gradient_factor,
            None => self.value(r2.sqrt()),
        })
    }

    /// G(r) = (1/r) dW/dr, so that ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ.
    pub fn gradient_factor(&self, r: f64) -> f64 {
        self.gradient_factor_from_squared(r * r)
    }

    /// G from the squared distance r² (no square root; what neighbour searches have).
    pub fn gradient_factor_from_squared(&self, r2: f64) -> f64 {
        let q2 = r2 * self.inverse_h2;
        if q2 >= self.support_in_h2 {
            return 0.0;
        }
        with_shape!(self.kind, S => self.gradient_scale() * S::gradient(q2))
    }

    /// G of each squared distance of `squared` into `factors` (0 beyond the support):
    /// [`Kernel::gradient_factor_from_squared`] to 2 ulp, by a loop with no call and no
    /// branch, which the compiler vectorises (a call to `exp` per pair would keep the
    /// pair passes scalar).
    #[inline(always)]
    pub fn gradient_factors_from_squared(&self, squared: &[f64], factors: &mut [f64]) {
        let (scale, support2) = (self.gradient_scale(), self.support_in_h2);
        with_shape!(self.kind, S => {
            for (factor, &r2) in factors.iter_mut().zip(squared) {
                let q2 = r2 * self.inverse_h2;
                let value = scale * S::gradient_in_support(q2);
                *factor = if q2 < support2 { value } else { 0.0 };
            }
        })
    }

    /// dG/dr, needed by Takeda's viscosity, eq. (13).
    pub fn gradient_factor_derivative(&self, r: f64) -> f64 {
        self.gradient_factor_derivative_from(r, self.gradient_factor(r))
    }

    /// dG/dr from an already known G(r) (for the Gaussian without an exponential).
    pub fn gradient_factor_derivative_from(&self, r: f64, gradient_factor: f64) -> f64 {
        r * self.gradient_factor_derivative_over_r(r * r, gradient_factor)
    }

    /// (1/r) dG/dr at the squared distance `r2` from an already known G(r), for terms that
    /// need r dG/dr = r² (1/r) dG/dr or (1/r) dG/dr itself (for the Gaussian without an
    /// exponential or a square root).
    #[inline(always)]
    pub fn gradient_factor_derivative_over_r(&self, r2: f64, gradient_factor: f64) -> f64 {
        with_shape!(self.kind, S => match S::GRADIENT_DERIVATIVE_OVER_GRADIENT {
            Some(ratio) => ratio * self.inverse_h2 * gradient_factor,
            None => {
                let q2 = r2 * self.inverse_h2;
                if q2 >= self.support_in_h2 {
                    0.0
                } else {
                    self.gradient_scale() * self.inverse_h2 * S::gradient_derivative(q2)
                }
            }
        })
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
    use std::f64::consts::PI;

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
    fn every_shape_integrates_to_one_in_2d_and_3d() {
        // The midpoint rule of a smooth function is exact far below round-off; what is
        // left is the cells the support's edge cuts, where the compact kernels vanish
        // with their derivatives and the Gaussian is e^-9: measured below 2e-7 in 2D
        // (600² cells) and 6e-7 in 3D (120³ cells).
        for kind in KernelKind::ALL {
            let k2 = Kernel::<2>::new(kind, 0.7);
            let error2 = grid_integral(&k2, 600) - 1.0;
            assert!(error2.abs() < 1e-5, "{}: 2D {error2:e}", kind.name());
            let k3 = Kernel::<3>::new(kind, 1.3);
            let error3 = grid_integral(&k3, 120) - 1.0;
            assert!(error3.abs() < 2e-4, "{}: 3D {error3:e}", kind.name());
        }
    }

    #[test]
    fn normalisations_are_the_closed_forms() {
        let gaussian_2d = 1.0 / (PI * (1.0 - (-9.0f64).exp()));
        let closed = [
            (KernelKind::Gaussian, 2, gaussian_2d),
            (KernelKind::WendlandC2, 2, 7.0 / (4.0 * PI)),
            (KernelKind::WendlandC2, 3, 21.0 / (16.0 * PI)),
            (KernelKind::WendlandC4, 2, 9.0 / (4.0 * PI)),
            (KernelKind::WendlandC4, 3, 495.0 / (256.0 * PI)),
            (KernelKind::QuinticSpline, 1, 1.0 / 120.0),
            (KernelKind::QuinticSpline, 2, 7.0 / (478.0 * PI)),
            (KernelKind::QuinticSpline, 3, 1.0 / (120.0 * PI)),
        ];
        for (kind, dimension, expected) in closed {
            let sigma = kind.normalisation(dimension);
            assert!(
                (sigma / expected - 1.0).abs() < 1e-12,
                "{} in {dimension}D: {sigma} against {expected}",
                kind.name()
            );
        }
    }

    #[test]
    fn gradient_factor_from_the_squared_distance_is_the_same() {
        for kind in KernelKind::ALL {
            let kernel = Kernel::<2>::new(kind, 0.4);
            let squared: Vec<f64> = (1..200).map(|k| (0.007 * k as f64).powi(2)).collect();
            let mut batch = vec![1.0; squared.len()];
            kernel.gradient_factors_from_squared(&squared, &mut batch);
            for (&r2, &g) in squared.iter().zip(&batch) {
                let one = kernel.gradient_factor_from_squared(r2);
                assert_eq!(kernel.gradient_factor(r2.sqrt()), one, "r² = {r2}");
                assert!((g - one).abs() <= 4.5e-16 * one.abs(), "r² = {r2}");
                // And W of a pair from its G.
                let value = kernel.value_of_pair(r2, one);
                assert!((value - kernel.value(r2.sqrt())).abs() <= 1e-14 * kernel.value(0.0));
            }
            let beyond = (kernel.support_radius() * 1.0001).powi(2);
            assert_eq!(kernel.gradient_factor_from_squared(beyond), 0.0);
            assert_eq!(kernel.value(kernel.support_radius()), 0.0);
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for kind in KernelKind::ALL {
            let kernel = Kernel::<3>::new(kind, 0.5);
            let scale = kernel.value(0.0) / (0.5 * 0.5);
            let x = SVector::<f64, 3>::new(0.31, -0.42, 0.2);
            let grad = kernel.gradient(&x);
            let eps = 1e-6;
            for axis in 0..3 {
                let (mut plus, mut minus) = (x, x);
                plus[axis] += eps;
                minus[axis] -= eps;
                let fd = (kernel.value(plus.norm()) - kernel.value(minus.norm())) / (2.0 * eps);
                assert!(
                    (fd - grad[axis]).abs() < 1e-7 * scale,
                    "{} axis {axis}",
                    kind.name()
                );
            }
            // dG/dr on both sides of the quintic's knots at h and 2h.
            for r in [0.13, 0.37, 0.6, 0.83, 1.1] {
                let fd = (kernel.gradient_factor(r + eps) - kernel.gradient_factor(r - eps))
                    / (2.0 * eps);
                let dg = kernel.gradient_factor_derivative(r);
                assert!(
                    (fd - dg).abs() < 1e-6 * scale / 0.5,
                    "{} r = {r}: {fd} against {dg}",
                    kind.name()
                );
                let from_g = kernel.gradient_factor_derivative_from(r, kernel.gradient_factor(r));
                assert!((from_g - dg).abs() <= 1e-13 * dg.abs().max(scale));
            }
        }
    }

    /// Σᵦ Vᵦ W(xₐ - xᵦ) and Σᵦ Vᵦ (xᵦ - xₐ) ⊗ ∇ₐWₐᵦ (1 and the identity in the continuum) over a square (cubic) lattice of
    /// spacing 1 around a site at `offset` from a lattice point.
    fn lattice_moments<const D: usize>(
        kernel: &Kernel<D>,
        offset: SVector<f64, D>,
    ) -> (f64, nalgebra::SMatrix<f64, D, D>) {
        let reach = kernel.support_radius().ceil() as i64 + 1;
        let width = (2 * reach + 1) as usize;
        let (mut zeroth, mut first) = (0.0, nalgebra::SMatrix::<f64, D, D>::zeros());
        for flat in 0..width.pow(D as u32) {
            let (mut rest, mut site) = (flat, SVector::<f64, D>::zeros());
            for axis in 0..D {
                site[axis] = (rest % width) as f64 - reach as f64;
                rest /= width;
            }
            let r_ab = offset - site;
            zeroth += kernel.value(r_ab.norm());
            first += (-r_ab) * kernel.gradient(&r_ab).transpose();
        }
        (zeroth, first)
    }

    #[test]
    fn lattice_moments_are_those_of_the_continuum() {
        // On a lattice the sums are the integrals up to the kernel's transform at the
        // reciprocal lattice vectors (Poisson summation). At h/dx = 1.33 that is small for
        // the Gaussian and the quintic spline, whose supports reach 4Δp, and of order 1%
        // for the Wendland kernels, whose support 2h reaches 2.66Δp; at h/dx = 2 theirs
        // shrink too. The bounds are the largest error measured over the sites (on a
        // lattice point, between, and a generic offset) in 2D and 3D, rounded up by half.
        let cases = [
            (KernelKind::Gaussian, 1.33, 1.6e-4, 4.8e-3),
            (KernelKind::QuinticSpline, 1.33, 1.8e-4, 1.5e-3),
            (KernelKind::WendlandC2, 1.33, 1.4e-2, 3.4e-2),
            (KernelKind::WendlandC4, 1.33, 1.2e-2, 2.4e-2),
            (KernelKind::WendlandC2, 2.0, 1.9e-3, 1.2e-3),
            (KernelKind::WendlandC4, 2.0, 6.3e-4, 2.0e-3),
        ];
        for (kind, h_over_dx, zeroth_bound, first_bound) in cases {
            let mut worst = (0.0f64, 0.0f64);
            for offset in [[0.0, 0.0], [0.5, 0.5], [0.3, -0.2]] {
                let kernel = Kernel::<2>::new(kind, h_over_dx);
                let (zeroth, first) = lattice_moments(&kernel, SVector::from(offset));
                let unit = nalgebra::SMatrix::<f64, 2, 2>::identity();
                worst.0 = worst.0.max((zeroth - 1.0).abs());
                worst.1 = worst.1.max((first - unit).abs().max());
            }
            for offset in [[0.0, 0.0, 0.0], [0.5, 0.2, 0.0]] {
                let kernel = Kernel::<3>::new(kind, h_over_dx);
                let (zeroth, first) = lattice_moments(&kernel, SVector::from(offset));
                let unit = nalgebra::SMatrix::<f64, 3, 3>::identity();
                worst.0 = worst.0.max((zeroth - 1.0).abs());
                worst.1 = worst.1.max((first - unit).abs().max());
            }
            let name = kind.name();
            assert!(
                worst.0 < zeroth_bound,
                "{name} at h/dx = {h_over_dx}: Σ VW - 1 = {:e}",
                worst.0
            );
            assert!(
                worst.1 < first_bound,
                "{name} at h/dx = {h_over_dx}: Σ V r ⊗ ∇W - I = {:e}",
                worst.1
            );
        }
    }
}
