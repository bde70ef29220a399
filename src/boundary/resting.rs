//! The paper's boundary: the outermost rings of the lattice as dummy particles at rest,
//! a no-slip, impermeable wall. They carry pressure unknowns and take part in every sum;
//! the homogeneous Neumann condition on the pressure needs no extra term (eqs. (5)-(8)).
use super::Boundary;

/// Dummy particles that keep v = 0 and never move.
#[derive(Debug, Clone, Copy, Default)]
pub struct RestingWall;

impl<const D: usize> Boundary<D> for RestingWall {
    fn name(&self) -> &'static str {
        "resting"
    }

    fn particles_rest(&self) -> bool {
        true
    }
}
