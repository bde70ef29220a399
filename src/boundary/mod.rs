//! What the boundary particles do in a step (`domain.wall`): the [`Boundary`] trait, and
//! its implementations, each in a module of its own: the paper's resting dummy rings
//! ([`resting`]), the far-field wall that moves with the unbounded plane's flow
//! ([`far_field`]) and a box's periodic faces ([`periodic`]).
//!
//! The time loop calls a boundary before and after each step and names none; a scheme
//! step that needs the boundary particles at rest (ISPH's implicit viscous step, WCSPH's
//! balanced start) asks [`Boundary::particles_rest`]. The periodic boundary declares its
//! box ([`Boundary::periodic_box`]), whose images the halo exchange makes across the
//! seams and into which migration wraps the positions.
//!
//! Imports [`crate::physics`] and [`crate::parallel`].
pub mod far_field;
pub mod periodic;
pub mod resting;

use crate::physics::lattice::RingLattice;
use crate::physics::particles::Particles;
use crate::physics::periodic::PeriodicBox;
use mpi::topology::SimpleCommunicator;
use serde::{Deserialize, Serialize};

/// What a boundary does to a step. Its particles are the dummy particles of the lattice
/// (`particles.boundary`): they take part in every SPH sum, and the schemes neither move
/// them nor change their velocity; the boundary does.
pub trait Boundary<const D: usize> {
    /// Its name in the case file (`domain.wall`).
    fn name(&self) -> &'static str;

    /// Whether its particles keep v = 0 at every step: a step that eliminates them as
    /// v = 0 (the implicit viscous step) or balances the flow against a wall at rest
    /// (WCSPH's balanced start) works only then.
    fn particles_rest(&self) -> bool;

    /// Whether [`Boundary::before_step`] reads the particles' `vorticity` of the state
    /// the step starts from, which the time loop then measures after every step.
    fn needs_vorticity(&self) -> bool {
        false
    }

    /// Before a step, on the state it starts from (owned particles and ghosts, with the
    /// vorticity measured if [`Boundary::needs_vorticity`]): set the boundary particles'
    /// state for the step (collective).
    fn before_step(&self, _comm: &SimpleCommunicator, _particles: &mut Particles<D>) {}

    /// After the scheme's step of `dt`: move the owned boundary particles, if they move.
    fn after_step(&self, _particles: &mut Particles<D>, _dt: f64) {}

    /// The box whose periodic faces the particles cross (none by default).
    fn periodic_box(&self) -> PeriodicBox<D> {
        PeriodicBox::none()
    }
}

/// `domain.wall`: which boundary the dummy particles of the outermost rings make.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Wall {
    /// At rest: a no-slip, impermeable wall (the paper's).
    #[default]
    Resting,
    /// Carrying, and moving with, the velocity the current vorticity induces in the
    /// unbounded plane ([`far_field`]).
    FarField,
}

impl Wall {
    /// The boundary of this kind around `lattice`, for a kernel of `support` radius.
    pub fn boundary<const D: usize>(
        self,
        lattice: &RingLattice,
        support: f64,
    ) -> Box<dyn Boundary<D>> {
        match self {
            Wall::Resting => Box::new(resting::RestingWall),
            Wall::FarField => Box::new(far_field::FarFieldWall::around(lattice, support)),
        }
    }

    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            Wall::Resting => "resting",
            Wall::FarField => "far_field",
        }
    }
}
