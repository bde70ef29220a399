//! The PETSc solver of the pressure Poisson equation: KSP (CG) and PC configured from
//! its table ([`PressureSolverConfig`]) with PETSc's options (under the solver's own
//! prefix) last, the trial set-up before the run, preconditioner reuse across steps, and
//! the checks of every solve (converged reason, true residual).
use super::config::{
    InitialGuess, Operator, Preconditioner, PressureReference, PressureSolverConfig, ResidualNorm,
};
use super::poisson::{
    assemble_poisson_rows, value_at_pinned_particle, PreconditioningRows, RowEntries,
    PINNED_PARTICLE,
};
use crate::parallel::comm;
use crate::petsc::{
    self, Index, KrylovOperator, Ksp, Matrix, Petsc, Rows, SolveInfo, SolveParams,
    SymmetricOperator, Vector,
};
use crate::physics::neighbors::NeighborList;
use crate::physics::particles::Particles;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use std::time::Instant;

/// The solved pressure and what it cost.
#[derive(Debug, Clone)]
pub struct PressureSolution {
    /// One value per owned particle.
    pub pressure: Vec<f64>,
    pub info: SolveInfo,
    pub assembly_seconds: f64,
    pub setup_seconds: f64,
    pub solve_seconds: f64,
    /// Nonzeros of the assembled matrix over all ranks.
    pub nonzeros: usize,
    /// Nonzeros of the matrix the preconditioner is built from, over all ranks.
    pub preconditioner_nonzeros: usize,
    /// The preconditioner was built for this step's matrix (not reused).
    pub preconditioner_built: bool,
}

/// The KSP (CG) and PC for the pressure Poisson equation; its PETSc objects live no
/// longer than the [`Petsc`] and communicator it was made with (`'a`).
pub struct PressureSolver<'a> {
    params: SolveParams,
    /// The communicator as PETSc takes it.
    comm: petsc::Comm<'a>,
    /// The KSP of the last solve, with its preconditioner.
    ksp: Option<Ksp<'a>>,
    reference: PressureReference,
    initial_guess: InitialGuess,
    operator: Operator,
    /// Solves one preconditioner may serve (`solver.reuse_preconditioner_steps`).
    reuse_steps: usize,
    /// Build the preconditioner from the near pairs only ([`preconditioner_cutoff`]).
    preconditioner_cutoff: Option<f64>,
    /// With the null space, build the preconditioner from the pinned matrix, which is
    /// definite, and hand it residuals without their mean, while CG multiplies by the
    /// singular A ([`pins_the_preconditioner`]).
    pinned_preconditioner: bool,
    /// The share of A's nonzeros that matrix keeps has been logged.
    sparsity_logged: bool,
    /// The preconditioner in `ksp`, once one has been built.
    built: Option<BuiltPreconditioner<'a>>,
    /// A solve that stopped at its iteration count without a convergence test has been
    /// reported.
    untested_logged: bool,
}

/// A preconditioner in use: the matrix it was built from (kept, since reusing steps hand
/// it to PETSc again instead of a new one), that matrix's nonzeros over all ranks, the
/// neighbour-list generation it was built in and the solves it has served.
struct BuiltPreconditioner<'a> {
    matrix: Matrix<'a>,
    nonzeros: usize,
    generation: usize,
    served: usize,
}

/// PETSc PC type for a case's choice on `ranks` ranks, and the default sub-options.
pub fn petsc_preconditioner(
    pc: Preconditioner,
    ranks: usize,
) -> (&'static str, Vec<(&'static str, &'static str)>) {
    match pc {
        Preconditioner::None => ("none", vec![]),
        Preconditioner::Jacobi => ("jacobi", vec![]),
        // ICC(0) factors in the rows' own order: the ISPH scheme numbers them in sweep
        // order (`ParticleOrder::Sweep`), which suits incomplete Cholesky without a
        // reordering each step. The measurements behind these choices (orderings, fill
        // levels, storage) are in docs/solvers.md.
        Preconditioner::Icc if ranks == 1 => ("icc", vec![]),
        Preconditioner::Icc => ("bjacobi", vec![("-sub_pc_type", "icc")]),
        Preconditioner::Gamg => ("gamg", vec![]),
        // BoomerAMG as a symmetric V-cycle for CG: one forward Gauss-Seidel sweep down
        // and one backward sweep up (half the smoothing of symmetric sweeps on both legs,
        // which dominate on the ~47-entry rows of eq. (9)); the coarsest level smoothed,
        // since Gaussian elimination breaks down on a singular coarse matrix (BoomerAMG
        // built from the singular A); PMIS coarsening with extended+i
        // interpolation. docs/solvers.md gives the measurements and what else was tried.
        Preconditioner::Hypre => (
            "hypre",
            vec![
                ("-pc_hypre_type", "boomeramg"),
                ("-pc_hypre_boomeramg_coarsen_type", "PMIS"),
                ("-pc_hypre_boomeramg_interp_type", "ext+i"),
                ("-pc_hypre_boomeramg_P_max", "4"),
                ("-pc_hypre_boomeramg_strong_threshold", "0.3"),
                ("-pc_hypre_boomeramg_relax_type_down", "SOR/Jacobi"),
                ("-pc_hypre_boomeramg_relax_type_up", "backward-SOR/Jacobi"),
                (
                    "-pc_hypre_boomeramg_relax_type_coarse",
                    "symmetric-SOR/Jacobi",
                ),
            ],
        ),
    }
}

/// Whether PC type `pc_type`, with `pressure_reference = "nullspace"`, is built from the
/// pinned matrix and handed residuals without their mean, while CG multiplies by the
/// singular A: the multigrid ones.
///
/// Built from the singular A, their cycles are singular on the coarse levels too (GAMG
/// factors its coarsest matrix by LU, shifting the zero pivot; BoomerAMG smooths it): near
/// 1e-12 of ‖b‖ the preconditioned residual stops falling while the true one still does,
/// and CG stops with DIVERGED_INDEFINITE_PC (docs/solvers.md). What they amplify is the
/// constant that rounding leaves in CG's residual, which KSP projects out of B r only
/// after B. The pinned matrix is definite and differs from A in one row and column, so
/// its preconditioner serves A on the constant-free vectors; removing the mean before B
/// as well ([`Ksp::project_constant_before_preconditioner`]) makes CG's preconditioner
/// P B P, positive definite there. None, Jacobi and ICC keep the singular A: Jacobi's
/// diagonal is the same, ICC from the pinned matrix took the same iterations, and their
/// runs stay as they were.
fn pins_the_preconditioner(pc_type: &str) -> bool {
    matches!(pc_type, "gamg" | "hypre")
}

/// Sets a throwaway solver with `params` (and the PETSc options) up on a small SPD
/// matrix, the 1D Laplacian with four rows per rank, every rank alike. Options PETSc
/// cannot use with this layout (a factorisation without a parallel solver package, an
/// unknown one) thus fail before the run, as an error the ranks agree on; in a step's
/// KSPSetUp a failed call aborts all ranks, since another rank may be waiting in a
/// collective call.
fn try_set_up(comm: petsc::Comm, rank: usize, params: &SolveParams) -> petsc::Result<()> {
    const ROWS_PER_RANK: usize = 4;
    let global = ROWS_PER_RANK * comm.size();
    let first = rank * ROWS_PER_RANK;
    let (mut offsets, mut columns, mut values) = (vec![0], Vec::new(), Vec::new());
    for row in first..first + ROWS_PER_RANK {
        for (column, value) in [
            (row.checked_sub(1), -1.0),
            (Some(row), 2.0),
            (Some(row + 1), -1.0),
        ] {
            if let Some(column) = column.filter(|&c| c < global) {
                columns.push(column as Index);
                values.push(value);
            }
        }
        offsets.push(columns.len());
    }
    let matrix = Matrix::from_rows(comm, Rows::new(comm, global, &offsets, &columns, &values)?)?;
    let mut ksp = Ksp::new(comm, params)?;
    ksp.set_operator(&matrix)?;
    ksp.set_up()
}

/// [`try_set_up`] on every rank, and one error all ranks agree on if it fails anywhere:
/// "`what` fail on a small test matrix, before the first step: ..." (collective).
pub(super) fn check_on_test_matrix(
    comm: petsc::Comm,
    rank: usize,
    params: &SolveParams,
    what: &str,
) -> petsc::Result<()> {
    let tried = try_set_up(comm, rank, params);
    if petsc::all_ranks_agree(comm, tried.is_ok())? {
        return Ok(());
    }
    let error = tried
        .err()
        .map_or("on another rank".to_string(), |e| e.to_string());
    Err(petsc::PetscError::Invalid(format!(
        "{what} fail on a small test matrix, before the first step: {error}"
    )))
}

impl<'a> PressureSolver<'a> {
    /// Configures KSP and PC from `solver` under the PETSc options `prefix` (e.g.
    /// "pressure_"); PETSc options (`-pressure_ksp_type`, `-pressure_pc_type`, ...)
    /// override it, since `KSPSetFromOptions` runs last.
    pub fn new(
        petsc: &'a Petsc<'_>,
        comm: &'a SimpleCommunicator,
        solver: &PressureSolverConfig,
        prefix: &str,
        preconditioner_cutoff: Option<f64>,
    ) -> petsc::Result<Self> {
        let petsc_comm = petsc::Comm::new(petsc, comm);
        let ranks = comm.size() as usize;
        let (pc_type, defaults) = petsc_preconditioner(solver.pc, ranks);
        let option = |name: &str| format!("-{prefix}{}", name.trim_start_matches('-'));
        // A user's `-pc_hypre_boomeramg_relax_type_all` must not be overridden by our
        // per-leg defaults (PETSc reads the legs after it).
        let relax_all = petsc.has_option(&option("-pc_hypre_boomeramg_relax_type_all"))?;
        for (name, value) in defaults {
            if relax_all && name.starts_with("-pc_hypre_boomeramg_relax_type_") {
                continue;
            }
            petsc.set_default_option(&option(name), value)?;
        }
        let params = SolveParams {
            ksp_type: solver.ksp.clone(),
            pc_type: pc_type.to_string(),
            rtol: solver.rtol,
            atol: solver.atol,
            max_iterations: solver.max_iterations,
            initial_guess_nonzero: solver.initial_guess == InitialGuess::Previous,
            unpreconditioned_norm: solver.residual_norm == ResidualNorm::Unpreconditioned,
            options_prefix: Some(prefix.to_string()),
        };
        // Fail early, on every rank alike, if the options are unusable.
        let ksp = Ksp::new(petsc_comm, &params)?;
        // PETSc's own ICC and ILU factor one process's matrix only; on several ranks
        // KSPSetUp would fail in the first step with a pointer to its solver table.
        let pc_type = ksp.pc_type()?;
        if ranks > 1
            && matches!(pc_type.as_str(), "icc" | "ilu")
            && !petsc.has_option(&option("-pc_factor_mat_solver_type"))?
        {
            return Err(petsc::PetscError::Invalid(format!(
                "-{prefix}pc_type {pc_type} has no parallel implementation in PETSc ({ranks} \
                 ranks): use pc = \"icc\" (block Jacobi with ICC(0) on each rank's block), \
                 or -{prefix}pc_type bjacobi -{prefix}sub_pc_type {pc_type}"
            )));
        }
        check_on_test_matrix(
            petsc_comm,
            comm.rank() as usize,
            &params,
            &format!("the solver options (-{prefix}*)"),
        )?;
        if solver.pc == Preconditioner::Icc && ranks > 1 && pc_type == "bjacobi" {
            log::info!(
                "pc = \"icc\" on {ranks} ranks: block Jacobi with ICC(0) on each rank's block"
            );
        }
        if let Some(warning) = ksp.symmetry_warning(prefix)? {
            if comm.rank() == 0 {
                log::warn!("{warning}");
            }
        }
        let pinned_preconditioner = solver.pressure_reference == PressureReference::Nullspace
            && pins_the_preconditioner(&pc_type);
        if pinned_preconditioner && comm.rank() == 0 {
            log::info!(
                "-{prefix}pc_type {pc_type} with pressure_reference = \"nullspace\": the \
                 preconditioner is built from the pinned matrix and handed residuals without \
                 their mean; CG iterates on the singular one"
            );
        }
        Ok(PressureSolver {
            params,
            comm: petsc_comm,
            ksp: Some(ksp),
            reference: solver.pressure_reference,
            initial_guess: solver.initial_guess,
            operator: solver.operator,
            reuse_steps: solver.reuse_preconditioner_steps,
            preconditioner_cutoff,
            pinned_preconditioner,
            sparsity_logged: false,
            built: None,
            untested_logged: false,
        })
    }

    /// The PC in use, e.g. "icc" or "bjacobi+icc" (after the first solve).
    pub fn preconditioner_description(&self) -> String {
        self.ksp
            .as_ref()
            .map_or(Ok("-".to_string()), Ksp::preconditioner_description)
            .unwrap_or_else(|e| format!("unknown ({e})"))
    }

    /// Solves A p = rhs for the owned particles (collective), from `guess` with
    /// `initial_guess = "previous"` (else from 0). `generation` identifies the
    /// particle-to-row numbering (see [`crate::schemes::StepView::generation`]): the
    /// preconditioner of an earlier step is reused only within the same numbering.
    pub fn solve<const D: usize>(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        generation: usize,
        rhs: &[f64],
        guess: &[f64],
    ) -> petsc::Result<PressureSolution> {
        let raw = self.comm;
        let owned = particles.owned();
        let global = comm::sum(comm, owned as f64) as usize;
        // The preconditioner of an earlier step still fits while the rows mean the same
        // particles (same list generation): it is then applied to this step's matrix,
        // and the matrix it was built from is kept instead of building one PETSc would
        // ignore (KSPSetReusePreconditioner). A new one gets a fresh KSP, since local
        // sizes may have changed and GAMG keeps coarse-level solvers sized for the old
        // matrix even through KSPReset (PETSc 3.18).
        let reuse = self
            .built
            .as_ref()
            .is_some_and(|built| built.generation == generation && built.served < self.reuse_steps);
        let started = Instant::now();
        let assembled = self.assemble(comm, particles, neighbors, reuse, global)?;
        let rhs = self.consistent_rhs(comm, particles, rhs, global);
        let mut b = Vector::new(raw, owned, global)?;
        b.set_local(&rhs)?;
        let mut x = Vector::new(raw, owned, global)?;
        if self.initial_guess == InitialGuess::Previous {
            x.set_local(guess)?;
        }
        let assembly_seconds = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let nonzeros = assembled.nonzeros;
        let built_now = assembled.preconditioning.is_some();
        let ksp = self.prepare_ksp(assembled, generation)?;
        let setup_seconds = if built_now {
            started.elapsed().as_secs_f64()
        } else {
            0.0
        };
        let started = Instant::now();
        let info = ksp.solve(&b, &mut x)?;
        let solve_seconds = started.elapsed().as_secs_f64();
        self.warn_untested(comm, &info);
        let mut pressure = x.to_local_vec()?;
        if self.reference == PressureReference::Nullspace {
            // The singular system fixes p only up to a constant; choose the paper's,
            // p = 0 at the initial centre particle. Since A p = b is consistent, this is
            // the solution of the pinned system (to the solver's tolerance).
            let reference = value_at_pinned_particle(comm, particles, &pressure);
            pressure.iter_mut().for_each(|p| *p -= reference);
        }
        Ok(PressureSolution {
            pressure,
            info,
            assembly_seconds,
            setup_seconds,
            solve_seconds,
            nonzeros,
            preconditioner_nonzeros: self.built.as_ref().map_or(0, |built| built.nonzeros),
            preconditioner_built: !reuse,
        })
    }

    /// The step's matrices: CG's operator A (with the constant null space for that
    /// reference) and, unless the preconditioner is reused, the AIJ matrix to build it
    /// from: A itself, or its near-pair part (`preconditioner_support`), either pinned
    /// beside a singular A for the multigrid PCs.
    fn assemble<const D: usize>(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        reuse: bool,
        global: usize,
    ) -> petsc::Result<Assembled<'a>> {
        let raw = self.comm;
        let pinned = (self.reference == PressureReference::PinCenter).then_some(PINNED_PARTICLE);
        // A matrix of its own to build the preconditioner from: the near pairs, or the
        // pinned A beside a singular one.
        let preconditioning = (!reuse
            && (self.preconditioner_cutoff.is_some() || self.pinned_preconditioner))
            .then(|| PreconditioningRows {
                cutoff: self.preconditioner_cutoff,
                pinned: pinned.or(self.pinned_preconditioner.then_some(PINNED_PARTICLE)),
            });
        // A reused preconditioner needs no matrix, so a symmetric operator is all that is
        // built, and it reads only the upper triangle and the coupling.
        let entries = if reuse && self.operator == Operator::Symmetric {
            RowEntries::UpperAndCoupling
        } else {
            RowEntries::All
        };
        let (poisson, near) =
            assemble_poisson_rows(particles, neighbors, pinned, preconditioning, entries);
        let nonzeros = comm::sum(comm, poisson.nonzeros as f64) as usize;
        // Rows are numbered rank after rank (`Decomposition::assign_rows`), as PETSc lays
        // them out.
        let rows = Rows::new(
            raw,
            global,
            &poisson.offsets,
            &poisson.columns,
            &poisson.values,
        )?;
        let mut preconditioning = if reuse {
            None
        } else {
            let preconditioner_nonzeros = near.as_ref().map_or(nonzeros, |near| {
                comm::sum(comm, near.nonzeros as f64) as usize
            });
            self.log_sparsity(comm, preconditioner_nonzeros, nonzeros);
            let matrix = match &near {
                Some(near) => Matrix::from_rows(
                    raw,
                    Rows::new(raw, global, &near.offsets, &near.columns, &near.values)?,
                )?,
                None => Matrix::from_rows(raw, rows)?,
            };
            Some((matrix, preconditioner_nonzeros))
        };
        // A is the preconditioning matrix itself only when it was just built from A as AIJ.
        let a_is_preconditioning = preconditioning.is_some() && near.is_none();
        let mut operator = match self.operator {
            Operator::Symmetric => Some(OwnedOperator::Symmetric(SymmetricOperator::from_rows(
                raw, rows,
            )?)),
            Operator::Aij if a_is_preconditioning => None,
            Operator::Aij => Some(OwnedOperator::Assembled(Matrix::from_rows(raw, rows)?)),
        };
        if self.reference == PressureReference::Nullspace {
            // KSP takes the null space from the operator alone; a pinned preconditioning
            // matrix has none.
            if let Some((matrix, _)) = &mut preconditioning {
                if !self.pinned_preconditioner {
                    matrix.set_constant_null_space(raw)?;
                }
            }
            match &mut operator {
                Some(OwnedOperator::Symmetric(shell)) => shell.set_constant_null_space(raw)?,
                Some(OwnedOperator::Assembled(matrix)) => matrix.set_constant_null_space(raw)?,
                None => {}
            }
        }
        Ok(Assembled {
            operator,
            preconditioning,
            nonzeros,
        })
    }

    /// Once: how much of A the preconditioner's matrix keeps.
    fn log_sparsity(&mut self, comm: &SimpleCommunicator, kept: usize, nonzeros: usize) {
        if self.preconditioner_cutoff.is_some() && !self.sparsity_logged && comm.rank() == 0 {
            log::info!(
                "preconditioner built from the pairs closer than preconditioner_support: \
                 {kept} of A's {nonzeros} nonzeros ({:.0}%)",
                100.0 * kept as f64 / nonzeros as f64
            );
        }
        self.sparsity_logged = true;
    }

    /// A has the constant null space (zero row sums), so A p = b is solvable only for
    /// Σ b = 0. The SPH divergence does not sum to zero exactly; its mean is removed so
    /// the mismatch is spread evenly instead of landing on the pinned particle's equation
    /// (which would otherwise absorb it all and drive a local instability there), whose
    /// right-hand side is then 0.
    fn consistent_rhs<const D: usize>(
        &self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        rhs: &[f64],
        global: usize,
    ) -> Vec<f64> {
        let mean = comm::sum(comm, rhs.iter().sum()) / global as f64;
        let mut rhs: Vec<f64> = rhs.iter().map(|b| b - mean).collect();
        if self.reference == PressureReference::PinCenter {
            for (b, id) in rhs.iter_mut().zip(&particles.id) {
                if *id == PINNED_PARTICLE {
                    *b = 0.0;
                }
            }
        }
        rhs
    }

    /// The KSP for this solve: a new one with a new preconditioner set up from the
    /// step's matrix, or the last one with its preconditioner and this step's operator.
    fn prepare_ksp(
        &mut self,
        assembled: Assembled<'a>,
        generation: usize,
    ) -> petsc::Result<&mut Ksp<'a>> {
        let Assembled {
            operator,
            preconditioning,
            ..
        } = assembled;
        let reused = preconditioning.is_none();
        if let Some((matrix, nonzeros)) = preconditioning {
            self.ksp = None;
            self.built = None;
            let ksp = self.ksp.insert(Ksp::new(self.comm, &self.params)?);
            if self.pinned_preconditioner {
                ksp.project_constant_before_preconditioner()?;
            }
            ksp.set_reuse_preconditioner(self.reuse_steps > 1)?;
            set_operators(ksp, operator.as_ref(), &matrix)?;
            ksp.set_up()?;
            self.built = Some(BuiltPreconditioner {
                matrix,
                nonzeros,
                generation,
                served: 0,
            });
        }
        let (Some(ksp), Some(built)) = (self.ksp.as_mut(), self.built.as_mut()) else {
            unreachable!("a preconditioner is built above unless one is reused");
        };
        if reused {
            set_operators(ksp, operator.as_ref(), &built.matrix)?;
        }
        built.served += 1;
        // The KSP holds references of its own to the operator (and a shell's context
        // lives as long as they do), so ours may go.
        Ok(ksp)
    }

    /// Once: a solve that stopped at its iteration count without testing a tolerance.
    fn warn_untested(&mut self, comm: &SimpleCommunicator, info: &SolveInfo) {
        if info.tested_no_tolerance() && !self.untested_logged {
            self.untested_logged = true;
            if comm.rank() == 0 {
                log::warn!(
                    "the pressure solve stopped after {} iterations without testing a \
                     tolerance (CONVERGED_ITS, as with -pressure_ksp_norm_type none or \
                     -pressure_ksp_type preonly): its true residual is {:.2e}; \
                     diagnostics.csv has every step's in true_residual",
                    info.iterations,
                    info.true_residual
                );
            }
        }
    }
}

/// A step's matrices ([`PressureSolver::assemble`]).
struct Assembled<'a> {
    operator: Option<OwnedOperator<'a>>,
    preconditioning: Option<(Matrix<'a>, usize)>,
    /// A's nonzeros over all ranks.
    nonzeros: usize,
}

/// CG's operator when it is not the preconditioning matrix itself.
enum OwnedOperator<'a> {
    Symmetric(SymmetricOperator<'a>),
    Assembled(Matrix<'a>),
}

/// Hands the KSP its operator (`operator`, or else `preconditioning`, which is then A)
/// and the matrix to build the preconditioner from.
fn set_operators(
    ksp: &mut Ksp,
    operator: Option<&OwnedOperator>,
    preconditioning: &Matrix,
) -> petsc::Result<()> {
    let operator = match operator {
        Some(OwnedOperator::Symmetric(shell)) => KrylovOperator::Symmetric(shell),
        Some(OwnedOperator::Assembled(matrix)) => KrylovOperator::Assembled(matrix),
        None => KrylovOperator::Assembled(preconditioning),
    };
    ksp.set_operators(operator, preconditioning)
}
