//! Global flow diagnostics written every step (reduced over all ranks).
use crate::parallel::comm;
use crate::physics::flows::ExactFlow;
use crate::physics::lattice::Lattice;
use crate::physics::particles::Particles;
use mpi::topology::SimpleCommunicator;
use nalgebra::SVector;

/// Flow quantities of one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlowDiagnostics {
    /// Largest fluid particle speed; +∞ if any speed (a dummy's too) is not finite (NaN
    /// included), so that a blow-up cannot hide behind `f64::max`, which ignores NaN.
    pub vmax: f64,
    /// Eq. (17): y_V = Σ yᵢ|vᵢ| / Σ |vᵢ| over the fluid particles (0 for fluid at rest).
    pub y_v: f64,
    /// ½ Σ mᵢ |vᵢ|² of the fluid particles' in-plane velocity.
    pub kinetic_energy: f64,
    /// Largest |w| of the axial velocity over the fluid particles, and their axial
    /// momentum Σ mᵢ wᵢ (per unit length; ρ₀ ∫ w dA). The pair terms of the viscous
    /// models are antisymmetric for equal densities (ISPH; WCSPH's Morris term for any),
    /// so it changes only by the viscous flux through the wall.
    pub max_axial_velocity: f64,
    pub axial_momentum: f64,
    /// Number of particles over all ranks.
    pub particles: usize,
}

/// One rank's share of [`FlowDiagnostics`], before the reduction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct LocalSums {
    vmax: f64,
    weighted_y: f64,
    speed_sum: f64,
    energy: f64,
    max_axial: f64,
    axial_momentum: f64,
}

/// Sums over the owned particles of this rank.
fn local_sums<const D: usize>(particles: &Particles<D>) -> LocalSums {
    let mut sums = LocalSums::default();
    for i in 0..particles.owned() {
        let speed = particles.velocity[i].norm();
        if !speed.is_finite() {
            sums.vmax = f64::INFINITY;
        }
        // The dummies carry the wall's velocity (zero, or the far field), not the flow's.
        if particles.boundary[i] {
            continue;
        }
        sums.vmax = sums.vmax.max(speed);
        let y = if D > 1 { particles.position[i][1] } else { 0.0 };
        sums.weighted_y += y * speed;
        sums.speed_sum += speed;
        sums.energy += 0.5 * particles.mass[i] * speed * speed;
        let w = particles.axial_velocity[i];
        sums.max_axial = sums.max_axial.max(w.abs());
        sums.axial_momentum += w * particles.mass[i];
    }
    sums
}

/// Evaluates [`FlowDiagnostics`] over the owned particles of every rank (collective).
pub fn flow_diagnostics<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &Particles<D>,
) -> FlowDiagnostics {
    let local = local_sums(particles);
    let [weighted_y, speed_sum, energy, axial_momentum, count] = comm::sums(
        comm,
        [
            local.weighted_y,
            local.speed_sum,
            local.energy,
            local.axial_momentum,
            particles.owned() as f64,
        ],
    );
    FlowDiagnostics {
        vmax: comm::max(comm, local.vmax),
        y_v: if speed_sum > 0.0 {
            weighted_y / speed_sum
        } else {
            0.0
        },
        kinetic_energy: energy,
        max_axial_velocity: comm::max(comm, local.max_axial),
        axial_momentum,
        particles: count as usize,
    }
}

/// The errors of the velocity against a flow's exact solution, |v| and |vₑ| over the
/// fluid particles, vₑ the exact velocity at the particle's position (PySPH's L1; its
/// own L∞ is the peak speed's error, which `vmax` gives):
/// L∞ = maxᵢ ||vᵢ| - |vₑ|| / maxᵢ |vₑ|, L1 = meanᵢ ||vᵢ| - |vₑ|| / meanᵢ |vₑ|.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExactErrors {
    pub linf: f64,
    pub l1: f64,
    /// The exact solution's kinetic energy.
    pub kinetic_energy: f64,
}

/// [`ExactErrors`] of the owned fluid particles of every rank at time `t` (collective).
pub fn exact_errors<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &Particles<D>,
    exact: &dyn ExactFlow,
    t: f64,
) -> ExactErrors {
    let (mut largest_error, mut largest_exact) = (0.0f64, 0.0f64);
    let (mut error_sum, mut exact_sum) = (0.0, 0.0);
    for i in (0..particles.owned()).filter(|&i| !particles.boundary[i]) {
        let x = SVector::<f64, 2>::from_fn(|axis, _| particles.position[i][axis]);
        let v = SVector::<f64, 2>::from_fn(|axis, _| particles.velocity[i][axis]);
        let speed = exact.velocity(x, t).norm();
        let error = (v.norm() - speed).abs();
        largest_error = largest_error.max(error);
        largest_exact = largest_exact.max(speed);
        error_sum += error;
        exact_sum += speed;
    }
    let [error_sum, exact_sum] = comm::sums(comm, [error_sum, exact_sum]);
    ExactErrors {
        linf: comm::max(comm, largest_error) / comm::max(comm, largest_exact),
        l1: error_sum / exact_sum,
        kinetic_energy: exact.kinetic_energy(t),
    }
}

/// Vorticity measures of one instant, from the particles' `vorticity` (fluid particles
/// only: the dummies' vorticity is the wall's, not the flow's), each a sum of ωᵢ Vᵢ
/// standing for the area integral, Vᵢ = mᵢ/ρᵢ.
///
/// The circulation and the centroid are taken over the inner disc r < R/2 (`region`),
/// away from the no-slip wall: its vorticity layer (the jump from the flow's speed to the
/// dummies' zero) is thin but lies at r ≈ R, where the centroid's lever arm is largest;
/// over the whole half plane it moves x_c of the R = 20 dipole from 2.01 to 1.56 at
/// t = 0. The vortices (core radius 1, at |x| ≤ 2.2, |y| ≤ 2) hold all but e^{-64} of
/// their vorticity there for R ≥ 20.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VorticityDiagnostics {
    /// Circulation of the inner half disc x > 0, r < R/2: Γ₊ = Σ ωᵢ Vᵢ over it.
    pub circulation: f64,
    /// Vorticity centroid of the same half disc: Σ (xᵢ, yᵢ) ωᵢ Vᵢ / Γ₊ (0 when Γ₊ = 0):
    /// where the vortex of that half is; `y_c` is where the dipole is.
    pub x_c: f64,
    pub y_c: f64,
    /// Enstrophy ½ Σ ωᵢ² Vᵢ over all fluid particles; a viscous flow in a no-slip
    /// container loses kinetic energy at dE/dt = -2ν × enstrophy.
    pub enstrophy: f64,
}

/// Evaluates [`VorticityDiagnostics`] over the owned particles of every rank
/// (collective). The half plane is that of the first axis, the centroid's y the second;
/// the circulation and centroid count the particles within `region` of the origin.
pub fn vorticity_diagnostics<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &Particles<D>,
    region: f64,
) -> VorticityDiagnostics {
    let mut local = [0.0; 4];
    for i in 0..particles.owned() {
        if particles.boundary[i] {
            continue;
        }
        let (omega, volume) = (
            particles.vorticity[i],
            particles.mass[i] / particles.density[i],
        );
        let x = particles.position[i];
        local[3] += 0.5 * omega * omega * volume;
        if x[0] > 0.0 && x.norm_squared() < region * region {
            local[0] += omega * volume;
            local[1] += x[0] * omega * volume;
            local[2] += x[1] * omega * volume;
        }
    }
    let [circulation, x_moment, y_moment, enstrophy] = comm::sums(comm, local);
    let centroid = |moment: f64| {
        if circulation != 0.0 {
            moment / circulation
        } else {
            0.0
        }
    };
    VorticityDiagnostics {
        circulation,
        x_c: centroid(x_moment),
        y_c: centroid(y_moment),
        enstrophy,
    }
}

/// Relative rise of the kinetic energy above its lowest earlier value beyond which a run
/// is said to gain energy: an unforced viscous flow only loses it, so a sustained rise is
/// numerical (particle-scale noise feeding the flow, say), though far from a blow-up.
pub const ENERGY_GAIN_TOLERANCE: f64 = 1e-3;

/// A rise of the kinetic energy above its lowest earlier value (see
/// [`ENERGY_GAIN_TOLERANCE`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EnergyGain {
    /// When the energy was lowest, and the output time at which it stood more than the
    /// tolerance above that.
    pub from_time: f64,
    pub to_time: f64,
    /// E(to_time)/E(from_time) - 1.
    pub relative_rise: f64,
}

/// Watches the kinetic energy step by step for a rise above its lowest value so far,
/// checked at the output times: a quick rise within one interval and a slow one over
/// many are caught alike.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyWatch {
    /// (time, energy) of the lowest energy so far.
    lowest: (f64, f64),
}

impl EnergyWatch {
    /// Starting from `lowest`, the (time, energy) of the lowest energy so far.
    pub fn new(lowest: (f64, f64)) -> Self {
        EnergyWatch { lowest }
    }

    /// Takes in the energy of a step.
    pub fn observe(&mut self, time: f64, energy: f64) {
        if energy < self.lowest.1 {
            self.lowest = (time, energy);
        }
    }

    /// The rise of `energy` at `time` above the lowest energy so far, if it exceeds
    /// [`ENERGY_GAIN_TOLERANCE`].
    pub fn gain(&self, time: f64, energy: f64) -> Option<EnergyGain> {
        let (from_time, before) = self.lowest;
        let relative_rise = energy / before - 1.0;
        (before > 0.0 && relative_rise > ENERGY_GAIN_TOLERANCE).then_some(EnergyGain {
            from_time,
            to_time: time,
            relative_rise,
        })
    }
}

/// The scheme's own loss of kinetic energy (what it removed beyond viscosity's 2ν∫Z dt)
/// above which a run warns, as a multiple of the viscous loss: beyond it the scheme, not
/// the physics, decides how the flow decays.
pub const OWN_DISSIPATION_FACTOR: f64 = 1.0;

/// Below this share of E(0), the scheme's own loss is not warned about whatever its
/// ratio to the viscous loss: early in a run both are small, and ISPH's first projection
/// removes the part of a free-space initial field that the wall does not admit (1.35% of
/// E(0) by t = 0.3 for the dipole at nr = 32, against viscosity's 0.77%), a start-up
/// loss rather than the scheme's dissipation.
pub const OWN_DISSIPATION_FLOOR: f64 = 0.02;

/// The kinetic energy a run lost from t = 0 to `time`, and how: the viscous share
/// 2ν∫Z dt (trapezoidal over the vorticity measurements) and the rest, the scheme's own
/// dissipation (with WCSPH also the energy held in compression at `time`). Shares of
/// E(0).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EnergyBudget {
    pub time: f64,
    /// 1 − E(t)/E(0).
    pub lost: f64,
    /// 2ν∫Z dt / E(0).
    pub viscous: f64,
    /// `lost − viscous`.
    pub scheme: f64,
}

impl EnergyBudget {
    /// The budget at `time` of a run that started with `initial` and holds `energy`,
    /// viscosity having taken `viscous_loss`.
    pub fn new(time: f64, initial: f64, energy: f64, viscous_loss: f64) -> Self {
        let lost = 1.0 - energy / initial;
        let viscous = viscous_loss / initial;
        EnergyBudget {
            time,
            lost,
            viscous,
            scheme: lost - viscous,
        }
    }

    /// Whether the scheme's own loss exceeds [`OWN_DISSIPATION_FACTOR`] times the
    /// viscous one (and [`OWN_DISSIPATION_FLOOR`]).
    pub fn scheme_dominates(&self) -> bool {
        self.scheme > OWN_DISSIPATION_FLOOR && self.scheme > OWN_DISSIPATION_FACTOR * self.viscous
    }
}

/// The first owned particle (by id) in a state no flow reaches, and why: a non-finite
/// value in any field, a non-positive density or volume, or a fluid particle that left
/// the `lattice`'s domain (for the ring lattice: beyond its outermost ring, outside the
/// wall).
pub fn impossible_particle<const D: usize>(
    particles: &Particles<D>,
    lattice: &dyn Lattice<D>,
) -> Option<String> {
    let why = |i: usize| -> Option<&'static str> {
        if !particles.is_finite(i) {
            Some("a non-finite value")
        } else if particles.density[i] <= 0.0 || particles.mass[i] <= 0.0 {
            Some("a non-positive density or volume")
        } else if !particles.boundary[i] && !lattice.holds(&particles.position[i]) {
            Some("it left the domain, beyond the wall")
        } else {
            None
        }
    };
    (0..particles.owned())
        .filter_map(|i| why(i).map(|reason| (particles.id[i], i, reason)))
        .min_by_key(|&(id, _, _)| id)
        .map(|(id, i, reason)| {
            format!(
                "particle {id} at {:?}: {reason} (density {:e}, velocity {:?})",
                particles.position[i].as_slice(),
                particles.density[i],
                particles.velocity[i].as_slice()
            )
        })
}

/// Kinetic energy, as a multiple of the initial one, beyond which a run has blown up.
/// The flows here are unforced, so viscosity only takes energy away (WCSPH trades a
/// little with compression, ISPH none); growing tenfold, it has come from an instability
/// (a fixed `time.dt` above the stability limits, say), not from the flow.
pub const ENERGY_GROWTH_LIMIT: f64 = 10.0;

/// Why the flow has blown up, if it has: a non-finite velocity anywhere, or a kinetic
/// energy above [`ENERGY_GROWTH_LIMIT`] times `initial_energy` (not tested for a fluid
/// that starts at rest).
pub fn blow_up(flow: &FlowDiagnostics, initial_energy: f64) -> Option<String> {
    if !(flow.vmax.is_finite() && flow.kinetic_energy.is_finite()) {
        return Some("non-finite velocity".to_string());
    }
    if initial_energy > 0.0 && flow.kinetic_energy > ENERGY_GROWTH_LIMIT * initial_energy {
        return Some(format!(
            "kinetic energy {:.3e}, more than {ENERGY_GROWTH_LIMIT} times the initial \
             {initial_energy:.3e} (vmax {:.3e}), though viscosity only dissipates",
            flow.kinetic_energy, flow.vmax
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_particles_are_named_by_id() {
        let mut particles = Particles::from_particles((0..4).map(|k| {
            crate::physics::particles::Particle::at_rest(
                10 + k,
                nalgebra::SVector::<f64, 2>::new(k as f64, 0.0),
                1.0,
                1.0,
            )
        }));
        // A disc of radius 5.
        let lattice = crate::physics::lattice::RingLattice {
            radius: 5.0,
            rings: 10,
            boundary_rows: 3,
        };
        assert_eq!(impossible_particle(&particles, &lattice), None);
        particles.position[3][0] = 6.0;
        let outside = impossible_particle(&particles, &lattice).expect("outside");
        assert!(outside.starts_with("particle 13 ") && outside.contains("left the domain"));
        particles.density[2] = 0.0;
        particles.velocity[1][1] = f64::NAN;
        let first = impossible_particle(&particles, &lattice).expect("several");
        assert!(
            first.starts_with("particle 11 ") && first.contains("non-finite"),
            "{first}"
        );
        particles.boundary[3] = true;
        particles.velocity[1][1] = 0.0;
        let density = impossible_particle(&particles, &lattice).expect("density");
        assert!(density.starts_with("particle 12 ") && density.contains("non-positive"));
    }

    #[test]
    fn an_energy_rise_above_the_lowest_energy_is_a_gain_quick_or_slow() {
        let watch = EnergyWatch::new((1.0, 2.0));
        assert_eq!(watch.gain(2.0, 1.999), None);
        assert_eq!(watch.gain(2.0, 2.001), None);
        let gain = watch.gain(2.0, 2.01).expect("a gain");
        assert_eq!((gain.from_time, gain.to_time), (1.0, 2.0));
        assert!((gain.relative_rise - 0.005).abs() < 1e-12);
        assert_eq!(
            EnergyWatch::new((0.0, 0.0)).gain(1.0, 1e-9),
            None,
            "fluid at rest"
        );
        // A slow rise, 0.04% an interval for twelve intervals after a fall: no interval
        // rises by 0.1%, the rise above the low does from the third interval on.
        let mut watch = EnergyWatch::new((0.0, 2.3));
        watch.observe(1.0, 2.29);
        let mut energy = 2.29;
        let first = (2..14).find_map(|t| {
            energy *= 1.0004;
            watch.observe(t as f64, energy);
            watch.gain(t as f64, energy)
        });
        let gain = first.expect("the slow rise is a gain");
        assert_eq!((gain.from_time, gain.to_time), (1.0, 4.0));
    }
    use crate::physics::particles::Particle;
    use nalgebra::SVector;

    fn moving(vx: f64, y: f64) -> Particle<2> {
        Particle {
            position: SVector::<f64, 2>::new(0.0, y),
            velocity: SVector::<f64, 2>::new(vx, 0.0),
            density: 1.0,
            mass: 2.0,
            pressure: 0.0,
            id: 0,
            boundary: false,
            acceleration: SVector::zeros(),
            vorticity: 0.0,
            axial_velocity: 0.0,
        }
    }

    #[test]
    fn sums_weigh_heights_by_speed() {
        let particles = Particles::from_particles([moving(1.0, 2.0), moving(-3.0, -1.0)]);
        let sums = local_sums(&particles);
        assert_eq!(sums.vmax, 3.0);
        assert_eq!(sums.weighted_y, 2.0 - 3.0);
        assert_eq!(sums.speed_sum, 4.0);
        assert_eq!(sums.energy, 1.0 + 9.0);
    }

    #[test]
    fn a_nan_velocity_makes_vmax_infinite_wherever_it_is() {
        for at in 0..3 {
            let mut list = vec![moving(1.0, 0.0), moving(2.0, 0.0), moving(0.5, 0.0)];
            list[at].velocity.x = f64::NAN;
            let sums = local_sums(&Particles::from_particles(list));
            assert_eq!(sums.vmax, f64::INFINITY, "NaN at {at}");
        }
    }

    #[test]
    fn blow_up_is_non_finite_speed_or_tenfold_energy() {
        let flow = |vmax: f64, kinetic_energy: f64| FlowDiagnostics {
            vmax,
            kinetic_energy,
            ..Default::default()
        };
        assert_eq!(blow_up(&flow(0.5, 2.0), 2.1), None);
        // Energy may grow a little (WCSPH compression), not tenfold.
        assert_eq!(blow_up(&flow(0.6, 20.0), 2.1), None);
        assert!(blow_up(&flow(7e4, 4.6e10), 2.1)
            .unwrap()
            .contains("kinetic energy"));
        assert!(blow_up(&flow(f64::INFINITY, 1.0), 2.1)
            .unwrap()
            .contains("non-finite"));
        assert!(blow_up(&flow(1.0, f64::NAN), 2.1).is_some());
        // Fluid at rest: only the finiteness test.
        assert_eq!(blow_up(&flow(1e-14, 1e-28), 0.0), None);
    }

    #[test]
    fn the_budget_splits_the_loss_into_viscous_and_own_shares() {
        // E(0) = 2, E = 1.8: 10% lost; viscosity took 0.05 = 2.5%, the scheme 7.5%.
        let budget = EnergyBudget::new(14.0, 2.0, 1.8, 0.05);
        assert!((budget.lost - 0.1).abs() < 1e-15);
        assert!((budget.viscous - 0.025).abs() < 1e-15);
        assert!((budget.scheme - 0.075).abs() < 1e-15);
        assert!(budget.scheme_dominates());
        // The scheme's loss below the viscous one, and one above it but below the floor
        // (1.5% against 0.5%).
        assert!(!EnergyBudget::new(14.0, 2.0, 1.8, 0.12).scheme_dominates());
        assert!(!EnergyBudget::new(1.0, 2.0, 1.96, 0.01).scheme_dominates());
    }
}
