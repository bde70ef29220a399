//! The Cartesian box lattice, [`BoxLattice`]: the box [lower, upper] filled at spacing
//! Δp, n = L/Δp sites along each axis at the cell centres lower + (i + ½) Δp, so that a
//! periodic axis continues the lattice across its seam unchanged. Along a bounded axis
//! `boundary_rows` more layers on each side, outside the box, are the wall's dummy
//! particles.
//!
//! [`BoxPacking::Hexagonal`] (2D) shifts every other row along x by half a spacing, the
//! more isotropic start (each site has six neighbours at one distance); its rows are
//! √3/2 Δp apart, their number rounded to an even one so that the pattern is periodic
//! along y, and the spacings along x and y are then stretched to fill the box exactly
//! (by less than half a row over the length).
use super::{Lattice, LatticeSite};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// How the sites of a box are packed (`domain.lattice`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxPacking {
    /// Square (cubic) cells.
    #[default]
    Square,
    /// Hexagonal rows (2D only).
    Hexagonal,
}

impl BoxPacking {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            BoxPacking::Square => "square",
            BoxPacking::Hexagonal => "hexagonal",
        }
    }
}

/// A box filled with a Cartesian lattice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxLattice<const D: usize> {
    lower: SVector<f64, D>,
    upper: SVector<f64, D>,
    /// Sites along each axis inside the box.
    counts: [usize; D],
    /// The spacing along each axis (Δp, or the hexagonal lattice's stretched ones).
    steps: SVector<f64, D>,
    /// Layers of dummy particles beyond each face of an axis (0 along a periodic one).
    wall_layers: [usize; D],
    packing: BoxPacking,
    spacing: f64,
}

/// `length` is a whole number of `step`s to within 1e-9 of a step: that number.
pub fn whole_steps(length: f64, step: f64) -> Option<usize> {
    let steps = length / step;
    let whole = steps.round();
    ((steps - whole).abs() <= 1e-9 && whole >= 1.0).then_some(whole as usize)
}

impl<const D: usize> BoxLattice<D> {
    /// The lattice of `packing` at `spacing` in [lower, upper], with `wall_layers`
    /// layers of dummy particles beyond the faces of each axis. Every length must be a
    /// whole number of spacings ([`whole_steps`]; the case checks it with a message).
    pub fn new(
        (lower, upper): (SVector<f64, D>, SVector<f64, D>),
        spacing: f64,
        packing: BoxPacking,
        wall_layers: [usize; D],
    ) -> Self {
        assert!(
            packing == BoxPacking::Square || D == 2,
            "the hexagonal lattice is two-dimensional"
        );
        let mut counts = [0usize; D];
        let mut steps = SVector::<f64, D>::repeat(spacing);
        for axis in 0..D {
            let length = upper[axis] - lower[axis];
            counts[axis] = match (packing, axis) {
                (BoxPacking::Hexagonal, 1) => {
                    let rows = length / (0.75f64.sqrt() * spacing);
                    (2.0 * (rows / 2.0).round()).max(2.0) as usize
                }
                _ => ((length / spacing).round() as usize).max(1),
            };
            steps[axis] = length / counts[axis] as f64;
        }
        BoxLattice {
            lower,
            upper,
            counts,
            steps,
            wall_layers,
            packing,
            spacing,
        }
    }

    /// Sites along `axis`, dummy layers included.
    fn extended(&self, axis: usize) -> usize {
        self.counts[axis] + 2 * self.wall_layers[axis]
    }

    /// The site with index `index` (row-major over the extended grid, axis 0 fastest).
    fn site(&self, id: u64) -> LatticeSite<D> {
        let mut rest = id as usize;
        let mut position = SVector::<f64, D>::zeros();
        let mut boundary = false;
        let mut indices = [0isize; D];
        for (axis, index) in indices.iter_mut().enumerate() {
            let n = self.extended(axis);
            *index = (rest % n) as isize - self.wall_layers[axis] as isize;
            rest /= n;
            boundary |= *index < 0 || *index >= self.counts[axis] as isize;
        }
        for axis in 0..D {
            let mut offset = indices[axis] as f64 + 0.5;
            if self.packing == BoxPacking::Hexagonal && axis == 0 {
                offset += 0.5 * indices[1].rem_euclid(2) as f64 - 0.25;
            }
            position[axis] = self.lower[axis] + offset * self.steps[axis];
        }
        LatticeSite {
            id,
            position,
            boundary,
        }
    }
}

impl<const D: usize> Lattice<D> for BoxLattice<D> {
    fn spacing(&self) -> f64 {
        self.spacing
    }

    /// The box's volume over its sites.
    fn particle_volume(&self) -> f64 {
        self.steps.iter().product()
    }

    fn particle_count(&self) -> usize {
        (0..D).map(|axis| self.extended(axis)).product()
    }

    fn boundary_count(&self) -> usize {
        self.particle_count() - self.counts.iter().product::<usize>()
    }

    fn sites_of(
        &self,
        residue: usize,
        modulus: usize,
    ) -> Box<dyn Iterator<Item = LatticeSite<D>> + '_> {
        let count = self.particle_count() as u64;
        Box::new(
            (residue as u64..count)
                .step_by(modulus.max(1))
                .map(|id| self.site(id)),
        )
    }

    /// The box and its dummy layers (a periodic axis has none: the box itself).
    fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        let walls =
            SVector::<f64, D>::from_fn(|axis, _| self.wall_layers[axis] as f64 * self.steps[axis]);
        (self.lower - walls, self.upper + walls)
    }

    /// Inside the box (a periodic axis wraps, so only bounded faces matter here).
    fn holds(&self, x: &SVector<f64, D>) -> bool {
        (0..D).all(|axis| {
            self.wall_layers[axis] == 0
                || (x[axis] >= self.lower[axis] && x[axis] <= self.upper[axis])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_square(packing: BoxPacking, walls: [usize; 2]) -> BoxLattice<2> {
        BoxLattice::new(
            (SVector::zeros(), SVector::repeat(1.0)),
            0.1,
            packing,
            walls,
        )
    }

    #[test]
    fn a_square_box_has_its_sites_at_the_cell_centres() {
        let lattice = unit_square(BoxPacking::Square, [0, 0]);
        assert_eq!(lattice.particle_count(), 100);
        assert_eq!(lattice.boundary_count(), 0);
        assert!((Lattice::<2>::particle_volume(&lattice) - 0.01).abs() < 1e-15);
        let sites: Vec<_> = lattice.sites_of(0, 1).collect();
        assert!((sites[0].position - SVector::<f64, 2>::new(0.05, 0.05)).norm() < 1e-15);
        assert!((sites[99].position - SVector::<f64, 2>::new(0.95, 0.95)).norm() < 1e-15);
        assert!(sites.iter().enumerate().all(|(i, s)| s.id == i as u64));
        // Each residue class holds exactly its ids.
        let mut ids: Vec<u64> = (0..7)
            .flat_map(|residue| lattice.sites_of(residue, 7).map(|s| s.id))
            .collect();
        ids.sort();
        assert_eq!(ids, (0..100).collect::<Vec<_>>());
        // Walls on the y faces: three layers each, outside the box.
        let walled = unit_square(BoxPacking::Square, [0, 3]);
        assert_eq!(walled.particle_count(), 10 * 16);
        assert_eq!(walled.boundary_count(), 60);
        for site in walled.sites_of(0, 1) {
            let inside = site.position[1] > 0.0 && site.position[1] < 1.0;
            assert_eq!(site.boundary, !inside, "{}", site.position);
        }
        // A cubic box in 3D.
        let cube = BoxLattice::<3>::new(
            (SVector::zeros(), SVector::repeat(2.0)),
            0.25,
            BoxPacking::Square,
            [0; 3],
        );
        assert_eq!(cube.particle_count(), 512);
    }

    #[test]
    fn a_hexagonal_box_repeats_across_its_seams() {
        let lattice = unit_square(BoxPacking::Hexagonal, [0, 0]);
        // 1/(0.1 √3/2) = 11.5 rows, rounded to 12 (even).
        assert_eq!(lattice.particle_count(), 10 * 12);
        let sites: Vec<_> = lattice.sites_of(0, 1).collect();
        // Nearest neighbours of a site in the middle, with the periodic images: six at
        // about one spacing (stretched by 1/12 ÷ √3/2·0.1 = 0.962 along y).
        let periodic = crate::physics::periodic::PeriodicBox {
            lower: SVector::zeros(),
            upper: SVector::repeat(1.0),
            periodic: [true, true],
        };
        for centre in [&sites[0], &sites[55], &sites[119]] {
            let mut distances: Vec<f64> = sites
                .iter()
                .filter(|s| s.id != centre.id)
                .map(|s| {
                    let mut nearest = f64::INFINITY;
                    for code in 0..9 {
                        let image = s.position + periodic.shift(code);
                        nearest = nearest.min((image - centre.position).norm());
                    }
                    nearest
                })
                .collect();
            distances.sort_by(f64::total_cmp);
            assert!(distances[5] < 0.1 * 1.001, "{:?}", &distances[..7]);
            assert!(distances[6] > 0.1 * 1.5, "{:?}", &distances[..7]);
        }
    }

    #[test]
    fn whole_numbers_of_spacings() {
        assert_eq!(whole_steps(1.0, 0.01), Some(100));
        assert_eq!(
            whole_steps(
                2.0 * std::f64::consts::PI,
                2.0 * std::f64::consts::PI / 64.0
            ),
            Some(64)
        );
        assert_eq!(whole_steps(1.0, 0.03), None);
        assert_eq!(whole_steps(1.0 + 1e-12, 0.01), Some(100));
    }
}
