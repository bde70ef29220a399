//! The renormalised Gaussian kernel of section II: support 3h,
//!
//!   W(r) = σ_D exp(-(r/h)²) for r < 3h and 0 beyond,
//!
//! with σ_D chosen so that W integrates to exactly 1 over its (truncated) support in D
//! dimensions. Its derivatives are multiples of itself: g = (1/q) dw/dq = -2w and
//! (1/q) dg/dq = -2g, so the pair sums need no second exponential.
use super::Shape;

/// The paper's Gaussian.
#[derive(Debug, Clone, Copy)]
pub struct Gaussian;

impl Shape for Gaussian {
    const SUPPORT_IN_H: f64 = 3.0;
    const VALUE_OVER_GRADIENT: Option<f64> = Some(-0.5);
    const GRADIENT_DERIVATIVE_OVER_GRADIENT: Option<f64> = Some(-2.0);

    fn value(q2: f64) -> f64 {
        profile(q2)
    }

    fn gradient(q2: f64) -> f64 {
        -2.0 * profile(q2)
    }

    fn gradient_derivative(q2: f64) -> f64 {
        4.0 * profile(q2)
    }

    #[inline(always)]
    fn gradient_in_support(q2: f64) -> f64 {
        -2.0 * profile_in_support(q2)
    }
}

/// The profile exp(-q²) of q² = (r/h)².
#[inline(always)]
pub fn profile(q2: f64) -> f64 {
    (-q2).exp()
}

/// exp(-q²) for q² in [0, 9] (a pair within the support), evaluated with plain
/// arithmetic only, no call and no branch, so that a loop over a row's neighbours can be
/// vectorised: within 2 ulp of `profile` (the unit test holds it to that).
///
/// Cody and Waite's reduction x = k ln2 + r, |r| ≤ ln2/2, with k rounded by adding and
/// subtracting 1.5·2⁵² and ln2 split in two so that k·ln2_hi is exact; e^r by its Taylor
/// series to r¹³ (the remainder r¹⁴/14! < 5e-18 relative); 2^k put into the exponent's
/// bits. Arguments beyond 9 give a finite value the caller discards (k stays ≥ -1022).
#[inline(always)]
pub fn profile_in_support(q2: f64) -> f64 {
    const SHIFTER: f64 = 6_755_399_441_055_744.0; // 1.5·2⁵²
    const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1/n! for n = 13 down to 2.
    const TAYLOR: [f64; 12] = [
        1.0 / 6_227_020_800.0,
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
    ];
    let x = -q2.min(700.0);
    let shifted = x * std::f64::consts::LOG2_E + SHIFTER;
    let k = shifted - SHIFTER;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut series = TAYLOR[0];
    for coefficient in &TAYLOR[1..] {
        series = series * r + coefficient;
    }
    let e_r = (series * r * r + r) + 1.0;
    // The low bits of `shifted` hold k (two's complement); k + 1023 is 2^k's exponent.
    let exponent = (shifted.to_bits() << 52).wrapping_add(1023 << 52);
    e_r * f64::from_bits(exponent)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two positive finite doubles.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn the_vectorisable_profile_is_the_exponential_to_two_ulp() {
        let mut worst = 0;
        for k in 0..=900_000 {
            let q2 = 9.0 * k as f64 / 900_000.0;
            worst = worst.max(ulps(profile_in_support(q2), profile(q2)));
        }
        // And at a pseudo-random spread of arguments between the grid points.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..200_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let q2 = 9.0 * (state >> 11) as f64 / (1u64 << 53) as f64;
            worst = worst.max(ulps(profile_in_support(q2), profile(q2)));
        }
        assert!(worst <= 2, "{worst} ulp");
        assert_eq!(profile_in_support(0.0), 1.0);
        assert!(profile_in_support(1e6).is_finite());
    }
}
