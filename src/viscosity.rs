//! The three viscous terms of section III, each a function of one pair, shared by the
//! ISPH and WCSPH schemes. Each returns the pair's contribution to the viscous
//! acceleration Πₐ (dvₐ/dt = ... + Πₐ); Πₐ is the sum over neighbours.
//!
//! μ = ρν with the kinematic viscosity ν = Γ/Re. In the denominators rₐᵦ² is regularised
//! to rₐᵦ² + η², η² = 0.01h² (Monaghan 1992), which only matters for near-coincident pairs.
use crate::kernel::GaussianKernel;
use crate::neighbors::NeighborList;
use crate::operators::{sum_over_pairs, Pair};
use crate::particles::Particles;
use nalgebra::SVector;
use serde::{Deserialize, Serialize};

/// Which viscous term to use (`sph.viscosity` in the case file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViscosityModel {
    /// Monaghan-Cleary-Gingold, eq. (10).
    MonaghanCleary,
    /// Morris et al., eq. (11).
    Morris,
    /// Takeda et al., eq. (13).
    Takeda,
}

/// What the viscous terms need besides the particles.
#[derive(Debug, Clone, Copy)]
pub struct ViscosityParams<const D: usize> {
    pub kernel: GaussianKernel<D>,
    /// Kinematic viscosity ν.
    pub nu: f64,
}

impl<const D: usize> ViscosityParams<D> {
    fn eta2(&self) -> f64 {
        0.01 * self.kernel.h() * self.kernel.h()
    }
}

/// Eq. (10), Monaghan-Cleary-Gingold:
/// Πₐ = 2(d+2) (μ/ρₐ) Σᵦ (mᵦ/ρᵦ) (vₐᵦ·rₐᵦ)/rₐᵦ² ∇ₐWₐᵦ; 2(d+2) = 8 in 2D.
///
/// The paper prints a leading minus sign; with its own definitions rₐᵦ = rₐ - rᵦ and
/// ∇ₐWₐᵦ that sign would make the term anti-diffusive, so the dissipative sign of
/// Monaghan (2005) is used.
pub fn monaghan_cleary_gingold<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> SVector<f64, D> {
    let (a, b) = (pair.a, pair.b);
    let mu = particles.density[a] * params.nu;
    let v_ab = particles.velocity[a] - particles.velocity[b];
    let factor = 2.0 * (D as f64 + 2.0) * mu / particles.density[a] * particles.mass[b] / particles.density[b]
        * v_ab.dot(&pair.r_ab)
        / (pair.r_ab.norm_squared() + params.eta2());
    pair.kernel_gradient() * factor
}

/// Eq. (11), Morris et al. (1997):
/// Πₐ = Σᵦ mᵦ (μₐ + μᵦ)/(ρₐρᵦ) vₐᵦ (rₐᵦ·∇ₐWₐᵦ)/rₐᵦ².
pub fn morris<const D: usize>(particles: &Particles<D>, pair: &Pair<D>, params: &ViscosityParams<D>) -> SVector<f64, D> {
    let (a, b) = (pair.a, pair.b);
    let (rho_a, rho_b) = (particles.density[a], particles.density[b]);
    let mu_sum = (rho_a + rho_b) * params.nu;
    let r2 = pair.r_ab.norm_squared();
    let v_ab = particles.velocity[a] - particles.velocity[b];
    v_ab * (particles.mass[b] * mu_sum / (rho_a * rho_b) * pair.gradient_factor * r2 / (r2 + params.eta2()))
}

/// Eq. (13), Takeda et al. (1994), with G = W'/r:
/// Πₐ = -(μ/ρₐ) Σᵦ (mᵦ/ρᵦ) { (r G' + d G) vₐᵦ + ⅓ [G vₐᵦ + G' (rₐᵦ·vₐᵦ/r) rₐᵦ] },
/// where r G' + d G = ∇²W (the paper's "2" is d for its 2D case).
pub fn takeda<const D: usize>(particles: &Particles<D>, pair: &Pair<D>, params: &ViscosityParams<D>) -> SVector<f64, D> {
    let (a, b) = (pair.a, pair.b);
    let r = pair.r_ab.norm();
    let g = pair.gradient_factor;
    let dg = params.kernel.gradient_factor_derivative(r);
    let v_ab = particles.velocity[a] - particles.velocity[b];
    let mu = particles.density[a] * params.nu;
    let shear = v_ab * (r * dg + D as f64 * g);
    let compressible = (v_ab * g + pair.r_ab * (dg * pair.r_ab.dot(&v_ab) / r)) / 3.0;
    (shear + compressible) * (-mu / particles.density[a] * particles.mass[b] / particles.density[b])
}

impl ViscosityModel {
    /// The pair term of this model.
    pub fn pair_term<const D: usize>(
        self,
        particles: &Particles<D>,
        pair: &Pair<D>,
        params: &ViscosityParams<D>,
    ) -> SVector<f64, D> {
        match self {
            ViscosityModel::MonaghanCleary => monaghan_cleary_gingold(particles, pair, params),
            ViscosityModel::Morris => morris(particles, pair, params),
            ViscosityModel::Takeda => takeda(particles, pair, params),
        }
    }

    /// Πₐ for every owned particle (zero for fixed boundary particles).
    pub fn acceleration<const D: usize>(
        self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        params: &ViscosityParams<D>,
    ) -> Vec<SVector<f64, D>> {
        let mut acceleration =
            sum_over_pairs(particles, neighbors, SVector::zeros(), |pair| self.pair_term(particles, pair, params));
        for (a, value) in acceleration.iter_mut().enumerate() {
            if particles.boundary[a] {
                *value = SVector::zeros();
            }
        }
        acceleration
    }
}
