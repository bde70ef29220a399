//! Where the particles of a case start: the [`Lattice`] trait (the sites, their spacing
//! and volume, the box that holds them), and its implementations, each in a module of
//! its own: the concentric rings of section IV ([`ring`]) and the Cartesian box lattice,
//! square or hexagonal ([`cartesian`]). The initial flows are set on the sites
//! ([`crate::physics::flows`]).
//!
//! A new lattice (a 3D one) is one more implementation of [`Lattice`].
pub mod cartesian;
pub mod ring;

pub use cartesian::{BoxLattice, BoxPacking};
pub use ring::{RingLattice, Site};

use nalgebra::SVector;
/// One site of a lattice in D dimensions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatticeSite<const D: usize> {
    pub id: u64,
    pub position: SVector<f64, D>,
    /// A dummy particle of the boundary (not fluid).
    pub boundary: bool,
}

/// A particle lattice: the sites, numbered 0, 1, ... by id, fluid and boundary alike.
pub trait Lattice<const D: usize> {
    /// The spacing Δp (the smoothing length is h = k·Δp).
    fn spacing(&self) -> f64;
    /// The volume each particle stands for (its mass is ρ₀ times it).
    fn particle_volume(&self) -> f64;
    /// Every site, boundary included.
    fn particle_count(&self) -> usize;
    /// The boundary's dummy particles.
    fn boundary_count(&self) -> usize;
    /// The sites with id ≡ `residue` (mod `modulus`), ids in order: one rank's share of
    /// the initial lattice, or a sample of it.
    fn sites_of(
        &self,
        residue: usize,
        modulus: usize,
    ) -> Box<dyn Iterator<Item = LatticeSite<D>> + '_>;
    /// The corners of a box that holds every site.
    fn bounds(&self) -> (SVector<f64, D>, SVector<f64, D>);
    /// Whether a fluid particle at `x` is still inside the domain.
    fn holds(&self, x: &SVector<f64, D>) -> bool;
}
