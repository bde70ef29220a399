//! SPH approximations of the continuum operators, shared by both schemes.
//!
//! Notation (paper, section III): rₐᵦ = rₐ - rᵦ, vₐᵦ = vₐ - vᵦ, Vᵦ = mᵦ/ρᵦ and
//! ∇ₐWₐᵦ = G(rₐᵦ) rₐᵦ with G = W'/r from [`crate::physics::kernel`]. Each function evaluates one
//! operator for every owned particle (rows of the [`NeighborList`]), in parallel.
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::{NeighborList, PairSet};
use crate::physics::particles::Particles;
use nalgebra::{SMatrix, SVector};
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
    /// The same pair seen from b.
    #[inline(always)]
    pub fn reversed(&self) -> Self {
        Pair {
            a: self.b,
            b: self.a,
            r_ab: -self.r_ab,
            gradient_factor: self.gradient_factor,
        }
    }

    /// ∇ₐWₐᵦ.
    pub fn kernel_gradient(&self) -> SVector<f64, D> {
        self.r_ab * self.gradient_factor
    }
}

/// What the pair terms of a pass over each pair once read of one particle, gathered once
/// per pass into one record: a neighbour's fields come from one place instead of one
/// array each, and the divisions the terms need (1/ρ, V = m/ρ, p/ρ²) are made once per
/// particle instead of once per side of each of its pairs.
#[derive(Debug, Clone, Copy)]
pub struct PairParticle<const D: usize> {
    pub velocity: SVector<f64, D>,
    pub mass: f64,
    pub density: f64,
    /// 1/ρ.
    pub inverse_density: f64,
    /// V = m/ρ, as [`volume`].
    pub volume: f64,
    /// p/ρ², as the symmetric pressure term has it.
    pub pressure_over_density2: f64,
    /// w (Batchelor flows; 0 without axial flow).
    pub axial_velocity: f64,
}

impl<const D: usize> PairParticle<D> {
    /// The records of every particle, owned and ghosts.
    pub fn gather(particles: &Particles<D>) -> Vec<Self> {
        (0..particles.len())
            .into_par_iter()
            .map(|a| {
                let (mass, density) = (particles.mass[a], particles.density[a]);
                PairParticle {
                    velocity: particles.velocity[a],
                    mass,
                    density,
                    inverse_density: 1.0 / density,
                    volume: volume(particles, a),
                    pressure_over_density2: particles.pressure[a] / (density * density),
                    axial_velocity: particles.axial_velocity[a],
                }
            })
            .collect()
    }
}

/// Σᵦ term(pair) for every owned particle a (in parallel), from a list of every pair
/// ([`PairSet::Both`]).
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
    assert_eq!(
        neighbors.pair_set(),
        PairSet::Both,
        "sum_over_pairs needs every pair"
    );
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

/// The same sums as [`sum_over_pairs`] (to round-off) from a list holding each pair once
/// ([`PairSet::Once`]): each listed pair is evaluated from both sides, term(a, b) added to
/// a and term(b, a) to b ([`sum_over_pair_sides`]).
pub fn sum_over_pairs_once<const D: usize, T, F>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
    zero: T,
    term: F,
) -> Vec<T>
where
    T: Copy + Send + Sync + std::ops::AddAssign,
    F: Fn(&Pair<D>) -> T + Sync,
{
    sum_over_pair_sides(
        &particles.position,
        neighbors,
        kernel,
        zero,
        #[inline(always)]
        |pair| (term(pair), term(&pair.reversed())),
    )
}

/// Neighbours whose kernel factors [`sum_over_pair_sides`] computes together: a whole row
/// of the paper's lattices (about 28 pairs each once, the skin's included) in one batch.
pub const KERNEL_BATCH: usize = 32;

/// Σ over the pairs of a list holding each pair once ([`PairSet::Once`]) of a term that
/// gives both sides of a pair at once, `sides(pair) = (term(a, b), term(b, a))`: the first
/// is added to a, the second to b when b is owned (a ghost's sums belong to its own rank,
/// which lists the pair too). G(rₐᵦ) is computed from `positions` (pairs in the skin,
/// beyond the support, are skipped): one kernel evaluation and one neighbour look-up per
/// pair, where stored lists cost two of each plus a refresh pass; and a term whose two
/// sides share their factors (most are ± a weight of the other particle times one
/// symmetric factor) computes those once.
///
/// A row's kernel factors are computed a batch of [`KERNEL_BATCH`] neighbours at a time
/// ([`Kernel::gradient_factors_from_squared`], a loop the compiler vectorises), before
/// the terms.
///
/// The rows are split into one block per rayon thread; each block sums into its own
/// array (pairs reach back to earlier rows), and the arrays are added in block order.
pub fn sum_over_pair_sides<const D: usize, T, F>(
    positions: &[SVector<f64, D>],
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
    zero: T,
    sides: F,
) -> Vec<T>
where
    T: Copy + Send + Sync + std::ops::AddAssign,
    F: Fn(&Pair<D>) -> (T, T) + Sync,
{
    assert_eq!(
        neighbors.pair_set(),
        PairSet::Once,
        "sum_over_pair_sides needs each pair once"
    );
    let rows = neighbors.rows();
    let block = rows.div_ceil(rayon::current_num_threads()).max(1);
    let sum_block = |first: usize| {
        let mut sums = vec![zero; rows];
        let mut separations = [SVector::<f64, D>::zeros(); KERNEL_BATCH];
        let (mut squared, mut factors) = ([0.0; KERNEL_BATCH], [0.0; KERNEL_BATCH]);
        for a in first..(first + block).min(rows) {
            let mut sum_a = zero;
            let x_a = positions[a];
            for batch in neighbors.neighbors_of(a).chunks(KERNEL_BATCH) {
                let n = batch.len();
                for ((&b, r_ab), r2) in batch.iter().zip(&mut separations).zip(&mut squared) {
                    *r_ab = x_a - positions[b as usize];
                    *r2 = r_ab.norm_squared();
                }
                kernel.gradient_factors_from_squared(&squared[..n], &mut factors[..n]);
                for ((&b, &r_ab), &gradient_factor) in batch.iter().zip(&separations).zip(&factors)
                {
                    if gradient_factor == 0.0 {
                        continue; // in the skin, beyond the support
                    }
                    let b = b as usize;
                    let (to_a, to_b) = sides(&Pair {
                        a,
                        b,
                        r_ab,
                        gradient_factor,
                    });
                    sum_a += to_a;
                    if b < rows {
                        sums[b] += to_b;
                    }
                }
            }
            sums[a] += sum_a;
        }
        sums
    };
    let firsts: Vec<usize> = (0..rows).step_by(block).collect();
    let mut blocks: Vec<Vec<T>> = firsts.into_par_iter().map(sum_block).collect();
    let Some(mut total) = (!blocks.is_empty()).then(|| blocks.remove(0)) else {
        return Vec::new();
    };
    for other in blocks {
        total
            .par_iter_mut()
            .zip(other.into_par_iter())
            .for_each(|(sum, part)| *sum += part);
    }
    total
}

/// Σᵦ term(pair) for every owned particle, from either kind of list: [`sum_over_pairs`]
/// for lists of every pair, [`sum_over_pairs_once`] for lists of each pair once.
pub fn sum_over_neighbors<const D: usize, T, F>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
    zero: T,
    term: F,
) -> Vec<T>
where
    T: Copy + Send + Sync + std::ops::AddAssign,
    F: Fn(&Pair<D>) -> T + Sync,
{
    match neighbors.pair_set() {
        PairSet::Both => sum_over_pairs(particles, neighbors, zero, term),
        PairSet::Once => sum_over_pairs_once(particles, neighbors, kernel, zero, term),
    }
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

/// One pair's term of the difference-form gradient of a vector field,
/// Vᵦ (fᵦ - fₐ) ⊗ ∇ₐWₐᵦ (row i, column j: ∂fᵢ/∂xⱼ).
pub fn gradient_term<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    field: &[SVector<f64, D>],
) -> SMatrix<f64, D, D> {
    (field[pair.b] - field[pair.a]) * pair.kernel_gradient().transpose() * volume(particles, pair.b)
}

/// One pair's term of the gradient-correction matrix M = Σᵦ Vᵦ (xᵦ - xₐ) ⊗ ∇ₐWₐᵦ
/// (Bonet and Lok, 1999), the [`gradient_term`] of the positions: a difference-form
/// gradient times M⁻¹ is exact for every linear field, whatever the lattice and near the
/// wall.
pub fn correction_term<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
) -> SMatrix<f64, D, D> {
    gradient_term(particles, pair, &particles.position)
}

/// M⁻¹ of a particle's summed [`correction_term`]s, or the identity where M cannot be
/// inverted (the plain difference form there).
pub fn correction_inverse<const D: usize>(m: &SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
    m.try_inverse().unwrap_or_else(SMatrix::identity)
}

/// Mₐ⁻¹ ([`correction_inverse`] of the summed [`correction_term`]s) at every owned
/// particle, from a list of every pair. The positions stay put during an ISPH step, so
/// one set serves the step's divergence and pressure gradients.
pub fn correction_inverses<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
) -> Vec<SMatrix<f64, D, D>> {
    sum_over_pairs(particles, neighbors, SMatrix::zeros(), |pair| {
        correction_term(particles, pair)
    })
    .iter()
    .map(correction_inverse)
    .collect()
}

/// Kernel-gradient-corrected divergence, tr(Gₐ Mₐ⁻¹) with Gₐ = Σᵦ Vᵦ (vᵦ - vₐ) ⊗ ∇ₐWₐᵦ
/// (Bonet and Lok 1999): exact for every linear field on any particle arrangement, where
/// the plain [`divergence`] gives a sheared, disordered lattice's shear flow a spurious
/// divergence of the order of the strain times |M - I|. `inverses` from
/// [`correction_inverses`].
pub fn corrected_divergence<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    field: &[SVector<f64, D>],
    inverses: &[SMatrix<f64, D, D>],
) -> Vec<f64> {
    sum_over_pairs(particles, neighbors, SMatrix::zeros(), |pair| {
        gradient_term(particles, pair, field)
    })
    .iter()
    .zip(inverses)
    .map(|(gradient, inverse)| (gradient * inverse).trace())
    .collect()
}

/// Kernel-gradient-corrected pressure gradient, Mₐ⁻ᵀ Σᵦ Vᵦ (pᵦ - pₐ) ∇ₐWₐᵦ: exact for every
/// linear pressure on any particle arrangement (the difference form's sum is Mᵀ∇p for
/// it), and like [`pressure_gradient_difference`] blind to a constant.
pub fn corrected_pressure_gradient<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    inverses: &[SMatrix<f64, D, D>],
) -> Vec<SVector<f64, D>> {
    pressure_gradient_difference(particles, neighbors)
        .iter()
        .zip(inverses)
        .map(|(gradient, inverse)| inverse.transpose() * gradient)
        .collect()
}

/// Sums of [`velocity_gradient`] for one particle: Σᵦ Vᵦ (vᵦ - vₐ) ⊗ ∇ₐWₐᵦ and the
/// same of the positions, Σᵦ Vᵦ (xᵦ - xₐ) ⊗ ∇ₐWₐᵦ (≈ I for a full, uniform support).
#[derive(Debug, Clone, Copy)]
struct GradientSums<const D: usize> {
    velocity: SMatrix<f64, D, D>,
    position: SMatrix<f64, D, D>,
}

impl<const D: usize> std::ops::AddAssign for GradientSums<D> {
    fn add_assign(&mut self, other: Self) {
        self.velocity += other.velocity;
        self.position += other.position;
    }
}

/// The velocity gradient (∇v)ᵢⱼ = ∂vᵢ/∂xⱼ at every owned particle, kernel-gradient
/// corrected: the difference form G = Σᵦ Vᵦ (vᵦ - vₐ) ⊗ ∇ₐWₐᵦ times the inverse of the
/// same sum of the positions, M ([`correction_term`]), so that every linear field has
/// its exact gradient whatever the lattice and near the wall. On a uniform lattice with a full support M ≈ I, and the plain difference form
/// (that of [`divergence`]) is off by the few per cent by which M differs from I on the
/// ring lattice. Where M cannot be inverted the plain form is returned.
pub fn velocity_gradient<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
) -> Vec<SMatrix<f64, D, D>> {
    let zero = GradientSums {
        velocity: SMatrix::zeros(),
        position: SMatrix::zeros(),
    };
    let sums = match neighbors.pair_set() {
        PairSet::Both => sum_over_pairs(particles, neighbors, zero, |pair| GradientSums {
            velocity: gradient_term(particles, pair, &particles.velocity),
            position: correction_term(particles, pair),
        }),
        PairSet::Once => {
            // Both sides share the products (fᵦ - fₐ) ⊗ ∇ₐWₐᵦ (b's is (fₐ - fᵦ) ⊗ ∇ᵦWᵦₐ,
            // the same), each side weighting them by the other particle's volume.
            let volumes: Vec<f64> = (0..particles.len())
                .into_par_iter()
                .map(|a| volume(particles, a))
                .collect();
            let v = &particles.velocity;
            let sides = |pair: &Pair<D>| {
                let gradient = pair.kernel_gradient().transpose();
                let velocity = (v[pair.b] - v[pair.a]) * gradient;
                let position = -pair.r_ab * gradient;
                let side = |volume: f64| GradientSums {
                    velocity: velocity * volume,
                    position: position * volume,
                };
                (side(volumes[pair.b]), side(volumes[pair.a]))
            };
            sum_over_pair_sides(&particles.position, neighbors, kernel, zero, sides)
        }
    };
    sums.into_iter()
        .map(|sum| sum.velocity * correction_inverse(&sum.position))
        .collect()
}

/// The axial vorticity ω = ∂v_y/∂x - ∂v_x/∂y (the curl in the plane of the first two
/// axes) at every owned particle, from the corrected [`velocity_gradient`]. Dummy
/// particles take part with their zero velocity; their own vorticity is returned too (the
/// wall's layer), and the diagnostics leave it out.
pub fn vorticity<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
) -> Vec<f64> {
    velocity_gradient(particles, neighbors, kernel)
        .iter()
        .map(|gradient| gradient[(1, 0)] - gradient[(0, 1)])
        .collect()
}

/// One pair's term of the continuity equation (3) in SPH form,
/// dρₐ/dt = Σᵦ mᵦ vₐᵦ·∇ₐWₐᵦ.
#[inline(always)] // called twice per pair in the pair loops
pub fn continuity_term<const D: usize>(particles: &Particles<D>, pair: &Pair<D>) -> f64 {
    particles.mass[pair.b]
        * (particles.velocity[pair.a] - particles.velocity[pair.b]).dot(&pair.kernel_gradient())
}

/// Both sides of a pair's [`continuity_term`], a's and b's, from the gathered particles:
/// vᵦₐ·∇ᵦWᵦₐ = vₐᵦ·∇ₐWₐᵦ, so one dot product serves both.
#[inline(always)] // called once per pair in the pair loops
pub fn continuity_sides<const D: usize>(
    gathered: &[PairParticle<D>],
    pair: &Pair<D>,
) -> (f64, f64) {
    let (a, b) = (&gathered[pair.a], &gathered[pair.b]);
    let flux = (a.velocity - b.velocity).dot(&pair.kernel_gradient());
    (b.mass * flux, a.mass * flux)
}

/// One pair's term of the δ-SPH density diffusion added to the continuity equation
/// (Molteni and Colagrossi 2009, Comput. Phys. Commun. 180, 861):
/// Dₐ = δ h c₀ Σᵦ Vᵦ 2(ρₐ - ρᵦ) rₐᵦ·∇ₐWₐᵦ / |rₐᵦ|², a Laplacian of the density
/// (`coefficient` = δ h c₀). For the Gaussian kernel rₐᵦ·∇ₐWₐᵦ / |rₐᵦ|² is the kernel's
/// gradient factor, so the term has no singularity. It damps the particle-scale density,
/// and so pressure, noise of WCSPH; Σₐ Vₐ Dₐ = 0 (the pair weight VₐVᵦ is symmetric and
/// the difference antisymmetric), so it moves density between particles, creating none.
#[inline(always)] // called twice per pair in the pair loops
pub fn density_diffusion_term<const D: usize>(
    particles: &Particles<D>,
    pair: &Pair<D>,
    coefficient: f64,
) -> f64 {
    let (density_a, density_b) = (particles.density[pair.a], particles.density[pair.b]);
    coefficient * volume(particles, pair.b) * 2.0 * (density_a - density_b) * pair.gradient_factor
}

/// Both sides of a pair's [`density_diffusion_term`], a's and b's, from the gathered
/// particles (none for a zero coefficient).
#[inline(always)] // called once per pair in the pair loops
pub fn density_diffusion_sides<const D: usize>(
    gathered: &[PairParticle<D>],
    pair: &Pair<D>,
    coefficient: f64,
) -> (f64, f64) {
    if coefficient == 0.0 {
        return (0.0, 0.0);
    }
    let (a, b) = (&gathered[pair.a], &gathered[pair.b]);
    let g = pair.gradient_factor;
    (
        coefficient * b.volume * 2.0 * (a.density - b.density) * g,
        coefficient * a.volume * 2.0 * (b.density - a.density) * g,
    )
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

/// Shepard average of a scalar field, ⟨φ⟩ₐ = Σᵦ Vᵦ φᵦ Wₐᵦ / Σᵦ Vᵦ Wₐᵦ over a and its
/// neighbours (Shepard 1968; the density filter of Colagrossi and Landrini 2003, J.
/// Comput. Phys. 191, 448). It keeps a constant exactly and damps a mode of wavelength λ
/// by about exp(-(πh/λ)²), the Gaussian's transform: to 0.013 at the lattice's 2Δp for
/// h/dx = 1.33, against 0.99 at a vortex core's 2π for h = 0.2. Used to take the
/// particle-scale part out of the previous pressure of the incremental projection.
pub fn shepard_average<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
    field: &[f64],
) -> Vec<f64> {
    let own_weight = kernel.value(0.0);
    let sums = sum_over_pairs(particles, neighbors, SVector::<f64, 2>::zeros(), |pair| {
        let value = kernel.value_of_pair(pair.r_ab.norm_squared(), pair.gradient_factor);
        let weight = volume(particles, pair.b) * value;
        SVector::<f64, 2>::new(weight * field[pair.b], weight)
    });
    sums.iter()
        .enumerate()
        .map(|(a, sum)| {
            let own = volume(particles, a) * own_weight;
            (sum[0] + own * field[a]) / (sum[1] + own)
        })
        .collect()
}

/// The particle concentration Cₐ = Σᵦ Vᵦ Wₐᵦ over a and its neighbours (a's own term
/// included): 1 where the particles fill space as their volumes say, below 1 where
/// they have spread apart, above where they have crowded. The kernel-sum density is
/// ρ₀Cₐ for particles of equal volume.
pub fn concentration<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    kernel: &Kernel<D>,
) -> Vec<f64> {
    let own_weight = kernel.value(0.0);
    let sums = sum_over_pairs(particles, neighbors, 0.0, |pair| {
        volume(particles, pair.b)
            * kernel.value_of_pair(pair.r_ab.norm_squared(), pair.gradient_factor)
    });
    sums.iter()
        .enumerate()
        .map(|(a, sum)| sum + volume(particles, a) * own_weight)
        .collect()
}

/// How WCSPH's pressure acceleration -(1/ρ)∇p is discretised (`wcsph.pressure_gradient`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PressureGradientForm {
    /// -Σᵦ mᵦ (pₐ/ρₐ² + pᵦ/ρᵦ²) ∇ₐWₐᵦ (the paper's; Monaghan 1992): pair forces equal
    /// and opposite, so momentum is conserved exactly, but where p < 0 each pair pulls
    /// together (the tensile instability).
    #[default]
    Symmetric,
    /// The tensile-instability control of δ⁺-SPH (Sun, Colagrossi, Marrone and Zhang
    /// 2017, Comput. Methods Appl. Mech. Eng. 315, 25): the symmetric form where pₐ ≥ 0,
    /// the difference form -(1/ρₐ) Σᵦ Vᵦ (pᵦ - pₐ) ∇ₐWₐᵦ where pₐ < 0, which is blind to
    /// the pressure's level and so cannot pull particles together. A domain without a
    /// free surface needs no exception to the switch.
    TensileControl,
    /// The difference form everywhere, as in the ISPH projection
    /// ([`pressure_gradient_difference`]).
    Difference,
}

impl PressureGradientForm {
    /// One pair's term of -(1/ρₐ)∇pₐ in this form.
    #[inline(always)] // called twice per pair in the pair loops
    pub fn acceleration_term<const D: usize>(
        self,
        particles: &Particles<D>,
        pair: &Pair<D>,
    ) -> SVector<f64, D> {
        pair.kernel_gradient() * -self.coefficient(particles, pair)
    }

    /// Both sides of a pair's [`PressureGradientForm::acceleration_term`], a's and b's
    /// (∇ᵦWᵦₐ = -∇ₐWₐᵦ); the symmetric form's from the gathered p/ρ², its sum
    /// pₐ/ρₐ² + pᵦ/ρᵦ² made once for both.
    #[inline(always)] // called once per pair in the pair loops
    pub fn acceleration_sides<const D: usize>(
        self,
        particles: &Particles<D>,
        gathered: &[PairParticle<D>],
        pair: &Pair<D>,
    ) -> (SVector<f64, D>, SVector<f64, D>) {
        let (coefficient_a, coefficient_b) = match self {
            PressureGradientForm::Symmetric => {
                let (a, b) = (&gathered[pair.a], &gathered[pair.b]);
                let sum = a.pressure_over_density2 + b.pressure_over_density2;
                (b.mass * sum, a.mass * sum)
            }
            _ => (
                self.coefficient(particles, pair),
                self.coefficient(particles, &pair.reversed()),
            ),
        };
        let gradient = pair.kernel_gradient();
        (gradient * -coefficient_a, gradient * coefficient_b)
    }

    /// The coefficient c of a pair's term -c ∇ₐWₐᵦ.
    #[inline(always)]
    fn coefficient<const D: usize>(self, particles: &Particles<D>, pair: &Pair<D>) -> f64 {
        let (p, rho) = (&particles.pressure, &particles.density);
        let (a, b) = (pair.a, pair.b);
        let difference = match self {
            PressureGradientForm::Symmetric => false,
            PressureGradientForm::TensileControl => p[a] < 0.0,
            PressureGradientForm::Difference => true,
        };
        if difference {
            particles.mass[b] * (p[b] - p[a]) / (rho[a] * rho[b])
        } else {
            particles.mass[b] * (p[a] / (rho[a] * rho[a]) + p[b] / (rho[b] * rho[b]))
        }
    }
}

/// Monaghan's artificial stress against the tensile instability (Monaghan 2000,
/// J. Comput. Phys. 159, 290; Gray, Monaghan and Swift 2001): where the pressure is
/// negative, the symmetric pressure force of [`PressureGradientForm::Symmetric`] pulls
/// neighbours together, and particles clump in pairs. The term adds a short-range
/// repulsion, -Σᵦ mᵦ (Rₐ + Rᵦ) fₐᵦⁿ ∇ₐWₐᵦ with Rₐ = ε |pₐ|/ρₐ² where pₐ < 0 (0 elsewhere),
/// fₐᵦ = W(rₐᵦ)/W(Δp) and n = 4: at the lattice spacing it is ε times the pressure term,
/// and it falls off as W⁴ beyond, so it acts on particle pairs closer than the spacing.
/// For the Gaussian kernel W ∝ G, so fₐᵦ = G(rₐᵦ)/G(Δp).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArtificialStress {
    epsilon: f64,
    /// G(Δp) of the initial spacing Δp.
    spacing_factor: f64,
}

impl ArtificialStress {
    /// The exponent n of fₐᵦⁿ (Monaghan's choice).
    pub const EXPONENT: i32 = 4;

    /// ε (`wcsph.artificial_stress`) for particles spaced `spacing` apart; None for ε = 0.
    pub fn new<const D: usize>(epsilon: f64, kernel: &Kernel<D>, spacing: f64) -> Option<Self> {
        (epsilon > 0.0).then(|| ArtificialStress {
            epsilon,
            spacing_factor: kernel.gradient_factor_from_squared(spacing * spacing),
        })
    }

    /// Rₐ = ε |pₐ|/ρₐ² for pₐ < 0, else 0.
    fn stress<const D: usize>(&self, particles: &Particles<D>, a: usize) -> f64 {
        let (p, rho) = (particles.pressure[a], particles.density[a]);
        if p < 0.0 {
            -self.epsilon * p / (rho * rho)
        } else {
            0.0
        }
    }

    /// One pair's term, -mᵦ (Rₐ + Rᵦ) fₐᵦⁿ ∇ₐWₐᵦ (antisymmetric in a and b times the
    /// masses, like the pressure term, so momentum is conserved).
    pub fn term<const D: usize>(
        &self,
        particles: &Particles<D>,
        pair: &Pair<D>,
    ) -> SVector<f64, D> {
        let stress = self.stress(particles, pair.a) + self.stress(particles, pair.b);
        if stress == 0.0 {
            return SVector::zeros();
        }
        let f = (pair.gradient_factor / self.spacing_factor).powi(Self::EXPONENT);
        pair.kernel_gradient() * (-particles.mass[pair.b] * stress * f)
    }
}

/// Weight of the pair a–b in the SPH Laplacian of eq. (9):
/// ∇²pₐ ≈ Σᵦ wₐᵦ (pₐ - pᵦ) with wₐᵦ = 2 Vᵦ rₐᵦ·∇ₐWₐᵦ / rₐᵦ² = 2 Vᵦ G(rₐᵦ) (≤ 0).
///
/// Vᵦ is replaced by the pair mean (Vₐ + Vᵦ)/2, equal to Vᵦ for the equal masses and
/// densities of ISPH, which keeps the matrix exactly symmetric in every case.
pub fn laplacian_weight<const D: usize>(particles: &Particles<D>, pair: &Pair<D>) -> f64 {
    laplacian_weight_of_volumes(
        volume(particles, pair.a),
        volume(particles, pair.b),
        pair.gradient_factor,
    )
}

/// [`laplacian_weight`] from the pair's volumes Vₐ, Vᵦ and G(rₐᵦ), for loops that have
/// the volumes at hand (the matrix assembly computes each once, not once per pair).
pub fn laplacian_weight_of_volumes(volume_a: f64, volume_b: f64, gradient_factor: f64) -> f64 {
    (volume_a + volume_b) * gradient_factor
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::neighbors::CellGrid;
    use crate::physics::particles::Particle;

    #[test]
    fn each_pair_once_gives_the_sums_of_every_pair() {
        // Scattered particles of unequal masses and densities; the last 150 act as ghosts.
        let particles = Particles::from_particles((0..800).map(|i| {
            let t = i as f64;
            Particle {
                position: SVector::<f64, 2>::new(
                    (t * 0.7548776662).fract(),
                    (t * 0.5698402910).fract(),
                ),
                velocity: SVector::<f64, 2>::new((t * 0.31).sin(), (t * 0.17).cos()),
                density: 1.0 + 0.1 * (t * 0.13).sin(),
                mass: 1.0 + 0.5 * (t * 0.29).cos(),
                pressure: (t * 0.07).sin(),
                id: i,
                boundary: false,
                acceleration: SVector::zeros(),
                vorticity: 0.0,
                axial_velocity: 0.0,
            }
        }));
        let rows = 650;
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 0.03);
        let skin = 0.2 * kernel.h();
        let grid = CellGrid::new(
            SVector::zeros(),
            SVector::repeat(1.0),
            kernel.support_radius() + skin,
        );
        let positions = &particles.position;
        let both =
            NeighborList::build_with_skin(&grid, &kernel, positions, rows, skin, PairSet::Both);
        let once =
            NeighborList::build_with_skin(&grid, &kernel, positions, rows, skin, PairSet::Once);
        assert!(once.pairs() < both.pairs() * 6 / 10);
        // The pressure changes sign over the particles: every branch of every form.
        for form in FORMS {
            let term = |pair: &Pair<2>| {
                form.acceleration_term(&particles, pair)
                    + SVector::<f64, 2>::repeat(continuity_term(&particles, pair))
            };
            let expected = sum_over_pairs(&particles, &both, SVector::zeros(), term);
            let got = sum_over_pairs_once(&particles, &once, &kernel, SVector::zeros(), term);
            // The same terms by their two sides at once, from the gathered particles, with
            // the density diffusion in the second component.
            let gathered = PairParticle::gather(&particles);
            let sides = sum_over_pair_sides(
                &particles.position,
                &once,
                &kernel,
                SVector::zeros(),
                |pair| {
                    let (pressure_a, pressure_b) =
                        form.acceleration_sides(&particles, &gathered, pair);
                    let (continuity_a, continuity_b) = continuity_sides(&gathered, pair);
                    let (diffusion_a, diffusion_b) = density_diffusion_sides(&gathered, pair, 0.3);
                    (
                        pressure_a + SVector::<f64, 2>::new(continuity_a, diffusion_a),
                        pressure_b + SVector::<f64, 2>::new(continuity_b, diffusion_b),
                    )
                },
            );
            let expected_sides = sum_over_pairs(&particles, &both, SVector::zeros(), |pair| {
                form.acceleration_term(&particles, pair)
                    + SVector::<f64, 2>::new(
                        continuity_term(&particles, pair),
                        density_diffusion_term(&particles, pair, 0.3),
                    )
            });
            let scale = expected.iter().map(|v| v.norm()).fold(0.0, f64::max);
            for (a, (e, g)) in expected.iter().zip(&got).enumerate() {
                assert!(
                    (e - g).norm() < 1e-12 * scale,
                    "{form:?}, particle {a}: {e} vs {g}"
                );
                let (e, g) = (expected_sides[a], sides[a]);
                assert!(
                    (e - g).norm() < 1e-12 * scale,
                    "{form:?}, particle {a}, both sides: {e} vs {g}"
                );
            }
        }
    }

    #[test]
    fn corrected_divergence_and_pressure_gradient_are_exact_for_linear_fields() {
        // Scattered particles (no lattice) of unequal volumes: a shear flow with a
        // divergence of 0.2 and a linear pressure, at the particles a full support away
        // from the cloud's edge.
        let shear = nalgebra::Matrix2::new(0.1, 0.7, -0.4, 0.1);
        let slope = SVector::<f64, 2>::new(0.3, -0.8);
        let particles = Particles::from_particles((0..3000).map(|i| {
            let t = i as f64;
            let position =
                SVector::<f64, 2>::new((t * 0.7548776662).fract(), (t * 0.5698402910).fract());
            Particle {
                velocity: shear * position,
                pressure: 2.0 + slope.dot(&position),
                density: 1.0 + 0.1 * (t * 0.13).sin(),
                ..Particle::at_rest(i, position, 1.0, (1.0 + 0.5 * (t * 0.29).cos()) / 3000.0)
            }
        }));
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 0.04);
        let grid = CellGrid::new(
            SVector::zeros(),
            SVector::repeat(1.0),
            kernel.support_radius(),
        );
        let (positions, rows) = (&particles.position, particles.len());
        let both =
            NeighborList::build_with_skin(&grid, &kernel, positions, rows, 0.0, PairSet::Both);
        let inverses = correction_inverses(&particles, &both);
        let corrected = corrected_divergence(&particles, &both, &particles.velocity, &inverses);
        let plain = divergence(&particles, &both, &particles.velocity);
        let gradient = corrected_pressure_gradient(&particles, &both, &inverses);
        let plain_gradient = pressure_gradient_difference(&particles, &both);
        let margin = kernel.support_radius();
        let inside =
            (0..rows).filter(|&a| positions[a].iter().all(|&x| x > margin && x < 1.0 - margin));
        let (mut worst, mut worst_plain) = (0.0f64, 0.0f64);
        for a in inside {
            assert!((corrected[a] - 0.2).abs() < 1e-10, "{a}: {}", corrected[a]);
            assert!((gradient[a] - slope).norm() < 1e-10, "{a}: {}", gradient[a]);
            worst = worst.max((gradient[a] - slope).norm());
            worst_plain = worst_plain
                .max((plain[a] - 0.2).abs())
                .max((plain_gradient[a] - slope).norm());
        }
        // The disorder the correction removes: the plain forms are off by far more.
        assert!(worst_plain > 1e-2, "plain forms off by only {worst_plain}");
        assert!(worst < 1e-10);
    }

    const FORMS: [PressureGradientForm; 3] = [
        PressureGradientForm::Symmetric,
        PressureGradientForm::TensileControl,
        PressureGradientForm::Difference,
    ];

    /// p = p₀ + 0.3 x at unit density: the difference form gives -∇p = (-0.3, 0) inside
    /// the disc whatever p₀, the symmetric one moves with p₀ by the lattice's Σ Vᵦ∇Wₐᵦ,
    /// and the tensile control is the difference form where p < 0 and the symmetric one
    /// where p > 0.
    #[test]
    fn pressure_gradient_forms_on_a_linear_field() {
        let (mut particles, kernel, both, _) = lattice_with(|_| SVector::zeros());
        let accelerations = |particles: &Particles<2>, form: PressureGradientForm| {
            sum_over_pairs(particles, &both, SVector::zeros(), |pair| {
                form.acceleration_term(particles, pair)
            })
        };
        let mut by_level = Vec::new();
        for level in [-5.0, 5.0] {
            for a in 0..particles.len() {
                particles.pressure[a] = level + 0.3 * particles.position[a].x;
            }
            by_level.push(FORMS.map(|form| accelerations(&particles, form)));
        }
        let interior: Vec<usize> = (0..both.rows())
            .filter(|&a| particles.position[a].norm() < 5.0 - 4.0 * kernel.h())
            .collect();
        let expected = SVector::<f64, 2>::new(-0.3, 0.0);
        let [negative, positive] = &by_level[..] else {
            unreachable!()
        };
        // Σᵦ mᵦ∇ₐWₐᵦ, the lattice's error, which a ring lattice does not cancel.
        let lattice_error = sum_over_pairs(&particles, &both, SVector::zeros(), |pair| {
            pair.kernel_gradient() * particles.mass[pair.b]
        });
        for &a in &interior {
            // Level-blind difference form, close to -∇p: off by 0.3 times the ring
            // lattice's departure of Σᵦ Vᵦ (xᵦ - xₐ) ⊗ ∇ₐWₐᵦ from -I, which has no closed
            // form (a regression guard: measured 0.0135 at worst, bound 0.015).
            assert!((negative[2][a] - positive[2][a]).norm() < 1e-12);
            assert!(
                (negative[2][a] - expected).norm() < 0.015,
                "{}",
                negative[2][a]
            );
            // The switch picks a form per particle by the sign of its pressure.
            assert_eq!(negative[1][a], negative[2][a]);
            assert_eq!(positive[1][a], positive[0][a]);
            // The symmetric form moves with the level by -2Δp₀ Σᵦ mᵦ∇ₐWₐᵦ (ρ = 1).
            let shift = positive[0][a] - negative[0][a];
            assert!(
                (shift + lattice_error[a] * 20.0).norm() < 1e-9,
                "{shift} vs {}",
                lattice_error[a]
            );
        }
    }

    /// The ring lattice of radius 5 with a velocity field, and its lists of every pair
    /// and of each pair once.
    fn lattice_with(
        velocity: impl Fn(SVector<f64, 2>) -> SVector<f64, 2>,
    ) -> (Particles<2>, Kernel<2>, NeighborList, NeighborList) {
        let lattice = crate::physics::lattice::RingLattice {
            radius: 5.0,
            rings: 60,
            boundary_rows: 3,
        };
        let dp = lattice.spacing();
        let particles = Particles::from_particles(lattice.sites().map(|site| Particle {
            velocity: velocity(site.position),
            ..Particle::at_rest(site.id, site.position, 1.0, dp * dp)
        }));
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 1.33 * dp);
        let extent = SVector::<f64, 2>::repeat(5.0 + kernel.support_radius());
        let grid = CellGrid::new(-extent, extent, kernel.support_radius());
        let (positions, owned) = (&particles.position, particles.owned());
        let both =
            NeighborList::build_with_skin(&grid, &kernel, positions, owned, 0.0, PairSet::Both);
        let once =
            NeighborList::build_with_skin(&grid, &kernel, positions, owned, 0.0, PairSet::Once);
        (particles, kernel, both, once)
    }

    #[test]
    fn vorticity_of_rotation_and_of_a_lamb_oseen_vortex() {
        // Solid-body rotation plus a shear, v = Ω (-y, x) + (0.3 y, 0): ω = 2Ω - 0.3
        // everywhere, the edge of the lattice included (the correction makes every linear
        // field exact).
        let (particles, kernel, both, once) =
            lattice_with(|x| SVector::<f64, 2>::new(-0.7 * x[1] + 0.3 * x[1], 0.7 * x[0]));
        let interior = 5.0 - kernel.support_radius() - 0.2;
        for list in [&both, &once] {
            let omega = vorticity(&particles, list, &kernel);
            let worst = omega.iter().map(|w| (w - 1.1).abs()).fold(0.0, f64::max);
            assert!(worst < 1e-9, "rotation and shear: worst error {worst}");
        }
        // Lamb-Oseen, q = 0.5: ω = 2q e^{-r²}. What is left is the kernel's smoothing,
        // (h²/4)∇²ω = -h² at the centre: 1.2% of the peak at h = 0.11.
        let (particles, kernel, both, once) =
            lattice_with(|x| crate::physics::flows::lamb_oseen_velocity(0.5, x));
        let omega = vorticity(&particles, &both, &kernel);
        let worst = (0..particles.owned())
            .filter(|a| particles.position[*a].norm() < interior)
            .map(|a| (omega[a] - (-particles.position[a].norm_squared()).exp()).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 0.013,
            "Lamb-Oseen: worst error {worst} of a peak of 1"
        );
        let from_once = vorticity(&particles, &once, &kernel);
        for (a, (x, y)) in omega.iter().zip(&from_once).enumerate() {
            assert!((x - y).abs() < 1e-12, "particle {a}: {x} vs {y}");
        }
    }

    #[test]
    fn concentration_is_one_on_the_lattice_and_follows_a_spread() {
        // The ring lattice's particles fill space as their volumes Δp² say: ring k holds
        // nint(2πk) particles in an annulus of area 2πk Δp², so the mean C is 1 up to the
        // rounding and the rings' irregularity, away from the edge (no dummies here).
        // Measured: 6e-5 from 1, against the bound 2e-4; single particles near the
        // centre's short rings are off by up to 6%.
        let (mut particles, kernel, both, _) = lattice_with(|_| SVector::zeros());
        let interior = 5.0 - kernel.support_radius() - 0.2;
        let inside: Vec<usize> = (0..particles.owned())
            .filter(|&a| particles.position[a].norm() < interior)
            .collect();
        let before = concentration(&particles, &both, &kernel);
        let mean = inside.iter().map(|&a| before[a]).sum::<f64>() / inside.len() as f64;
        assert!((mean - 1.0).abs() < 2e-4, "mean concentration {mean}");
        // Spread uniformly by 1% in each direction: C falls by the area's 2%, to the
        // change of the lattice's irregularity with Δp/h (measured: 9.8e-4 at worst).
        for x in particles.position.iter_mut() {
            *x *= 1.01;
        }
        let extent = SVector::<f64, 2>::repeat(5.1 + kernel.support_radius());
        let grid = CellGrid::new(-extent, extent, kernel.support_radius());
        let owned = particles.owned();
        let spread = NeighborList::build_with_skin(
            &grid,
            &kernel,
            &particles.position,
            owned,
            0.0,
            PairSet::Both,
        );
        let after = concentration(&particles, &spread, &kernel);
        for &a in inside
            .iter()
            .filter(|&&a| particles.position[a].norm() < interior - 0.5)
        {
            let ratio = after[a] / before[a];
            assert!((ratio - 1.0 / 1.0201).abs() < 1e-3, "particle {a}: {ratio}");
        }
    }

    #[test]
    fn shepard_average_keeps_constants_and_smooth_fields_and_damps_particle_noise() {
        let (particles, kernel, both, _) = lattice_with(|_| SVector::zeros());
        let owned = particles.owned();
        let constant = shepard_average(&particles, &both, &kernel, &vec![2.5; owned]);
        assert!(constant.iter().all(|p| (p - 2.5).abs() < 1e-12));
        // A vortex core's pressure-like profile: changed by the smoothing's (h²/4)∇² only.
        let smooth: Vec<f64> = (0..owned)
            .map(|a| (-particles.position[a].norm_squared()).exp())
            .collect();
        let averaged = shepard_average(&particles, &both, &kernel, &smooth);
        let interior = 5.0 - kernel.support_radius() - 0.2;
        let worst = (0..owned)
            .filter(|&a| particles.position[a].norm() < interior)
            .map(|a| (averaged[a] - smooth[a]).abs())
            .fold(0.0, f64::max);
        // (h²/4)|∇²e^{-r²}| ≤ h² at the centre: 1.2% of the peak at h = 0.11 (measured
        // 1.15%).
        assert!(worst < 0.013, "smooth field changed by {worst}");
        // Particle-scale noise, ±1 from one particle to the next: a ±1 alternation along
        // each ring alone would keep the Gaussian's Ŵ(π/Δp) = e^{-π²(h/Δp)²/4} = 0.013 of
        // its amplitude (mean square 1.6e-4); from ring to ring the ids' parity has no
        // regular phase, so no closed form: a regression guard, measured 2.4e-4, bound
        // 5e-4.
        let noise: Vec<f64> = (0..owned)
            .map(|a| if particles.id[a] % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let averaged = shepard_average(&particles, &both, &kernel, &noise);
        let inner: Vec<f64> = (0..owned)
            .filter(|&a| particles.position[a].norm() < interior)
            .map(|a| averaged[a] * averaged[a])
            .collect();
        let mean_square = inner.iter().sum::<f64>() / inner.len() as f64;
        assert!(
            mean_square < 5e-4,
            "noise kept a mean square of {mean_square}"
        );
    }

    #[test]
    fn artificial_stress_repels_close_pairs_at_negative_pressure_only() {
        let (mut particles, kernel, both, once) = lattice_with(|_| SVector::zeros());
        let dp = crate::physics::lattice::RingLattice {
            radius: 5.0,
            rings: 60,
            boundary_rows: 3,
        }
        .spacing();
        let stress = ArtificialStress::new(0.2, &kernel, dp).expect("ε > 0");
        assert!(ArtificialStress::new(0.0, &kernel, dp).is_none());
        let sums = |particles: &Particles<2>| {
            sum_over_pairs_once(particles, &once, &kernel, SVector::zeros(), |pair| {
                stress.term(particles, pair) * particles.mass[pair.a]
            })
        };
        // p >= 0 everywhere: no term.
        for a in 0..particles.len() {
            particles.pressure[a] = 0.5 * particles.position[a][0].abs();
        }
        assert!(sums(&particles).iter().all(|f| f.norm() == 0.0));
        // p < 0: total force zero (momentum conserved), and a pair pushed apart.
        for a in 0..particles.len() {
            particles.pressure[a] = -1.0 - 0.1 * particles.position[a][1];
        }
        let forces = sums(&particles);
        let total: SVector<f64, 2> = forces.iter().sum();
        let scale: f64 = forces.iter().map(|f| f.norm()).sum();
        assert!(total.norm() < 1e-12 * scale, "{total} of {scale}");
        let (others, factors) = both.of(0);
        let pair = Pair {
            a: 0,
            b: others[0] as usize,
            r_ab: particles.position[0] - particles.position[others[0] as usize],
            gradient_factor: factors[0],
        };
        // Along r_ab (from b to a): repulsive.
        assert!(stress.term(&particles, &pair).dot(&pair.r_ab) > 0.0);
        // At the lattice spacing f = 1: ε (|pₐ|/ρₐ² + |pᵦ|/ρᵦ²) times the pressure term's size.
        let at_spacing = Pair {
            r_ab: SVector::<f64, 2>::new(dp, 0.0),
            gradient_factor: kernel.gradient_factor_from_squared(dp * dp),
            ..pair
        };
        let expected = 0.2
            * (-particles.pressure[0] - particles.pressure[pair.b])
            * particles.mass[pair.b]
            * at_spacing.kernel_gradient().norm();
        let got = stress.term(&particles, &at_spacing).norm();
        assert!(
            (got - expected).abs() < 1e-12 * expected,
            "{got} vs {expected}"
        );
    }

    #[test]
    fn density_diffusion_is_the_laplacian_of_the_density() {
        // ρ = 1 + ε(x² + y²): ∇²ρ = 4ε inside the lattice (away from its edge, where the
        // sum misses neighbours), whatever the velocity; a uniform density gives 0.
        let (mut particles, kernel, _, once) = lattice_with(|_| SVector::zeros());
        let epsilon = 1e-3;
        let interior = 5.0 - kernel.support_radius() - 0.2;
        let diffusion = |particles: &Particles<2>| {
            sum_over_pairs_once(particles, &once, &kernel, 0.0, |pair| {
                density_diffusion_term(particles, pair, 1.0)
            })
        };
        assert!(diffusion(&particles).iter().all(|d| d.abs() < 1e-14));
        for a in 0..particles.len() {
            particles.density[a] = 1.0 + epsilon * particles.position[a].norm_squared();
            particles.mass[a] *= particles.density[a];
        }
        let worst = diffusion(&particles)
            .iter()
            .enumerate()
            .filter(|(a, _)| particles.position[*a].norm() < interior)
            .map(|(_, d)| (d / (4.0 * epsilon) - 1.0).abs())
            .fold(0.0, f64::max);
        // The Morris form's discretisation error on this ring lattice (h/Δp = 1.33): the
        // truncated Gaussian's continuum 9e^{-9}/(1 - e^{-9}) = 0.11%, and the lattice's
        // irregularity, worst near the centre's short rings, which has no closed form: a
        // regression guard, measured 3.36%, bound 4%.
        assert!(worst < 0.04, "worst relative error {worst}");
        // Σ Vₐ Dₐ = 0: density moves between particles.
        let total: f64 = diffusion(&particles)
            .iter()
            .enumerate()
            .map(|(a, d)| particles.mass[a] / particles.density[a] * d)
            .sum();
        assert!(total.abs() < 1e-12, "{total}");
    }
}
