//! Global flow diagnostics written every step (reduced over all ranks).
use crate::comm;
use crate::particles::Particles;
use mpi::topology::SimpleCommunicator;

/// Flow quantities of one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlowDiagnostics {
    /// Largest particle speed.
    pub vmax: f64,
    /// Eq. (17): y_V = Σ yᵢ|vᵢ| / Σ |vᵢ| over all particles (0 for fluid at rest).
    pub y_v: f64,
    /// ½ Σ mᵢ |vᵢ|².
    pub kinetic_energy: f64,
    /// Number of particles over all ranks.
    pub particles: usize,
}

/// Evaluates [`FlowDiagnostics`] over the owned particles of every rank (collective).
pub fn flow_diagnostics<const D: usize>(
    comm: &SimpleCommunicator,
    particles: &Particles<D>,
) -> FlowDiagnostics {
    let owned = particles.owned();
    let (mut vmax, mut weighted_y, mut speed_sum, mut energy) = (0.0f64, 0.0, 0.0, 0.0);
    for i in 0..owned {
        let speed = particles.velocity[i].norm();
        vmax = vmax.max(speed);
        let y = if D > 1 { particles.position[i][1] } else { 0.0 };
        weighted_y += y * speed;
        speed_sum += speed;
        energy += 0.5 * particles.mass[i] * speed * speed;
    }
    let [weighted_y, speed_sum, energy, count] =
        comm::sums(comm, [weighted_y, speed_sum, energy, owned as f64]);
    FlowDiagnostics {
        vmax: comm::max(comm, vmax),
        y_v: if speed_sum > 0.0 {
            weighted_y / speed_sum
        } else {
            0.0
        },
        kinetic_energy: energy,
        particles: count as usize,
    }
}
