//! The lattice of section IV, [`RingLattice`]: concentric rings of equally spaced
//! particles, the outermost rows the wall's dummy particles.
use super::{Lattice, LatticeSite};
use nalgebra::SVector;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The concentric ring lattice of section IV: one particle at the centre, then rings at
/// radii k·Δp (k = 1..nr, Δp = R/nr), ring k holding nint(2π k Δp / Δp) = nint(2πk)
/// equally spaced particles. The outermost `boundary_rows` rings are dummy particles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RingLattice {
    /// R, radius of the disc (`domain.radius`).
    #[serde(default = "RingLattice::default_radius")]
    pub radius: f64,
    /// nr, the number of rings: Δp = R/nr (`domain.rings`).
    #[serde(default = "RingLattice::default_rings")]
    pub rings: usize,
    /// The outermost rings, made of dummy particles (`domain.boundary_rows`).
    #[serde(default = "RingLattice::default_boundary_rows")]
    pub boundary_rows: usize,
}

impl Default for RingLattice {
    /// The paper's: R = 20, nr = 126, three rows of dummy particles.
    fn default() -> Self {
        RingLattice {
            radius: Self::default_radius(),
            rings: Self::default_rings(),
            boundary_rows: Self::default_boundary_rows(),
        }
    }
}

/// One lattice site.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Site {
    pub id: u64,
    pub position: SVector<f64, 2>,
    pub boundary: bool,
}

impl RingLattice {
    fn default_radius() -> f64 {
        20.0
    }
    fn default_rings() -> usize {
        126
    }
    fn default_boundary_rows() -> usize {
        3
    }

    /// Ring spacing Δp = R/nr.
    pub fn spacing(&self) -> f64 {
        self.radius / self.rings as f64
    }

    /// Particles on ring k (k ≥ 1).
    pub fn ring_count(k: usize) -> usize {
        (2.0 * PI * k as f64).round() as usize
    }

    /// Total number of particles, boundary included.
    pub fn particle_count(&self) -> usize {
        1 + (1..=self.rings).map(Self::ring_count).sum::<usize>()
    }

    /// Radius of the innermost ring of dummy particles: where the wall starts.
    pub fn wall_radius(&self) -> f64 {
        (self.rings + 1 - self.boundary_rows.min(self.rings)) as f64 * self.spacing()
    }

    /// Number of dummy boundary particles.
    pub fn boundary_count(&self) -> usize {
        (self.rings + 1 - self.boundary_rows.min(self.rings)..=self.rings)
            .map(Self::ring_count)
            .sum()
    }

    /// Every site, ids in order: centre 0, then ring by ring counter-clockwise from +x.
    pub fn sites(&self) -> impl Iterator<Item = Site> + '_ {
        self.sites_of(0, 1)
    }

    /// The sites with id ≡ `residue` (mod `modulus`), ids in order: one rank's share of
    /// the initial lattice, or a sample of it. Only those sites are visited.
    pub fn sites_of(&self, residue: usize, modulus: usize) -> impl Iterator<Item = Site> + '_ {
        let (residue, modulus) = (residue as u64, modulus.max(1) as u64);
        let dp = self.spacing();
        let first_boundary_ring = self.rings + 1 - self.boundary_rows.min(self.rings);
        let centre = Site {
            id: 0,
            position: SVector::<f64, 2>::zeros(),
            boundary: self.boundary_rows > self.rings,
        };
        // (ring k, id of its first site), the ids counted ring by ring.
        let firsts = (1..=self.rings).scan(1u64, |next, k| {
            let first = *next;
            *next += Self::ring_count(k) as u64;
            Some((k, first))
        });
        let rings = firsts.flat_map(move |(k, first_id)| {
            let count = Self::ring_count(k);
            // The first j on this ring with first_id + j ≡ residue.
            let start = (residue + modulus - first_id % modulus) % modulus;
            (start as usize..count)
                .step_by(modulus as usize)
                .map(move |j| {
                    let angle = 2.0 * PI * j as f64 / count as f64;
                    let r = k as f64 * dp;
                    Site {
                        id: first_id + j as u64,
                        position: SVector::<f64, 2>::new(r * angle.cos(), r * angle.sin()),
                        boundary: k >= first_boundary_ring,
                    }
                })
        });
        std::iter::once(centre)
            .filter(move |_| residue % modulus == 0)
            .chain(rings)
    }
}

/// The ring lattice lies in the plane of the first two axes.
impl<const D: usize> Lattice<D> for RingLattice {
    fn spacing(&self) -> f64 {
        RingLattice::spacing(self)
    }

    /// Δp²: each ring of radius kΔp holds about 2πk sites, so a site stands for the area
    /// 2πkΔp·Δp / 2πk.
    fn particle_volume(&self) -> f64 {
        RingLattice::spacing(self) * RingLattice::spacing(self)
    }

    fn particle_count(&self) -> usize {
        RingLattice::particle_count(self)
    }

    fn boundary_count(&self) -> usize {
        RingLattice::boundary_count(self)
    }

    fn sites_of(
        &self,
        residue: usize,
        modulus: usize,
    ) -> Box<dyn Iterator<Item = LatticeSite<D>> + '_> {
        Box::new(
            RingLattice::sites_of(self, residue, modulus).map(|site| LatticeSite {
                id: site.id,
                position: SVector::<f64, D>::from_fn(|axis, _| {
                    site.position.get(axis).copied().unwrap_or(0.0)
                }),
                boundary: site.boundary,
            }),
        )
    }

    /// The square around the disc.
    fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>) {
        let extent = SVector::<f64, D>::from_fn(|axis, _| if axis < 2 { self.radius } else { 0.0 });
        (-extent, extent)
    }

    /// Within the outermost ring.
    fn holds(&self, x: &SVector<f64, D>) -> bool {
        x.norm() <= self.radius
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_counts() {
        let lattice = RingLattice {
            radius: 20.0,
            rings: 590,
            boundary_rows: 3,
        };
        // 1 + Σₖ nint(2πk) is 1 + π nr(nr + 1) to within nr/2 (each ring rounds by at
        // most ½): 1 095 442.9 ± 295 for nr = 590 (the count is 1 095 444).
        let smooth = 1.0 + std::f64::consts::PI * 590.0 * 591.0;
        assert!(
            (lattice.particle_count() as f64 - smooth).abs() <= 295.0,
            "{}",
            lattice.particle_count()
        );
        let small = RingLattice {
            radius: 1.0,
            rings: 4,
            boundary_rows: 1,
        };
        // By hand: nint(2π) = 6, nint(4π) = 13, nint(6π) = 19, nint(8π) = 25.
        assert_eq!(small.particle_count(), 1 + 6 + 13 + 19 + 25);
        assert_eq!(small.boundary_count(), 25);
        let sites: Vec<Site> = small.sites().collect();
        assert_eq!(sites.len(), small.particle_count());
        assert_eq!(
            sites.iter().filter(|s| s.boundary).count(),
            small.boundary_count()
        );
        assert_eq!(small.boundary_count(), RingLattice::ring_count(4));
        assert!(sites.iter().enumerate().all(|(i, s)| s.id == i as u64));
        // Each residue class visits exactly its own ids.
        for modulus in [1, 2, 3, 7, 200] {
            let mut ids: Vec<u64> = (0..modulus)
                .flat_map(|residue| small.sites_of(residue, modulus).map(|s| s.id))
                .collect();
            assert!(ids.iter().all(|&id| id < sites.len() as u64));
            ids.sort();
            assert_eq!(ids, (0..sites.len() as u64).collect::<Vec<_>>());
            assert!(small
                .sites_of(1, modulus)
                .all(|s| s.id % modulus as u64 == 1 % modulus as u64));
        }
    }
}
