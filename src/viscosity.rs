//! The three viscous terms of section III, each a function of one pair, shared by the
//! ISPH and WCSPH schemes. Each returns the pair's contribution to the viscous
//! acceleration Πₐ (dvₐ/dt = ... + Πₐ); Πₐ is the sum over neighbours.
//!
//! μ = ρν with the kinematic viscosity ν = Γ/Re. The 1/rₐᵦ² factors are used as printed,
//! without the usual η² = 0.01h² regularisation (it costs about 1% accuracy on the ring
//! lattice); a coincident pair (rₐᵦ = 0) contributes nothing.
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

/// 1/r², or 0 for a coincident pair.
fn inverse_square(r2: f64) -> f64 {
    if r2 > 0.0 {
        1.0 / r2
    } else {
        0.0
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
    let factor = 2.0 * (D as f64 + 2.0) * mu / particles.density[a] * particles.mass[b]
        / particles.density[b]
        * v_ab.dot(&pair.r_ab)
        * inverse_square(pair.r_ab.norm_squared());
    pair.kernel_gradient() * factor
}

/// Eq. (11), Morris et al. (1997):
/// Πₐ = Σᵦ mᵦ (μₐ + μᵦ)/(ρₐρᵦ) vₐᵦ (rₐᵦ·∇ₐWₐᵦ)/rₐᵦ².
pub fn morris<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> SVector<f64, D> {
    let (a, b) = (pair.a, pair.b);
    let (rho_a, rho_b) = (particles.density[a], particles.density[b]);
    let mu_sum = (rho_a + rho_b) * params.nu;
    let v_ab = particles.velocity[a] - particles.velocity[b];
    // (rₐᵦ·∇ₐWₐᵦ)/rₐᵦ² = G(rₐᵦ).
    v_ab * (particles.mass[b] * mu_sum / (rho_a * rho_b) * pair.gradient_factor)
}

/// Eq. (13), Takeda et al. (1994), with G = W'/r:
/// Πₐ = -(μ/ρₐ) Σᵦ (mᵦ/ρᵦ) { (r G' + d G) vₐᵦ + ⅓ [G vₐᵦ + G' (rₐᵦ·vₐᵦ/r) rₐᵦ] },
/// where r G' + d G = ∇²W (the paper's "2" is d for its 2D case).
pub fn takeda<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> SVector<f64, D> {
    let (a, b) = (pair.a, pair.b);
    let r = pair.r_ab.norm();
    if r == 0.0 {
        return SVector::zeros();
    }
    let g = pair.gradient_factor;
    let dg = params.kernel.gradient_factor_derivative_from(r, g);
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
        let mut acceleration = sum_over_pairs(particles, neighbors, SVector::zeros(), |pair| {
            self.pair_term(particles, pair, params)
        });
        for (a, value) in acceleration.iter_mut().enumerate() {
            if particles.boundary[a] {
                *value = SVector::zeros();
            }
        }
        acceleration
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neighbors::CellGrid;
    use crate::particles::Particle;

    /// Square lattice with a smooth velocity field; returns the particles, list, kernel.
    fn square(
        h_over_dx: f64,
        field: impl Fn(SVector<f64, 2>) -> SVector<f64, 2>,
    ) -> (Particles<2>, NeighborList, ViscosityParams<2>) {
        let dp = 0.05;
        let n = 60;
        let particles = Particles::from_particles((0..n * n).map(|k| {
            let position =
                SVector::<f64, 2>::new((k % n) as f64 * dp - 1.5, (k / n) as f64 * dp - 1.5);
            Particle {
                position,
                velocity: field(position),
                density: 1.0,
                mass: dp * dp,
                pressure: 0.0,
                id: k as u64,
                boundary: false,
                acceleration: SVector::<f64, 2>::zeros(),
                vorticity: 0.0,
            }
        }));
        let kernel = GaussianKernel::<2>::new(h_over_dx * dp);
        let grid = CellGrid::new(
            SVector::<f64, 2>::repeat(-1.6),
            SVector::<f64, 2>::repeat(1.6),
            kernel.support_radius(),
        );
        let neighbors = NeighborList::build(&grid, &kernel, &particles.position, particles.owned());
        (particles, neighbors, ViscosityParams { kernel, nu: 0.1 })
    }

    #[test]
    fn every_model_gives_nu_laplacian_of_a_divergence_free_field() {
        // v = (sin y, 0)·... : a shear field with ν∇²v = -ν (sin y, 0) and ∇·v = 0.
        for (h_over_dx, tolerance) in [(1.33, 0.07), (2.0, 0.025)] {
            let (particles, neighbors, params) =
                square(h_over_dx, |x| SVector::<f64, 2>::new(x[1].sin(), 0.0));
            let centre = (0..particles.owned())
                .min_by(|&a, &b| {
                    let da = (particles.position[a] - SVector::<f64, 2>::new(0.0, 0.5)).norm();
                    let db = (particles.position[b] - SVector::<f64, 2>::new(0.0, 0.5)).norm();
                    da.partial_cmp(&db).unwrap()
                })
                .unwrap();
            let exact = -params.nu * particles.position[centre][1].sin();
            for model in [
                ViscosityModel::Morris,
                ViscosityModel::MonaghanCleary,
                ViscosityModel::Takeda,
            ] {
                let acceleration = model.acceleration(&particles, &neighbors, &params)[centre];
                let error = (acceleration[0] - exact).abs() / exact.abs();
                eprintln!("{model:?} h/dx {h_over_dx}: relative error {error:.4}");
                assert!(
                    error < tolerance,
                    "{model:?}: {} vs {exact}",
                    acceleration[0]
                );
                assert!(
                    acceleration[1].abs() < 1e-3 * exact.abs(),
                    "{model:?}: spurious y {}",
                    acceleration[1]
                );
            }
        }
    }

    #[test]
    fn uniform_motion_feels_no_viscosity() {
        let (particles, neighbors, params) = square(1.33, |_| SVector::<f64, 2>::new(0.3, -0.2));
        for model in [
            ViscosityModel::Morris,
            ViscosityModel::MonaghanCleary,
            ViscosityModel::Takeda,
        ] {
            let acceleration = model.acceleration(&particles, &neighbors, &params);
            assert!(acceleration.iter().all(|a| a.norm() < 1e-12), "{model:?}");
        }
    }
}
