//! Weakly compressible SPH (section V): density from the continuity equation (3),
//! pressure from the Tait equation of state (16), the symmetric SPH pressure gradient (or
//! the tensile-instability control of [`PressureGradientForm`]) and
//! the same viscous terms as ISPH, integrated with a second-order leapfrog.
//!
//! Leapfrog (kick-drift-kick, with the closing kick of one step merged into the opening
//! kick of the next so that there is one force evaluation per step):
//!
//! 1. pressure pᵢ = p(ρᵢⁿ) for every particle, eq. (16);
//! 2. rates at tⁿ from (xⁿ, vⁿ, ρⁿ): aₐ = -(1/ρₐ)∇pₐ + Πₐ and dρₐ/dt, eq. (3), with
//!    `wcsph.density_diffusion` δ > 0 plus the δ-SPH diffusion δ h c₀ ∇²ρ, with
//!    `wcsph.artificial_stress` ε > 0 plus Monaghan's artificial stress in aₐ
//!    ([`ArtificialStress`]);
//! 3. kick: v^{n+½} = v^{n-½} + ½(Δt_prev + Δt) aⁿ, ρ^{n+½} likewise with dρ/dt, where
//!    v^{n-½} = vⁿ - ½Δt_prev a^{n-1} (at the start v^{-½} = v⁰);
//! 4. drift: x^{n+1} = xⁿ + Δt v^{n+½};
//! 5. the velocity and density kept on the particles (and written out) are the
//!    synchronised predictions v^{n+1} = v^{n+½} + ½Δt aⁿ, ρ^{n+1} likewise;
//! 6. with `sph.shifting`, the particle shift planned from xⁿ ([`crate::physics::shifting`]).
//!
//! With `wcsph.start = "balanced"` the initial velocity and density are first made
//! consistent with the wall and with each other ([`balanced_start`]).
//!
//! Dummy boundary particles evolve their density by continuity like fluid, but the step
//! neither moves them nor changes their velocity: their boundary does
//! ([`crate::boundary`]).
//!
//! The scheme's configuration is the `[wcsph]` table ([`config`]); it is built from it by
//! [`Wcsph::new`].
pub mod balanced_start;
pub mod config;

use crate::parallel::comm;
use crate::physics::equation_of_state::TaitEquationOfState;
use crate::physics::neighbors::{NeighborList, PairSet};
use crate::physics::operators::{
    self, sum_over_pair_sides, ArtificialStress, Pair, PairParticle, PressureGradientForm,
};
use crate::physics::particles::{Particles, SchemeField};
use crate::physics::shifting::ParticleShifting;
use crate::physics::viscosity::{ViscosityModel, ViscosityParams};
use crate::schemes::wcsph::balanced_start::{BalanceReport, BalancedStart};
use crate::schemes::{Scheme, SchemePhysics, StageDissipation, StepReport, StepView};
use config::{WcsphConfig, WcsphStart};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::SVector;

/// dρ/dt of the last step, eq. (3): the next step's half kick reaches back with it, so a
/// snapshot (and a resume) carries it.
pub const DENSITY_RATE: SchemeField = SchemeField {
    name: "density_rate",
    snapshot: true,
};

/// dw/dt of the last step for the axial velocity w (Batchelor flows), for the same half
/// kick.
pub const AXIAL_RATE: SchemeField = SchemeField {
    name: "axial_rate",
    snapshot: true,
};

impl WcsphConfig {
    /// The particle fields WCSPH adds to the shared ones, for a flow with or without
    /// axial velocity; with the balanced start also its pressure matrix rows.
    pub fn particle_fields(&self, axial: bool) -> Vec<SchemeField> {
        let mut fields = vec![DENSITY_RATE];
        if axial {
            fields.push(AXIAL_RATE);
        }
        if self.start == WcsphStart::Balanced {
            fields.extend_from_slice(balanced_start::PARTICLE_FIELDS);
        }
        fields
    }
}

/// Time derivatives of one particle.
#[derive(Debug, Clone, Copy)]
pub struct Rates<const D: usize> {
    pub acceleration: SVector<f64, D>,
    pub density_rate: f64,
    /// dw/dt of the axial velocity (0 without axial flow).
    pub axial: f64,
    /// Πₐ, the viscous term alone (also in `acceleration`): the energy budget's viscous
    /// power per unit mass is vₐ·Πₐ.
    pub viscous: SVector<f64, D>,
}

impl<const D: usize> std::ops::AddAssign for Rates<D> {
    fn add_assign(&mut self, other: Self) {
        self.acceleration += other.acceleration;
        self.density_rate += other.density_rate;
        self.axial += other.axial;
        self.viscous += other.viscous;
    }
}

/// Every pairwise term of WCSPH's rates and what they need: the pressure gradient (with
/// the artificial stress, if any), the viscous term, the continuity equation with its
/// density diffusion and, with axial flow, ν∇²w. A field of its own, apart from the
/// scheme's (non-`Sync`) solver state, so that the parallel pair loop can borrow it.
#[derive(Debug, Clone, Copy)]
pub struct PairTerms<const D: usize> {
    /// The discrete -(1/ρ)∇p (`wcsph.pressure_gradient`).
    pub pressure_gradient: PressureGradientForm,
    /// Monaghan's artificial stress (`wcsph.artificial_stress`), or None.
    pub artificial_stress: Option<ArtificialStress>,
    pub viscosity: ViscosityModel,
    pub params: ViscosityParams<D>,
    /// δ h c₀ of the δ-SPH density diffusion (0: none).
    pub density_diffusion: f64,
}

impl<const D: usize> PairTerms<D> {
    /// Every owned particle's rates at the particles' current state, every pairwise term in
    /// one pass over the pairs of `neighbors` (each once; `axial`: with ν∇²w).
    pub fn rates(
        &self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        axial: bool,
    ) -> Vec<Rates<D>> {
        // One copy of the pair loop per viscosity model, with and without axial flow, with
        // and without the options beyond the paper's terms: the copy tests none of them at
        // each pair, and a model without a radial part computes none.
        let model = self.viscosity as usize;
        debug_assert_eq!(ViscosityModel::ALL[model], self.viscosity);
        let options = self.pressure_gradient != PressureGradientForm::Symmetric
            || self.artificial_stress.is_some()
            || self.density_diffusion != 0.0;
        let flags = (axial, options);
        match model {
            0 => self.rates_of_model::<0>(particles, neighbors, flags),
            1 => self.rates_of_model::<1>(particles, neighbors, flags),
            _ => self.rates_of_model::<2>(particles, neighbors, flags),
        }
    }

    /// [`PairTerms::rates_of`] of the model `ViscosityModel::ALL[MODEL]` for the
    /// `(axial, options)` of the run.
    fn rates_of_model<const MODEL: usize>(
        &self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        (axial, options): (bool, bool),
    ) -> Vec<Rates<D>> {
        let (p, n) = (particles, neighbors);
        match (axial, options) {
            (false, false) => self.rates_of::<MODEL, false, false>(p, n),
            (false, true) => self.rates_of::<MODEL, false, true>(p, n),
            (true, false) => self.rates_of::<MODEL, true, false>(p, n),
            (true, true) => self.rates_of::<MODEL, true, true>(p, n),
        }
    }

    /// [`PairTerms::rates`] with the viscosity model `ViscosityModel::ALL[MODEL]`, the
    /// axial flow (or none) and the options (or the paper's terms alone: the symmetric
    /// pressure gradient, no artificial stress, no density diffusion) as constants.
    fn rates_of<const MODEL: usize, const AXIAL: bool, const OPTIONS: bool>(
        &self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
    ) -> Vec<Rates<D>> {
        let zero = Rates {
            acceleration: SVector::zeros(),
            density_rate: 0.0,
            axial: 0.0,
            viscous: SVector::zeros(),
        };
        let gathered = PairParticle::gather(particles);
        sum_over_pair_sides(
            &particles.position,
            neighbors,
            &self.params.kernel,
            zero,
            #[inline(always)]
            |pair| self.rate_sides::<MODEL, AXIAL, OPTIONS>(particles, &gathered, pair),
        )
    }

    /// The pair's contributions to a's and to b's rates, each term's two sides from the
    /// factors they share, read from the `gathered` particles; the constants as in
    /// [`PairTerms::rates_of`]. (They are read here, in the loop's body, rather than
    /// captured by it: a captured value is a load at each pair.)
    // Always inlined: the pair loop's one call per pair, and LLVM's size limit would
    // otherwise leave it (and the terms inside it) as calls.
    #[inline(always)]
    fn rate_sides<const MODEL: usize, const AXIAL: bool, const OPTIONS: bool>(
        &self,
        particles: &Particles<D>,
        gathered: &[PairParticle<D>],
        pair: &Pair<D>,
    ) -> (Rates<D>, Rates<D>) {
        let (viscosity, params) = (ViscosityModel::ALL[MODEL], &self.params);
        let (pressure_gradient, artificial_stress, density_diffusion) = if OPTIONS {
            (
                self.pressure_gradient,
                self.artificial_stress,
                self.density_diffusion,
            )
        } else {
            (PressureGradientForm::Symmetric, None, 0.0)
        };
        let (pressure_a, pressure_b) =
            pressure_gradient.acceleration_sides(particles, gathered, pair);
        let (viscous_a, viscous_b) = viscosity.pair_term_sides(gathered, pair, params);
        let (mut acceleration_a, mut acceleration_b) =
            (pressure_a + viscous_a, pressure_b + viscous_b);
        if let Some(stress) = artificial_stress {
            acceleration_a += stress.term(particles, pair);
            acceleration_b += stress.term(particles, &pair.reversed());
        }
        let (continuity_a, continuity_b) = operators::continuity_sides(gathered, pair);
        let (diffusion_a, diffusion_b) =
            operators::density_diffusion_sides(gathered, pair, density_diffusion);
        let (axial_a, axial_b) = if AXIAL {
            viscosity.axial_term_sides(gathered, pair, params)
        } else {
            (0.0, 0.0)
        };
        (
            Rates {
                acceleration: acceleration_a,
                density_rate: continuity_a + diffusion_a,
                axial: axial_a,
                viscous: viscous_a,
            },
            Rates {
                acceleration: acceleration_b,
                density_rate: continuity_b + diffusion_b,
                axial: axial_b,
                viscous: viscous_b,
            },
        )
    }
}

/// The WCSPH scheme: viscosity model, equation of state and the leapfrog's last step.
pub struct Wcsph<'a, const D: usize> {
    pub terms: PairTerms<D>,
    pub eos: TaitEquationOfState,
    pub shifting: Option<ParticleShifting<D>>,
    /// The balanced start still to make (`wcsph.start = "balanced"`), and what it did.
    pub start: Option<BalancedStart<'a, D>>,
    balance: Option<BalanceReport>,
    previous_dt: f64,
}

impl<'a, const D: usize> Wcsph<'a, D> {
    /// The scheme of `config` for `physics` at the sound speed `sound_speed`
    /// ([`WcsphConfig::sound_speed`]), with the balanced start still to make, if any.
    pub fn new(
        config: &WcsphConfig,
        physics: SchemePhysics<D>,
        sound_speed: f64,
        start: Option<BalancedStart<'a, D>>,
    ) -> Self {
        let kernel = physics.params.kernel;
        let eos = TaitEquationOfState::new(physics.rest_density, sound_speed);
        // δ h c₀ from δ.
        let density_diffusion = config.density_diffusion * kernel.h() * eos.sound_speed;
        Wcsph {
            terms: PairTerms {
                pressure_gradient: config.pressure_gradient,
                artificial_stress: ArtificialStress::new(
                    config.artificial_stress,
                    &kernel,
                    physics.spacing,
                ),
                viscosity: physics.viscosity,
                params: physics.params,
                density_diffusion,
            },
            eos,
            shifting: physics.shifting,
            start,
            balance: None,
            previous_dt: 0.0,
        }
    }
}

impl<const D: usize> Scheme<D> for Wcsph<'_, D> {
    /// The balanced start, if asked for; its solver is released after it.
    fn start(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
    ) -> anyhow::Result<()> {
        let Some(mut start) = self.start.take() else {
            return Ok(());
        };
        let report = start.apply(comm, particles, view, &self.eos)?;
        if comm.rank() == 0 {
            log::info!(
                "balanced start: projection changed v by up to {:.3e}; pressure {:.4} to {:.4}, \
                 density within {:.3e} of rho0 (KSP {} + {} its)",
                report.max_projection_change,
                report.min_pressure,
                report.max_pressure,
                report.max_density_change,
                report.ksp_iterations[0],
                report.ksp_iterations[1]
            );
        }
        self.balance = Some(report);
        Ok(())
    }

    /// The start's pressure matrix needs rows, until the start is made.
    fn after_reorder(&mut self, comm: &SimpleCommunicator, particles: &mut Particles<D>) {
        if self.start.is_some() {
            crate::schemes::isph::number_rows(comm, particles);
        }
    }

    fn summary(&self) -> serde_json::Map<String, serde_json::Value> {
        let mut map = serde_json::Map::new();
        if let Some(report) = &self.balance {
            map.insert(
                "balanced_start".into(),
                serde_json::to_value(report).expect("a struct serialises"),
            );
        }
        map
    }

    fn advance(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &mut Particles<D>,
        view: &StepView,
        dt: f64,
    ) -> anyhow::Result<StepReport> {
        let shift = super::plan_shift(comm, self.shifting, particles, view.neighbors, dt);
        // 1. Equation of state for owned particles and ghosts alike.
        for (pressure, &density) in particles.pressure.iter_mut().zip(&particles.density) {
            *pressure = self.eos.pressure(density);
        }
        // 2. Rates at tⁿ, every pairwise term in one pass over the pairs (each once).
        let axial = particles.field_id(AXIAL_RATE.name);
        let rates = self.terms.rates(particles, view.neighbors, axial.is_some());
        // 3.-5. Kick, drift, synchronised prediction.
        let (previous, kick) = (self.previous_dt, 0.5 * (self.previous_dt + dt));
        let density_rate = particles
            .field_id(DENSITY_RATE.name)
            .expect("WCSPH declares its density rate");
        let mut max_acceleration = 0.0f64;
        // Σ m vⁿ·Πⁿ and the step's change of ½ Σ m |v|², for the energy budget.
        let (mut viscous_power, mut energy_change) = (0.0, 0.0);
        for (a, rate) in rates.iter().enumerate() {
            let half_density =
                particles.density[a] - 0.5 * previous * particles.field(density_rate)[a];
            let density = half_density + kick * rate.density_rate;
            particles.density[a] = density + 0.5 * dt * rate.density_rate;
            particles.field_mut(density_rate)[a] = rate.density_rate;
            if particles.boundary[a] {
                continue;
            }
            if let Some(axial) = axial {
                // The same leapfrog for w, with no pressure term.
                let half = particles.axial_velocity[a] - 0.5 * previous * particles.field(axial)[a];
                let kicked = half + kick * rate.axial;
                particles.axial_velocity[a] = kicked + 0.5 * dt * rate.axial;
                particles.field_mut(axial)[a] = rate.axial;
            }
            let half_velocity =
                particles.velocity[a] - particles.acceleration[a] * (0.5 * previous);
            let velocity = half_velocity + rate.acceleration * kick;
            particles.position[a] += velocity * dt;
            let (mass, old) = (particles.mass[a], particles.velocity[a]);
            particles.velocity[a] = velocity + rate.acceleration * (0.5 * dt);
            particles.acceleration[a] = rate.acceleration;
            viscous_power += mass * old.dot(&rate.viscous);
            energy_change +=
                0.5 * mass * (particles.velocity[a].norm_squared() - old.norm_squared());
            max_acceleration = max_acceleration.max(rate.acceleration.norm());
        }
        let [viscous_power, energy_change] = comm::sums(comm, [viscous_power, energy_change]);
        let stage_dissipation = StageDissipation {
            viscous: -viscous_power,
            pressure: viscous_power - energy_change / dt,
        };
        // 6. Particle shifting.
        // Collective only with shifting (the same on every rank: it is the case's).
        let max_shift = shift.map_or(0.0, |shift| comm::max(comm, shift.apply(particles)));
        self.previous_dt = dt;
        Ok(StepReport {
            max_acceleration: comm::max(comm, max_acceleration),
            max_shift,
            stage_dissipation: Some(stage_dissipation),
            ..StepReport::default()
        })
    }

    /// The half kick of the next step reaches back over the last step's Δt.
    fn resume(&mut self, last_dt: f64) {
        self.previous_dt = last_dt;
    }

    /// 0.2h: a WCSPH step moves particles by at most CFL·h·v/(c + v) ≈ h/90, so the lists
    /// last about nine steps.
    fn neighbor_skin(&self) -> f64 {
        NEIGHBOR_SKIN_IN_H * self.terms.params.kernel.h()
    }

    /// Each pair once, G computed in the one pass that needs it: one kernel evaluation
    /// per pair and step serves both particles.
    fn neighbor_pairs(&self) -> PairSet {
        PairSet::Once
    }
}

/// Skin of the reusable WCSPH neighbour lists, in units of h.
pub const NEIGHBOR_SKIN_IN_H: f64 = 0.2;
