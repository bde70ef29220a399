//! One rank's SPH physics, with no MPI and no files: the kernel, the particle lattice
//! and fields, neighbour lists, the SPH operators (eq. (9) among them), the viscosity
//! models of eqs. (10), (11) and (13), particle shifting, the Tait equation of state and
//! the initial flows with their exact solutions. Each piece defines its own parameter
//! types, from which the case schema is built ([`crate::case`]).
//!
//! Imports nothing else of the crate.
pub mod equation_of_state;
pub mod flows;
pub mod kernel;
pub mod lattice;
pub mod neighbors;
pub mod operators;
pub mod particles;
pub mod shifting;
pub mod viscosity;
