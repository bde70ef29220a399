//! Incompressible SPH: the projection scheme of Lee et al. (2008), ref. [13] of the paper
//! (sections II and VI). One step, from tⁿ to tⁿ⁺¹ with all SPH sums on the particle
//! positions xⁿ:
//!
//! 1. intermediate velocity  v* = vⁿ + Δt Πₐ(vⁿ)   (viscosity, eq. (10), (11) or (13)),
//!    or with `isph.viscous_step = "implicit"` from (I − Δt Π) v* = vⁿ
//!    ([`implicit_viscous_step`]);
//! 2. pressure Poisson equation  ∇²p = (ρ/Δt) ∇·v*, with the Laplacian of eq. (9),
//!    assembled into a PETSc AIJ matrix and solved with KSP CG; p = 0 at the particle
//!    initially at the centre (or a constant null space). With
//!    `isph.density_relaxation = γ` > 0 the divergence gains γ(1 − Cₐ/Cₐ⁰)/Δt, Cₐ the
//!    particle concentration and Cₐ⁰ the particle's own at the start, so that the
//!    projection also returns a fraction γ of the particles' drift from their initial
//!    spacing (a density-invariance source; Asai et al. 2012);
//! 3. projection  vⁿ⁺¹ = v* - (Δt/ρ) ∇p (the divergence of step 2 and this gradient in
//!    the difference form, or kernel-gradient corrected with `isph.gradient = "corrected"`).
//!    With `isph.projection = "incremental"`, v* also carries -(Δt/ρ)∇pⁿ, the equation is
//!    solved for the increment φ = pⁿ⁺¹ - pⁿ, and vⁿ⁺¹ = v* - (Δt/ρ)∇φ. Since the SPH
//!    Laplacian of eq. (9) is not the divergence of the SPH gradient, the two differ:
//!    the discrete divergence left in vⁿ⁺¹ is that of the increment, not of the pressure;
//! 4. positions  xⁿ⁺¹ = xⁿ + Δt (vⁿ + vⁿ⁺¹)/2  (trapezoidal, second order);
//! 5. with `sph.shifting`, the particle shift planned from xⁿ ([`crate::physics::shifting`]).
//!
//! Dummy boundary particles take part in every sum and carry pressure unknowns, but the
//! step neither moves them nor changes their velocity: their boundary does
//! ([`crate::boundary`]). The homogeneous Neumann condition needs no extra term
//! (eqs. (5)-(8)).
//!
//! The scheme's configuration is the `[isph]` table ([`config`]); it is built from it by
//! [`Isph::new`].
pub mod config;
pub mod implicit_viscous_step;
mod poisson;
mod pressure_solver;

pub use implicit_viscous_step::ViscousSolver;
pub use poisson::{
    assemble_poisson_rows, number_rows, preconditioner_cutoff, PoissonRows, RowEntries,
    PINNED_PARTICLE, ROW,
};
pub use pressure_solver::{petsc_preconditioner, PressureSolution, PressureSolver};

use crate::parallel::comm;
use crate::parallel::decomposition::ParticleOrder;
use crate::petsc;
use crate::physics::neighbors::{list_skin_in_h, NeighborList};
use crate::physics::operators;
use crate::physics::particles::{Particles, SchemeField};
use crate::physics::shifting::ParticleShifting;
use crate::physics::viscosity::{ViscosityModel, ViscosityParams};
use crate::schemes::{Scheme, SchemePhysics, StageDissipation, StepReport, StepView};
use config::{IsphConfig, Operator, Projection, ProjectionGradient, TimeIntegration, ViscousStep};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// Each particle's concentration at the start of the run, Cₐ⁰ of the density-invariance
/// source (written, so that a resumed run goes on with the same reference).
pub const REFERENCE_CONCENTRATION: SchemeField = SchemeField {
    name: "reference_concentration",
    snapshot: true,
};

impl IsphConfig {
    /// The particle fields ISPH adds to the shared ones: the pressure matrix row, and
    /// with the density-invariance source the reference concentration.
    pub fn particle_fields(&self) -> Vec<SchemeField> {
        if self.density_relaxation != 0.0 {
            vec![ROW, REFERENCE_CONCENTRATION]
        } else {
            vec![ROW]
        }
    }

    /// Whether the viscous criterion h²/ν limits the step: only for the explicit
    /// viscous step (the implicit ones are unconditionally stable for the diffusion).
    pub fn viscous_criterion(&self) -> bool {
        self.viscous_step == ViscousStep::Explicit
    }
}

/// What the pressure solves of one invocation did, for `summary.json`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SolverSummary {
    pub mean_ksp_iterations: f64,
    pub max_ksp_iterations: usize,
    /// The norm `isph.pressure_solver.rtol` was measured in (its `residual_norm`, or
    /// `-ksp_norm_type`; "-" before a solve).
    pub residual_norm: String,
    /// Largest ‖b - A p‖ / ‖b‖ over the pressure solves.
    pub max_true_residual: f64,
    pub preconditioner: String,
    /// How CG multiplies by the pressure matrix (`isph.pressure_solver.operator`).
    pub krylov_operator: String,
    /// Nonzeros of the last pressure matrix.
    pub pressure_matrix_nonzeros: usize,
    /// `isph.pressure_solver.preconditioner_support` in units of h.
    pub preconditioner_support: f64,
    /// Nonzeros of the last matrix the preconditioner was built from: A's, or fewer with
    /// `preconditioner_support` below the kernel's support.
    pub preconditioner_matrix_nonzeros: usize,
    /// Pressure preconditioners built (fewer than the steps when reused).
    pub preconditioner_setups: usize,
}

/// Running totals of the pressure solves.
#[derive(Debug, Clone, Default)]
struct SolveTotals {
    solves: usize,
    iterations: usize,
    max_iterations: usize,
    max_true_residual: f64,
    residual_norm: Option<&'static str>,
    matrix_nonzeros: usize,
    preconditioner_nonzeros: usize,
    preconditioner_setups: usize,
}

impl SolveTotals {
    fn add(&mut self, solution: &PressureSolution) {
        let info = &solution.info;
        self.solves += 1;
        self.iterations += info.iterations;
        self.max_iterations = self.max_iterations.max(info.iterations);
        self.max_true_residual = self.max_true_residual.max(info.true_residual);
        self.residual_norm = Some(info.norm);
        self.matrix_nonzeros = solution.nonzeros;
        self.preconditioner_nonzeros = solution.preconditioner_nonzeros;
        self.preconditioner_setups += usize::from(solution.preconditioner_built);
    }

    fn mean_iterations(&self) -> f64 {
        if self.solves == 0 {
            0.0
        } else {
            self.iterations as f64 / self.solves as f64
        }
    }
}

/// The projection's divergence of v* and pressure gradient (`isph.gradient`): the
/// paper's difference forms, or both kernel-gradient corrected with the step's Mₐ⁻¹
/// (the positions do not move before the projection).
enum ProjectionOperators<const D: usize> {
    Difference,
    Corrected(Vec<SMatrix<f64, D, D>>),
}

impl<const D: usize> ProjectionOperators<D> {
    fn new(
        gradient: ProjectionGradient,
        particles: &Particles<D>,
        neighbors: &NeighborList,
    ) -> Self {
        match gradient {
            ProjectionGradient::Difference => ProjectionOperators::Difference,
            ProjectionGradient::Corrected => {
                ProjectionOperators::Corrected(operators::correction_inverses(particles, neighbors))
            }
        }
    }

    fn divergence(
        &self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        field: &[SVector<f64, D>],
    ) -> Vec<f64> {
        match self {
            ProjectionOperators::Difference => operators::divergence(particles, neighbors, field),
            ProjectionOperators::Corrected(inverses) => {
                operators::corrected_divergence(particles, neighbors, field, inverses)
            }
        }
    }

    fn pressure_gradient(
        &self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
    ) -> Vec<SVector<f64, D>> {
        match self {
            ProjectionOperators::Difference => {
                operators::pressure_gradient_difference(particles, neighbors)
            }
            ProjectionOperators::Corrected(inverses) => {
                operators::corrected_pressure_gradient(particles, neighbors, inverses)
            }
        }
    }
}

/// The ISPH scheme: viscosity model, pressure solver and neighbour-list skin.
pub struct Isph<'a, const D: usize> {
    pub viscosity: ViscosityModel,
    pub params: ViscosityParams<D>,
    pub solver: PressureSolver<'a>,
    /// Skin of the neighbour lists (0: rebuilt every step).
    pub skin: f64,
    /// Steps one build of the lists (and so one preconditioner) serves at most.
    pub lifetime: usize,
    /// `isph.pressure_solver.operator` and `.preconditioner_support`, for the summary.
    pub operator: Operator,
    pub preconditioner_support: f64,
    /// The flow has an axial velocity to diffuse (`flow.kind` a Batchelor flow).
    pub axial: bool,
    pub shifting: Option<ParticleShifting<D>>,
    /// The implicit viscous step's solver (`isph.viscous_step = "implicit"` or
    /// `"crank_nicolson"`), or None for the explicit step.
    pub viscous: Option<ViscousSolver<'a>>,
    /// `isph.projection`.
    pub projection: Projection,
    /// `isph.gradient`: the projection's divergence and pressure gradient.
    pub gradient: ProjectionGradient,
    /// `isph.density_relaxation`: γ of the density-invariance source (0: none).
    pub density_relaxation: f64,
    /// `isph.time_integration`.
    pub time_integration: TimeIntegration,
    /// The leapfrog's first step is still to take the half step's kick of the initial
    /// pressure (set by [`Scheme::start`], so a resumed run never takes it).
    half_kick_pending: bool,
    totals: SolveTotals,
}

impl<'a, const D: usize> Isph<'a, D> {
    /// The scheme of `config` for `physics`, with its solvers: the pressure solver
    /// (PETSc options prefix `-pressure_`) and, for an implicit viscous step, the viscous
    /// one (`-viscous_`).
    ///
    /// A preconditioner is only reusable while particles keep their rows, i.e. while the
    /// neighbour lists are. To reuse one over `reuse_steps` steps the lists need a skin
    /// of twice the distance a particle may travel meanwhile: the lists built at the
    /// start of the first step must hold at the start of the last, `reuse_steps - 1`
    /// steps later, and CFL on h bounds each step's move by `cfl` h (10% margin, since
    /// vmax is that of the step's start). The lists then live `reuse_steps` steps, so
    /// each rebuild of theirs is one of the preconditioner's.
    pub fn new(
        config: &IsphConfig,
        physics: SchemePhysics<D>,
        petsc: &'a petsc::Petsc<'_>,
        comm: &'a SimpleCommunicator,
    ) -> petsc::Result<Self> {
        let kernel = physics.params.kernel;
        let solver_config = &config.pressure_solver;
        let preconditioner_support =
            solver_config.preconditioner_support_in_h(kernel.kind().support_in_h());
        let solver = PressureSolver::new(
            petsc,
            comm,
            solver_config,
            PRESSURE_OPTIONS_PREFIX,
            preconditioner_cutoff(&kernel, preconditioner_support),
        )?;
        let viscous = match config.viscous_step.implicit_weight() {
            None => None,
            Some(theta) => Some(ViscousSolver::new(
                petsc,
                comm,
                &config.viscous_solver,
                theta,
            )?),
        };
        let reuse_steps = solver_config.reuse_preconditioner_steps;
        let skin = list_skin_in_h(reuse_steps, physics.cfl) * kernel.h();
        Ok(Isph {
            viscosity: physics.viscosity,
            params: physics.params,
            solver,
            skin,
            lifetime: reuse_steps,
            operator: solver_config.operator,
            preconditioner_support,
            axial: physics.axial,
            shifting: physics.shifting,
            viscous,
            projection: config.projection,
            gradient: config.gradient,
            density_relaxation: config.density_relaxation,
            time_integration: config.time_integration,
            half_kick_pending: false,
            totals: SolveTotals::default(),
        })
    }
}

/// The PETSc options prefix of ISPH's pressure solver (`-pressure_ksp_type`, ...).
pub const PRESSURE_OPTIONS_PREFIX: &str = "pressure_";

/// Stage 1's result: v* of every particle slot and the owned particles' new axial
/// velocity (for an axial flow).
type ViscousStepResult<const D: usize> = (Vec<SVector<f64, D>>, Option<Vec<f64>>);

impl<const D: usize> Isph<'_, D> {
    /// Stage 1: the intermediate velocity v* (owned particles and their ghosts' slots,
    /// ghosts still to refresh) and, for an axial flow, the owned particles' new axial
    /// velocity, explicit or implicit.
    fn viscous_step(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        view: &StepView,
        dt: f64,
    ) -> anyhow::Result<ViscousStepResult<D>> {
        let owned = particles.owned();
        let mut intermediate = particles.velocity.clone();
        let Some(solver) = &mut self.viscous else {
            let viscous = self
                .viscosity
                .acceleration(particles, view.neighbors, &self.params);
            for (a, acceleration) in viscous.iter().enumerate() {
                intermediate[a] += acceleration * dt;
            }
            let axial = self.axial.then(|| {
                let rates =
                    self.viscosity
                        .axial_acceleration(particles, view.neighbors, &self.params);
                (0..owned)
                    .map(|a| particles.axial_velocity[a] + rates[a] * dt)
                    .collect()
            });
            return Ok((intermediate, axial));
        };
        let step = implicit_viscous_step::ImplicitStep {
            comm,
            particles,
            neighbors: view.neighbors,
            model: self.viscosity,
            params: &self.params,
            dt,
        };
        let axial = self.axial;
        let solved = step.velocity(solver).and_then(|velocity| {
            intermediate[..owned].copy_from_slice(&velocity);
            axial.then(|| step.axial_velocity(solver)).transpose()
        });
        let axial = settle_solve(
            comm,
            solved,
            "viscous",
            Some("the implicit viscous solve (isph.viscous_solver, options -viscous_*)"),
        )?;
        Ok((intermediate, axial))
    }
}

impl<const D: usize> Isph<'_, D> {
    /// Stage 2: A p = -(ρ/Δt) ∇·v* (with the density-invariance source, if any), solved
    /// from the previous pressure (or, for the increment, from 0); the particles'
    /// pressure becomes the solution (or gains it) and the ghosts are refreshed.
    fn pressure_stage(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        (operators, intermediate): (&ProjectionOperators<D>, &[SVector<f64, D>]),
        dt: f64,
    ) -> anyhow::Result<PressureSolution> {
        let owned = particles.owned();
        let factor = self.time_integration.divergence_factor();
        let mut divergence = operators.divergence(particles, view.neighbors, intermediate);
        divergence.iter_mut().for_each(|d| *d *= factor);
        self.add_density_error(comm, particles, view, dt, &mut divergence);
        let rhs: Vec<f64> = (0..owned)
            .map(|a| -particles.density[a] / dt * divergence[a])
            .collect();
        let incremental = self.projection.is_incremental();
        // The increment's guess is 0; the pressure's the previous pressure.
        let zeros;
        let guess: &[f64] = if incremental {
            zeros = vec![0.0; owned];
            &zeros
        } else {
            &particles.pressure[..owned]
        };
        let solution = self.solve_pressure(
            comm,
            (particles, view),
            (&rhs, guess),
            "the pressure solve (isph.pressure_solver, options -pressure_*)",
        )?;
        if incremental {
            for (p, increment) in particles.pressure.iter_mut().zip(&solution.pressure) {
                *p += increment;
            }
        } else {
            particles.pressure[..owned].copy_from_slice(&solution.pressure);
        }
        view.halo.update_scalars(comm, &mut particles.pressure);
        Ok(solution)
    }

    /// A p = `rhs` from `guess` with the pressure solver, counted in the totals;
    /// `context` names the solve in an error.
    fn solve_pressure(
        &mut self,
        comm: &SimpleCommunicator,
        (particles, view): (&Particles<D>, &StepView),
        (rhs, guess): (&[f64], &[f64]),
        context: &'static str,
    ) -> anyhow::Result<PressureSolution> {
        let solved =
            self.solver
                .solve(comm, particles, view.neighbors, view.generation, rhs, guess);
        let solution = settle_solve(comm, solved, "pressure", Some(context))?;
        self.totals.add(&solution);
        Ok(solution)
    }
}

/// Stages 3 and 4 for the owned fluid particles: vⁿ⁺¹ = v* − (Δt/ρ)(∇pⁿ⁺¹ − ∇pⁿ) (the
/// second term only for the incremental projection, whose v* carries it), the
/// acceleration (vⁿ⁺¹ − vⁿ)/Δt kept for the next step's criterion, and the positions:
/// trapezoidal, xⁿ⁺¹ = xⁿ + Δt (vⁿ + vⁿ⁺¹)/2, or for the leapfrog xᵏ⁺¹ = xᵏ + Δt vᵏ⁺¹ᐟ².
/// Returns the largest acceleration on this rank.
fn project<const D: usize>(
    particles: &mut Particles<D>,
    (intermediate, old_velocity): (&[SVector<f64, D>], &[SVector<f64, D>]),
    (gradient, previous_gradient): (&[SVector<f64, D>], Option<&[SVector<f64, D>]>),
    (dt, integration): (f64, TimeIntegration),
) -> f64 {
    let mut max_acceleration = 0.0f64;
    for a in 0..particles.owned() {
        if particles.boundary[a] {
            continue;
        }
        let mut change = gradient[a];
        if let Some(previous) = previous_gradient {
            change -= previous[a];
        }
        let new_velocity = intermediate[a] - change * (dt / particles.density[a]);
        // Kept (and written) for the next step's acceleration criterion.
        particles.acceleration[a] = (new_velocity - old_velocity[a]) / dt;
        max_acceleration = max_acceleration.max(particles.acceleration[a].norm());
        particles.position[a] += match integration {
            TimeIntegration::FirstOrder => (old_velocity[a] + new_velocity) * (0.5 * dt),
            TimeIntegration::Leapfrog => new_velocity * dt,
        };
        particles.velocity[a] = new_velocity;
    }
    max_acceleration
}

impl<const D: usize> Isph<'_, D> {
    /// The density-invariance source: γ(1 − Cₐ/Cₐ⁰)/Δt added to each fluid particle's
    /// divergence of v*, so that vⁿ⁺¹ converges where the particles have spread apart
    /// from their initial spacing and diverges where they have crowded, closing a
    /// fraction γ of the gap in one step. The divergence-free projection alone leaves
    /// the positions' O(Δt) drift uncorrected: in a swirling core the particles spread
    /// apart and carry their axial velocity out with them. The return is a velocity, so
    /// it moves the flow as well: it spins an isolated vortex's core up (docs/method.md,
    /// "The density-invariance source").
    fn add_density_error(
        &self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        view: &StepView,
        dt: f64,
        divergence: &mut [f64],
    ) {
        if self.density_relaxation == 0.0 {
            return;
        }
        let kernel = &self.params.kernel;
        let concentration = operators::concentration(particles, view.neighbors, kernel);
        let reference = particles.field(reference_concentration(particles));
        let mut error = vec![0.0; particles.len()];
        for (a, value) in error[..particles.owned()].iter_mut().enumerate() {
            if !particles.boundary[a] {
                *value = 1.0 - concentration[a] / reference[a];
            }
        }
        view.halo.update_scalars(comm, &mut error);
        // Only the error's smooth part: its particle-scale part, the lattice's disorder,
        // would come back as particle-scale velocity noise of size γ δC h/Δt.
        let smooth = operators::shepard_average(particles, view.neighbors, kernel, &error);
        for (a, value) in divergence.iter_mut().enumerate() {
            if !particles.boundary[a] {
                *value += self.density_relaxation * smooth[a] / dt;
            }
        }
    }
}

fn reference_concentration<const D: usize>(
    particles: &Particles<D>,
) -> crate::physics::particles::FieldId {
    particles
        .field_id(REFERENCE_CONCENTRATION.name)
        .expect("ISPH declares the reference concentration with the density-invariance source")
}

/// What a failed solve means for the run: one that did not converge is seen alike by
/// every rank, so it becomes the step's error (with `context`) and the run stops
/// cleanly; any other PETSc failure may leave other ranks inside a collective, so every
/// rank is aborted.
pub fn settle_solve<T>(
    comm: &SimpleCommunicator,
    result: petsc::Result<T>,
    solver: &str,
    context: Option<&'static str>,
) -> anyhow::Result<T> {
    match result {
        Ok(value) => Ok(value),
        Err(petsc::PetscError::NotConverged(reason)) => {
            let error = anyhow::Error::new(reason);
            Err(match context {
                Some(context) => error.context(context),
                None => error,
            })
        }
        Err(error) => {
            log::error!("{solver} solve failed: {error}; aborting all ranks");
            comm.abort(3)
        }
    }
}

/// The previous pressure without its particle-scale part, for the filtered incremental
/// projection: its Shepard average, less the average's value at the pinned particle so
/// that p stays 0 there (collective; ghosts refreshed).
fn filter_pressure<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &mut Particles<D>,
    view: &StepView,
    kernel: &crate::physics::kernel::Kernel<D>,
) {
    let filtered =
        operators::shepard_average(particles, view.neighbors, kernel, &particles.pressure);
    let reference = poisson::value_at_pinned_particle(comm, particles, &filtered);
    for (p, value) in particles.pressure.iter_mut().zip(&filtered) {
        *p = value - reference;
    }
    view.halo.update_scalars(comm, &mut particles.pressure);
}

impl<const D: usize> Isph<'_, D> {
    /// The leapfrog's start. The reflection keeps whatever divergence v⁰ has (with the
    /// opposite sign each step), so v⁰ is first projected onto the projection's own
    /// divergence-free fields, as the first-order step's first projection does; then the
    /// pressure of that field, from the divergence of the momentum equation for a
    /// divergence-free velocity, ∇²p = −ρ ∂ᵢvⱼ ∂ⱼvᵢ, is kept in the particles' pressure
    /// for the first step's half kick.
    fn start_leapfrog(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
    ) -> anyhow::Result<()> {
        let owned = particles.owned();
        let operators = ProjectionOperators::new(self.gradient, particles, view.neighbors);
        // A = −∇² (eq. (9) with its sign): A φ = −ρ ∇·v⁰, then v⁰ − ∇φ/ρ.
        let divergence = operators.divergence(particles, view.neighbors, &particles.velocity);
        let rhs: Vec<f64> = (0..owned)
            .map(|a| -particles.density[a] * divergence[a])
            .collect();
        self.solve_into_pressure(
            comm,
            particles,
            view,
            &rhs,
            "the initial projection (isph.pressure_solver, options -pressure_*)",
        )?;
        let gradient = operators.pressure_gradient(particles, view.neighbors);
        kick(comm, particles, view, &gradient, -1.0);
        // A p = ρ ∂ᵢvⱼ ∂ⱼvᵢ.
        let gradient = operators::velocity_gradient(particles, view.neighbors, &self.params.kernel);
        let rhs: Vec<f64> = (0..owned)
            .map(|a| particles.density[a] * (gradient[a] * gradient[a]).trace())
            .collect();
        self.solve_into_pressure(
            comm,
            particles,
            view,
            &rhs,
            "the initial pressure solve (isph.pressure_solver, options -pressure_*)",
        )?;
        self.half_kick_pending = true;
        Ok(())
    }

    /// A p = `rhs` from p = 0 into the particles' pressure (ghosts refreshed); `context`
    /// names the solve in an error.
    fn solve_into_pressure(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        rhs: &[f64],
        context: &'static str,
    ) -> anyhow::Result<()> {
        let owned = particles.owned();
        let zeros = vec![0.0; owned];
        let solution = self.solve_pressure(comm, (particles, view), (rhs, &zeros), context)?;
        particles.pressure[..owned].copy_from_slice(&solution.pressure);
        view.halo.update_scalars(comm, &mut particles.pressure);
        Ok(())
    }

    /// The leapfrog's first step starts from the velocity half a step before the
    /// start, v⁻¹ᐟ² = v⁰ + (Δt/2ρ)∇p⁰, so that the step's reflection gives v¹ᐟ².
    fn take_half_kick(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        dt: f64,
    ) {
        let operators = ProjectionOperators::new(self.gradient, particles, view.neighbors);
        let gradient = operators.pressure_gradient(particles, view.neighbors);
        kick(comm, particles, view, &gradient, 0.5 * dt);
        self.half_kick_pending = false;
    }
}

/// vₐ += `scale` ∇pₐ/ρₐ for the owned fluid particles (`gradient` their ∇p), ghosts
/// refreshed: the leapfrog start's projection and half kick.
fn kick<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &mut Particles<D>,
    view: &StepView,
    gradient: &[SVector<f64, D>],
    scale: f64,
) {
    for a in (0..particles.owned()).filter(|&a| !particles.boundary[a]) {
        particles.velocity[a] += gradient[a] * (scale / particles.density[a]);
    }
    view.halo.update_vectors(comm, &mut particles.velocity);
}

impl<const D: usize> Scheme<D> for Isph<'_, D> {
    /// With the density-invariance source, each particle's concentration at the start
    /// becomes its reference; the leapfrog solves for the initial field's pressure.
    fn start(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
    ) -> anyhow::Result<()> {
        if self.time_integration == TimeIntegration::Leapfrog {
            self.start_leapfrog(comm, particles, view)?;
        }
        if self.density_relaxation != 0.0 {
            let concentration =
                operators::concentration(particles, view.neighbors, &self.params.kernel);
            let field = reference_concentration(particles);
            let owned = particles.owned();
            particles.field_mut(field)[..owned].copy_from_slice(&concentration[..owned]);
        }
        Ok(())
    }

    fn advance(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        dt: f64,
    ) -> anyhow::Result<StepReport> {
        if self.half_kick_pending {
            self.take_half_kick(comm, particles, view, dt);
        }
        let owned = particles.owned();
        let old_velocity: Vec<SVector<f64, D>> = particles.velocity[..owned].to_vec();
        let shift = super::plan_shift(comm, self.shifting, particles, view.neighbors, dt);

        // 1. Intermediate velocity from the viscous term (and, for the incremental
        //    projection, the previous pressure's gradient).
        let started = std::time::Instant::now();
        let (mut intermediate, axial) = self.viscous_step(comm, particles, view, dt)?;
        let viscous_seconds = started.elapsed().as_secs_f64();
        let energies_before = [
            particles.fluid_kinetic_energy(&old_velocity),
            particles.fluid_kinetic_energy(&intermediate),
        ];
        // The axial velocity takes only the viscous step: no pressure gradient acts on it.
        if let Some(axial) = axial {
            particles.axial_velocity[..owned].copy_from_slice(&axial);
        }
        if self.projection == Projection::IncrementalFiltered {
            filter_pressure(comm, particles, view, &self.params.kernel);
        }
        let projection_operators =
            ProjectionOperators::new(self.gradient, particles, view.neighbors);
        let previous_gradient = self.projection.is_incremental().then(|| {
            let gradient = projection_operators.pressure_gradient(particles, view.neighbors);
            for a in (0..owned).filter(|&a| !particles.boundary[a]) {
                intermediate[a] -= gradient[a] * (dt / particles.density[a]);
            }
            gradient
        });
        view.halo.update_vectors(comm, &mut intermediate);

        // 2. Pressure Poisson equation, eq. (9), for the pressure itself or (incremental)
        //    its change over the step.
        let solution = self.pressure_stage(
            comm,
            particles,
            view,
            (&projection_operators, &intermediate),
            dt,
        )?;
        // 3. Projection onto (discretely) divergence-free velocities, 4. positions.
        let gradient = projection_operators.pressure_gradient(particles, view.neighbors);
        let max_acceleration = project(
            particles,
            (&intermediate, &old_velocity),
            (&gradient, previous_gradient.as_deref()),
            (dt, self.time_integration),
        );
        let [start, viscous, projected] = comm::sums(
            comm,
            [
                energies_before[0],
                energies_before[1],
                particles.fluid_kinetic_energy(&particles.velocity),
            ],
        );
        // 5. Particle shifting.
        // Collective only with shifting (the same on every rank: it is the case's).
        let max_shift = shift.map_or(0.0, |shift| comm::max(comm, shift.apply(particles)));
        Ok(StepReport {
            solve: Some(solution.info),
            assembly_seconds: solution.assembly_seconds,
            setup_seconds: solution.setup_seconds,
            solve_seconds: solution.solve_seconds,
            viscous_seconds,
            max_acceleration: comm::max(comm, max_acceleration),
            max_shift,
            stage_dissipation: Some(StageDissipation {
                viscous: (start - viscous) / dt,
                pressure: (viscous - projected) / dt,
            }),
        })
    }

    fn neighbor_skin(&self) -> f64 {
        self.skin
    }

    fn neighbor_list_lifetime(&self) -> usize {
        self.lifetime
    }

    /// Sweep order: rows numbered in an order good for incomplete Cholesky.
    fn particle_order(&self) -> ParticleOrder {
        ParticleOrder::Sweep
    }

    /// The matrix rows follow the particles' new order.
    fn after_reorder(&mut self, comm: &SimpleCommunicator, particles: &mut Particles<D>) {
        number_rows(comm, particles);
    }

    fn summary(&self) -> serde_json::Map<String, serde_json::Value> {
        let totals = &self.totals;
        let summary = SolverSummary {
            mean_ksp_iterations: totals.mean_iterations(),
            max_ksp_iterations: totals.max_iterations,
            residual_norm: totals.residual_norm.unwrap_or("-").into(),
            max_true_residual: totals.max_true_residual,
            preconditioner: self.solver.preconditioner_description(),
            krylov_operator: format!("{:?}", self.operator).to_lowercase(),
            pressure_matrix_nonzeros: totals.matrix_nonzeros,
            preconditioner_support: self.preconditioner_support,
            preconditioner_matrix_nonzeros: totals.preconditioner_nonzeros,
            preconditioner_setups: totals.preconditioner_setups,
        };
        let mut map = match serde_json::to_value(summary) {
            Ok(serde_json::Value::Object(map)) => map,
            _ => unreachable!("a struct serialises to an object"),
        };
        if let Some(viscous) = &self.viscous {
            let totals = &viscous.totals;
            map.insert(
                "viscous_mean_ksp_iterations".into(),
                totals.mean_iterations().into(),
            );
            map.insert(
                "viscous_max_ksp_iterations".into(),
                totals.max_iterations.into(),
            );
            map.insert(
                "viscous_max_true_residual".into(),
                totals.max_true_residual.into(),
            );
        }
        map
    }

    fn closing_note(&self) -> String {
        if self.totals.solves == 0 {
            return String::new();
        }
        let viscous = self.viscous.as_ref().map_or(String::new(), |viscous| {
            format!(
                "; implicit viscous step: mean KSP iterations {:.1}",
                viscous.totals.mean_iterations()
            )
        });
        format!(
            "; mean KSP iterations {:.1} ({}){viscous}",
            self.totals.mean_iterations(),
            self.solver.preconditioner_description()
        )
    }
}
