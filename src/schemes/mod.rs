//! The SPH formulations: the [`Scheme`] trait the time loop drives, the [`StepView`] of
//! one step's lists and the [`StepReport`] a step returns; ISPH ([`isph`]) and WCSPH
//! ([`wcsph`]), each with its own configuration table, solvers, particle fields and
//! stability criteria ([`stability`]), and what both take from the rest of the case
//! ([`SchemePhysics`]).
//!
//! Imports [`crate::physics`], [`crate::parallel`], [`crate::petsc`] and
//! [`crate::boundary`].
pub mod isph;
pub mod stability;
pub mod wcsph;

use crate::parallel::decomposition::{Halo, ParticleOrder};
use crate::petsc::SolveInfo;
use crate::physics::neighbors::{NeighborList, PairSet};
use crate::physics::particles::Particles;
use crate::physics::shifting::ParticleShifting;
use crate::physics::viscosity::{ViscosityModel, ViscosityParams};
use mpi::topology::SimpleCommunicator;
use serde::{Deserialize, Serialize};

/// Which SPH formulation runs (`scheme`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SchemeKind {
    /// Incompressible SPH, projection method (sections II, VI).
    Isph,
    /// Weakly compressible SPH (section V).
    Wcsph,
}

impl SchemeKind {
    /// The name the case file uses.
    pub fn name(self) -> &'static str {
        match self {
            SchemeKind::Isph => "isph",
            SchemeKind::Wcsph => "wcsph",
        }
    }
}

/// What both schemes take from the rest of the case: the viscous term and its kernel,
/// the shifting, whether the flow carries an axial velocity, the lattice spacing, the
/// rest density and the CFL number of the steps.
#[derive(Debug, Clone, Copy)]
pub struct SchemePhysics<const D: usize> {
    pub viscosity: ViscosityModel,
    pub params: ViscosityParams<D>,
    pub shifting: Option<ParticleShifting<D>>,
    /// The flow has an axial velocity to diffuse (the Batchelor flows).
    pub axial: bool,
    /// Δp.
    pub spacing: f64,
    /// ρ₀.
    pub rest_density: f64,
    /// `time.cfl`: with it a scheme sizes the skin of lists it keeps over steps.
    pub cfl: f64,
}

/// The step's shift, if the case shifts, planned from the state the step starts from
/// (collective: the flow's largest speed, for [`ParticleShifting::at_largest_speed`]).
pub fn plan_shift<const D: usize>(
    comm: &SimpleCommunicator,
    shifting: Option<ParticleShifting<D>>,
    particles: &Particles<D>,
    neighbors: &NeighborList,
    dt: f64,
) -> Option<crate::physics::shifting::Shift<D>> {
    let shifting = shifting?;
    let largest_speed = if shifting.at_largest_speed {
        let local = (0..particles.owned())
            .filter(|&a| !particles.boundary[a])
            .map(|a| particles.velocity[a].norm())
            .fold(0.0, f64::max);
        crate::parallel::comm::max(comm, local)
    } else {
        0.0
    };
    Some(shifting.plan(particles, neighbors, dt, largest_speed))
}

/// This step's halo and neighbour lists, valid for the positions at the step's start.
pub struct StepView<'a> {
    pub halo: &'a Halo,
    pub neighbors: &'a NeighborList,
    /// Counts the rebuilds of the lists: while it stays the same, no particle migrated
    /// or was reordered, so particles keep their matrix rows.
    pub generation: usize,
}

/// What a scheme's step reports back to the time loop: its linear solve, if it made one,
/// for the diagnostics line, and the seconds of the solve's phases (the rest of the
/// step's time is counted as `rest`). What a scheme keeps over the run goes to
/// `summary.json` through [`Scheme::summary`].
#[derive(Debug, Clone, Default)]
pub struct StepReport {
    pub solve: Option<SolveInfo>,
    pub assembly_seconds: f64,
    pub setup_seconds: f64,
    pub solve_seconds: f64,
    /// The viscous stage (ISPH): the explicit sum, or the implicit step's assembly and
    /// solves.
    pub viscous_seconds: f64,
    /// Largest particle acceleration over all ranks (for the next step's Δt).
    pub max_acceleration: f64,
    /// Largest particle shift of the step over all ranks, in units of h (0 without
    /// `sph.shifting`).
    pub max_shift: f64,
    /// Where the step's kinetic energy went, term by term.
    pub stage_dissipation: Option<StageDissipation>,
}

/// The kinetic energy each stage of a step removes, per unit time, summed over all
/// ranks' fluid particles. With the loss of the particle shift (the rest), they add up to
/// the step's measured dissipation.
///
/// ISPH: (E before − E after)/Δt of each stage of the projection step. WCSPH, whose step
/// has no separate stages: the viscous term's power −Σ m v·Π at the step's start, and the
/// rest of the step's loss (E before − E after)/Δt as the pressure term's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageDissipation {
    /// The viscous term. ISPH: vⁿ → v* (without the incremental projection's −Δt∇pⁿ/ρ);
    /// WCSPH: −Σ m v·Π.
    pub viscous: f64,
    /// The pressure term. ISPH: v* → vⁿ⁺¹, where an exact projection of a v* that is
    /// divergence-free already removes nothing, of one that is not ½ Σ m |Δt∇p/ρ|²/Δt;
    /// WCSPH: the step's loss less the viscous term's, the work of −∇p/ρ (and of the
    /// artificial stress) with the leapfrog's own, which also holds the reversible
    /// exchange with the fluid's compression.
    pub pressure: f64,
}

/// One SPH formulation.
pub trait Scheme<const D: usize> {
    /// Advances the owned particles by `dt` (collective).
    fn advance(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        dt: f64,
    ) -> anyhow::Result<StepReport>;

    /// Prepares the initial state of a run that is not resumed, on the first step's
    /// lists, before anything is measured or written, and refreshes the ghosts of what it
    /// changed (collective). Most schemes take the initial state as it is.
    fn start(
        &mut self,
        _comm: &SimpleCommunicator,
        _particles: &mut Particles<D>,
        _view: &StepView,
    ) -> anyhow::Result<()> {
        Ok(())
    }

    /// Extra search radius beyond 3h that lets neighbour lists and halos be reused over
    /// several steps (0: rebuild every step).
    fn neighbor_skin(&self) -> f64 {
        0.0
    }

    /// Steps a build of the neighbour lists may serve at most, even if no particle has
    /// moved beyond the skin (a scheme aligning other reuse, such as a preconditioner's,
    /// with the lists').
    fn neighbor_list_lifetime(&self) -> usize {
        usize::MAX
    }

    /// Restores what the scheme keeps between steps when a run resumes after a step of
    /// `last_dt` (the particle fields are restored by the caller).
    fn resume(&mut self, _last_dt: f64) {}

    /// Which pairs the neighbour lists hold: every pair from both ends, or each once.
    fn neighbor_pairs(&self) -> PairSet {
        PairSet::Both
    }

    /// How each rank orders its particles after a rebuild of the lists.
    fn particle_order(&self) -> ParticleOrder {
        ParticleOrder::Curve
    }

    /// Called after every rebuild of the lists, once particles have migrated and been
    /// reordered and before the halo is exchanged (collective): where a scheme numbers
    /// what follows the particles' order, such as ISPH's matrix rows.
    fn after_reorder(&mut self, _comm: &SimpleCommunicator, _particles: &mut Particles<D>) {}

    /// The scheme's own entries of `summary.json` (solver statistics and the like).
    fn summary(&self) -> serde_json::Map<String, serde_json::Value> {
        serde_json::Map::new()
    }

    /// A few words on the run's solves for the closing log line ("" for none).
    fn closing_note(&self) -> String {
        String::new()
    }
}
