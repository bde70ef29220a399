//! isph: incompressible (ISPH) and weakly compressible (WCSPH) SPH for viscous vortical
//! flows, after González et al., "WCSPH and ISPH calculations of a counter-rotating
//! vortex dipole" (the paper; equation numbers in the docs are its).
//!
//! The crate is a house of layers, each a folder that imports only the ones below it
//! (`scripts/module_graph.py` checks it):
//!
//! | layer | what it owns |
//! |---|---|
//! | [`physics`] | one rank's SPH: kernel, lattice, particle fields, neighbour lists, the SPH operators, viscosity models, shifting, equation of state, the initial flows |
//! | [`petsc`] | the PETSc binding; all `unsafe` code |
//! | [`parallel`] | MPI between ranks: reductions, the decomposition, halos, the neighbour lists a step reuses |
//! | [`boundary`] | what the boundary particles do in a step: the resting dummy rings, the far-field wall |
//! | [`schemes`] | the SPH formulations (ISPH, WCSPH), each with its own configuration, solvers and stability criteria |
//! | [`case`] | the case file: its schema (built from the types below), `--set`, the keys of earlier releases, the range checks |
//! | [`io`] | the output files: the snapshot series, diagnostics, summary |
//! | [`run`] | a run: the initial or resumed state, the time loop in named stages, diagnostics, progress, stop requests; [`run::run`] is the library's entry point |
//! | [`cli`] | the command line: arguments, MPI start-up, exit codes, the panic hook |
pub mod boundary;
pub mod case;
pub mod cli;
pub mod io;
pub mod parallel;
pub mod petsc;
pub mod physics;
pub mod run;
pub mod schemes;
