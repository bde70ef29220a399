//! Sparse PETSc matrices (`MATAIJ`: SeqAIJ on one rank, MPIAIJ on several).
use super::error::{check, PetscError, Result};
use super::{ffi, Index};
use std::marker::PhantomData;
use std::os::raw::c_void;

/// This rank's rows of a square matrix distributed by rows, in compressed-row form and
/// checked on every rank ([`Rows::new`]).
#[derive(Debug, Clone, Copy)]
pub struct Rows<'a> {
    pub(super) global_rows: usize,
    pub(super) offsets: &'a [usize],
    pub(super) columns: &'a [Index],
    pub(super) values: &'a [f64],
}

impl<'a> Rows<'a> {
    /// Local row `i` is `columns[offsets[i]..offsets[i + 1]]` (global column indices,
    /// strictly increasing) with `values` alongside; `global_rows` rows in all, numbered
    /// as PETSc lays them out: contiguously, rank after rank.
    ///
    /// Collective: malformed rows on any rank make every rank return
    /// [`PetscError::Invalid`], so no rank is left waiting in a later collective call.
    pub fn new(
        comm: super::Comm,
        global_rows: usize,
        offsets: &'a [usize],
        columns: &'a [Index],
        values: &'a [f64],
    ) -> Result<Rows<'a>> {
        let checked = check_rows(global_rows, offsets, columns, values);
        if !all_ranks_agree(comm, checked.is_ok())? {
            checked?;
            return Err(PetscError::invalid(
                "another rank's matrix rows are malformed",
            ));
        }
        Ok(Rows {
            global_rows,
            offsets,
            columns,
            values,
        })
    }

    pub(super) fn local_rows(&self) -> usize {
        self.offsets.len() - 1
    }

    /// The global rows PETSc assigns to this rank (collective).
    pub(super) fn owned_range(&self, comm: super::Comm) -> Result<std::ops::Range<Index>> {
        ownership_range(comm, self.local_rows(), self.global_rows)
    }
}

/// A square AIJ matrix whose rows are distributed like the particles.
pub struct Matrix<'a> {
    pub(crate) raw: ffi::Mat,
    alive: PhantomData<super::Comm<'a>>,
}

impl<'a> Matrix<'a> {
    /// Creates an AIJ matrix from this rank's `rows` (collective).
    ///
    /// The rows are split into PETSc's two blocks, columns owned by this rank and columns
    /// owned by others, and PETSc stores them as they are (MatCreateSeqAIJWithArrays on one
    /// rank, MatCreateMPIAIJWithSplitArrays on several): exact preallocation by
    /// construction, no MatSetValues and no assembly stash. Each block owns its arrays,
    /// which are freed when PETSc destroys the block (a composed PetscContainer), so they
    /// outlive this guard for as long as a KSP or PC keeps a reference.
    pub fn from_rows(comm: super::Comm<'a>, rows: Rows) -> Result<Matrix<'a>> {
        let (local_rows, owned) = (rows.local_rows(), rows.owned_range(comm)?);
        let (global_rows, offsets, columns, values) =
            (rows.global_rows, rows.offsets, rows.columns, rows.values);
        let mut diagonal = Box::new(CompressedRows::with_capacity(local_rows, columns.len()));
        let mut off_diagonal = Box::new(CompressedRows::with_capacity(local_rows, 0));
        for row in offsets.windows(2) {
            let range = row[0]..row[1];
            for (&column, &value) in columns[range.clone()].iter().zip(&values[range]) {
                if owned.contains(&column) {
                    diagonal.push(column - owned.start, value);
                } else {
                    off_diagonal.push(column, value);
                }
            }
            diagonal.end_row();
            off_diagonal.end_row();
        }
        let (n, big_n) = (local_rows as Index, global_rows as Index);
        let mut raw: ffi::Mat = std::ptr::null_mut();
        if comm.size() == 1 {
            // SAFETY: the arrays hold a valid n x n CSR matrix: `check_rows` bounds the
            // offsets and sorts the columns, and on one rank PETSc's layout owns all N = n
            // columns, so every column went to this block in 0..n. PETSc keeps the
            // pointers; the boxed buffers do not move and are handed to the matrix below.
            let code = unsafe {
                ffi::MatCreateSeqAIJWithArrays(
                    comm.raw(),
                    n,
                    n,
                    diagonal.offsets.as_mut_ptr(),
                    diagonal.columns.as_mut_ptr(),
                    diagonal.values.as_mut_ptr(),
                    &mut raw,
                )
            };
            check("MatCreateSeqAIJWithArrays", code)?;
            let matrix = Matrix {
                raw,
                alive: PhantomData,
            };
            give_arrays(matrix.raw, diagonal)?;
            return Ok(matrix);
        }
        // SAFETY: as above for both blocks: the diagonal block's columns are local, in
        // 0..n, the off-diagonal block's global, in 0..N outside this rank's range (both
        // from PETSc's own layout); PETSc compacts the latter in place (the arrays are ours
        // and mutable).
        let code = unsafe {
            ffi::MatCreateMPIAIJWithSplitArrays(
                comm.raw(),
                n,
                n,
                big_n,
                big_n,
                diagonal.offsets.as_mut_ptr(),
                diagonal.columns.as_mut_ptr(),
                diagonal.values.as_mut_ptr(),
                off_diagonal.offsets.as_mut_ptr(),
                off_diagonal.columns.as_mut_ptr(),
                off_diagonal.values.as_mut_ptr(),
                &mut raw,
            )
        };
        check("MatCreateMPIAIJWithSplitArrays", code)?;
        let matrix = Matrix {
            raw,
            alive: PhantomData,
        };
        let mut diagonal_block: ffi::Mat = std::ptr::null_mut();
        let mut off_diagonal_block: ffi::Mat = std::ptr::null_mut();
        let mut column_map: *const Index = std::ptr::null();
        // SAFETY: `matrix.raw` is an MPIAIJ matrix; the outputs are borrowed references to
        // its blocks (no reference count taken), used only to compose the arrays on them.
        check("MatMPIAIJGetSeqAIJ", unsafe {
            ffi::MatMPIAIJGetSeqAIJ(
                matrix.raw,
                &mut diagonal_block,
                &mut off_diagonal_block,
                &mut column_map,
            )
        })?;
        give_arrays(diagonal_block, diagonal)?;
        give_arrays(off_diagonal_block, off_diagonal)?;
        Ok(matrix)
    }

    /// Attaches the constant vector as the matrix's null space (MatSetNullSpace).
    pub fn set_constant_null_space(&mut self, comm: super::Comm) -> Result<()> {
        attach_constant_null_space(self.raw, comm)
    }

    /// y = A x (MatMult, collective); `x` and `y` have the matrix's row layout.
    pub fn multiply(&self, x: &super::Vector, y: &mut super::Vector) -> Result<()> {
        // SAFETY: all three objects are valid and alive; x and y are distinct vectors
        // (one borrowed shared, one exclusive), whose sizes PETSc checks against A's.
        check("MatMult", unsafe { ffi::MatMult(self.raw, x.raw, y.raw) })
    }
}

impl Drop for Matrix<'_> {
    fn drop(&mut self) {
        // SAFETY: the guard owns the matrix; destroyed once.
        unsafe {
            ffi::MatDestroy(&mut self.raw);
        }
    }
}

/// Attaches the constant vector as the null space of `matrix` (MatSetNullSpace).
pub(super) fn attach_constant_null_space(matrix: ffi::Mat, comm: super::Comm) -> Result<()> {
    let mut space: ffi::MatNullSpace = std::ptr::null_mut();
    // SAFETY: creates a null space holding only the constant; the matrix (valid, on
    // `comm`) takes its own reference, so ours is destroyed right after.
    unsafe {
        check(
            "MatNullSpaceCreate",
            ffi::MatNullSpaceCreate(
                comm.raw(),
                ffi::PetscBool::PETSC_TRUE,
                0,
                std::ptr::null(),
                &mut space,
            ),
        )?;
        let attached = check("MatSetNullSpace", ffi::MatSetNullSpace(matrix, space));
        let destroyed = check("MatNullSpaceDestroy", ffi::MatNullSpaceDestroy(&mut space));
        attached.and(destroyed)
    }
}

/// Checks what PETSc relies on without checking it itself (a non-debug build): offsets
/// from 0 to the number of entries, never decreasing; one value per column; columns
/// strictly increasing within a row and in 0..`global_rows`; sizes within PetscInt.
fn check_rows(
    global_rows: usize,
    offsets: &[usize],
    columns: &[Index],
    values: &[f64],
) -> Result<()> {
    let Some(local_rows) = offsets.len().checked_sub(1) else {
        return Err(PetscError::invalid(
            "row offsets need one entry more than there are rows",
        ));
    };
    if global_rows > Index::MAX as usize || columns.len() > Index::MAX as usize {
        return Err(PetscError::invalid("matrix too large for 32-bit PetscInt"));
    }
    if local_rows > global_rows {
        return Err(PetscError::invalid("more local rows than global rows"));
    }
    if offsets[0] != 0
        || offsets[local_rows] != columns.len()
        || values.len() != columns.len()
        || !offsets.windows(2).all(|row| row[0] <= row[1])
    {
        return Err(PetscError::invalid(
            "row offsets must increase from 0 to the number of columns and values",
        ));
    }
    for row in offsets.windows(2) {
        let row_columns = &columns[row[0]..row[1]];
        if !row_columns.windows(2).all(|pair| pair[0] < pair[1]) {
            return Err(PetscError::invalid(
                "columns within a row must be strictly increasing",
            ));
        }
        if row_columns
            .iter()
            .any(|&column| column < 0 || column as usize >= global_rows)
        {
            return Err(PetscError::invalid("column index out of range"));
        }
    }
    Ok(())
}

/// True on every rank if `ok` holds on every rank (collective; PetscGlobalMinMaxInt).
pub(crate) fn all_ranks_agree(comm: super::Comm, ok: bool) -> Result<bool> {
    let flag = Index::from(ok);
    let mut global = [0 as Index; 2];
    // SAFETY: both arrays hold the two entries PETSc reads and writes.
    check("PetscGlobalMinMaxInt", unsafe {
        ffi::PetscGlobalMinMaxInt(comm.raw(), [flag, flag].as_ptr(), global.as_mut_ptr())
    })?;
    Ok(global[0] == 1)
}

/// The global rows PETSc assigns to this rank when it holds `local_rows` of
/// `global_rows` (collective; an error on every rank alike if the counts do not add up).
fn ownership_range(
    comm: super::Comm,
    local_rows: usize,
    global_rows: usize,
) -> Result<std::ops::Range<Index>> {
    let mut layout: ffi::PetscLayout = std::ptr::null_mut();
    let (mut start, mut end): (Index, Index) = (0, 0);
    // SAFETY: the layout is created, read and destroyed here; outputs are writable.
    unsafe {
        check(
            "PetscLayoutCreateFromSizes",
            ffi::PetscLayoutCreateFromSizes(
                comm.raw(),
                local_rows as Index,
                global_rows as Index,
                1,
                &mut layout,
            ),
        )?;
        let range = check(
            "PetscLayoutGetRange",
            ffi::PetscLayoutGetRange(layout, &mut start, &mut end),
        );
        let destroyed = check("PetscLayoutDestroy", ffi::PetscLayoutDestroy(&mut layout));
        range?;
        destroyed?;
    }
    Ok(start..end)
}

/// One PETSc block's rows in compressed-row form (PetscInt offsets, as PETSc stores them).
pub(super) struct CompressedRows {
    pub(super) offsets: Vec<Index>,
    pub(super) columns: Vec<Index>,
    pub(super) values: Vec<f64>,
}

impl CompressedRows {
    pub(super) fn with_capacity(rows: usize, entries: usize) -> Self {
        let mut offsets = Vec::with_capacity(rows + 1);
        offsets.push(0);
        CompressedRows {
            offsets,
            columns: Vec::with_capacity(entries),
            values: Vec::with_capacity(entries),
        }
    }

    pub(super) fn push(&mut self, column: Index, value: f64) {
        self.columns.push(column);
        self.values.push(value);
    }

    pub(super) fn end_row(&mut self) {
        self.offsets.push(self.columns.len() as Index);
    }
}

/// Makes the PETSc object `block` own `arrays`: they are composed on it in a
/// PetscContainer and dropped when PETSc destroys the block, whoever holds it last.
///
/// On failure the caller's error path destroys the matrix, which reads none of the arrays
/// (PETSc neither frees nor reads arrays it was given when destroying). If the destroy
/// hook was already set, the container frees the arrays; otherwise they are freed here.
fn give_arrays(block: ffi::Mat, arrays: Box<CompressedRows>) -> Result<()> {
    /// PETSc's destroy hook of the container: takes the box back and drops it.
    ///
    /// # Safety
    /// `context` is the `Box::into_raw` of a `CompressedRows`, and this is called once
    /// for it (when the container is destroyed).
    unsafe extern "C" fn drop_arrays(context: *mut c_void) -> ffi::PetscErrorCode {
        // SAFETY: `context` is the pointer of `Box::into_raw` below, and PETSc calls this
        // once, when the container is destroyed.
        drop(unsafe { Box::from_raw(context as *mut CompressedRows) });
        0
    }
    let object = block as ffi::PetscObject;
    let arrays = Box::into_raw(arrays) as *mut c_void;
    let mut container: ffi::PetscContainer = std::ptr::null_mut();
    let mut comm: ffi::MPI_Comm = std::ptr::null_mut();
    // SAFETY: `object` is a valid matrix. The container is created on its communicator
    // and holds the arrays; once the destroy hook is set, the container owns them, and
    // until then they are ours to free. The block takes its own reference in
    // PetscObjectCompose, so ours is dropped at the end.
    unsafe {
        let handed_over = (|| {
            check(
                "PetscObjectGetComm",
                ffi::PetscObjectGetComm(object, &mut comm),
            )?;
            check(
                "PetscContainerCreate",
                ffi::PetscContainerCreate(comm, &mut container),
            )?;
            check(
                "PetscContainerSetPointer",
                ffi::PetscContainerSetPointer(container, arrays),
            )?;
            check(
                "PetscContainerSetUserDestroy",
                ffi::PetscContainerSetUserDestroy(container, Some(drop_arrays)),
            )
        })();
        if let Err(error) = handed_over {
            if !container.is_null() {
                // The first error is the one reported.
                let _ = ffi::PetscContainerDestroy(&mut container);
            }
            drop(Box::from_raw(arrays as *mut CompressedRows));
            return Err(error);
        }
        let composed = check(
            "PetscObjectCompose",
            ffi::PetscObjectCompose(object, c"isph_csr_arrays".as_ptr(), container as _),
        );
        let destroyed = check(
            "PetscContainerDestroy",
            ffi::PetscContainerDestroy(&mut container),
        );
        composed.and(destroyed)
    }
}

#[cfg(test)]
mod tests {
    use super::super::{
        Comm, KrylovOperator, Ksp, Petsc, PetscError, SolveParams, SymmetricOperator, Vector,
    };
    use super::*;

    /// Rows of tridiag(-1, 2, -1) of size n (one rank), in global columns.
    fn second_difference(n: usize) -> (Vec<usize>, Vec<Index>, Vec<f64>) {
        let (mut offsets, mut columns, mut values) = (vec![0], vec![], vec![]);
        for i in 0..n as Index {
            for (column, value) in [(i - 1, -1.0), (i, 2.0), (i + 1, -1.0)] {
                if (0..n as Index).contains(&column) {
                    columns.push(column);
                    values.push(value);
                }
            }
            offsets.push(columns.len());
        }
        (offsets, columns, values)
    }

    // The only test of this binary that starts MPI and PETSc (each starts once per process).
    #[test]
    fn matrices_and_symmetric_operators_from_rows_solve_after_their_guards_are_dropped_and_refuse_bad_rows(
    ) {
        let universe = mpi::initialize().expect("MPI starts once per test process");
        let world = universe.world();
        let petsc =
            Petsc::initialize(&universe, &["isph-unit-test".to_string()]).expect("PETSc starts");
        assert!(
            matches!(
                Petsc::initialize(&universe, &["again".to_string()]),
                Err(PetscError::Invalid(_))
            ),
            "a second PETSc in the process"
        );
        let comm = Comm::new(&petsc, &world);
        let n = 6;
        let (offsets, columns, values) = second_difference(n);

        let refused = |offsets: &[usize], columns: &[Index], values: &[f64]| {
            matches!(
                Rows::new(comm, n, offsets, columns, values),
                Err(PetscError::Invalid(_))
            )
        };
        let mut unsorted = columns.clone();
        unsorted.swap(0, 1);
        assert!(refused(&offsets, &unsorted, &values), "unsorted row");
        let mut outside = columns.clone();
        outside[2] = n as Index;
        assert!(refused(&offsets, &outside, &values), "column out of range");
        assert!(
            refused(&offsets[..n], &columns, &values),
            "offsets too short"
        );
        assert!(
            refused(&offsets, &columns, &values[1..]),
            "values too short"
        );
        assert!(
            matches!(
                Rows::new(comm, n - 1, &offsets, &columns, &values),
                Err(PetscError::Invalid(_))
            ),
            "more rows than the global count"
        );

        // A x = b for x = (1, 2, ..., n): b = (0, ..., 0, n + 1).
        let rows = Rows::new(comm, n, &offsets, &columns, &values).unwrap();
        let matrix = Matrix::from_rows(comm, rows).unwrap();
        let params = SolveParams {
            ksp_type: "cg".to_string(),
            pc_type: "icc".to_string(),
            rtol: 1e-12,
            atol: 0.0,
            max_iterations: 100,
            initial_guess_nonzero: false,
            unpreconditioned_norm: false,
            options_prefix: None,
        };
        // A failed call names PETSc's own message, not only its error class.
        let misspelt = SolveParams {
            pc_type: "no_such_pc".to_string(),
            ..params.clone()
        };
        match Ksp::new(comm, &misspelt) {
            Err(PetscError::Call { message, .. }) => {
                assert!(message.contains("no_such_pc"), "{message}")
            }
            other => panic!("expected a failed call, got {:?}", other.err()),
        }
        let mut ksp = Ksp::new(comm, &params).unwrap();
        ksp.set_operator(&matrix).unwrap();
        // The KSP holds the matrix, and with it the arrays, past the guard.
        drop(matrix);
        ksp.set_up().unwrap();
        let mut b = Vector::new(comm, n, n).unwrap();
        let mut rhs = vec![0.0; n];
        rhs[n - 1] = (n + 1) as f64;
        b.set_local(&rhs).unwrap();
        let mut x = Vector::new(comm, n, n).unwrap();
        let info = ksp.solve(&b, &mut x).unwrap();
        assert!(info.true_residual < 1e-10, "{info:?}");
        assert_eq!(info.norm, "preconditioned");
        let solution = x.to_local_vec().unwrap();
        for (i, value) in solution.iter().enumerate() {
            assert!((value - (i + 1) as f64).abs() < 1e-9, "x[{i}] = {value}");
        }

        // The same solve with CG multiplying by the symmetric shell operator, also past
        // its guard, and the preconditioner from the AIJ matrix; rtol now on ‖b - A x‖.
        let operator = SymmetricOperator::from_rows(comm, rows).unwrap();
        let matrix = Matrix::from_rows(comm, rows).unwrap();
        let params = SolveParams {
            unpreconditioned_norm: true,
            ..params
        };
        let mut shell_ksp = Ksp::new(comm, &params).unwrap();
        shell_ksp
            .set_operators(KrylovOperator::Symmetric(&operator), &matrix)
            .unwrap();
        drop((operator, matrix));
        shell_ksp.set_up().unwrap();
        let mut y = Vector::new(comm, n, n).unwrap();
        let info = shell_ksp.solve(&b, &mut y).unwrap();
        assert!(info.iterations >= 1);
        // KSP's own norm is now the true residual, which meets rtol.
        let b_norm = ((n + 1) as f64).abs();
        assert_eq!(info.norm, "unpreconditioned");
        assert!(info.true_residual <= 1e-12, "{info:?}");
        assert!(
            (info.residual / b_norm - info.true_residual).abs() <= 1e-3 * info.true_residual,
            "{info:?}"
        );
        let shell_solution = y.to_local_vec().unwrap();
        for (i, value) in shell_solution.iter().enumerate() {
            assert!((value - (i + 1) as f64).abs() < 1e-9, "x[{i}] = {value}");
        }
        // A singular system: the same rows with zero sums (tridiag(-1, 2, -1) with the
        // corner entries 1), the constant null space attached to it alone, and the
        // preconditioner built from it pinned at row 0 (a definite matrix) and handed
        // constant-free residuals. b = (1, 0, ..., 0, -1) sums to zero; x up to a
        // constant is (n-1, n-2, ..., 0), x[i] - x[i+1] = 1.
        let mut singular_values = values.clone();
        let last = singular_values.len() - 1;
        singular_values[0] = 1.0;
        singular_values[last] = 1.0;
        let mut singular = Matrix::from_rows(
            comm,
            Rows::new(comm, n, &offsets, &columns, &singular_values).unwrap(),
        )
        .unwrap();
        singular.set_constant_null_space(comm).unwrap();
        let (mut pinned_offsets, mut pinned_columns, mut pinned_values) = (vec![0], vec![], vec![]);
        for row in 0..n {
            for k in offsets[row]..offsets[row + 1] {
                let column = columns[k] as usize;
                if column == row || (row != 0 && column != 0) {
                    pinned_columns.push(columns[k]);
                    pinned_values.push(singular_values[k]);
                }
            }
            pinned_offsets.push(pinned_columns.len());
        }
        let pinned = Matrix::from_rows(
            comm,
            Rows::new(comm, n, &pinned_offsets, &pinned_columns, &pinned_values).unwrap(),
        )
        .unwrap();
        let mut projected_ksp = Ksp::new(comm, &params).unwrap();
        projected_ksp
            .project_constant_before_preconditioner()
            .unwrap();
        projected_ksp
            .set_operators(KrylovOperator::Assembled(&singular), &pinned)
            .unwrap();
        drop((singular, pinned));
        projected_ksp.set_up().unwrap();
        assert_eq!(projected_ksp.pc_type().unwrap(), "icc");
        assert_eq!(projected_ksp.preconditioner_description().unwrap(), "icc");
        let mut rhs = vec![0.0; n];
        (rhs[0], rhs[n - 1]) = (1.0, -1.0);
        b.set_local(&rhs).unwrap();
        let mut z = Vector::new(comm, n, n).unwrap();
        let info = projected_ksp.solve(&b, &mut z).unwrap();
        assert!(info.true_residual <= 1e-12, "{info:?}");
        let free_solution = z.to_local_vec().unwrap();
        for pair in free_solution.windows(2) {
            assert!((pair[0] - pair[1] - 1.0).abs() < 1e-9, "{free_solution:?}");
        }
        // PETSc objects go before PetscFinalize.
        drop((ksp, shell_ksp, projected_ksp, b, x, y, z));
        drop(petsc);
    }
}
