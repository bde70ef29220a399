//! Wendland's compactly supported kernels of continuity C2 and C4 for two and three
//! dimensions (H. Wendland 1995, Adv. Comput. Math. 4, 389; in the support 2h of Dehnen
//! and Aly 2012, MNRAS 425, 1068, table 1), with t = 1 - q/2:
//!
//!   C2: W = σ_D/h^D t⁴ (1 + 2q),
//!   C4: W = σ_D/h^D t⁶ (1 + 3q + 35q²/12),
//!
//! for q = r/h < 2 and 0 beyond. Their Fourier transforms are positive, so neither
//! pairs particles at any h/dx (Dehnen and Aly). Their derivatives are polynomials in t
//! and q: C2 g = (1/q) dw/dq = -5t³ and (1/q) dg/dq = 7.5 t²/q; C4 g = -(14/3) t⁵
//! (1 + 5q/2) and (1/q) dg/dq = 35 t⁴.
use super::Shape;

/// Wendland C2 (`sph.kernel = "wendland_c2"`).
#[derive(Debug, Clone, Copy)]
pub struct WendlandC2;

/// Wendland C4 (`sph.kernel = "wendland_c4"`).
#[derive(Debug, Clone, Copy)]
pub struct WendlandC4;

/// q = √q² and t = 1 - q/2, t clamped at 0 so that the support's edge needs no branch.
#[inline(always)]
fn q_and_t(q2: f64) -> (f64, f64) {
    let q = q2.sqrt();
    (q, (1.0 - 0.5 * q).max(0.0))
}

impl Shape for WendlandC2 {
    const SUPPORT_IN_H: f64 = 2.0;

    #[inline(always)]
    fn value(q2: f64) -> f64 {
        let (q, t) = q_and_t(q2);
        let t2 = t * t;
        t2 * t2 * (1.0 + 2.0 * q)
    }

    #[inline(always)]
    fn gradient(q2: f64) -> f64 {
        let (_, t) = q_and_t(q2);
        -5.0 * t * t * t
    }

    #[inline(always)]
    fn gradient_derivative(q2: f64) -> f64 {
        let (q, t) = q_and_t(q2);
        7.5 * t * t / q
    }
}

impl Shape for WendlandC4 {
    const SUPPORT_IN_H: f64 = 2.0;

    #[inline(always)]
    fn value(q2: f64) -> f64 {
        let (q, t) = q_and_t(q2);
        let t2 = t * t;
        t2 * t2 * t2 * (1.0 + 3.0 * q + 35.0 / 12.0 * q2)
    }

    #[inline(always)]
    fn gradient(q2: f64) -> f64 {
        let (q, t) = q_and_t(q2);
        let t2 = t * t;
        -14.0 / 3.0 * t2 * t2 * t * (1.0 + 2.5 * q)
    }

    #[inline(always)]
    fn gradient_derivative(q2: f64) -> f64 {
        let (_, t) = q_and_t(q2);
        let t2 = t * t;
        35.0 * t2 * t2
    }
}
