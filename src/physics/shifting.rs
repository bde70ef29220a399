//! Particle shifting: a small displacement of each fluid particle down the gradient of
//! the particle concentration, which keeps the distribution ordered where the flow's
//! shear would otherwise leave clumps and voids (the particle-scale noise that the
//! physical viscosity hides at Re = 100 and no longer does at Re = 5000).
//!
//! Fickian form of Lind et al. (2012), "Incompressible smoothed particle hydrodynamics
//! for free-surface flows: a generalised diffusion-based algorithm for stability and
//! validations for impulsive flows and propagating waves", J. Comput. Phys. 231, eq.
//! (21)-(24), with the diffusion coefficient of Skillen et al. (2013), Comput. Methods
//! Appl. Mech. Engrg. 265, eq. (13):
//!
//!   δrₐ = -A h |vₐ| Δt ∇Cₐ,   ∇Cₐ = Σᵦ Vᵦ ∇ₐWₐᵦ,
//!
//! so a particle shifts in proportion to the distance it travels (nothing in fluid at
//! rest, whatever Δt), by a fraction A h|∇C| of it. Each shift is capped at
//! [`MAX_SHIFT_IN_H`] h. The fields a particle carries are then moved with it to first
//! order, φₐ ← φₐ + ∇φₐ·δrₐ (velocity, axial velocity, density), with the corrected
//! gradient of [`crate::physics::operators::velocity_gradient`], so that shifting moves the
//! particles and not the flow.
//!
//! In a step the shift is planned from the step's start (xⁿ and its neighbour lists,
//! the same sums every other term uses) and applied after the scheme's own update: the
//! positions xⁿ⁺¹ gain δrₐ and the fields their Taylor correction (their gradients at
//! xⁿ, an O(Δt δr) difference from those at xⁿ⁺¹). Dummy particles neither shift nor
//! change, but take part in ∇C, which keeps fluid particles off the wall.
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::NeighborList;
use crate::physics::operators::{correction_inverse, correction_term, sum_over_neighbors, volume};
use crate::physics::particles::Particles;
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Which shifting to apply (`sph.shifting`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShiftingKind {
    /// No shifting: the paper's schemes.
    #[default]
    None,
    /// Fickian shifting, δr = -A h |v| Δt ∇C.
    Fickian,
    /// Fickian shifting at the flow's largest speed U, δr = -A h U Δt ∇C, as in the
    /// shifting of Xu, Stansby and Laurence (2009), J. Comput. Phys. 228, 6703, eq. (20),
    /// whose displacement scale is U_max Δt: it keeps shifting where the flow stagnates,
    /// the hyperbolic points of the Taylor-Green vortex where a Lagrangian lattice
    /// stretches into lines and |v| vanishes.
    FickianLargestSpeed,
}

/// Largest shift of one particle in one step, in units of h: six times the largest the
/// Re = 5000 dipole asks for (0.017h at nr = 186), it bounds the shift only where ∇C is
/// large, a particle pressed against another, so that no step moves one across a
/// neighbour's place (Δp = h/1.33).
pub const MAX_SHIFT_IN_H: f64 = 0.1;

/// The shifting of one run: its coefficient and kernel.
#[derive(Debug, Clone, Copy)]
pub struct ParticleShifting<const D: usize> {
    /// A of δr = -A h |v| Δt ∇C (`sph.shifting_coefficient`).
    pub coefficient: f64,
    pub kernel: Kernel<D>,
    /// The flow's largest speed in place of each particle's own.
    pub at_largest_speed: bool,
}

/// One particle's sums: ∇C, the position moment M = Σ Vᵦ (xᵦ - xₐ) ⊗ ∇ₐWₐᵦ and the
/// differences of the fields it corrects.
#[derive(Debug, Clone, Copy)]
struct ShiftSums<const D: usize> {
    concentration: SVector<f64, D>,
    position: SMatrix<f64, D, D>,
    velocity: SMatrix<f64, D, D>,
    axial: SVector<f64, D>,
    density: SVector<f64, D>,
}

impl<const D: usize> std::ops::AddAssign for ShiftSums<D> {
    fn add_assign(&mut self, other: Self) {
        self.concentration += other.concentration;
        self.position += other.position;
        self.velocity += other.velocity;
        self.axial += other.axial;
        self.density += other.density;
    }
}

/// A planned shift: each owned particle's displacement and the change of its fields.
#[derive(Debug, Clone, Default)]
pub struct Shift<const D: usize> {
    h: f64,
    displacement: Vec<SVector<f64, D>>,
    velocity: Vec<SVector<f64, D>>,
    axial: Vec<f64>,
    density: Vec<f64>,
}

impl<const D: usize> ParticleShifting<D> {
    /// The shifting of `kind` with coefficient A (`sph.shifting`,
    /// `sph.shifting_coefficient`), if any.
    pub fn of_kind(kind: ShiftingKind, coefficient: f64, kernel: Kernel<D>) -> Option<Self> {
        match kind {
            ShiftingKind::None => None,
            ShiftingKind::Fickian | ShiftingKind::FickianLargestSpeed => Some(ParticleShifting {
                coefficient,
                kernel,
                at_largest_speed: kind == ShiftingKind::FickianLargestSpeed,
            }),
        }
    }

    /// Plans the shift of every owned fluid particle over a step of `dt` from the current
    /// positions and fields (ghosts included) and the lists valid for them;
    /// `largest_speed` is the flow's (read with [`ParticleShifting::at_largest_speed`]).
    pub fn plan(
        &self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        dt: f64,
        largest_speed: f64,
    ) -> Shift<D> {
        let (v, w, rho) = (
            &particles.velocity,
            &particles.axial_velocity,
            &particles.density,
        );
        let zero = ShiftSums {
            concentration: SVector::zeros(),
            position: SMatrix::zeros(),
            velocity: SMatrix::zeros(),
            axial: SVector::zeros(),
            density: SVector::zeros(),
        };
        let sums = sum_over_neighbors(particles, neighbors, &self.kernel, zero, |pair| {
            let (a, b) = (pair.a, pair.b);
            let gradient = pair.kernel_gradient() * volume(particles, b);
            ShiftSums {
                concentration: gradient,
                position: correction_term(particles, pair),
                velocity: (v[b] - v[a]) * gradient.transpose(),
                axial: gradient * (w[b] - w[a]),
                density: gradient * (rho[b] - rho[a]),
            }
        });
        let h = self.kernel.h();
        let owned = particles.owned();
        let mut shift = Shift {
            h,
            displacement: vec![SVector::zeros(); owned],
            velocity: vec![SVector::zeros(); owned],
            axial: vec![0.0; owned],
            density: vec![0.0; owned],
        };
        for (a, sum) in sums.iter().enumerate().take(owned) {
            if particles.boundary[a] {
                continue;
            }
            let speed = if self.at_largest_speed {
                largest_speed
            } else {
                v[a].norm()
            };
            let mut displacement = -sum.concentration * (self.coefficient * h * speed * dt);
            let length = displacement.norm();
            if length > MAX_SHIFT_IN_H * h {
                displacement *= MAX_SHIFT_IN_H * h / length;
            }
            // Corrected gradients: (Σ Vᵦ (φᵦ - φₐ) ⊗ ∇ₐWₐᵦ) M⁻¹, exact for linear fields.
            let moved = correction_inverse(&sum.position) * displacement;
            shift.displacement[a] = displacement;
            shift.velocity[a] = sum.velocity * moved;
            shift.axial[a] = sum.axial.dot(&moved);
            shift.density[a] = sum.density.dot(&moved);
        }
        shift
    }
}

impl<const D: usize> Shift<D> {
    /// Moves the owned particles by the planned shift and corrects their fields; returns
    /// the largest shift of this rank in units of h.
    pub fn apply(&self, particles: &mut Particles<D>) -> f64 {
        for a in 0..self.displacement.len() {
            particles.position[a] += self.displacement[a];
            particles.velocity[a] += self.velocity[a];
            particles.axial_velocity[a] += self.axial[a];
            particles.density[a] += self.density[a];
        }
        self.largest() / self.h
    }

    /// Largest displacement of this shift on this rank.
    pub fn largest(&self) -> f64 {
        self.displacement
            .iter()
            .map(|d| d.norm())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::neighbors::{CellGrid, PairSet};
    use crate::physics::particles::Particle;

    const SPACING: f64 = 0.1;

    /// A square lattice of fluid particles in [-1, 1]² with `velocity(x)` and
    /// `axial(x)`, one of them displaced by `offset`.
    fn lattice(
        velocity: impl Fn(SVector<f64, 2>) -> SVector<f64, 2>,
        axial: impl Fn(SVector<f64, 2>) -> f64,
        offset: SVector<f64, 2>,
    ) -> (Particles<2>, usize) {
        let mut list = Vec::new();
        let n = 21;
        let mut centre = 0;
        for i in 0..n {
            for j in 0..n {
                let mut x =
                    SVector::<f64, 2>::new(-1.0 + SPACING * i as f64, -1.0 + SPACING * j as f64);
                if i == n / 2 && j == n / 2 {
                    x += offset;
                    centre = list.len();
                }
                let mut particle = Particle::at_rest((i * n + j) as u64, x, 1.0, SPACING * SPACING);
                particle.velocity = velocity(x);
                particle.axial_velocity = axial(x);
                list.push(particle);
            }
        }
        (Particles::from_particles(list), centre)
    }

    fn lists(particles: &Particles<2>, kernel: &Kernel<2>) -> NeighborList {
        let grid = CellGrid::new(
            SVector::<f64, 2>::new(-1.5, -1.5),
            SVector::<f64, 2>::new(1.5, 1.5),
            kernel.support_radius(),
        );
        NeighborList::build_with_skin(
            &grid,
            kernel,
            &particles.position,
            particles.owned(),
            0.0,
            PairSet::Both,
        )
    }

    /// ∇C of a particle displaced by `offset` from a site of the infinite square lattice
    /// (spacing [`SPACING`], volumes Δp², h = `h`), from the Gaussian alone. With the
    /// untruncated W = e^{-r²/h²}/(πh²), the sum over every site of Vᵦ W(x - xᵦ) is
    /// S(x) = Σₘ Ŵ(2πm/Δp) e^{2πi m·x/Δp} = 1 + 2e^{-π²(h/Δp)²} (cos 2πx/Δp + cos 2πy/Δp),
    /// to terms of size e^{-2π²(h/Δp)²} (Poisson summation, Ŵ(k) = e^{-k²h²/4}); the
    /// particle's own site is not a neighbour, and the kernel is W cut at 3h and
    /// renormalised by 1/(1 - e^{-9}), so
    ///
    ///   ∇C = (∇S(δ) - Vₐ∇W(δ) - Σ' Vᵦ∇W(δ - xᵦ)) / (1 - e^{-9}),
    ///
    /// Σ' over the sites at 3h or more from the particle (to 8h; W < e^{-64} beyond).
    fn displaced_concentration_gradient(offset: SVector<f64, 2>, h: f64) -> SVector<f64, 2> {
        let (dp, h2) = (SPACING, h * h);
        let pi = std::f64::consts::PI;
        let gradient = |r: SVector<f64, 2>| {
            r * (-2.0 / h2 * (-r.norm_squared() / h2).exp() / (pi * h2) * dp * dp)
        };
        let ripple = -(4.0 * pi / dp) * (-(pi * h / dp).powi(2)).exp();
        let lattice_sum = SVector::<f64, 2>::new(
            ripple * (2.0 * pi * offset[0] / dp).sin(),
            ripple * (2.0 * pi * offset[1] / dp).sin(),
        );
        let n = (8.0 * h / dp).ceil() as i64 + 1;
        let mut beyond = SVector::<f64, 2>::zeros();
        for i in -n..=n {
            for j in -n..=n {
                let r = offset - SVector::<f64, 2>::new(i as f64 * dp, j as f64 * dp);
                if r.norm() >= 3.0 * h {
                    beyond += gradient(r);
                }
            }
        }
        (lattice_sum - gradient(offset) - beyond) / (1.0 - (-9.0f64).exp())
    }

    #[test]
    fn a_displaced_particle_is_pushed_back_towards_its_lattice_site() {
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 1.33 * SPACING);
        let offset = SVector::<f64, 2>::new(0.02, -0.01);
        let uniform = |_| SVector::<f64, 2>::new(1.0, 0.0);
        let (particles, centre) = lattice(uniform, |_| 0.0, offset);
        let neighbors = lists(&particles, &kernel);
        let shifting = ParticleShifting {
            coefficient: 2.0,
            kernel,
            at_largest_speed: false,
        };
        let dt = 0.01;
        let shift = shifting.plan(&particles, &neighbors, dt, 0.0);
        let displacement = shift.displacement[centre];
        // δr = -A h |v| Δt ∇C with ∇C from the Gaussian alone: the missing site's
        // -Vₐ∇W(δ), which points along the offset, is nearly all of it (0.02% is the
        // sites at the cut), so the particle moves back by 12% of its travel |v| Δt.
        let expected =
            -displaced_concentration_gradient(offset, kernel.h()) * (2.0 * kernel.h() * dt);
        // Measured: within 4e-13 of it, the round-off (the Poisson terms left out are of
        // size e^{-2π²(h/Δp)²}).
        assert!(
            (displacement - expected).norm() < 1e-10 * expected.norm(),
            "{displacement:?} against {expected:?}"
        );
        assert!(displacement.dot(&offset) < 0.0, "{displacement:?}");
        // A uniform velocity has no gradient: shifting leaves it alone.
        assert!(shift.velocity[centre].norm() < 1e-12);
        // On the ideal lattice nothing moves (far from the lattice's edge).
        let (ordered, centre) = lattice(uniform, |_| 0.0, SVector::zeros());
        let neighbors = lists(&ordered, &kernel);
        let shift = shifting.plan(&ordered, &neighbors, dt, 0.0);
        assert!(shift.displacement[centre].norm() < 1e-14);
    }

    #[test]
    fn shifting_carries_linear_fields_with_the_particle() {
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 1.33 * SPACING);
        let offset = SVector::<f64, 2>::new(0.03, 0.02);
        // A rotation plus a shear, and a linear axial field: after the shift each
        // particle holds the field's value at its new position, to round-off.
        let velocity = |x: SVector<f64, 2>| {
            SVector::<f64, 2>::new(0.3 - 0.7 * x[1], 0.5 + 0.2 * x[0] + 0.4 * x[1])
        };
        let axial = |x: SVector<f64, 2>| 1.0 + 0.6 * x[0] - 0.9 * x[1];
        let (mut particles, centre) = lattice(velocity, axial, offset);
        let neighbors = lists(&particles, &kernel);
        let shifting = ParticleShifting {
            coefficient: 2.0,
            kernel,
            at_largest_speed: false,
        };
        let shift = shifting.plan(&particles, &neighbors, 0.05, 0.0);
        assert!(shift.largest() > 1e-5, "something must move");
        shift.apply(&mut particles);
        let x = particles.position[centre];
        assert!((particles.velocity[centre] - velocity(x)).norm() < 1e-10);
        assert!((particles.axial_velocity[centre] - axial(x)).abs() < 1e-10);
        assert!(particles.density[centre] == 1.0);
    }

    #[test]
    fn the_shift_is_capped() {
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 1.33 * SPACING);
        let fast = |_| SVector::<f64, 2>::new(100.0, 0.0);
        let (particles, centre) = lattice(fast, |_| 0.0, SVector::<f64, 2>::new(0.04, 0.0));
        let neighbors = lists(&particles, &kernel);
        let shifting = ParticleShifting {
            coefficient: 2.0,
            kernel,
            at_largest_speed: false,
        };
        let shift = shifting.plan(&particles, &neighbors, 1.0, 0.0);
        // Uncapped, -A h |v| Δt ∇C would move it by 149h.
        let uncapped =
            displaced_concentration_gradient(SVector::<f64, 2>::new(0.04, 0.0), kernel.h()).norm()
                * (2.0 * kernel.h() * 100.0);
        assert!(
            uncapped > 1000.0 * MAX_SHIFT_IN_H * kernel.h(),
            "{uncapped}"
        );
        let length = shift.displacement[centre].norm();
        assert!(
            (length - MAX_SHIFT_IN_H * kernel.h()).abs() < 1e-12,
            "{length}"
        );
    }

    #[test]
    fn at_the_largest_speed_a_particle_where_the_flow_stagnates_shifts_too() {
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 1.33 * SPACING);
        let offset = SVector::<f64, 2>::new(0.03, 0.0);
        let (particles, centre) = lattice(|_| SVector::zeros(), |_| 0.0, offset);
        let neighbors = lists(&particles, &kernel);
        let plan = |at_largest_speed| {
            let shifting = ParticleShifting {
                coefficient: 2.0,
                kernel,
                at_largest_speed,
            };
            shifting.plan(&particles, &neighbors, 0.01, 1.5)
        };
        // At its own speed, zero, it stays; at the flow's 1.5 it moves back towards
        // its site by A h U Δt |∇C|, along -x.
        assert_eq!(plan(false).largest(), 0.0);
        let moved = plan(true).displacement[centre];
        let expected = displaced_concentration_gradient(offset, kernel.h()).norm()
            * (2.0 * kernel.h() * 1.5 * 0.01);
        assert!(moved[0] < 0.0 && moved[1].abs() < 1e-15, "{moved}");
        assert!(
            (moved.norm() - expected).abs() < 1e-12 * expected,
            "{moved}"
        );
    }
}
