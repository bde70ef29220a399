//! The quintic spline of Morris, Fox and Zhu (1997, J. Comput. Phys. 136, 214), the
//! kernel of their viscosity, eq. (11), and of PySPH's Taylor-Green examples: support 3h,
//!
//!   W = σ_D/h^D [(3 - q)⁵₊ - 6 (2 - q)⁵₊ + 15 (1 - q)⁵₊],  (x)₊ = max(x, 0),
//!
//! σ_2 = 7/(478π), σ_3 = 1/(120π). g = (1/q) dw/dq and (1/q) dg/dq divide by q; below
//! q = 1, where the three terms cancel to O(q), they are their expanded polynomials
//! (g = -5 (24 - 24q² + 10q³), (1/q) dg/dq = 240 - 150q), so that no digits are lost
//! near the centre.
use super::Shape;

/// The quintic spline (`sph.kernel = "quintic_spline"`).
#[derive(Debug, Clone, Copy)]
pub struct QuinticSpline;

/// (3 - q)₊, (2 - q)₊, (1 - q)₊.
#[inline(always)]
fn pieces(q: f64) -> (f64, f64, f64) {
    ((3.0 - q).max(0.0), (2.0 - q).max(0.0), (1.0 - q).max(0.0))
}

/// dw/dq = -5 [(3 - q)⁴ - 6 (2 - q)⁴ + 15 (1 - q)⁴] and d²w/dq² = 20 [(3 - q)³ - ...].
#[inline(always)]
fn first_and_second_derivative(q: f64) -> (f64, f64) {
    let (a, b, c) = pieces(q);
    let (a3, b3, c3) = (a * a * a, b * b * b, c * c * c);
    (
        -5.0 * (a3 * a - 6.0 * b3 * b + 15.0 * c3 * c),
        20.0 * (a3 - 6.0 * b3 + 15.0 * c3),
    )
}

impl Shape for QuinticSpline {
    const SUPPORT_IN_H: f64 = 3.0;

    #[inline(always)]
    fn value(q2: f64) -> f64 {
        let (a, b, c) = pieces(q2.sqrt());
        let fifth = |x: f64| {
            let x2 = x * x;
            x2 * x2 * x
        };
        fifth(a) - 6.0 * fifth(b) + 15.0 * fifth(c)
    }

    #[inline(always)]
    fn gradient(q2: f64) -> f64 {
        let q = q2.sqrt();
        if q < 1.0 {
            -5.0 * (24.0 - 24.0 * q2 + 10.0 * q2 * q)
        } else {
            first_and_second_derivative(q).0 / q
        }
    }

    #[inline(always)]
    fn gradient_derivative(q2: f64) -> f64 {
        let q = q2.sqrt();
        if q < 1.0 {
            240.0 - 150.0 * q
        } else {
            // (1/q) d(w'/q)/dq = (q w'' - w')/q³.
            let (first, second) = first_and_second_derivative(q);
            (q * second - first) / (q2 * q)
        }
    }
}
