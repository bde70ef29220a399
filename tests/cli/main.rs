//! End-to-end tests of the `isph` binary under `mpirun` (one integration-test binary),
//! in modules by topic; the helpers they share are in `common`.
mod common;

mod accuracy;
mod axial;
mod bad_input;
mod balanced_start;
mod crash_safety;
mod failures;
mod far_field;
mod fuzz;
mod implicit_viscosity;
mod options;
mod output;
mod periodic;
mod physics;
mod projection;
mod re5000_projection;
mod resume_and_stop;
mod shifting;
mod solver;
mod unchanged;
