//! SPH approximations of the continuum operators, shared by both schemes.
//!
//! Notation (paper, section III): rₐᵦ = rₐ - rᵦ, vₐᵦ = vₐ - vᵦ, Vᵦ = mᵦ/ρᵦ and
//! ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ with G = W'/r from [`crate::kernel`]. Each function evaluates one
//! operator for every owned particle (rows of the [`NeighborList`]), in parallel.
use crate::neighbors::NeighborList;
use crate::particles::Particles;
use nalgebra::SVector;
use rayon::prelude::*;

/// One interacting pair as seen from particle a: what every pairwise term needs.
#[derive(Debug, Clone, Copy)]
pub struct Pair<const D: usize> {
    pub a: usize,
    pub b: usize,
    /// rₐᵦ = rₐ - rᵦ.
    pub r_ab: SVector<f64, D>,
    /// G(rₐᵦ) = W'(r)/r.
    pub gradient_factor: f64,
}

impl<const D: usize> Pair<D> {
    /// ∇ₐWₐᵦ.
    pub fn kernel_gradient(&self) -> SVector<f64, D> {
        self.r_ab * self.gradient_factor
    }
}

/// Σᵦ term(pair) for every owned particle a (in parallel).
pub fn sum_over_pairs<const D: usize, T, F>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    zero: T,
    term: F,
) -> Vec<T>
where
    T: Copy + Send + Sync + std::ops::AddAssign,
    F: Fn(&Pair<D>) -> T + Sync,
{
    (0..neighbors.rows())
        .into_par_iter()
        .map(|a| {
            let (others, factors) = neighbors.of(a);
            let mut sum = zero;
            for (&b, &gradient_factor) in others.iter().zip(factors) {
                let b = b as usize;
                let pair = Pair {
                    a,
                    b,
                    r_ab: particles.position[a] - particles.position[b],
                    gradient_factor,
                };
                sum += term(&pair);
            }
            sum
        })
        .collect()
}

/// Volume Vᵦ = mᵦ/ρᵦ.
pub fn volume<const D: usize>(particles: &Particles<D>, b: usize) -> f64 {
    particles.mass[b] / particles.density[b]
}

/// SPH divergence ∇·v at a: Σᵦ Vᵦ (vᵦ - vₐ)·∇ₐWₐᵦ (zero for a uniform field).
pub fn divergence<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    field: &[SVector<f64, D>],
) -> Vec<f64> {
    sum_over_pairs(particles, neighbors, 0.0, |pair| {
        volume(particles, pair.b) * (field[pair.b] - field[pair.a]).dot(&pair.kernel_gradient())
    })
}

/// One pair's term of the continuity equation (3) in SPH form,
/// dρₐ/dt = Σᵦ mᵦ vₐᵦ·∇ₐWₐᵦ.
pub fn continuity_term<const D: usize>(particles: &Particles<D>, pair: &Pair<D>) -> f64 {
    particles.mass[pair.b]
        * (particles.velocity[pair.a] - particles.velocity[pair.b]).dot(&pair.kernel_gradient())
}

/// Pressure gradient in difference form, ∇pₐ = Σᵦ Vᵦ (pᵦ - pₐ) ∇ₐWₐᵦ.
///
/// Used by the ISPH projection: it is blind to a constant added to p, as the Neumann
/// Poisson problem of eq. (9) is (its pressure is defined up to a constant), so the
/// reference pressure chosen (pinned centre or null space) cannot push particles.
pub fn pressure_gradient_difference<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
) -> Vec<SVector<f64, D>> {
    let p = &particles.pressure;
    sum_over_pairs(particles, neighbors, SVector::zeros(), |pair| {
        pair.kernel_gradient() * (volume(particles, pair.b) * (p[pair.b] - p[pair.a]))
    })
}

/// One pair's term of the symmetric (momentum-conserving) pressure acceleration,
/// -(1/ρₐ)∇pₐ = -Σᵦ mᵦ (pₐ/ρₐ² + pᵦ/ρᵦ²) ∇ₐWₐᵦ, used by WCSPH.
pub fn pressure_acceleration_term<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
) -> SVector<f64, D> {
    let (p, rho) = (&particles.pressure, &particles.density);
    let (a, b) = (pair.a, pair.b);
    let coefficient = particles.mass[b] * (p[a] / (rho[a] * rho[a]) + p[b] / (rho[b] * rho[b]));
    pair.kernel_gradient() * -coefficient
}

/// Weight of the pair a–b in the SPH Laplacian of eq. (9):
/// ∇²pₐ ≈ Σᵦ wₐᵦ (pₐ - pᵦ) with wₐᵦ = 2 Vᵦ rₐᵦ·∇ₐWₐᵦ / rₐᵦ² = 2 Vᵦ G(rₐᵦ) (≤ 0).
///
/// Vᵦ is replaced by the pair mean (Vₐ + Vᵦ)/2, equal to Vᵦ for the equal masses and
/// densities of ISPH, which keeps the matrix exactly symmetric in every case.
pub fn laplacian_weight<const D: usize>(particles: &Particles<D>, pair: &Pair<D>) -> f64 {
    let mean_volume = 0.5 * (volume(particles, pair.a) + volume(particles, pair.b));
    2.0 * mean_volume * pair.gradient_factor
}

/// The eq. (9) Laplacian applied to a scalar field (for tests and diagnostics).
pub fn laplacian<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    field: &[f64],
) -> Vec<f64> {
    sum_over_pairs(particles, neighbors, 0.0, |pair| {
        laplacian_weight(particles, pair) * (field[pair.a] - field[pair.b])
    })
}
