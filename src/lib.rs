//! isph: incompressible (ISPH) and weakly compressible (WCSPH) SPH for viscous vortical
//! flows, after González et al., "WCSPH and ISPH calculations of a counter-rotating
//! vortex dipole" (the paper; equation numbers in the docs are its).
pub mod balanced_start;
pub mod case;
pub mod cli;
pub mod comm;
pub mod decomp;
pub mod diagnostics;
pub mod equation_of_state;
pub mod far_field;
pub mod fault;
pub mod init;
pub mod io;
pub mod isph;
pub mod kernel;
pub mod lattice;
pub mod neighborhood;
pub mod neighbors;
pub mod operators;
pub mod particles;
pub mod petsc;
pub mod progress;
pub mod resume;
pub mod scheme;
pub mod shifting;
pub mod simulation;
pub mod stop;
pub mod timestep;
pub mod viscosity;
pub mod wcsph;
