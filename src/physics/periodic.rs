//! Periodic axes of a box domain: the box [lower, upper) with, per axis, whether it is
//! periodic. A particle that leaves through a periodic face comes back through the
//! opposite one ([`PeriodicBox::wrap`]); one near a periodic face is seen by those near
//! the opposite face through its image, a copy moved by ± the box's length along that
//! axis ([`PeriodicBox::images`]). The halo exchange makes the images as ghosts
//! ([`crate::parallel::decomposition`]), so the SPH sums and the neighbour search know
//! nothing of the seam.
//!
//! Nothing here assumes D = 2: an image is a move of -1, 0 or +1 box lengths along each
//! axis, coded in base 3 ([`ImageCode`]).
use nalgebra::SVector;

/// Which move an image is: the base-3 digits of the code, axis 0 first, are the moves
/// -1, 0, +1 (digit 0, 1, 2) in box lengths along each axis.
pub type ImageCode = u8;

/// The box and its periodic axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicBox<const D: usize> {
    pub lower: SVector<f64, D>,
    pub upper: SVector<f64, D>,
    pub periodic: [bool; D],
}

impl<const D: usize> PeriodicBox<D> {
    /// The code of the particle itself (no move).
    pub const IDENTITY: ImageCode = {
        let mut code = 0u32;
        let mut axis = 0;
        while axis < D {
            code = code * 3 + 1;
            axis += 1;
        }
        code as ImageCode
    };

    /// No periodic axis: images never arise and nothing wraps.
    pub fn none() -> Self {
        PeriodicBox {
            lower: SVector::zeros(),
            upper: SVector::zeros(),
            periodic: [false; D],
        }
    }

    /// Whether any axis is periodic.
    pub fn any(&self) -> bool {
        self.periodic.iter().any(|&p| p)
    }

    /// The box's length along `axis`.
    pub fn length(&self, axis: usize) -> f64 {
        self.upper[axis] - self.lower[axis]
    }

    /// `x` moved back into [lower, upper) along each periodic axis.
    pub fn wrap(&self, x: &mut SVector<f64, D>) {
        for axis in 0..D {
            if self.periodic[axis] {
                let length = self.length(axis);
                let offset = (x[axis] - self.lower[axis]).rem_euclid(length);
                // rem_euclid may round up to the length itself for a tiny negative offset.
                x[axis] = self.lower[axis] + if offset < length { offset } else { 0.0 };
            }
        }
    }

    /// The move of the image `code`.
    pub fn shift(&self, code: ImageCode) -> SVector<f64, D> {
        let mut rest = code as usize;
        let mut shift = SVector::<f64, D>::zeros();
        for axis in 0..D {
            shift[axis] = ((rest % 3) as f64 - 1.0) * self.length(axis);
            rest /= 3;
        }
        shift
    }

    /// The images of a particle at `x` (in the box) that lie within `reach` of it, the
    /// particle itself excluded: along each periodic axis where x is within `reach` of
    /// a face, the move towards the opposite side, and in 2D and 3D the corners' and
    /// edges' combinations of those moves.
    pub fn images(&self, x: &SVector<f64, D>, reach: f64) -> impl Iterator<Item = ImageCode> {
        // Per axis the moves allowed: 0 always, +1 near the lower face, -1 near the upper.
        let mut allowed = [[false; 3]; D];
        for axis in 0..D {
            allowed[axis][1] = true;
            if self.periodic[axis] {
                allowed[axis][2] = x[axis] - self.lower[axis] < reach;
                allowed[axis][0] = self.upper[axis] - x[axis] < reach;
            }
        }
        let identity = Self::IDENTITY;
        (0..3u32.pow(D as u32) as ImageCode).filter(move |&code| {
            let mut rest = code as usize;
            (0..D).all(|axis| {
                let digit = rest % 3;
                rest /= 3;
                allowed[axis][digit]
            }) && code != identity
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square() -> PeriodicBox<2> {
        PeriodicBox {
            lower: SVector::<f64, 2>::new(0.0, 0.0),
            upper: SVector::<f64, 2>::new(1.0, 2.0),
            periodic: [true, true],
        }
    }

    #[test]
    fn wrapping_lands_in_the_box() {
        let domain = unit_square();
        for (x, expected) in [
            ([1.25, -0.5], [0.25, 1.5]),
            ([-1e-18, 2.0], [0.0, 0.0]),
            ([0.5, 4.75], [0.5, 0.75]),
        ] {
            let mut x = SVector::from(x);
            domain.wrap(&mut x);
            assert!((x - SVector::from(expected)).norm() < 1e-15, "{x}");
            assert!((0..2).all(|axis| x[axis] >= 0.0 && x[axis] < domain.upper[axis]));
        }
        // A bounded axis is left alone.
        let half = PeriodicBox {
            periodic: [true, false],
            ..domain
        };
        let mut x = SVector::<f64, 2>::new(1.5, 3.0);
        half.wrap(&mut x);
        assert_eq!(x, SVector::<f64, 2>::new(0.5, 3.0));
    }

    #[test]
    fn images_are_the_copies_within_reach() {
        let domain = unit_square();
        assert_eq!(PeriodicBox::<2>::IDENTITY, 4);
        assert_eq!(PeriodicBox::<3>::IDENTITY, 13);
        let moves = |x: [f64; 2]| -> Vec<SVector<f64, 2>> {
            domain
                .images(&SVector::from(x), 0.1)
                .map(|code| domain.shift(code))
                .collect()
        };
        assert!(moves([0.5, 1.0]).is_empty());
        assert_eq!(moves([0.05, 1.0]), vec![SVector::<f64, 2>::new(1.0, 0.0)]);
        assert_eq!(moves([0.5, 1.95]), vec![SVector::<f64, 2>::new(0.0, -2.0)]);
        // A corner: its two faces' images and the diagonal one.
        let mut corner = moves([0.95, 0.02]);
        corner.sort_by(|a, b| a.as_slice().partial_cmp(b.as_slice()).unwrap());
        assert_eq!(
            corner,
            vec![
                SVector::<f64, 2>::new(-1.0, 0.0),
                SVector::<f64, 2>::new(-1.0, 2.0),
                SVector::<f64, 2>::new(0.0, 2.0),
            ]
        );
        // Every image within reach of the box is found, and none farther: brute force
        // over a grid of points and all eight moves.
        let reach = 0.13;
        for i in 0..40 {
            for j in 0..80 {
                let x = SVector::<f64, 2>::new(0.025 * i as f64, 0.025 * j as f64);
                let found: Vec<ImageCode> = domain.images(&x, reach).collect();
                for code in 0..9 {
                    let image = x + domain.shift(code);
                    let near = (0..2).all(|axis| {
                        image[axis] > domain.lower[axis] - reach
                            && image[axis] < domain.upper[axis] + reach
                    });
                    if code != 4 {
                        assert_eq!(found.contains(&code), near, "x = {x}, code {code}");
                    }
                }
            }
        }
        // A bounded axis has no images.
        let bounded = PeriodicBox {
            periodic: [false, true],
            ..domain
        };
        assert_eq!(bounded.images(&SVector::from([0.01, 1.0]), 0.1).count(), 0);
    }
}
