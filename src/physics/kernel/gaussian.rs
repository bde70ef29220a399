//! The renormalised Gaussian kernel of section II: support 3h,
//!
//!   W(r) = σ_D exp(-(r/h)²) for r < 3h and 0 beyond,
//!
//! with σ_D chosen so that W integrates to exactly 1 over its (truncated) support in D
//! dimensions.

/// Support radius in units of h.
pub const SUPPORT_IN_H: f64 = 3.0;

/// The profile exp(-q²) of q² = (r/h)².
#[inline(always)]
pub fn profile(q2: f64) -> f64 {
    (-q2).exp()
}

/// σ_D/h^D: 1 over the integral of exp(-(r/h)²) over the ball of radius 3h in `dimension`
/// dimensions.
pub fn normalisation(dimension: usize, h: f64) -> f64 {
    let volume =
        h.powi(dimension as i32) * super::unit_sphere_area(dimension) * radial_moment(dimension);
    1.0 / volume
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
