//! The box's boundary: its periodic faces, across which the particles see each other's
//! images and through which they leave and come back ([`crate::physics::periodic`]; the
//! halo exchange makes the images and migration wraps the positions), and along any
//! bounded axis layers of dummy particles at rest, a no-slip wall as the disc's.
use super::Boundary;
use crate::physics::periodic::PeriodicBox;

/// Periodic faces, and resting dummy particles on the others.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicBoundary<const D: usize> {
    periodic: PeriodicBox<D>,
}

impl<const D: usize> PeriodicBoundary<D> {
    pub fn new(periodic: PeriodicBox<D>) -> Self {
        PeriodicBoundary { periodic }
    }
}

impl<const D: usize> Boundary<D> for PeriodicBoundary<D> {
    fn name(&self) -> &'static str {
        "periodic"
    }

    fn particles_rest(&self) -> bool {
        true
    }

    fn periodic_box(&self) -> PeriodicBox<D> {
        self.periodic
    }
}
