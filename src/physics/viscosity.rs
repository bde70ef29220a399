//! The three viscous terms of section III, each a function of one pair, shared by the
//! ISPH and WCSPH schemes. Each returns the pair's contribution to the viscous
//! acceleration Πₐ (dvₐ/dt = ... + Πₐ); Πₐ is the sum over neighbours.
//!
//! μ = ρν with the kinematic viscosity ν = Γ/Re. The 1/rₐᵦ² factors are used as printed,
//! without the usual η² = 0.01h² regularisation (it costs about 1% accuracy on the ring
//! lattice); a coincident pair (rₐᵦ = 0) contributes nothing.
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::NeighborList;
use crate::physics::operators::{sum_over_pairs, Pair, PairParticle};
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

impl ViscosityModel {
    /// Every model, `ALL[model as usize] == model`: a pair loop can take the model as a
    /// constant (`const MODEL: usize`) and so be compiled once per model, with no test of
    /// it at every pair.
    pub const ALL: [ViscosityModel; 3] = [
        ViscosityModel::MonaghanCleary,
        ViscosityModel::Morris,
        ViscosityModel::Takeda,
    ];
}

/// What the viscous terms need besides the particles.
#[derive(Debug, Clone, Copy)]
pub struct ViscosityParams<const D: usize> {
    pub kernel: Kernel<D>,
    /// Kinematic viscosity ν.
    pub nu: f64,
}

/// 1/3, for the Takeda term's thirds (a product, where a quotient would cost a division
/// per pair).
const THIRD: f64 = 1.0 / 3.0;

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

    /// The weight wᵦ of the coupling Cₐᵦ = wᵦ Kₐᵦ ([`ViscosityModel::symmetric_coupling`])
    /// for particle b's mass and volume Vᵦ = mᵦ/ρᵦ: mᵦ for Morris, Vᵦ for the others.
    #[inline(always)]
    pub fn weight(self, mass: f64, volume: f64) -> f64 {
        match self {
            ViscosityModel::Morris => mass,
            ViscosityModel::MonaghanCleary | ViscosityModel::Takeda => volume,
        }
    }

    /// Every model's coupling is Cₐᵦ = wᵦ Kₐᵦ, the other particle's weight wᵦ
    /// ([`ViscosityModel::weight`]) times a factor Kₐᵦ = Kᵦₐ the same from both ends of
    /// the pair (it holds rₐᵦ only as rₐᵦ rₐᵦᵀ and |rₐᵦ|), so that a pass over each pair
    /// once computes it once for both particles. This is K, equal to
    /// [`ViscosityModel::pair_coupling`]/wᵦ to round-off (`inverse_densities` = (1/ρₐ, 1/ρᵦ)):
    ///
    /// - Monaghan-Cleary-Gingold, eq. (10): radial 2(d+2) ν G/r²;
    /// - Morris, eq. (11): isotropic ν (ρₐ + ρᵦ)/(ρₐρᵦ) G = ν (1/ρₐ + 1/ρᵦ) G;
    /// - Takeda, eq. (13): isotropic -ν (r G' + d G + G/3), radial -ν G'/(3r), both from
    ///   G'/r and r² ([`Kernel::gradient_factor_derivative_over_r`], no square root).
    #[inline(always)] // called once per pair in the pair loops
    pub fn symmetric_coupling<const D: usize>(
        self,
        pair: &Pair<D>,
        (inverse_a, inverse_b): (f64, f64),
        params: &ViscosityParams<D>,
    ) -> PairCoupling {
        let (g, r2, nu) = (pair.gradient_factor, pair.r_ab.norm_squared(), params.nu);
        let (isotropic, radial) = match self {
            ViscosityModel::MonaghanCleary => {
                (0.0, 2.0 * (D as f64 + 2.0) * nu * g * inverse_square(r2))
            }
            ViscosityModel::Morris => (nu * (inverse_a + inverse_b) * g, 0.0),
            ViscosityModel::Takeda if r2 == 0.0 => (0.0, 0.0),
            ViscosityModel::Takeda => {
                let dg_over_r = params.kernel.gradient_factor_derivative_over_r(r2, g);
                (
                    -nu * (r2 * dg_over_r + D as f64 * g + g * THIRD),
                    -nu * dg_over_r * THIRD,
                )
            }
        };
        PairCoupling { isotropic, radial }
    }

    /// The factor kₐᵦ = kᵦₐ of the axial coefficient cₐᵦ = wᵦ kₐᵦ ([`axial_coupling`], the
    /// same to round-off): Morris ν (1/ρₐ + 1/ρᵦ) G, Monaghan-Cleary-Gingold 2ν G, Takeda
    /// -ν (r G' + d G).
    #[inline(always)] // called once per pair in the pair loops
    pub fn symmetric_axial_coupling<const D: usize>(
        self,
        pair: &Pair<D>,
        (inverse_a, inverse_b): (f64, f64),
        params: &ViscosityParams<D>,
    ) -> f64 {
        let (g, r2, nu) = (pair.gradient_factor, pair.r_ab.norm_squared(), params.nu);
        match self {
            ViscosityModel::Morris => nu * (inverse_a + inverse_b) * g,
            ViscosityModel::MonaghanCleary => 2.0 * nu * g,
            ViscosityModel::Takeda if r2 == 0.0 => 0.0,
            ViscosityModel::Takeda => {
                let dg_over_r = params.kernel.gradient_factor_derivative_over_r(r2, g);
                -nu * (r2 * dg_over_r + D as f64 * g)
            }
        }
    }

    /// Both sides of a pair's [`ViscosityModel::pair_term`], a's and b's, from the
    /// gathered particles: Kₐᵦvₐᵦ made once, times wᵦ for a and times -wₐ for b
    /// (vᵦₐ = -vₐᵦ).
    #[inline(always)] // called once per pair in the pair loops
    pub fn pair_term_sides<const D: usize>(
        self,
        gathered: &[PairParticle<D>],
        pair: &Pair<D>,
        params: &ViscosityParams<D>,
    ) -> (SVector<f64, D>, SVector<f64, D>) {
        let (a, b) = (&gathered[pair.a], &gathered[pair.b]);
        let k = self.symmetric_coupling(pair, (a.inverse_density, b.inverse_density), params);
        let term = k.apply(&pair.r_ab, &(a.velocity - b.velocity));
        (
            term * self.weight(b.mass, b.volume),
            term * -self.weight(a.mass, a.volume),
        )
    }

    /// Both sides of a pair's [`axial_pair_term`], a's and b's, from the gathered
    /// particles, as [`ViscosityModel::pair_term_sides`].
    #[inline(always)] // called once per pair in the pair loops
    pub fn axial_term_sides<const D: usize>(
        self,
        gathered: &[PairParticle<D>],
        pair: &Pair<D>,
        params: &ViscosityParams<D>,
    ) -> (f64, f64) {
        let (a, b) = (&gathered[pair.a], &gathered[pair.b]);
        let densities = (a.inverse_density, b.inverse_density);
        let term = self.symmetric_axial_coupling(pair, densities, params)
            * (a.axial_velocity - b.axial_velocity);
        (
            term * self.weight(b.mass, b.volume),
            term * -self.weight(a.mass, a.volume),
        )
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

    /// The pair loops take a model as its index in `ALL`.
    #[test]
    fn every_model_is_at_its_index() {
        for model in ViscosityModel::ALL {
            assert_eq!(ViscosityModel::ALL[model as usize], model);
        }
    }

    /// Every model's two sides from its symmetric factor are its one-sided terms seen from
    /// a and from b, to round-off, on scattered particles of unequal masses and densities
    /// (coincident pairs included).
    #[test]
    fn both_sides_of_a_pair_are_its_one_sided_terms() {
        let particles = Particles::from_particles((0..400).map(|i| {
            let t = i as f64;
            Particle {
                position: SVector::<f64, 2>::new((t * 0.7548776662).fract(), (t * 0.56984).fract()),
                velocity: SVector::<f64, 2>::new((t * 0.31).sin(), (t * 0.17).cos()),
                density: 1.0 + 0.1 * (t * 0.13).sin(),
                mass: 1.0 + 0.5 * (t * 0.29).cos(),
                axial_velocity: (t * 0.23).sin(),
                ..Particle::at_rest(i, SVector::zeros(), 1.0, 1.0)
            }
        }));
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 0.05);
        let gathered = PairParticle::gather(&particles);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-13 * x.abs().max(y.abs());
        for model in [
            ViscosityModel::MonaghanCleary,
            ViscosityModel::Morris,
            ViscosityModel::Takeda,
        ] {
            let params = ViscosityParams { kernel, nu: 0.03 };
            for (a, b) in (0..40).flat_map(|a| (a..400).map(move |b| (a, b))) {
                let r_ab = particles.position[a] - particles.position[b];
                let gradient_factor = kernel.gradient_factor_from_squared(r_ab.norm_squared());
                let pair = Pair {
                    a,
                    b,
                    r_ab,
                    gradient_factor,
                };
                let (to_a, to_b) = model.pair_term_sides(&gathered, &pair, &params);
                let (from_a, from_b) = (
                    model.pair_term(&particles, &pair, &params),
                    model.pair_term(&particles, &pair.reversed(), &params),
                );
                for axis in 0..2 {
                    assert!(close(to_a[axis], from_a[axis]), "{model:?} {a} {b}");
                    assert!(close(to_b[axis], from_b[axis]), "{model:?} {a} {b}");
                }
                let (axial_a, axial_b) = model.axial_term_sides(&gathered, &pair, &params);
                assert!(close(
                    axial_a,
                    axial_pair_term(model, &particles, &pair, &params)
                ));
                let reversed = axial_pair_term(model, &particles, &pair.reversed(), &params);
                assert!(close(axial_b, reversed), "{model:?} {a} {b}");
            }
        }
    }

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

    /// What the three models give on the square lattice (spacing `dp`, a site at the
    /// origin), computed from the Gaussian alone, without the neighbour lists or the pair
    /// terms: the untruncated Gaussian W = e^{-r²/h²}/(πh²) has the lattice sums
    /// Σᵦ Δp² f(xᵦ) = Σₘ f̂(2πm/Δp) (Poisson summation, Ŵ(k) = e^{-k²h²/4}), whose terms
    /// m ≠ 0 are of size e^{-π²(h/Δp)²} (2.6e-8 at h/dx = 1.33, 1.3e-14 at 1.8), and the
    /// kernel is W cut at 3h and multiplied by 1/(1 - e^{-9}). So each prediction is a
    /// closed form, less the sum over the sites beyond the cut
    /// ([`Lattice::beyond_support`]), times that factor.
    struct Lattice {
        h: f64,
        dp: f64,
    }

    impl Lattice {
        fn w(&self, x: f64, y: f64) -> f64 {
            let h2 = self.h * self.h;
            (-(x * x + y * y) / h2).exp() / (std::f64::consts::PI * h2)
        }

        /// ∇²W = (4r²/h⁴ - 4/h²) W.
        fn laplacian_w(&self, x: f64, y: f64) -> f64 {
            let h2 = self.h * self.h;
            (4.0 * (x * x + y * y) / (h2 * h2) - 4.0 / h2) * self.w(x, y)
        }

        /// ∂²W/∂x² = (4x²/h⁴ - 2/h²) W.
        fn dxx_w(&self, x: f64, y: f64) -> f64 {
            let h2 = self.h * self.h;
            (4.0 * x * x / (h2 * h2) - 2.0 / h2) * self.w(x, y)
        }

        /// 1/(1 - e^{-9}): the kernel's renormalisation on its support.
        fn renormalisation(&self) -> f64 {
            1.0 / (1.0 - (-9.0f64).exp())
        }

        /// Σ Δp² f(iΔp, jΔp) over the sites at r ≥ 3h (to 8h; W < e^{-64} beyond): what
        /// the kernel's cut takes from a lattice sum.
        fn beyond_support(&self, f: impl Fn(f64, f64) -> f64) -> f64 {
            let n = (8.0 * self.h / self.dp).ceil() as i64;
            let mut sum = 0.0;
            for i in -n..=n {
                for j in -n..=n {
                    let (x, y) = (i as f64 * self.dp, j as f64 * self.dp);
                    if (x * x + y * y).sqrt() >= 3.0 * self.h {
                        sum += self.dp * self.dp * f(x, y);
                    }
                }
            }
            sum
        }
    }

    /// The particle nearest `point`.
    fn nearest(particles: &Particles<2>, point: SVector<f64, 2>) -> usize {
        (0..particles.owned())
            .min_by(|&a, &b| {
                let da = (particles.position[a] - point).norm();
                let db = (particles.position[b] - point).norm();
                da.partial_cmp(&db).unwrap()
            })
            .unwrap()
    }

    #[test]
    fn every_model_gives_nu_laplacian_of_a_divergence_free_field() {
        // v = (sin y, 0): a shear field with ν∇²v = -ν (sin y, 0) and ∇·v = 0, at the
        // site (0, 0.5). h/dx = 1.8 rather than 2, whose cut at 3h = 6Δp passes through
        // the sites (±6, 0), (0, ±6): round-off in their positions decides which count
        // ((-6, 0) and (0, -6) do, the other two not), and the odd part of v no longer
        // cancels.
        //
        // Morris (and Takeda) from the Gaussian alone ([`Lattice`]): with η = yᵦ - yₐ the
        // odd part of sin(yₐ + η) cancels over the lattice, and
        //   Morris  Πₓ = 2ν Σ Vᵦ G (1 - cos η) sin yₐ = -(4ν/h²)(1 - e^{-h²/4}) sin yₐ,
        //   Takeda  Πₓ = -ν Σ Vᵦ (∇²W + ⅓∂ₓₓW)(1 - cos η) sin yₐ = -ν e^{-h²/4} sin yₐ
        // for the untruncated Gaussian, less the sites beyond 3h. Their error against
        // ν∇²v: the continuum's h²/8 and h²/4 (0.06% and 0.11% at h/dx = 1.33) and the cut
        // (together 0.26% and 2.1% at h/dx = 1.33, 0.16% and 0.93% at 1.8).
        // Monaghan-Cleary-Gingold's weight x²/r² is not smooth at r = 0, so its lattice
        // sum has no such closed form: its bound is a regression guard, the measured error
        // (6.35% at h/dx = 1.33, 1.99% at 1.8) plus a tenth.
        for (h_over_dx, monaghan_cleary_bound) in [(1.33, 0.07), (1.8, 0.022)] {
            let (particles, neighbors, params) =
                square(h_over_dx, |x| SVector::<f64, 2>::new(x[1].sin(), 0.0));
            let centre = nearest(&particles, SVector::<f64, 2>::new(0.0, 0.5));
            let y = particles.position[centre][1];
            let exact = -params.nu * y.sin();
            let lattice = Lattice {
                h: params.kernel.h(),
                dp: 0.05,
            };
            let (h2, nu, spread) = (
                lattice.h * lattice.h,
                params.nu,
                (-lattice.h * lattice.h / 4.0).exp(),
            );
            let morris = nu
                * lattice.renormalisation()
                * y.sin()
                * (-(4.0 / h2) * (1.0 - spread)
                    + (4.0 / h2)
                        * lattice.beyond_support(|x, y| lattice.w(x, y) * (1.0 - y.cos())));
            let takeda = -nu
                * lattice.renormalisation()
                * y.sin()
                * (spread
                    - lattice.beyond_support(|x, y| {
                        (lattice.laplacian_w(x, y) + lattice.dxx_w(x, y) / 3.0) * (1.0 - y.cos())
                    }));
            for (model, predicted) in [
                (ViscosityModel::Morris, Some(morris)),
                (ViscosityModel::MonaghanCleary, None),
                (ViscosityModel::Takeda, Some(takeda)),
            ] {
                let acceleration = model.acceleration(&particles, &neighbors, &params)[centre];
                let error = (acceleration[0] - exact).abs() / exact.abs();
                eprintln!("{model:?} h/dx {h_over_dx}: relative error {error:.4}");
                match predicted {
                    // Within 1e-4 of ν∇²v: the Poisson terms m ≠ 0, e^{-π²(h/Δp)²} times a
                    // polynomial in π²(h/Δp)², measured 1.7e-6 (Morris) and 2.6e-5
                    // (Takeda) at h/dx = 1.33, below 1e-10 at 1.8.
                    Some(predicted) => assert!(
                        (acceleration[0] - predicted).abs() < 1e-4 * exact.abs(),
                        "{model:?}: {} against the lattice's {predicted}",
                        acceleration[0]
                    ),
                    None => assert!(
                        error < monaghan_cleary_bound,
                        "{model:?}: {} vs {exact}",
                        acceleration[0]
                    ),
                }
                // No y part, by the lattice's mirror symmetry x -> -x (measured: 2e-13 of
                // ν∇²v, the round-off of the sites' positions).
                assert!(
                    acceleration[1].abs() < 1e-11 * exact.abs(),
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
        //
        // On a quadratic field f, fₐ - fᵦ = -∇f·r - ½ rᵀHr (r = xᵦ - xₐ, H the Hessian), the
        // odd part cancels over the lattice, and the untruncated Gaussian's moments are
        // Σ Vᵦ W rᵢrⱼ = (h²/2)δᵢⱼ and Σ Vᵦ ∇²W rᵢrⱼ = 2δᵢⱼ, Σ Vᵦ ∂ₓₓW y² = 0 ([`Lattice`]):
        // every form below is exact but for the sites beyond the cut at 3h, which give the
        // whole error.
        //   Morris = Monaghan-Cleary-Gingold, axial: ν (tr H - (2/h²) Σ' Vᵦ W rᵀHr),
        //   Takeda, axial:                          ν (tr H - ½ Σ' Vᵦ ∇²W rᵀHr),
        //   Morris, in-plane x:                     ν (2 - (2/h²) Σ' Vᵦ W 2y²),
        //   Takeda, in-plane x:                     ν (2 - Σ' Vᵦ (∇²W + ⅓∂ₓₓW) y²),
        // Σ' the sum beyond the cut, each times the renormalisation: 0.21% for Morris (both),
        // 1.91% and 1.98% for Takeda. Monaghan-Cleary-Gingold's in-plane term has no such
        // form (its weight x²/r²): its 6.32% is a measured value, kept only as the bound the
        // axial term must stay within.
        let (mut particles, neighbors, params) =
            square(1.33, |x| SVector::<f64, 2>::new(x[1] * x[1], x[0] * x[0]));
        for a in 0..particles.owned() {
            let x = particles.position[a];
            particles.axial_velocity[a] = 1.0 + x[0] * x[0] + 2.0 * x[1] * x[1] - x[0] * x[1];
        }
        let centre = nearest(&particles, SVector::zeros());
        let lattice = Lattice {
            h: params.kernel.h(),
            dp: 0.05,
        };
        let (h2, scale) = (lattice.h * lattice.h, params.nu * lattice.renormalisation());
        let hessian = |x: f64, y: f64| 2.0 * x * x + 4.0 * y * y - 2.0 * x * y;
        let morris_axial = scale
            * (6.0 - 2.0 / h2 * lattice.beyond_support(|x, y| lattice.w(x, y) * hessian(x, y)));
        let takeda_axial = scale
            * (6.0
                - 0.5 * lattice.beyond_support(|x, y| lattice.laplacian_w(x, y) * hessian(x, y)));
        let morris_planar =
            scale * (2.0 - 2.0 / h2 * lattice.beyond_support(|x, y| lattice.w(x, y) * 2.0 * y * y));
        let takeda_planar = scale
            * (2.0
                - lattice.beyond_support(|x, y| {
                    (lattice.laplacian_w(x, y) + lattice.dxx_w(x, y) / 3.0) * y * y
                }));
        for (model, axial_predicted, planar_predicted) in [
            (ViscosityModel::Morris, morris_axial, Some(morris_planar)),
            (ViscosityModel::MonaghanCleary, morris_axial, None),
            (ViscosityModel::Takeda, takeda_axial, Some(takeda_planar)),
        ] {
            let axial = model.axial_acceleration(&particles, &neighbors, &params)[centre];
            let axial_error = (axial - 6.0 * params.nu).abs() / (6.0 * params.nu);
            let planar = model.acceleration(&particles, &neighbors, &params)[centre][0];
            let planar_error = (planar - 2.0 * params.nu).abs() / (2.0 * params.nu);
            eprintln!("{model:?}: axial error {axial_error:.2e}, in-plane {planar_error:.2e}");
            // Within 1e-4 of ν∇²: the Poisson terms m ≠ 0, measured 1.7e-6 (Morris) and
            // 2.7e-5 (Takeda).
            assert!(
                (axial - axial_predicted).abs() < 1e-4 * 6.0 * params.nu,
                "{model:?}: {axial} against the lattice's {axial_predicted}"
            );
            if let Some(planar_predicted) = planar_predicted {
                assert!(
                    (planar - planar_predicted).abs() < 1e-4 * 2.0 * params.nu,
                    "{model:?}: in-plane {planar} against the lattice's {planar_predicted}"
                );
            }
            // No model diffuses w worse than it does v.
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
    /// Πₐ = λ vₐ, and -λ is the rate at which the model damps particle noise; the exact
    /// ν∇² gives λ = -2π² ν/Δp². With sᵦ = 1 - (-1)^(i+j) the lattice sums are
    /// Σ Vᵦ sᵦ f(xᵦ) = Σₘ f̂(2πm/Δp) - Σₘ f̂((2m + (1, 1))π/Δp) ([`Lattice`]), the second
    /// led by four terms of size e^{-π²(h/Δp)²/2}, and
    /// - Morris, eq. (11): λ = 2ν Σ Vᵦ G sᵦ = -(4ν/h²)(1 + 4e^{-π²(h/Δp)²}
    ///   - 4e^{-π²(h/Δp)²/2}): -2.2598 ν/Δp² at h/dx = 1.33;
    /// - Monaghan-Cleary-Gingold, eq. (10): λ = 8ν Σ Vᵦ G sᵦ x²/r², which the lattice's
    ///   symmetry x <-> y makes 4ν Σ Vᵦ G sᵦ, twice Morris's;
    /// - Takeda, eq. (13): λ = -ν Σ Vᵦ sᵦ (∇²W + ⅓∂ₓₓW), whose f̂(k) = -(k² + kₓ²/3) Ŵ(k)
    ///   vanishes at k = 0: λ = -(28π²/3)(ν/Δp²) e^{-π²(h/Δp)²/2} (1 - 2e^{-π²(h/Δp)²/2})
    ///   (the last term from the unshifted sum's m = (±1, 0), (0, ±1)): -0.0149 ν/Δp²,
    ///   and -0.0104 with the cut at 3h;
    ///
    /// each less the sites beyond the cut. Takeda's term, built on the kernel's second
    /// derivative, whose near pairs are anti-diffusive, almost cancels on the mode: it
    /// leaves particle noise undamped (docs/validation.md, Fig. 3).
    #[test]
    fn takeda_barely_damps_the_particle_scale_mode() {
        let dp = 0.05;
        let (particles, neighbors, params) = square(1.33, |x| {
            let (i, j) = ((x[0] / dp).round() as i64, (x[1] / dp).round() as i64);
            SVector::<f64, 2>::new(if (i + j) % 2 == 0 { 1.0 } else { -1.0 }, 0.0)
        });
        let centre = nearest(&particles, SVector::zeros());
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
        let lattice = Lattice {
            h: params.kernel.h(),
            dp,
        };
        let pi2 = std::f64::consts::PI.powi(2);
        let q2 = (lattice.h / dp).powi(2);
        let (alias, shifted) = ((-pi2 * q2).exp(), (-pi2 * q2 / 2.0).exp());
        let sign = |x: f64, y: f64| {
            let (i, j) = ((x / dp).round() as i64, (y / dp).round() as i64);
            if (i + j) % 2 == 0 {
                0.0
            } else {
                2.0
            }
        };
        let (h2, dp2) = (lattice.h * lattice.h, dp * dp);
        let expected_morris = -(4.0 * dp2 / h2)
            * lattice.renormalisation()
            * (1.0 + 4.0 * alias
                - 4.0 * shifted
                - lattice.beyond_support(|x, y| lattice.w(x, y) * sign(x, y)));
        let expected_takeda = -lattice.renormalisation()
            * ((28.0 * pi2 / 3.0) * shifted * (1.0 - 2.0 * shifted)
                - dp2
                    * lattice.beyond_support(|x, y| {
                        (lattice.laplacian_w(x, y) + lattice.dxx_w(x, y) / 3.0) * sign(x, y)
                    }));
        // Measured: each within 3e-13 of its prediction, the round-off of the sites'
        // positions (the Poisson terms left out are below 1e-14).
        assert!(
            (morris - expected_morris).abs() < 1e-9,
            "Morris {morris} against {expected_morris}"
        );
        assert!(
            (monaghan_cleary - 2.0 * expected_morris).abs() < 2e-9,
            "Monaghan-Cleary-Gingold {monaghan_cleary} against {}",
            2.0 * expected_morris
        );
        assert!(
            (takeda - expected_takeda).abs() < 1e-9,
            "Takeda {takeda} against {expected_takeda}"
        );
        assert!(takeda.abs() < 0.01 * morris.abs(), "Takeda {takeda}");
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
