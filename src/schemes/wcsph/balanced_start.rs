//! The balanced start of WCSPH (`wcsph.start = "balanced"`): the initial state made one
//! the compressible equations can hold, so that the run does not begin by radiating
//! sound.
//!
//! The paper's WCSPH starts from the free-space velocity field at the rest density. That
//! state is out of balance twice: the velocity crosses the wall (the free-space field
//! of the dipole is |v| ≈ 0.005 there), and the vortex cores lack the pressure deficit
//! that holds their rotation (p ≈ -ρ v² there, a density deficit of v²/c² ≈ 1% at
//! c = 10 vmax). WCSPH corrects both by sound waves, which at Re = 5000 ring in the
//! closed disc undamped. ISPH corrects both in its first projection. This start does
//! what that projection does, on the initial particles, with the ISPH pressure matrix of
//! eq. (9) and its Neumann wall:
//!
//! 1. projection: v ← v - (1/ρ)∇φ with ∇·((1/ρ)∇φ) = ∇·v, so that v is (discretely)
//!    divergence-free and does not cross the wall (the wall's image flow is switched on);
//! 2. the pressure of that velocity: the Poisson equation of incompressible flow,
//!    ∇²p = -ρ ∂ᵢvⱼ ∂ⱼvᵢ (the divergence of the momentum equation; viscosity adds
//!    ν∇²(∇·v) = 0), with the corrected SPH velocity gradient on the right;
//! 3. its level: p less its volume-weighted mean over the fluid, so that to first order
//!    the mean density stays ρ₀ (the mass and the area are fixed);
//! 4. the density of that pressure by the inverse Tait equation, fluid and dummy
//!    particles alike ([`TaitEquationOfState::density`]).
//!
//! The axial velocity of a Batchelor flow is left as it is: no pressure acts on it.
use crate::parallel::comm;
use crate::petsc::{self, Petsc};
use crate::physics::equation_of_state::TaitEquationOfState;
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::{CellGrid, NeighborList, PairSet};
use crate::physics::operators;
use crate::physics::particles::Particles;
use crate::schemes::isph::config::PressureSolverConfig;
use crate::schemes::isph::{
    preconditioner_cutoff, settle_solve, PressureSolution, PressureSolver, ROW,
};
use crate::schemes::StepView;
use mpi::topology::SimpleCommunicator;

/// The PETSc options prefix of the balanced start's solver (`-balanced_start_ksp_type`,
/// ...).
pub const OPTIONS_PREFIX: &str = "balanced_start_";

/// The fields the balanced start adds to WCSPH's: the pressure matrix rows.
pub const PARTICLE_FIELDS: &[crate::physics::particles::SchemeField] = &[ROW];

/// What the start measured, for the log and `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct BalanceReport {
    /// Largest |v_before - v_after| of the projection over the fluid particles.
    pub max_projection_change: f64,
    /// Lowest and highest balanced pressure.
    pub min_pressure: f64,
    pub max_pressure: f64,
    /// Largest |ρ/ρ₀ - 1| the pressure asks for.
    pub max_density_change: f64,
    /// KSP iterations of the two solves.
    pub ksp_iterations: [usize; 2],
}

/// The two Poisson solves of the start, the solver that makes them
/// (`[wcsph.balanced_start_solver]`), and the cell grid of their neighbour lists.
pub struct BalancedStart<'a, const D: usize> {
    solver: PressureSolver<'a>,
    kernel: Kernel<D>,
    grid: CellGrid<D>,
}

impl<'a, const D: usize> BalancedStart<'a, D> {
    /// The start's solver of `config` (PETSc options prefix `-balanced_start_`), with
    /// the kernel and the grid (no skin) of its lists.
    pub fn new(
        petsc: &'a Petsc<'_>,
        comm: &'a SimpleCommunicator,
        config: &PressureSolverConfig,
        kernel: Kernel<D>,
        grid: CellGrid<D>,
    ) -> petsc::Result<Self> {
        let solver = PressureSolver::new(
            petsc,
            comm,
            config,
            OPTIONS_PREFIX,
            preconditioner_cutoff(
                &kernel,
                config.preconditioner_support_in_h(kernel.kind().support_in_h()),
            ),
        )?;
        Ok(BalancedStart {
            solver,
            kernel,
            grid,
        })
    }

    /// Balances the owned particles' velocity and density on the lists of the first
    /// step, and refreshes the ghosts (collective). The rows must have been numbered
    /// ([`crate::schemes::isph::number_rows`], done by WCSPH's reorder hook while a start is
    /// pending).
    pub fn apply(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        eos: &TaitEquationOfState,
    ) -> anyhow::Result<BalanceReport> {
        let owned = particles.owned();
        // The pressure matrix and the divergence read every pair from both ends, on the
        // particles and ghosts of the first step (no skin: they serve this start only).
        let neighbors = NeighborList::build_with_skin(
            &self.grid,
            &self.kernel,
            &particles.position,
            particles.owned(),
            0.0,
            PairSet::Both,
        );

        // 1. Projection, as ISPH's with Δt = 1: A φ = -ρ ∇·v, v ← v - ∇φ/ρ.
        let divergence = operators::divergence(particles, &neighbors, &particles.velocity);
        let rhs: Vec<f64> = (0..owned)
            .map(|a| -particles.density[a] * divergence[a])
            .collect();
        let potential = self.solve(comm, particles, &neighbors, &rhs)?;
        particles.pressure[..owned].copy_from_slice(&potential.pressure);
        view.halo.update_scalars(comm, &mut particles.pressure);
        let gradient = operators::pressure_gradient_difference(particles, &neighbors);
        let mut max_change = 0.0f64;
        for a in (0..owned).filter(|&a| !particles.boundary[a]) {
            let change = gradient[a] / particles.density[a];
            particles.velocity[a] -= change;
            max_change = max_change.max(change.norm());
        }
        view.halo.update_vectors(comm, &mut particles.velocity);

        // 2. The pressure of the projected velocity: A p = ρ ∂ᵢvⱼ ∂ⱼvᵢ (A = -L).
        let velocity_gradient = operators::velocity_gradient(particles, &neighbors, &self.kernel);
        let rhs: Vec<f64> = (0..owned)
            .map(|a| {
                let g = &velocity_gradient[a];
                particles.density[a] * (g * g).trace()
            })
            .collect();
        let pressure = self.solve(comm, particles, &neighbors, &rhs)?;

        // 3. Zero mean over the fluid, by volume.
        let (weighted, volume) = (0..owned).filter(|&a| !particles.boundary[a]).fold(
            (0.0, 0.0),
            |(weighted, volume), a| {
                let v = operators::volume(particles, a);
                (weighted + v * pressure.pressure[a], volume + v)
            },
        );
        let [weighted, volume] = comm::sums(comm, [weighted, volume]);
        let mean = weighted / volume;

        // 4. Density by the inverse equation of state.
        let (mut low, mut high, mut density_change) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
        for a in 0..owned {
            let p = pressure.pressure[a] - mean;
            particles.pressure[a] = p;
            particles.density[a] = eos.density(p);
            if !particles.boundary[a] {
                low = low.min(p);
                high = high.max(p);
            }
            density_change =
                density_change.max((particles.density[a] / eos.rest_density - 1.0).abs());
        }
        view.halo.refresh(comm, particles);
        view.halo.update_scalars(comm, &mut particles.pressure);
        Ok(BalanceReport {
            max_projection_change: comm::max(comm, max_change),
            min_pressure: -comm::max(comm, -low),
            max_pressure: comm::max(comm, high),
            max_density_change: comm::max(comm, density_change),
            ksp_iterations: [potential.info.iterations, pressure.info.iterations],
        })
    }

    fn solve(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        rhs: &[f64],
    ) -> anyhow::Result<PressureSolution> {
        let guess = vec![0.0; rhs.len()];
        // One numbering for both solves: the second may reuse the first's preconditioner.
        let solved = self
            .solver
            .solve(comm, particles, neighbors, usize::MAX, rhs, &guess);
        settle_solve(
            comm,
            solved,
            "balanced start",
            Some("a Poisson solve of the balanced start (wcsph.balanced_start_solver, options -balanced_start_*)"),
        )
    }
}
