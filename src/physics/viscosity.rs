//! The three viscous terms of section III, each a function of one pair, shared by the
//! ISPH and WCSPH schemes. Each returns the pair's contribution to the viscous
//! acceleration Πₐ (dvₐ/dt = ... + Πₐ); Πₐ is the sum over neighbours.
//!
//! μ = ρν with the kinematic viscosity ν = Γ/Re. The 1/rₐᵦ² factors are used as printed,
//! without the usual η² = 0.01h² regularisation (it costs about 1% accuracy on the ring
//! lattice); a coincident pair (rₐᵦ = 0) contributes nothing.
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::NeighborList;
use crate::physics::operators::{sum_over_pairs, Pair};
use crate::physics::particles::Particles;
use nalgebra::{SMatrix, SVector};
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
    pub kernel: Kernel<D>,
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

/// One pair's viscous term as a linear map of the velocity difference: every model's
/// pair term is Cₐᵦ vₐᵦ with Cₐᵦ = `isotropic` I + `radial` rₐᵦ rₐᵦᵀ. The explicit step
/// applies it ([`PairCoupling::apply`]); the implicit one assembles Cₐᵦ into its matrix
/// ([`PairCoupling::matrix`]), so both use the same formula.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairCoupling {
    pub isotropic: f64,
    pub radial: f64,
}

impl PairCoupling {
    /// Cₐᵦ vₐᵦ.
    pub fn apply<const D: usize>(
        &self,
        r_ab: &SVector<f64, D>,
        v_ab: &SVector<f64, D>,
    ) -> SVector<f64, D> {
        let isotropic = v_ab * self.isotropic;
        if self.radial == 0.0 {
            isotropic
        } else {
            isotropic + r_ab * (self.radial * r_ab.dot(v_ab))
        }
    }

    /// Cₐᵦ as a D × D matrix.
    pub fn matrix<const D: usize>(&self, r_ab: &SVector<f64, D>) -> SMatrix<f64, D, D> {
        SMatrix::<f64, D, D>::identity() * self.isotropic + r_ab * r_ab.transpose() * self.radial
    }
}

/// Eq. (10), Monaghan-Cleary-Gingold:
/// Πₐ = 2(d+2) (μ/ρₐ) Σᵦ (mᵦ/ρᵦ) (vₐᵦ·rₐᵦ)/rₐᵦ² ∇ₐWₐᵦ; 2(d+2) = 8 in 2D. With
/// ∇ₐWₐᵦ = G rₐᵦ its coupling is radial: 2(d+2) ν (mᵦ/ρᵦ) G/rₐᵦ².
///
/// The paper prints a leading minus sign; with its own definitions rₐᵦ = rₐ - rᵦ and
/// ∇ₐWₐᵦ that sign would make the term anti-diffusive, so the dissipative sign of
/// Monaghan (2005) is used.
#[inline(always)] // called twice per pair in the pair loops
pub fn monaghan_cleary_gingold<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> PairCoupling {
    let b = pair.b;
    // μ/ρₐ = ν.
    let radial = 2.0 * (D as f64 + 2.0) * params.nu * particles.mass[b] / particles.density[b]
        * pair.gradient_factor
        * inverse_square(pair.r_ab.norm_squared());
    PairCoupling {
        isotropic: 0.0,
        radial,
    }
}

/// Eq. (11), Morris et al. (1997):
/// Πₐ = Σᵦ mᵦ (μₐ + μᵦ)/(ρₐρᵦ) vₐᵦ (rₐᵦ·∇ₐWₐᵦ)/rₐᵦ²; (rₐᵦ·∇ₐWₐᵦ)/rₐᵦ² = G(rₐᵦ), so the
/// coupling is isotropic: each velocity component is diffused alone.
#[inline(always)] // called twice per pair in the pair loops
pub fn morris<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> PairCoupling {
    let (a, b) = (pair.a, pair.b);
    let (rho_a, rho_b) = (particles.density[a], particles.density[b]);
    let mu_sum = (rho_a + rho_b) * params.nu;
    PairCoupling {
        isotropic: particles.mass[b] * mu_sum / (rho_a * rho_b) * pair.gradient_factor,
        radial: 0.0,
    }
}

/// Eq. (13), Takeda et al. (1994), with G = W'/r:
/// Πₐ = -(μ/ρₐ) Σᵦ (mᵦ/ρᵦ) { (r G' + d G) vₐᵦ + ⅓ [G vₐᵦ + G' (rₐᵦ·vₐᵦ/r) rₐᵦ] },
/// where r G' + d G = ∇²W (the paper's "2" is d for its 2D case): isotropic
/// -ν (mᵦ/ρᵦ) (r G' + d G + G/3), radial -ν (mᵦ/ρᵦ) G'/(3r).
#[inline(always)] // called twice per pair in the pair loops
pub fn takeda<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> PairCoupling {
    let b = pair.b;
    let r = pair.r_ab.norm();
    if r == 0.0 {
        return PairCoupling {
            isotropic: 0.0,
            radial: 0.0,
        };
    }
    let g = pair.gradient_factor;
    let dg = params.kernel.gradient_factor_derivative_from(r, g);
    // μ/ρₐ = ν.
    let scale = -params.nu * particles.mass[b] / particles.density[b];
    PairCoupling {
        isotropic: scale * (r * dg + D as f64 * g + g / 3.0),
        radial: scale * dg / (3.0 * r),
    }
}

/// The axial (normal to the plane) component of each model's term, for a flow that does
/// not depend on z, as the coefficient cₐᵦ of the pair's contribution cₐᵦ wₐᵦ to ν∇²w, w
/// the `axial_velocity` (docs/method.md derives each form).
///
/// - Morris, eq. (11): the same as in the plane, its pair term being a multiple of vₐᵦ:
///   Σᵦ mᵦ (μₐ + μᵦ)/(ρₐρᵦ) wₐᵦ G.
/// - Monaghan-Cleary-Gingold, eq. (10): its term projects vₐᵦ on the separation, which
///   lies in the plane, so as printed it never diffuses w. Its in-plane form approximates
///   ν(∇²v + 2∇(∇·v)) (the 2(d+2) normalises the projection); for w the second part is
///   ∂_z(∇·v) = 0, and the first is the scalar Laplacian of the same Taylor expansion,
///   2 Σᵦ Vᵦ wₐᵦ G (Brookshaw 1985; Cleary and Monaghan 1999): (μ/ρₐ) 2 Σᵦ (mᵦ/ρᵦ) wₐᵦ G.
/// - Takeda, eq. (13): its bracket is ∇²W vₐᵦ plus ⅓ ∂ᵢ∂ⱼW vⱼ,ₐᵦ (the compressible part);
///   the kernel does not depend on z, so ∂_z∂ⱼW = 0 and w keeps the first part only:
///   -(μ/ρₐ) Σᵦ (mᵦ/ρᵦ) (r G' + d G) wₐᵦ.
#[inline(always)] // called twice per pair in the pair loops
pub fn axial_coupling<const D: usize>(
    model: ViscosityModel,
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> f64 {
    let (a, b) = (pair.a, pair.b);
    let (rho_a, rho_b) = (particles.density[a], particles.density[b]);
    let g = pair.gradient_factor;
    match model {
        ViscosityModel::Morris => {
            particles.mass[b] * (rho_a + rho_b) * params.nu / (rho_a * rho_b) * g
        }
        ViscosityModel::MonaghanCleary => 2.0 * params.nu * particles.mass[b] / rho_b * g,
        ViscosityModel::Takeda => {
            let r = pair.r_ab.norm();
            if r == 0.0 {
                return 0.0;
            }
            let dg = params.kernel.gradient_factor_derivative_from(r, g);
            -params.nu * particles.mass[b] / rho_b * (r * dg + D as f64 * g)
        }
    }
}

/// The pair's contribution to the axial viscous acceleration ν∇²w ([`axial_coupling`]).
#[inline(always)] // called twice per pair in the pair loops
pub fn axial_pair_term<const D: usize>(
    model: ViscosityModel,
    particles: &Particles<D>,
    pair: &Pair<D>,
    params: &ViscosityParams<D>,
) -> f64 {
    let w_ab = particles.axial_velocity[pair.a] - particles.axial_velocity[pair.b];
    axial_coupling(model, particles, pair, params) * w_ab
}

impl ViscosityModel {
    /// The pair coupling Cₐᵦ of this model ([`PairCoupling`]).
    #[inline(always)] // called twice per pair in the pair loops
    pub fn pair_coupling<const D: usize>(
        self,
        particles: &Particles<D>,
        pair: &Pair<D>,
        params: &ViscosityParams<D>,
    ) -> PairCoupling {
        match self {
            ViscosityModel::MonaghanCleary => monaghan_cleary_gingold(particles, pair, params),
            ViscosityModel::Morris => morris(particles, pair, params),
            ViscosityModel::Takeda => takeda(particles, pair, params),
        }
    }

    /// The pair term Cₐᵦ vₐᵦ of this model.
    #[inline(always)] // called twice per pair in the pair loops
    pub fn pair_term<const D: usize>(
        self,
        particles: &Particles<D>,
        pair: &Pair<D>,
        params: &ViscosityParams<D>,
    ) -> SVector<f64, D> {
        let v_ab = particles.velocity[pair.a] - particles.velocity[pair.b];
        self.pair_coupling(particles, pair, params)
            .apply(&pair.r_ab, &v_ab)
    }

    /// Whether the model's coupling mixes the velocity components (a radial part), so
    /// that an implicit viscous step is one block system rather than one system per
    /// component.
    pub fn couples_components(self) -> bool {
        !matches!(self, ViscosityModel::Morris)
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

    /// The axial viscous acceleration ν∇²w of every owned particle ([`axial_pair_term`];
    /// zero for fixed boundary particles).
    pub fn axial_acceleration<const D: usize>(
        self,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        params: &ViscosityParams<D>,
    ) -> Vec<f64> {
        let mut acceleration = sum_over_pairs(particles, neighbors, 0.0, |pair| {
            axial_pair_term(self, particles, pair, params)
        });
        for (a, value) in acceleration.iter_mut().enumerate() {
            if particles.boundary[a] {
                *value = 0.0;
            }
        }
        acceleration
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::neighbors::CellGrid;
    use crate::physics::particles::Particle;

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
                axial_velocity: 0.0,
            }
        }));
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, h_over_dx * dp);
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
    fn every_model_diffuses_the_axial_velocity_as_nu_laplacian() {
        // w = 1 + x² + 2y² - xy: ν∇²w = 6ν everywhere. Beside it, the in-plane term of the
        // same models on the divergence-free v = (y², x²) (ν∇²v = (2ν, 2ν)) for the
        // accuracy the in-plane terms reach on the same lattice.
        let (mut particles, neighbors, params) =
            square(1.33, |x| SVector::<f64, 2>::new(x[1] * x[1], x[0] * x[0]));
        for a in 0..particles.owned() {
            let x = particles.position[a];
            particles.axial_velocity[a] = 1.0 + x[0] * x[0] + 2.0 * x[1] * x[1] - x[0] * x[1];
        }
        let centre = (0..particles.owned())
            .min_by(|&a, &b| {
                let (da, db) = (particles.position[a].norm(), particles.position[b].norm());
                da.partial_cmp(&db).unwrap()
            })
            .unwrap();
        for model in [
            ViscosityModel::Morris,
            ViscosityModel::MonaghanCleary,
            ViscosityModel::Takeda,
        ] {
            let axial = model.axial_acceleration(&particles, &neighbors, &params)[centre];
            let axial_error = (axial - 6.0 * params.nu).abs() / (6.0 * params.nu);
            let planar = model.acceleration(&particles, &neighbors, &params)[centre][0];
            let planar_error = (planar - 2.0 * params.nu).abs() / (2.0 * params.nu);
            eprintln!("{model:?}: axial error {axial_error:.2e}, in-plane {planar_error:.2e}");
            // Measured: Morris 0.21% (in-plane 0.21%), Monaghan-Cleary-Gingold 0.21%
            // (6.3%), Takeda 1.9% (2.0%): no model diffuses w worse than it does v.
            assert!(
                axial_error < 0.025,
                "{model:?}: {axial} against {}",
                6.0 * params.nu
            );
            assert!(
                axial_error <= 1.1 * planar_error,
                "{model:?}: axial error {axial_error} beyond the in-plane {planar_error}"
            );
        }
        // A uniform axial flow feels nothing.
        particles.axial_velocity.iter_mut().for_each(|w| *w = 0.7);
        for model in [
            ViscosityModel::Morris,
            ViscosityModel::MonaghanCleary,
            ViscosityModel::Takeda,
        ] {
            let axial = model.axial_acceleration(&particles, &neighbors, &params);
            assert!(axial.iter().all(|w| w.abs() < 1e-12), "{model:?}");
        }
    }

    /// The particle-scale (checkerboard) mode v = e (-1)^(i+j) of the square lattice:
    /// Πₐ = λ vₐ, and -λ is the rate at which the model damps particle noise. The exact
    /// ν∇² gives λ = -2π² ν/Δp²; Morris's first-derivative (Brookshaw) form damps it at
    /// about 2.3 ν/Δp² at h/dx = 1.33, while Takeda's eq. (13), built on the kernel's
    /// second derivative, whose near pairs are anti-diffusive, almost cancels on it
    /// (-0.010 ν/Δp²): it leaves particle noise undamped (docs/validation.md, Fig. 3).
    #[test]
    fn takeda_barely_damps_the_particle_scale_mode() {
        let dp = 0.05;
        let (particles, neighbors, params) = square(1.33, |x| {
            let (i, j) = ((x[0] / dp).round() as i64, (x[1] / dp).round() as i64);
            SVector::<f64, 2>::new(if (i + j) % 2 == 0 { 1.0 } else { -1.0 }, 0.0)
        });
        let centre = (0..particles.owned())
            .min_by(|&a, &b| {
                let (da, db) = (particles.position[a].norm(), particles.position[b].norm());
                da.partial_cmp(&db).unwrap()
            })
            .unwrap();
        let rate = |model: ViscosityModel| {
            let acceleration = model.acceleration(&particles, &neighbors, &params)[centre];
            let v = particles.velocity[centre][0];
            assert!(acceleration[1].abs() < 1e-9, "{model:?}: the mode's y part");
            acceleration[0] / v * dp * dp / params.nu
        };
        let (morris, monaghan_cleary, takeda) = (
            rate(ViscosityModel::Morris),
            rate(ViscosityModel::MonaghanCleary),
            rate(ViscosityModel::Takeda),
        );
        eprintln!("λ Δp²/ν: Morris {morris:.4}, Monaghan-Cleary-Gingold {monaghan_cleary:.4}, Takeda {takeda:.4}");
        assert!((-2.4..-2.1).contains(&morris), "Morris {morris}");
        assert!(
            monaghan_cleary < -1.0,
            "Monaghan-Cleary-Gingold {monaghan_cleary}"
        );
        assert!((-0.05..=0.0).contains(&takeda), "Takeda {takeda}");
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
