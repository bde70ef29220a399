//! The wall as the unbounded plane's far field (`domain.wall = "far_field"`): the dummy
//! particles carry, and move with, the velocity that the fluid's current vorticity would
//! induce in the unbounded plane, from its multipole expansion about the origin
//! (z = x + i y, Vⱼ the particle volume, ωⱼ its SPH vorticity):
//!
//!   u − i v = 1/(2π i) Σₖ aₖ / zᵏ⁺¹,   aₖ = Σⱼ ωⱼ Vⱼ zⱼᵏ,   k = 0 … [`ORDER`],
//!
//! the Biot-Savart law of the particles' vorticity expanded in zⱼ/z (Greengard and Rokhlin
//! 1987), exact outside the vorticity up to the truncation (|zⱼ|/|z|)^(ORDER+1). a₀ is the
//! circulation, a₁ the dipole moment (the impulse, which the unbounded plane conserves),
//! a₂ follows the dipole's centroid.
//!
//! Why: the resting wall of the paper is impermeable, so the first projection cancels the
//! free-space field that crosses it by switching on the wall's image flow, of size μ/R²
//! (μ the dipole moment): at R = 20 it costs the dipole about 1% of vmax at once and a few
//! per cent of its speed (docs/validation.md, "The wall"). A boundary that moves with the
//! unbounded plane's flow and imposes its velocity leaves the flow inside it that of the
//! unbounded plane: what is left is the expansion's truncation, the lag of the vorticity
//! it is computed from (that of the step's start) and the discrete wall's slip (at R = 20,
//! by t = 14, together 0.1 points of the dipole's vmax at h/dx = 1.33 and 0.013 at 1.8
//! with shifting, against the resting wall's 1.6; docs/validation.md, "The far-field
//! wall"). The dummies move by Δt u (explicit Euler):
//! the field there is slow and smooth (|u| ≈ 0.005 at R = 20, about 0.07 over t = 14),
//! so the wall layer keeps its shape.
use super::Boundary;
use crate::parallel::comm;
use crate::physics::lattice::RingLattice;
use crate::physics::operators;
use crate::physics::particles::Particles;
use mpi::topology::SimpleCommunicator;
use nalgebra::{Complex, SVector};

/// The far-field wall of a disc: its dummy particles carry the far field of the fluid
/// whose kernel support does not reach them.
#[derive(Debug, Clone, Copy)]
pub struct FarFieldWall {
    /// The fluid within this radius is the far field's source
    /// ([`VorticityMoments::of_fluid`]).
    sources_radius: f64,
}

impl FarFieldWall {
    /// The wall of `lattice`'s dummy rings for a kernel of `support` radius.
    pub fn around(lattice: &RingLattice, support: f64) -> Self {
        FarFieldWall {
            sources_radius: lattice.wall_radius() - support,
        }
    }
}

impl<const D: usize> Boundary<D> for FarFieldWall {
    fn name(&self) -> &'static str {
        "far_field"
    }

    /// They move with the unbounded plane's flow.
    fn particles_rest(&self) -> bool {
        false
    }

    /// The far field is that of the vorticity at the step's start.
    fn needs_vorticity(&self) -> bool {
        true
    }

    /// This step's wall: the far field of the vorticity at its start. Imposed here, not
    /// when that vorticity was measured, so that a run resumed from a snapshot written
    /// then takes the same wall.
    fn before_step(&self, comm: &SimpleCommunicator, particles: &mut Particles<D>) {
        let moments = VorticityMoments::of_fluid(comm, particles, self.sources_radius);
        impose(particles, &moments);
    }

    fn after_step(&self, particles: &mut Particles<D>, dt: f64) {
        move_wall(particles, dt);
    }
}

/// The highest moment kept. From the dipole's vortices (|zⱼ| ≲ 5) to a wall at R = 20
/// the truncation is (5/20)⁹ ≈ 4·10⁻⁶ of the field there.
pub const ORDER: usize = 8;

/// The multipole moments aₖ = Σⱼ Γⱼ zⱼᵏ of a planar vorticity field about the origin.
#[derive(Debug, Clone, Copy)]
pub struct VorticityMoments([Complex<f64>; ORDER + 1]);

impl VorticityMoments {
    /// Of point vortices: (position, circulation Γⱼ).
    pub fn of_point_vortices(vortices: impl IntoIterator<Item = ([f64; 2], f64)>) -> Self {
        let mut moments = [Complex::new(0.0, 0.0); ORDER + 1];
        for ([x, y], circulation) in vortices {
            let z = Complex::new(x, y);
            let mut power = Complex::new(circulation, 0.0);
            for moment in moments.iter_mut() {
                *moment += power;
                power *= z;
            }
        }
        VorticityMoments(moments)
    }

    /// Of the fluid particles' vorticity (`particles.vorticity` of the owned fluid
    /// particles within `radius` of the origin, each weighted by its volume), summed over
    /// the ranks (collective).
    ///
    /// `radius` keeps out the fluid whose kernel support reaches the wall: there the SPH
    /// vorticity also measures the slip between the fluid and the dummies (a layer of
    /// |ω| ~ 10⁻⁴ at R = 20, which the unbounded flow has not), and counted it would feed
    /// back into the wall's own velocity (at nr = 48 it moves the wall's by 4%).
    pub fn of_fluid<const D: usize>(
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        radius: f64,
    ) -> Self {
        let local = Self::of_point_vortices(
            (0..particles.owned())
                .filter(|&a| !particles.boundary[a] && particles.position[a].norm() < radius)
                .map(|a| {
                    let x = &particles.position[a];
                    (
                        [x[0], x[1]],
                        particles.vorticity[a] * operators::volume(particles, a),
                    )
                }),
        );
        let mut words = [0.0; 2 * (ORDER + 1)];
        for (k, moment) in local.0.iter().enumerate() {
            (words[2 * k], words[2 * k + 1]) = (moment.re, moment.im);
        }
        let words = comm::sums(comm, words);
        VorticityMoments(std::array::from_fn(|k| {
            Complex::new(words[2 * k], words[2 * k + 1])
        }))
    }

    /// The velocity the vorticity induces at `x` in the unbounded plane (valid outside
    /// the vorticity: |x| above every |xⱼ| that carries some).
    pub fn velocity(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let inverse = Complex::new(x, y).inv();
        let mut power = inverse;
        let mut sum = Complex::new(0.0, 0.0);
        for moment in &self.0 {
            sum += moment * power;
            power *= inverse;
        }
        let conjugate_velocity = sum / Complex::new(0.0, 2.0 * std::f64::consts::PI);
        [conjugate_velocity.re, -conjugate_velocity.im]
    }
}

/// Sets every dummy particle's velocity, owned and ghost alike, to the far field of
/// `moments` at its position (ghosts too, so that no halo exchange is needed: every rank
/// holds the same moments).
pub fn impose<const D: usize>(particles: &mut Particles<D>, moments: &VorticityMoments) {
    assert!(D == 2, "the far-field wall is planar");
    for a in 0..particles.len() {
        if particles.boundary[a] {
            let x = &particles.position[a];
            let [u, v] = moments.velocity([x[0], x[1]]);
            particles.velocity[a] = SVector::<f64, D>::from_fn(|axis, _| [u, v][axis]);
        }
    }
}

/// Moves the owned dummy particles over `dt` with the velocity they carry.
pub fn move_wall<const D: usize>(particles: &mut Particles<D>, dt: f64) {
    for a in 0..particles.owned() {
        if particles.boundary[a] {
            let velocity = particles.velocity[a];
            particles.position[a] += velocity * dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Biot-Savart of point vortices, summed directly.
    fn direct(vortices: &[([f64; 2], f64)], [x, y]: [f64; 2]) -> [f64; 2] {
        vortices
            .iter()
            .fold([0.0, 0.0], |[u, v], &([xj, yj], gamma)| {
                let (dx, dy) = (x - xj, y - yj);
                let factor = gamma / (2.0 * std::f64::consts::PI * (dx * dx + dy * dy));
                [u - factor * dy, v + factor * dx]
            })
    }

    #[test]
    fn a_point_vortex_at_the_origin_turns_counterclockwise() {
        let moments =
            VorticityMoments::of_point_vortices([([0.0, 0.0], 2.0 * std::f64::consts::PI)]);
        let [u, v] = moments.velocity([2.0, 0.0]);
        assert!(u.abs() < 1e-15 && (v - 0.5).abs() < 1e-15, "{u} {v}");
    }

    #[test]
    fn the_expansion_matches_the_direct_sum_outside_the_vortices() {
        // A dipole displaced from the origin, with a third weak vortex: every moment
        // matters.
        let vortices = [([2.1, -1.4], 3.0), ([-1.9, -1.6], -3.0), ([0.3, 0.8], 0.2)];
        let moments = VorticityMoments::of_point_vortices(vortices);
        // a₀ the circulation, a₁ the dipole moment.
        assert!((moments.0[0].re - 0.2).abs() < 1e-14 && moments.0[0].im == 0.0);
        let (mx, my) = (moments.0[1].re, moments.0[1].im);
        assert!((mx - (3.0 * 2.1 + 3.0 * 1.9 + 0.2 * 0.3)).abs() < 1e-13);
        assert!((my - (-3.0 * 1.4 + 3.0 * 1.6 + 0.2 * 0.8)).abs() < 1e-13);
        // The terms left out, k > ORDER, of Γⱼ/(z - zⱼ) = Γⱼ Σₖ zⱼᵏ/zᵏ⁺¹ sum to at most
        // Σⱼ |Γⱼ|/(2π|z|) ρⱼ^(ORDER+1)/(1 - ρⱼ), ρⱼ = |zⱼ|/|z|: 4.1e-10 at |z| = 20, a
        // bound the expansion must meet (measured: 3.2e-10 at worst, 9e-8 of the field).
        let radius = 20.0;
        let bound: f64 = vortices
            .iter()
            .map(|&([xj, yj], gamma)| {
                let rho = xj.hypot(yj) / radius;
                gamma.abs() / (2.0 * std::f64::consts::PI * radius) * rho.powi(ORDER as i32 + 1)
                    / (1.0 - rho)
            })
            .sum();
        assert!(bound < 5e-10, "{bound}");
        for angle in [0.0, 0.7, 2.0, 3.5, 5.1] {
            let x = [radius * f64::cos(angle), radius * f64::sin(angle)];
            let (expanded, exact) = (moments.velocity(x), direct(&vortices, x));
            let error = (expanded[0] - exact[0]).hypot(expanded[1] - exact[1]);
            assert!(
                error <= bound + 1e-15,
                "at {x:?}: {expanded:?} against {exact:?}, error {error:e} above {bound:e}"
            );
        }
    }

    #[test]
    fn the_wall_carries_the_field_and_moves_with_it() {
        let mut particles = Particles::<2>::from_particles((0..3).map(|k| {
            let mut particle = crate::physics::particles::Particle::at_rest(
                k,
                SVector::<f64, 2>::new(10.0 + k as f64, 0.0),
                1.0,
                1.0,
            );
            particle.boundary = k > 0;
            particle
        }));
        let moments = VorticityMoments::of_point_vortices([([0.0, 0.0], 1.0)]);
        impose(&mut particles, &moments);
        assert_eq!(
            particles.velocity[0],
            SVector::<f64, 2>::zeros(),
            "fluid untouched"
        );
        let expected = 1.0 / (2.0 * std::f64::consts::PI * 11.0);
        assert!((particles.velocity[1][1] - expected).abs() < 1e-15);
        move_wall(&mut particles, 2.0);
        assert!((particles.position[1][1] - 2.0 * expected).abs() < 1e-15);
        assert_eq!(particles.position[0][1], 0.0);
    }
}
