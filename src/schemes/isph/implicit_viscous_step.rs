//! The implicit viscous step (`isph.viscous_step = "implicit"` or `"crank_nicolson"`): the
//! intermediate velocity from the θ-scheme on the viscous term,
//!
//!   (I − θ Δt Π) v* = vⁿ + (1 − θ) Δt Π(vⁿ),   Πₐ(v) = Σᵦ Cₐᵦ (vₐ − vᵦ),
//!
//! with the pair coupling Cₐᵦ of the chosen model ([`PairCoupling`]), instead of the
//! explicit v* = vⁿ + Δt Π(vⁿ): θ = 1 is backward Euler (first order in Δt, damps every
//! mode), θ = ½ Crank-Nicolson (second order; its stiffest modes, those with
//! Δt |λ| ≫ 1, are left undamped, which the other criteria's steps, Δt ν/h² of order
//! 1, keep far from). Both are unconditionally stable for the diffusion, so the time step
//! loses its viscous criterion h²/ν.
//!
//! Each row a is multiplied by the particle's volume Vₐ: Vₐ Cₐᵦ is symmetric in a and b
//! for every model at ISPH's uniform density, so the system is symmetric, and positive
//! definite where −Π is (CG). Dummy boundary particles keep v = 0: their columns are
//! eliminated into the fluid rows (vᵦ = 0 drops the term), and their own rows are Vₐ vₐ = 0.
//!
//! Morris's coupling is isotropic, so its system is one scalar matrix solved once per
//! velocity component; the radial part of Monaghan-Cleary-Gingold and Takeda mixes the
//! components, so theirs is one system with a D × D block per pair, its unknowns
//! interleaved (row D·a + i is component i of particle a). The axial velocity of the
//! Batchelor flows is one more scalar system, with the model's axial coupling.
//!
//! The solver is its own PETSc KSP, configured from `[isph.viscous_solver]` with the
//! options prefix `viscous_` (`-viscous_ksp_type`, `-viscous_pc_type`, ...), so the
//! pressure solver's options do not reach it.
use super::config::ViscousSolverConfig;
use super::pressure_solver::check_on_test_matrix;
use crate::parallel::comm;
use crate::petsc::{self, Index, Ksp, Matrix, Petsc, Rows, SolveInfo, SolveParams, Vector};
use crate::physics::neighbors::NeighborList;
use crate::physics::operators::{self, Pair};
use crate::physics::particles::Particles;
use crate::physics::viscosity::{axial_coupling, ViscosityModel, ViscosityParams};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;

/// Prefix of the viscous solver's PETSc options.
pub const OPTIONS_PREFIX: &str = "viscous_";

/// This rank's rows of Vₐ(I − Δt Π) in PETSc's compressed-row form, B unknowns per
/// particle, global columns.
#[derive(Debug, Clone, Default)]
pub struct ViscousRows {
    pub offsets: Vec<usize>,
    pub columns: Vec<Index>,
    pub values: Vec<f64>,
}

/// Each particle's global row, the ISPH pressure numbering ([`super::ROW`]).
fn particle_rows<const D: usize>(particles: &Particles<D>) -> &[f64] {
    particles.field(
        particles
            .field_id(super::ROW.name)
            .expect("ISPH declares its row field"),
    )
}

/// The rows of one chunk of particles.
#[derive(Default)]
struct Chunk {
    lengths: Vec<usize>,
    columns: Vec<Index>,
    values: Vec<f64>,
}

/// Assembles Vₐ(I − `dt` Π) for the owned particles with B unknowns per particle, from
/// `coupling`, the pair's B × B coupling Cₐᵦ (in parallel over particles).
pub fn assemble_viscous_rows<const D: usize, const B: usize, F>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    dt: f64,
    coupling: F,
) -> ViscousRows
where
    F: Fn(&Pair<D>) -> SMatrix<f64, B, B> + Sync,
{
    let owned = particles.owned();
    let row = particle_rows(particles);
    let chunk_size = owned.div_ceil(4 * rayon::current_num_threads()).max(1);
    let chunks: Vec<Chunk> = (0..owned.div_ceil(chunk_size))
        .into_par_iter()
        .map(|chunk| {
            let first = chunk * chunk_size;
            let rows = first..(first + chunk_size).min(owned);
            // At most one entry per pair and one diagonal per particle, B × B each.
            let bound = (neighbors.interacting_pairs_of(rows.clone()) + rows.len()) * B * B;
            let mut out = Chunk {
                lengths: Vec::with_capacity(rows.len() * B),
                columns: Vec::with_capacity(bound),
                values: Vec::with_capacity(bound),
            };
            // The open particle's entries: (particle row, block), its own first.
            let mut entries: Vec<(Index, SMatrix<f64, B, B>)> = Vec::new();
            for a in rows {
                let volume = operators::volume(particles, a);
                entries.clear();
                entries.push((row[a] as Index, SMatrix::identity() * volume));
                if !particles.boundary[a] {
                    let mut sum = SMatrix::<f64, B, B>::zeros();
                    let (others, factors) = neighbors.of(a);
                    for (&b, &gradient_factor) in others.iter().zip(factors) {
                        let b = b as usize;
                        let pair = Pair {
                            a,
                            b,
                            r_ab: particles.position[a] - particles.position[b],
                            gradient_factor,
                        };
                        let c = coupling(&pair);
                        sum += c;
                        // A boundary neighbour's v = 0 contributes to the diagonal only.
                        if !particles.boundary[b] {
                            entries.push((row[b] as Index, c * (dt * volume)));
                        }
                    }
                    entries[0].1 -= sum * (dt * volume);
                }
                entries.sort_unstable_by_key(|&(column, _)| column);
                for i in 0..B {
                    for (column, block) in &entries {
                        for j in 0..B {
                            out.columns.push(B as Index * column + j as Index);
                            out.values.push(block[(i, j)]);
                        }
                    }
                    out.lengths.push(entries.len() * B);
                }
            }
            out
        })
        .collect();
    let entries: usize = chunks.iter().map(|chunk| chunk.columns.len()).sum();
    let mut rows = ViscousRows {
        offsets: Vec::with_capacity(B * owned + 1),
        columns: Vec::with_capacity(entries),
        values: Vec::with_capacity(entries),
    };
    rows.offsets.push(0);
    for chunk in chunks {
        for length in chunk.lengths {
            let end = rows.offsets.last().copied().unwrap_or(0) + length;
            rows.offsets.push(end);
        }
        rows.columns.extend_from_slice(&chunk.columns);
        rows.values.extend_from_slice(&chunk.values);
    }
    rows
}

/// Running totals of the viscous solves, for `summary.json`.
#[derive(Debug, Clone, Default)]
pub struct ViscousTotals {
    pub solves: usize,
    pub iterations: usize,
    pub max_iterations: usize,
    pub max_true_residual: f64,
}

impl ViscousTotals {
    fn add(&mut self, info: &SolveInfo) {
        self.solves += 1;
        self.iterations += info.iterations;
        self.max_iterations = self.max_iterations.max(info.iterations);
        self.max_true_residual = self.max_true_residual.max(info.true_residual);
    }

    pub fn mean_iterations(&self) -> f64 {
        if self.solves == 0 {
            0.0
        } else {
            self.iterations as f64 / self.solves as f64
        }
    }
}

/// The KSP of the implicit viscous step: its parameters, set from the `-viscous_*`
/// options each step (a new KSP per step, since the local sizes follow the particles).
pub struct ViscousSolver<'a> {
    /// θ of the θ-scheme: 1 backward Euler, ½ Crank-Nicolson.
    pub theta: f64,
    comm: petsc::Comm<'a>,
    params: SolveParams,
    pub totals: ViscousTotals,
}

impl<'a> ViscousSolver<'a> {
    /// The solver with its defaults, tried on a small matrix before the run so that
    /// unusable `-viscous_*` options fail at once, alike on every rank (collective).
    pub fn new(
        petsc: &'a Petsc<'_>,
        comm: &'a SimpleCommunicator,
        config: &ViscousSolverConfig,
        theta: f64,
    ) -> petsc::Result<Self> {
        let petsc_comm = petsc::Comm::new(petsc, comm);
        let params = SolveParams {
            ksp_type: config.ksp.clone(),
            pc_type: config.pc.clone(),
            rtol: config.rtol,
            atol: 0.0,
            max_iterations: config.max_iterations,
            initial_guess_nonzero: true,
            unpreconditioned_norm: true,
            options_prefix: Some(OPTIONS_PREFIX.into()),
        };
        check_on_test_matrix(
            petsc_comm,
            comm.rank() as usize,
            &params,
            &format!("the viscous solver's options (-{OPTIONS_PREFIX}*)"),
        )?;
        Ok(ViscousSolver {
            theta,
            comm: petsc_comm,
            params,
            totals: ViscousTotals::default(),
        })
    }

    /// Solves `rows` x = b for each (v, initial guess) of `systems`, all with the same
    /// matrix A = V(I − θΔt Π) and one KSP (collective), where b is the θ-scheme's
    /// right-hand side V(I + (1 − θ)Δt Π) v = (V v − (1 − θ) A v)/θ: the explicit half
    /// of Crank-Nicolson is one product with the assembled matrix instead of another SPH
    /// sum. `volume_times` is V v (0 on the boundary). Returns the solutions in order.
    pub fn solve(
        &mut self,
        comm: &SimpleCommunicator,
        rows: &ViscousRows,
        systems: &[ThetaSystem],
    ) -> petsc::Result<Vec<Vec<f64>>> {
        let local = rows.offsets.len() - 1;
        let global = comm::sum(comm, local as f64) as usize;
        let petsc_rows = Rows::new(
            self.comm,
            global,
            &rows.offsets,
            &rows.columns,
            &rows.values,
        )?;
        let matrix = Matrix::from_rows(self.comm, petsc_rows)?;
        let mut ksp = Ksp::new(self.comm, &self.params)?;
        ksp.set_operator(&matrix)?;
        let theta = self.theta;
        let mut solutions = Vec::with_capacity(systems.len());
        for system in systems {
            let mut b = Vector::new(self.comm, local, global)?;
            let mut x = Vector::new(self.comm, local, global)?;
            x.set_local(&system.current)?;
            if theta < 1.0 {
                // b = (V v − (1 − θ) A v)/θ, with x = v for the product.
                matrix.multiply(&x, &mut b)?;
                b.with_local_mut(|b| {
                    for (b, volume_times) in b.iter_mut().zip(&system.volume_times) {
                        *b = (volume_times - (1.0 - theta) * *b) / theta;
                    }
                })?;
            } else {
                b.set_local(&system.volume_times)?;
            }
            let info = ksp.solve(&b, &mut x)?;
            self.totals.add(&info);
            solutions.push(x.to_local_vec()?);
        }
        Ok(solutions)
    }
}

/// One right-hand side of [`ViscousSolver::solve`]: the current field v (also the first
/// guess) and V v.
pub struct ThetaSystem {
    pub current: Vec<f64>,
    pub volume_times: Vec<f64>,
}

/// One step's implicit viscous stage: the particles and lists at the step's start, the
/// model and Δt.
pub struct ImplicitStep<'s, const D: usize> {
    pub comm: &'s SimpleCommunicator,
    pub particles: &'s Particles<D>,
    pub neighbors: &'s NeighborList,
    pub model: ViscosityModel,
    pub params: &'s ViscosityParams<D>,
    pub dt: f64,
}

impl<const D: usize> ImplicitStep<'_, D> {
    /// The intermediate velocity v* of the owned particles, from
    /// (I − θΔt Π) v* = vⁿ + (1 − θ)Δt Π(vⁿ) with the model's coupling (collective).
    pub fn velocity(&self, solver: &mut ViscousSolver) -> petsc::Result<Vec<SVector<f64, D>>> {
        let (particles, model, params) = (self.particles, self.model, self.params);
        let owned = particles.owned();
        let dt = solver.theta * self.dt;
        // Vₐ vₐⁿ (0 on the boundary, whose rows say vₐ = 0).
        let volume_times = |a: usize, i: usize| {
            if particles.boundary[a] {
                0.0
            } else {
                operators::volume(particles, a) * particles.velocity[a][i]
            }
        };
        let mut velocity = vec![SVector::<f64, D>::zeros(); owned];
        if model.couples_components() {
            let rows = assemble_viscous_rows::<D, D, _>(particles, self.neighbors, dt, |pair| {
                model
                    .pair_coupling(particles, pair, params)
                    .matrix(&pair.r_ab)
            });
            let interleaved = |value: &dyn Fn(usize, usize) -> f64| -> Vec<f64> {
                (0..owned)
                    .flat_map(|a| (0..D).map(move |i| (a, i)))
                    .map(|(a, i)| value(a, i))
                    .collect()
            };
            let system = ThetaSystem {
                current: interleaved(&|a, i| particles.velocity[a][i]),
                volume_times: interleaved(&volume_times),
            };
            let solution = solver.solve(self.comm, &rows, &[system])?;
            for (a, v) in velocity.iter_mut().enumerate() {
                for i in 0..D {
                    v[i] = solution[0][D * a + i];
                }
            }
        } else {
            let rows = assemble_viscous_rows::<D, 1, _>(particles, self.neighbors, dt, |pair| {
                SMatrix::<f64, 1, 1>::new(model.pair_coupling(particles, pair, params).isotropic)
            });
            let systems: Vec<ThetaSystem> = (0..D)
                .map(|i| ThetaSystem {
                    current: (0..owned).map(|a| particles.velocity[a][i]).collect(),
                    volume_times: (0..owned).map(|a| volume_times(a, i)).collect(),
                })
                .collect();
            let solutions = solver.solve(self.comm, &rows, &systems)?;
            for (i, solution) in solutions.iter().enumerate() {
                for (v, value) in velocity.iter_mut().zip(solution) {
                    v[i] = *value;
                }
            }
        }
        Ok(velocity)
    }

    /// The axial velocity w* of the owned particles after the implicit viscous step,
    /// (I − θΔt ν∇²) w* = wⁿ + (1 − θ)Δt ν∇²wⁿ with the model's axial coupling
    /// (collective).
    pub fn axial_velocity(&self, solver: &mut ViscousSolver) -> petsc::Result<Vec<f64>> {
        let (particles, model, params) = (self.particles, self.model, self.params);
        let owned = particles.owned();
        let rows = assemble_viscous_rows::<D, 1, _>(
            particles,
            self.neighbors,
            solver.theta * self.dt,
            |pair| SMatrix::<f64, 1, 1>::new(axial_coupling(model, particles, pair, params)),
        );
        let system = ThetaSystem {
            current: particles.axial_velocity[..owned].to_vec(),
            volume_times: (0..owned)
                .map(|a| {
                    if particles.boundary[a] {
                        0.0
                    } else {
                        operators::volume(particles, a) * particles.axial_velocity[a]
                    }
                })
                .collect(),
        };
        let mut solutions = solver.solve(self.comm, &rows, &[system])?;
        Ok(solutions.remove(0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::kernel::{Kernel, KernelKind};
    use crate::physics::lattice::RingLattice;
    use crate::physics::neighbors::CellGrid;
    use crate::physics::particles::Particle;
    use std::collections::HashMap;

    /// A one-rank ring lattice (rows = ids) with a smooth swirling flow, at rest on the
    /// boundary, and its neighbour list and viscosity parameters.
    fn flow() -> (Particles<2>, NeighborList, ViscosityParams<2>) {
        let lattice = RingLattice {
            radius: 3.0,
            rings: 24,
            boundary_rows: 3,
        };
        let dp = lattice.spacing();
        let mut particles = Particles::from_particles(lattice.sites().map(|site| {
            let x = site.position;
            let swirl = SVector::<f64, 2>::new(-x[1], x[0]) * (-x.norm_squared()).exp();
            Particle {
                boundary: site.boundary,
                velocity: if site.boundary {
                    SVector::zeros()
                } else {
                    swirl + SVector::<f64, 2>::new(0.1 * x[1] * x[1], 0.05 * x[0])
                },
                axial_velocity: if site.boundary {
                    0.0
                } else {
                    (-x.norm_squared()).exp()
                },
                ..Particle::at_rest(site.id, x, 1.0, dp * dp)
            }
        }));
        particles.declare(&[super::super::ROW]);
        let ids = particles.id.clone();
        let field = particles.field_id(super::super::ROW.name).unwrap();
        for (row, id) in particles.field_mut(field).iter_mut().zip(ids) {
            *row = id as f64;
        }
        let kernel = Kernel::<2>::new(KernelKind::Gaussian, 1.33 * dp);
        let extent = SVector::<f64, 2>::repeat(3.0 + kernel.support_radius());
        let grid = CellGrid::new(-extent, extent, kernel.support_radius());
        let neighbors = NeighborList::build(&grid, &kernel, &particles.position, particles.owned());
        (particles, neighbors, ViscosityParams { kernel, nu: 0.05 })
    }

    /// The rows applied to x.
    fn multiply(rows: &ViscousRows, x: &[f64]) -> Vec<f64> {
        rows.offsets
            .windows(2)
            .map(|row| {
                (row[0]..row[1])
                    .map(|k| rows.values[k] * x[rows.columns[k] as usize])
                    .sum()
            })
            .collect()
    }

    /// Largest |Aᵢⱼ − Aⱼᵢ| relative to the largest entry.
    fn asymmetry(rows: &ViscousRows) -> f64 {
        let mut entries = HashMap::new();
        for (i, row) in rows.offsets.windows(2).enumerate() {
            for k in row[0]..row[1] {
                entries.insert((i as Index, rows.columns[k]), rows.values[k]);
            }
        }
        let largest = rows.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        entries
            .iter()
            .map(|(&(i, j), value)| (value - entries.get(&(j, i)).copied().unwrap_or(0.0)).abs())
            .fold(0.0, f64::max)
            / largest
    }

    #[test]
    fn the_matrix_applies_the_explicit_operator_of_every_model() {
        // Vₐ(v − Δt Π(v)) from the assembled rows equals the explicit viscous term of the
        // same model, block and scalar forms alike, and the rows are symmetric.
        let (particles, neighbors, params) = flow();
        let owned = particles.owned();
        let dt = 0.3;
        for model in [
            ViscosityModel::Morris,
            ViscosityModel::MonaghanCleary,
            ViscosityModel::Takeda,
        ] {
            let rate = model.acceleration(&particles, &neighbors, &params);
            let expected = |a: usize| {
                (particles.velocity[a] - rate[a] * dt) * operators::volume(&particles, a)
            };
            let block = assemble_viscous_rows::<2, 2, _>(&particles, &neighbors, dt, |pair| {
                model
                    .pair_coupling(&particles, pair, &params)
                    .matrix(&pair.r_ab)
            });
            let x: Vec<f64> = particles.velocity[..owned]
                .iter()
                .flat_map(|v| [v[0], v[1]])
                .collect();
            let product = multiply(&block, &x);
            let scale = (0..owned).map(|a| expected(a).norm()).fold(0.0, f64::max);
            for a in 0..owned {
                for i in 0..2 {
                    let error = (product[2 * a + i] - expected(a)[i]).abs();
                    assert!(error < 1e-12 * scale, "{model:?} particle {a}: {error:e}");
                }
            }
            assert!(asymmetry(&block) < 1e-14, "{model:?}");
            if !model.couples_components() {
                let scalar = assemble_viscous_rows::<2, 1, _>(&particles, &neighbors, dt, |pair| {
                    SMatrix::<f64, 1, 1>::new(
                        model.pair_coupling(&particles, pair, &params).isotropic,
                    )
                });
                for i in 0..2 {
                    let x: Vec<f64> = particles.velocity[..owned].iter().map(|v| v[i]).collect();
                    let product = multiply(&scalar, &x);
                    for (a, value) in product.iter().enumerate() {
                        assert!((value - expected(a)[i]).abs() < 1e-12 * scale, "{model:?}");
                    }
                }
            }
            // The axial rows against the explicit axial term.
            let axial_rate = model.axial_acceleration(&particles, &neighbors, &params);
            let axial = assemble_viscous_rows::<2, 1, _>(&particles, &neighbors, dt, |pair| {
                SMatrix::<f64, 1, 1>::new(axial_coupling(model, &particles, pair, &params))
            });
            let product = multiply(&axial, &particles.axial_velocity[..owned]);
            for (a, value) in product.iter().enumerate() {
                let expected = (particles.axial_velocity[a] - axial_rate[a] * dt)
                    * operators::volume(&particles, a);
                assert!((value - expected).abs() < 1e-12, "{model:?} axial {a}");
            }
            assert!(asymmetry(&axial) < 1e-14, "{model:?} axial");
        }
    }
}
