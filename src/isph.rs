//! Incompressible SPH: the projection scheme of Lee et al. (2008), ref. [13] of the paper
//! (sections II and VI). One step, from tⁿ to tⁿ⁺¹ with all SPH sums on the particle
//! positions xⁿ:
//!
//! 1. intermediate velocity  v* = vⁿ + Δt Πₐ(vⁿ)   (viscosity, eq. (10), (11) or (13));
//! 2. pressure Poisson equation  ∇²p = (ρ/Δt) ∇·v*, with the Laplacian of eq. (9),
//!    assembled into a PETSc AIJ matrix and solved with KSP CG; p = 0 at the particle
//!    initially at the centre (or a constant null space);
//! 3. projection  vⁿ⁺¹ = v* - (Δt/ρ) ∇p;
//! 4. positions  xⁿ⁺¹ = xⁿ + Δt (vⁿ + vⁿ⁺¹)/2  (trapezoidal, second order).
//!
//! Dummy boundary particles take part in every sum and carry pressure unknowns, but keep
//! zero velocity and never move. The homogeneous Neumann condition needs no extra term
//! (eqs. (5)-(8)).
use crate::case::{
    InitialGuess, Operator, Preconditioner, PressureReference, ResidualNorm, Solver,
};
use crate::comm;
use crate::decomp::ParticleOrder;
use crate::kernel::GaussianKernel;
use crate::neighbors::NeighborList;
use crate::operators;
use crate::particles::Particles;
use crate::petsc::{
    self, Index, KrylovOperator, Ksp, Matrix, Petsc, Rows, SolveInfo, SolveParams,
    SymmetricOperator, Vector,
};
use crate::simulation::{Context, Scheme, StepReport, StepView};
use crate::viscosity::{ViscosityModel, ViscosityParams};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::SVector;
use std::time::Instant;

/// Global id of the particle whose pressure is pinned to 0 (the initial centre).
pub const PINNED_PARTICLE: u64 = 0;

/// Rows of the pressure matrix A = -L owned by this rank, in global column indices, where
/// L is the eq. (9) Laplacian: (L p)ₐ = Σᵦ wₐᵦ (pₐ - pᵦ), wₐᵦ ≤ 0. So Aₐₐ = -Σᵦ wₐᵦ and
/// Aₐᵦ = wₐᵦ: symmetric, zero row sums, positive semi-definite (definite once pinned).
#[derive(Debug, Clone, Default)]
pub struct PoissonRows {
    /// Row a is `columns[offsets[a]..offsets[a+1]]`, in increasing column order.
    pub offsets: Vec<usize>,
    pub columns: Vec<Index>,
    pub values: Vec<f64>,
    /// Nonzeros of the whole rows, whether stored or not ([`RowEntries`]).
    pub nonzeros: usize,
}

/// Which entries of each row [`assemble_poisson_rows`] stores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RowEntries {
    /// All of them, as an AIJ matrix needs.
    All,
    /// The diagonal, the columns of this rank's later rows and every column of another
    /// rank's: what [`SymmetricOperator::from_rows`] reads of a symmetric matrix, about
    /// half the entries, so half the rows to sort and copy.
    UpperAndCoupling,
}

/// Assembles [`PoissonRows`] for the owned particles. With `pinned = Some(id)` the row
/// and column of that particle are eliminated symmetrically (as MatZeroRowsColumns with
/// p = 0 would): its row keeps only its diagonal, other rows drop its column. Listed
/// pairs beyond the kernel support (lists with a skin) are left out. `entries` says which
/// entries are stored; the diagonal always sums the whole row.
///
/// With `preconditioner_cutoff = Some(g)` it also returns, from the same pass, the rows
/// of the same Laplacian over the nearer pairs only, those with |G(rₐᵦ)| > g (see
/// [`preconditioner_cutoff`]): symmetric with zero row sums too, so the dropped
/// couplings are in effect lumped into the diagonal and the constant stays in its null
/// space. Those are whole rows: a cutoff needs `entries = RowEntries::All`.
pub fn assemble_poisson_rows<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    pinned: Option<u64>,
    preconditioner_cutoff: Option<f64>,
    entries: RowEntries,
) -> (PoissonRows, Option<PoissonRows>) {
    assert!(
        preconditioner_cutoff.is_none() || entries == RowEntries::All,
        "the near-pair rows are taken from whole rows"
    );
    let owned = particles.owned();
    let stored_pairs = match entries {
        RowEntries::All => neighbors.pairs(),
        // Half the pairs, and a little more for those with ghosts.
        RowEntries::UpperAndCoupling => neighbors.pairs() / 2 + neighbors.pairs() / 16,
    };
    let mut rows = PoissonRows::with_capacity(owned, stored_pairs + owned);
    // At c = 2 about half the pairs are near ones.
    let mut near_rows = preconditioner_cutoff
        .map(|_| PoissonRows::with_capacity(owned, neighbors.pairs() / 2 + owned));
    let cutoff = preconditioner_cutoff.unwrap_or(0.0);
    let mut scratch = SortScratch::default();
    // Which of the open row's entries (in pushed order, diagonal first) are near pairs.
    let mut near_entries: Vec<bool> = Vec::new();
    let volumes: Vec<f64> = (0..particles.len())
        .map(|b| operators::volume(particles, b))
        .collect();
    for a in 0..owned {
        rows.start_row(particles.row[a] as Index);
        near_entries.clear();
        near_entries.push(true);
        let is_pinned_row = pinned == Some(particles.id[a]);
        let (mut diagonal, mut near_diagonal) = (0.0, 0.0);
        let (others, factors) = neighbors.of(a);
        for (&b, &gradient_factor) in others.iter().zip(factors) {
            if gradient_factor == 0.0 {
                continue;
            }
            let b = b as usize;
            let weight =
                operators::laplacian_weight_of_volumes(volumes[a], volumes[b], gradient_factor);
            let near = gradient_factor.abs() > cutoff;
            diagonal -= weight;
            if near {
                near_diagonal -= weight;
            }
            if is_pinned_row || pinned == Some(particles.id[b]) {
                continue;
            }
            rows.nonzeros += 1;
            let stored =
                entries == RowEntries::All || b >= owned || particles.row[b] > particles.row[a];
            if !stored {
                continue;
            }
            rows.push(particles.row[b] as Index, weight);
            near_entries.push(near);
        }
        rows.finish_row(diagonal, &mut scratch);
        if let Some(near_rows) = &mut near_rows {
            near_rows.push_near_part_of_last_row(&rows, &scratch, &near_entries, near_diagonal);
        }
    }
    (rows, near_rows)
}

/// The |G(r)| below which [`assemble_poisson_rows`] leaves a pair out of the matrix the
/// preconditioner is built from: that of r = `support_in_h` h, so pairs closer than
/// that are kept (`solver.preconditioner_support`). None for the whole kernel support.
pub fn preconditioner_cutoff<const D: usize>(
    kernel: &GaussianKernel<D>,
    support_in_h: f64,
) -> Option<f64> {
    let radius = support_in_h * kernel.h();
    (radius < kernel.support_radius())
        .then(|| kernel.gradient_factor_from_squared(radius * radius).abs())
}

impl PoissonRows {
    fn with_capacity(rows: usize, entries: usize) -> Self {
        let mut offsets = Vec::with_capacity(rows + 1);
        offsets.push(0);
        PoissonRows {
            offsets,
            columns: Vec::with_capacity(entries),
            values: Vec::with_capacity(entries),
            nonzeros: 0,
        }
    }

    /// Opens PETSc row `row` with its diagonal entry, whose value
    /// [`PoissonRows::finish_row`] sets.
    fn start_row(&mut self, row: Index) {
        self.columns.push(row);
        self.values.push(0.0);
        self.nonzeros += 1;
    }

    /// An off-diagonal entry of the open row.
    fn push(&mut self, column: Index, value: f64) {
        self.columns.push(column);
        self.values.push(value);
    }

    /// Appends the entries of `rows`' last row flagged in `near` (indexed by the order
    /// they were pushed in, the diagonal first), with `diagonal` as diagonal entry.
    /// `scratch` holds that row's sort keys ([`sort_row`]), so the row comes out sorted
    /// without a second sort.
    fn push_near_part_of_last_row(
        &mut self,
        rows: &PoissonRows,
        scratch: &SortScratch,
        near: &[bool],
        diagonal: f64,
    ) {
        let start = rows.offsets[rows.offsets.len() - 2];
        for (k, &key) in scratch.keys.iter().enumerate() {
            let pushed = key as u32 as usize;
            if near[pushed] {
                let value = if pushed == 0 {
                    diagonal
                } else {
                    rows.values[start + k]
                };
                self.push(rows.columns[start + k], value);
                self.nonzeros += 1;
            }
        }
        self.offsets.push(self.columns.len());
    }

    /// Sets the open row's diagonal and sorts the row.
    fn finish_row(&mut self, diagonal: f64, scratch: &mut SortScratch) {
        let start = *self.offsets.last().expect("offsets start with 0");
        self.values[start] = diagonal;
        sort_row(
            &mut self.columns[start..],
            &mut self.values[start..],
            scratch,
        );
        self.offsets.push(self.columns.len());
    }
}

/// Sorts one row's entries by column, as PETSc's AIJ storage needs them
/// ([`Matrix::from_rows`]). Each column is sorted as one integer key with its position in
/// the low 32 bits, about three times faster than sorting (column, value) pairs; the
/// values then follow. `scratch` is reused from row to row and keeps the sorted keys.
fn sort_row(columns: &mut [Index], values: &mut [f64], scratch: &mut SortScratch) {
    let SortScratch { keys, entries } = scratch;
    keys.clear();
    keys.extend(
        columns
            .iter()
            .enumerate()
            .map(|(k, &column)| ((column as u32 as u64) << 32) | k as u64),
    );
    keys.sort_unstable();
    entries.clear();
    entries.extend(columns.iter().copied().zip(values.iter().copied()));
    for (k, &key) in keys.iter().enumerate() {
        let (column, value) = entries[key as u32 as usize];
        columns[k] = column;
        values[k] = value;
    }
}

/// Buffers of [`sort_row`].
#[derive(Default)]
struct SortScratch {
    keys: Vec<u64>,
    entries: Vec<(Index, f64)>,
}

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
        // order (`ParticleOrder::Sweep`), for ICC(0) as good as reverse Cuthill-McKee and
        // cheaper to set up (no reordering each step), and ~30% fewer CG iterations than
        // the Hilbert-curve order (nr = 186: 205 instead of 300). Factoring only the
        // pairs within 2h (`solver.preconditioner_support = 2`, 47% of the nonzeros)
        // costs 35% more iterations but halves the sweeps, a net gain now that CG's
        // product is the symmetric shell. Tried and rejected: ICC(1) and ICC(2) (fewer,
        // but dearer, iterations), SBAIJ storage (PETSc's symmetric product is 15-35%
        // slower here than AIJ's).
        Preconditioner::Icc if ranks == 1 => ("icc", vec![]),
        Preconditioner::Icc => ("bjacobi", vec![("-sub_pc_type", "icc")]),
        Preconditioner::Gamg => ("gamg", vec![]),
        // BoomerAMG with one forward Gauss-Seidel sweep down and one backward sweep up:
        // still a symmetric V-cycle, at half the smoothing cost of PETSc's default
        // symmetric sweeps on both legs, which dominate on the ~47-entry rows of eq. (9)
        // (2 ranks, warm start, reuse 4, set-up + solve per step: nr = 186 0.57 -> 0.41 s,
        // nr = 590 8.3 -> 5.8 s, 1-2 more iterations). The coarsest level is smoothed
        // instead of solved by Gaussian elimination, which breaks down on the singular
        // coarse matrix of `pressure_reference = "nullspace"` (nr = 590); at nr = 186 CG
        // with the null space still stops with DIVERGED_INDEFINITE_PC near 1e-13, so the
        // README says to pin with hypre. PMIS coarsening with extended+i interpolation
        // (P_max 4) and strong threshold 0.3, instead of hypre's defaults (Falgout,
        // classical, 0.25): one iteration fewer and ~12% less set-up + solve per step at
        // nr = 186 and 590 (2 ranks, warm start, reuse 4; three alternated 8-step pairs
        // each, nr = 590: 5.55-5.93 s against 6.36-6.66 s). Tried: HMIS with the same
        // interpolation was 5-15% slower, Chebyshev smoothing breaks down with the null
        // space, l1-Jacobi and aggressive coarsening need 50-100% more iterations.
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

impl<'a> PressureSolver<'a> {
    /// Configures KSP and PC from the case; PETSc options (`-ksp_type`, `-pc_type`, ...)
    /// override it, since `KSPSetFromOptions` runs last.
    pub fn new(
        petsc: &'a Petsc<'_>,
        comm: &'a SimpleCommunicator,
        solver: &Solver,
        ranks: usize,
        preconditioner_cutoff: Option<f64>,
    ) -> petsc::Result<Self> {
        let petsc_comm = petsc::Comm::new(petsc, comm);
        let (pc_type, defaults) = petsc_preconditioner(solver.pc, ranks);
        // A user's `-pc_hypre_boomeramg_relax_type_all` must not be overridden by our
        // per-leg defaults (PETSc reads the legs after it).
        let relax_all = petsc.has_option("-pc_hypre_boomeramg_relax_type_all")?;
        for (name, value) in defaults {
            if relax_all && name.starts_with("-pc_hypre_boomeramg_relax_type_") {
                continue;
            }
            petsc.set_default_option(name, value)?;
        }
        let params = SolveParams {
            ksp_type: solver.ksp.clone(),
            pc_type: pc_type.to_string(),
            rtol: solver.rtol,
            atol: solver.atol,
            max_iterations: solver.max_iterations,
            initial_guess_nonzero: solver.initial_guess == InitialGuess::Previous,
            unpreconditioned_norm: solver.residual_norm == ResidualNorm::Unpreconditioned,
        };
        // Fail early, on every rank alike, if the options are unusable.
        let ksp = Ksp::new(petsc_comm, &params)?;
        // PETSc's own ICC and ILU factor one process's matrix only; on several ranks
        // KSPSetUp would fail in the first step with a pointer to its solver table.
        let pc_type = ksp.pc_type()?;
        if ranks > 1
            && matches!(pc_type.as_str(), "icc" | "ilu")
            && !petsc.has_option("-pc_factor_mat_solver_type")?
        {
            return Err(petsc::PetscError::Invalid(format!(
                "-pc_type {pc_type} has no parallel implementation in PETSc ({ranks} ranks): \
                 use solver.pc = \"icc\" (block Jacobi with ICC(0) on each rank's block), \
                 or -pc_type bjacobi -sub_pc_type {pc_type}"
            )));
        }
        let tried = try_set_up(petsc_comm, comm.rank() as usize, &params);
        if !petsc::all_ranks_agree(petsc_comm, tried.is_ok())? {
            let error = tried
                .err()
                .map_or("on another rank".to_string(), |e| e.to_string());
            return Err(petsc::PetscError::Invalid(format!(
                "the solver options fail on a small test matrix, before the first step: {error}"
            )));
        }
        if solver.pc == Preconditioner::Icc && ranks > 1 && pc_type == "bjacobi" {
            log::info!(
                "pc = \"icc\" on {ranks} ranks: block Jacobi with ICC(0) on each rank's block"
            );
        }
        if let Some(warning) = ksp.symmetry_warning()? {
            if comm.rank() == 0 {
                log::warn!("{warning}");
            }
        }
        if pc_type == "hypre"
            && solver.pressure_reference == PressureReference::Nullspace
            && comm.rank() == 0
        {
            log::warn!(
                "BoomerAMG with solver.pressure_reference = \"nullspace\": CG has stopped \
                 with DIVERGED_INDEFINITE_PC on this singular matrix within the first steps \
                 (README); \"pin_center\" is the reference that works with hypre"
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

    /// Solves A p = rhs for the owned particles (collective). `generation` identifies the
    /// particle-to-row numbering (see [`StepView::generation`]): the preconditioner of an
    /// earlier step is reused only within the same numbering.
    pub fn solve<const D: usize>(
        &mut self,
        comm: &SimpleCommunicator,
        particles: &Particles<D>,
        neighbors: &NeighborList,
        generation: usize,
        rhs: &[f64],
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
        let pinned = (self.reference == PressureReference::PinCenter).then_some(PINNED_PARTICLE);
        let cutoff = if reuse {
            None
        } else {
            self.preconditioner_cutoff
        };
        // A reused preconditioner needs no matrix, so a symmetric operator is all that is
        // built, and it reads only the upper triangle and the coupling.
        let entries = if reuse && self.operator == Operator::Symmetric {
            RowEntries::UpperAndCoupling
        } else {
            RowEntries::All
        };
        let (poisson, near) = assemble_poisson_rows(particles, neighbors, pinned, cutoff, entries);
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
        // The preconditioner is built from an AIJ matrix: A itself, or its near-pair part
        // (`solver.preconditioner_support`). CG multiplies by A: stored once as the
        // symmetric shell (`solver.operator = "symmetric"`), or as AIJ.
        let mut new_preconditioning = if reuse {
            None
        } else {
            let preconditioner_nonzeros = near.as_ref().map_or(nonzeros, |near| {
                comm::sum(comm, near.nonzeros as f64) as usize
            });
            if near.is_some() && !self.sparsity_logged && comm.rank() == 0 {
                log::info!(
                    "preconditioner built from the pairs closer than solver.preconditioner_support: \
                     {preconditioner_nonzeros} of A's {nonzeros} nonzeros ({:.0}%)",
                    100.0 * preconditioner_nonzeros as f64 / nonzeros as f64
                );
            }
            self.sparsity_logged = true;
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
        let a_is_preconditioning = new_preconditioning.is_some() && near.is_none();
        let mut operator = match self.operator {
            Operator::Symmetric => Some(OwnedOperator::Symmetric(SymmetricOperator::from_rows(
                raw, rows,
            )?)),
            Operator::Aij if a_is_preconditioning => None,
            Operator::Aij => Some(OwnedOperator::Assembled(Matrix::from_rows(raw, rows)?)),
        };
        // A has the constant null space (zero row sums), so A p = b is solvable only for
        // Σ b = 0. The SPH divergence does not sum to zero exactly; remove its mean so the
        // mismatch is spread evenly instead of landing on the pinned particle's equation
        // (which would otherwise absorb it all and drive a local instability there).
        let mean = comm::sum(comm, rhs.iter().sum()) / global as f64;
        let mut rhs: Vec<f64> = rhs.iter().map(|b| b - mean).collect();
        match self.reference {
            PressureReference::PinCenter => {
                for (b, id) in rhs.iter_mut().zip(&particles.id) {
                    if *id == PINNED_PARTICLE {
                        *b = 0.0;
                    }
                }
            }
            PressureReference::Nullspace => {
                if let Some((matrix, _)) = &mut new_preconditioning {
                    matrix.set_constant_null_space(raw)?;
                }
                match &mut operator {
                    Some(OwnedOperator::Symmetric(shell)) => shell.set_constant_null_space(raw)?,
                    Some(OwnedOperator::Assembled(matrix)) => {
                        matrix.set_constant_null_space(raw)?
                    }
                    None => {}
                }
            }
        }
        let mut b = Vector::new(raw, owned, global)?;
        b.set_local(&rhs)?;
        let mut x = Vector::new(raw, owned, global)?;
        if self.initial_guess == InitialGuess::Previous {
            x.set_local(&particles.pressure[..owned])?;
        }
        let assembly_seconds = started.elapsed().as_secs_f64();
        let started = Instant::now();
        let mut setup_seconds = 0.0;
        if let Some((matrix, nonzeros)) = new_preconditioning {
            self.ksp = None;
            self.built = None;
            let ksp = self.ksp.insert(Ksp::new(raw, &self.params)?);
            ksp.set_reuse_preconditioner(self.reuse_steps > 1)?;
            set_operators(ksp, operator.as_ref(), &matrix)?;
            ksp.set_up()?;
            self.built = Some(BuiltPreconditioner {
                matrix,
                nonzeros,
                generation,
                served: 0,
            });
            setup_seconds = started.elapsed().as_secs_f64();
        }
        let (Some(ksp), Some(built)) = (self.ksp.as_mut(), self.built.as_mut()) else {
            unreachable!("a preconditioner is built above unless one is reused");
        };
        if reuse {
            set_operators(ksp, operator.as_ref(), &built.matrix)?;
        }
        built.served += 1;
        let preconditioner_nonzeros = built.nonzeros;
        let started = Instant::now();
        let info = ksp.solve(&b, &mut x)?;
        let solve_seconds = started.elapsed().as_secs_f64();
        if info.tested_no_tolerance() && !self.untested_logged {
            self.untested_logged = true;
            if comm.rank() == 0 {
                log::warn!(
                    "the pressure solve stopped after {} iterations without testing a \
                     tolerance (CONVERGED_ITS, as with -ksp_norm_type none or -ksp_type \
                     preonly): its true residual is {:.2e}; diagnostics.csv has every \
                     step's in true_residual",
                    info.iterations,
                    info.true_residual
                );
            }
        }
        let mut pressure = x.to_local_vec()?;
        if self.reference == PressureReference::Nullspace {
            // The singular system fixes p only up to a constant; choose the paper's,
            // p = 0 at the initial centre particle. Since A p = b is consistent, this is
            // the solution of the pinned system (to the solver's tolerance).
            let local: f64 = (0..owned)
                .filter(|&a| particles.id[a] == PINNED_PARTICLE)
                .map(|a| pressure[a])
                .sum();
            let reference = comm::sum(comm, local);
            pressure.iter_mut().for_each(|p| *p -= reference);
        }
        Ok(PressureSolution {
            pressure,
            info,
            assembly_seconds,
            setup_seconds,
            solve_seconds,
            nonzeros,
            preconditioner_nonzeros,
            preconditioner_built: !reuse,
        })
    }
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

/// Skin of the neighbour lists, in units of h, for a preconditioner reused over
/// `reuse_steps` steps at CFL number `cfl`: 2 · 1.1 (k - 1) CFL (see [`Isph::new`]).
pub fn list_skin_in_h(reuse_steps: usize, cfl: f64) -> f64 {
    2.0 * 1.1 * reuse_steps.saturating_sub(1) as f64 * cfl
}

/// The ISPH scheme: viscosity model, pressure solver and neighbour-list skin.
pub struct Isph<'a, const D: usize> {
    pub viscosity: ViscosityModel,
    pub params: ViscosityParams<D>,
    pub solver: PressureSolver<'a>,
    /// Skin of the neighbour lists (0: rebuilt every step).
    pub skin: f64,
    /// Steps one build of the lists (and so one preconditioner) serves at most.
    pub lifetime: usize,
}

impl<'a, const D: usize> Isph<'a, D> {
    /// A preconditioner is only reusable while particles keep their rows, i.e. while the
    /// neighbour lists are. To reuse one over `reuse_steps` steps the lists need a skin
    /// of twice the distance a particle may travel meanwhile: the lists built at the
    /// start of the first step must hold at the start of the last, `reuse_steps - 1`
    /// steps later, and CFL on h bounds each step's move by `cfl` h (10% margin, since
    /// vmax is that of the step's start). The lists then live `reuse_steps` steps, so
    /// each rebuild of theirs is one of the preconditioner's.
    pub fn new(
        viscosity: ViscosityModel,
        params: ViscosityParams<D>,
        solver: PressureSolver<'a>,
        reuse_steps: usize,
        cfl: f64,
    ) -> Self {
        let skin = list_skin_in_h(reuse_steps, cfl) * params.kernel.h();
        Isph {
            viscosity,
            params,
            solver,
            skin,
            lifetime: reuse_steps,
        }
    }
}

impl<const D: usize> Scheme<D> for Isph<'_, D> {
    fn advance(
        &mut self,
        context: &Context<D>,
        particles: &mut Particles<D>,
        view: &StepView,
        dt: f64,
    ) -> anyhow::Result<StepReport> {
        let comm = context.comm;
        let owned = particles.owned();
        let old_velocity: Vec<SVector<f64, D>> = particles.velocity[..owned].to_vec();

        // 1. Intermediate velocity from the viscous term.
        let viscous = self
            .viscosity
            .acceleration(particles, view.neighbors, &self.params);
        let mut intermediate = particles.velocity.clone();
        for (a, acceleration) in viscous.iter().enumerate() {
            intermediate[a] += acceleration * dt;
        }
        view.halo.update_vectors(comm, &mut intermediate);

        // 2. Pressure Poisson equation, eq. (9): A p = -(ρ/Δt) ∇·v*.
        let divergence = operators::divergence(particles, view.neighbors, &intermediate);
        let rhs: Vec<f64> = (0..owned)
            .map(|a| -particles.density[a] / dt * divergence[a])
            .collect();
        let solution =
            match self
                .solver
                .solve(comm, particles, view.neighbors, view.generation, &rhs)
            {
                Ok(solution) => solution,
                // Non-convergence is seen alike by every rank: stop cleanly.
                Err(petsc::PetscError::NotConverged(reason)) => return Err(reason.into()),
                // A failed PETSc call may leave other ranks inside a collective: abort them all.
                Err(error) => {
                    log::error!("pressure solve failed: {error}; aborting all ranks");
                    comm.abort(3)
                }
            };
        particles.pressure[..owned].copy_from_slice(&solution.pressure);
        view.halo.update_scalars(comm, &mut particles.pressure);

        // 3. Projection onto (discretely) divergence-free velocities.
        let gradient = operators::pressure_gradient_difference(particles, view.neighbors);
        let mut max_acceleration = 0.0f64;
        for a in 0..owned {
            if particles.boundary[a] {
                continue;
            }
            let new_velocity = intermediate[a] - gradient[a] * (dt / particles.density[a]);
            // Kept (and written) for the next step's acceleration criterion.
            particles.acceleration[a] = (new_velocity - old_velocity[a]) / dt;
            max_acceleration = max_acceleration.max(particles.acceleration[a].norm());
            // 4. Trapezoidal position update.
            particles.position[a] += (old_velocity[a] + new_velocity) * (0.5 * dt);
            particles.velocity[a] = new_velocity;
        }
        Ok(StepReport {
            solve: Some(solution.info),
            assembly_seconds: solution.assembly_seconds,
            setup_seconds: solution.setup_seconds,
            solve_seconds: solution.solve_seconds,
            matrix_nonzeros: solution.nonzeros,
            preconditioner_nonzeros: solution.preconditioner_nonzeros,
            preconditioner_built: solution.preconditioner_built,
            max_acceleration: comm::max(comm, max_acceleration),
        })
    }

    fn neighbor_skin(&self) -> f64 {
        self.skin
    }

    fn neighbor_list_lifetime(&self) -> usize {
        self.lifetime
    }

    /// Sweep order: rows numbered in an order good for incomplete Cholesky.
    fn particle_order(&self) -> ParticleOrder {
        ParticleOrder::Sweep
    }

    fn preconditioner(&self) -> String {
        self.solver.preconditioner_description()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::RingLattice;
    use crate::kernel::GaussianKernel;
    use crate::neighbors::CellGrid;
    use crate::particles::Particle;
    use std::collections::HashMap;

    /// A one-rank ring lattice with its neighbour list (rows = local indices).
    fn lattice(rings: usize, h_over_dx: f64) -> (Particles<2>, NeighborList, f64) {
        let lattice = RingLattice {
            radius: 5.0,
            rings,
            boundary_rows: 3,
        };
        let dp = lattice.spacing();
        let particles = Particles::from_particles(lattice.sites().map(|site| Particle {
            position: site.position,
            velocity: SVector::<f64, 2>::zeros(),
            density: 1.0,
            mass: dp * dp,
            pressure: 0.0,
            id: site.id,
            boundary: site.boundary,
            row: site.id,
            acceleration: SVector::<f64, 2>::zeros(),
            density_rate: 0.0,
        }));
        let kernel = GaussianKernel::<2>::new(h_over_dx * dp);
        let extent = SVector::<f64, 2>::repeat(5.0 + kernel.support_radius());
        let grid = CellGrid::new(-extent, extent, kernel.support_radius());
        let neighbors = NeighborList::build(&grid, &kernel, &particles.position, particles.owned());
        (particles, neighbors, kernel.support_radius())
    }

    #[test]
    fn laplacian_of_r_squared_is_four_in_the_interior() {
        let (particles, neighbors, support) = lattice(60, 1.33);
        let field: Vec<f64> = particles
            .position
            .iter()
            .map(|x| x.norm_squared())
            .collect();
        let laplacian = operators::laplacian(&particles, &neighbors, &field);
        let interior = 5.0 - support - 0.5;
        let values: Vec<f64> = (0..particles.owned())
            .filter(|&a| particles.position[a].norm() < interior)
            .map(|a| laplacian[a])
            .collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let worst = values.iter().map(|v| (v - 4.0).abs()).fold(0.0, f64::max);
        assert!((mean - 4.0).abs() < 0.02, "mean {mean}");
        assert!(worst < 0.25, "worst deviation {worst}");
    }

    #[test]
    fn sort_row_orders_columns_and_carries_values_for_any_row_length() {
        let mut scratch = SortScratch::default();
        for len in [0, 1, 2, 47, 128, 129, 1000, 70_000] {
            // Distinct odd columns in a scrambled order (k -> 7919 k mod len is one-to-one,
            // 7919 being a prime that divides no length); each value names its column.
            let mut columns: Vec<Index> = (0..len as Index)
                .map(|k| 2 * ((k * 7919) % len.max(1) as Index) + 1)
                .collect();
            let mut values: Vec<f64> = columns.iter().map(|&c| c as f64 + 0.5).collect();
            sort_row(&mut columns, &mut values, &mut scratch);
            assert!(columns.windows(2).all(|w| w[0] < w[1]), "length {len}");
            for (&c, &v) in columns.iter().zip(&values) {
                assert_eq!(v, c as f64 + 0.5, "length {len}");
            }
        }
    }

    /// The diagonal entry of row `a`.
    fn diagonal(rows: &PoissonRows, a: usize) -> f64 {
        let range = rows.offsets[a]..rows.offsets[a + 1];
        let k = range.clone().find(|&k| rows.columns[k] == a as Index);
        rows.values[k.expect("a diagonal entry")]
    }

    /// Rows sorted, with zero sums and positive diagonals, and A[i,j] == A[j,i] exactly;
    /// returns the entries by (row, column).
    fn assert_symmetric_laplacian(rows: &PoissonRows) -> HashMap<(Index, Index), f64> {
        let mut entries = HashMap::new();
        for a in 0..rows.offsets.len() - 1 {
            let range = rows.offsets[a]..rows.offsets[a + 1];
            assert!(rows.columns[range.clone()].is_sorted());
            let sum: f64 = rows.values[range.clone()].iter().sum();
            assert!(
                sum.abs() < 1e-9 * diagonal(rows, a),
                "row {a} sums to {sum}"
            );
            assert!(diagonal(rows, a) > 0.0);
            for k in range {
                entries.insert((a as Index, rows.columns[k]), rows.values[k]);
            }
        }
        for (&(i, j), &value) in &entries {
            assert_eq!(
                entries.get(&(j, i)),
                Some(&value),
                "A[{i},{j}] != A[{j},{i}]"
            );
        }
        entries
    }

    #[test]
    fn matrix_is_symmetric_with_zero_row_sums_before_the_pin() {
        let (particles, neighbors, _) = lattice(20, 1.33);
        let (rows, near) =
            assemble_poisson_rows(&particles, &neighbors, None, None, RowEntries::All);
        assert!(near.is_none());
        assert_symmetric_laplacian(&rows);
        // Pinning removes row and column 0 except the diagonal, keeping symmetry.
        let (pinned, _) = assemble_poisson_rows(
            &particles,
            &neighbors,
            Some(PINNED_PARTICLE),
            None,
            RowEntries::All,
        );
        assert_eq!(pinned.offsets[1] - pinned.offsets[0], 1);
        assert_eq!(pinned.values[0], diagonal(&rows, 0));
        assert!(!pinned.columns[pinned.offsets[1]..].contains(&0));
    }

    #[test]
    fn upper_rows_are_the_whole_rows_cut_to_the_upper_triangle() {
        let (particles, neighbors, _) = lattice(20, 1.33);
        for pinned in [None, Some(PINNED_PARTICLE)] {
            let (full, _) =
                assemble_poisson_rows(&particles, &neighbors, pinned, None, RowEntries::All);
            let (upper, _) = assemble_poisson_rows(
                &particles,
                &neighbors,
                pinned,
                None,
                RowEntries::UpperAndCoupling,
            );
            assert_eq!(upper.nonzeros, full.nonzeros);
            assert_eq!(full.nonzeros, full.columns.len());
            for a in 0..full.offsets.len() - 1 {
                let row = particles.row[a] as Index;
                let cut: Vec<(Index, f64)> = (full.offsets[a]..full.offsets[a + 1])
                    .map(|k| (full.columns[k], full.values[k]))
                    .filter(|&(column, _)| column >= row)
                    .collect();
                let stored: Vec<(Index, f64)> = (upper.offsets[a]..upper.offsets[a + 1])
                    .map(|k| (upper.columns[k], upper.values[k]))
                    .collect();
                assert_eq!(stored, cut, "row {row}, pinned {pinned:?}");
            }
            // One rank, so no coupling: the diagonal and half of the rest.
            let rows = full.offsets.len() - 1;
            assert_eq!(2 * upper.columns.len(), full.columns.len() + rows);
        }
    }

    #[test]
    fn preconditioning_rows_are_the_laplacian_of_the_pairs_within_the_support() {
        let (particles, neighbors, support) = lattice(20, 1.33);
        let h = support / 3.0;
        let kernel = GaussianKernel::<2>::new(h);
        assert_eq!(preconditioner_cutoff(&kernel, 3.0), None);
        let cutoff = preconditioner_cutoff(&kernel, 2.0);
        assert_eq!(
            cutoff,
            Some(kernel.gradient_factor_from_squared(4.0 * h * h).abs())
        );
        let (full, _) = assemble_poisson_rows(&particles, &neighbors, None, None, RowEntries::All);
        let (rows, near) =
            assemble_poisson_rows(&particles, &neighbors, None, cutoff, RowEntries::All);
        // A itself is unchanged, to the bit.
        assert_eq!((&rows.columns, &rows.values), (&full.columns, &full.values));
        let near = near.expect("asked for");
        let near_entries = assert_symmetric_laplacian(&near);
        let full_entries = assert_symmetric_laplacian(&full);
        let mut kept = 0;
        for (&(i, j), &value) in &full_entries {
            if i == j {
                continue;
            }
            let distance = (particles.position[i as usize] - particles.position[j as usize]).norm();
            assert_eq!(
                near_entries.get(&(i, j)),
                (distance < 2.0 * h).then_some(&value),
                "pair {i}-{j} at r = {:.3} h",
                distance / h
            );
            kept += usize::from(distance < 2.0 * h);
        }
        let off_diagonal = full_entries.len() - full.offsets.len() + 1;
        assert!(
            kept > off_diagonal / 3 && kept < off_diagonal / 2,
            "{kept} of {off_diagonal}"
        );
        // The pin eliminates the centre's row and column from both.
        let (_, pinned) = assemble_poisson_rows(
            &particles,
            &neighbors,
            Some(PINNED_PARTICLE),
            cutoff,
            RowEntries::All,
        );
        let pinned = pinned.expect("asked for");
        assert_eq!(pinned.offsets[1] - pinned.offsets[0], 1);
        assert_eq!(pinned.values[0], diagonal(&near, 0));
        assert!(!pinned.columns[pinned.offsets[1]..].contains(&0));
    }
}
