//! Sparse PETSc matrices (`MATAIJ`: SeqAIJ on one rank, MPIAIJ on several).
use super::error::{check, PetscError, Result};
use super::{ffi, Index};

/// A square AIJ matrix whose rows are distributed like the particles.
pub struct Matrix {
    pub(crate) raw: ffi::Mat,
}

impl Matrix {
    /// Creates an AIJ matrix with `local_rows` rows here (`global_rows` in all) and exact
    /// preallocation: `diagonal_nonzeros[i]` entries of local row `i` in columns owned by
    /// this rank, `off_diagonal_nonzeros[i]` in columns owned by others. Inserting beyond
    /// that is an error (MAT_NEW_NONZERO_ALLOCATION_ERR), never a silent reallocation.
    pub fn new_aij(
        comm: super::Comm,
        local_rows: usize,
        global_rows: usize,
        diagonal_nonzeros: &[Index],
        off_diagonal_nonzeros: &[Index],
    ) -> Result<Matrix> {
        if diagonal_nonzeros.len() != local_rows || off_diagonal_nonzeros.len() != local_rows {
            return Err(PetscError::invalid(
                "preallocation arrays must have one entry per local row",
            ));
        }
        let mut raw: ffi::Mat = std::ptr::null_mut();
        let (n, big_n) = (local_rows as Index, global_rows as Index);
        // SAFETY: the nnz arrays hold `local_rows` entries each and are only read during the
        // call; `raw` receives a new matrix owned by the returned guard.
        let code = unsafe {
            ffi::MatCreateAIJ(
                comm.raw(),
                n,
                n,
                big_n,
                big_n,
                0,
                diagonal_nonzeros.as_ptr(),
                0,
                off_diagonal_nonzeros.as_ptr(),
                &mut raw,
            )
        };
        check("MatCreateAIJ", code)?;
        let matrix = Matrix { raw };
        // SAFETY: `raw` is a valid matrix.
        let code = unsafe {
            ffi::MatSetOption(
                matrix.raw,
                ffi::MatOption::MAT_NEW_NONZERO_ALLOCATION_ERR,
                ffi::PetscBool::PETSC_TRUE,
            )
        };
        check("MatSetOption", code)?;
        Ok(matrix)
    }

    /// Inserts one row: `values[k]` at global (`row`, `columns[k]`).
    pub fn set_row(&mut self, row: Index, columns: &[Index], values: &[f64]) -> Result<()> {
        if columns.len() != values.len() {
            return Err(PetscError::invalid("columns and values differ in length"));
        }
        // SAFETY: one row index, `columns.len()` column indices and values, all read-only.
        let code = unsafe {
            ffi::MatSetValues(
                self.raw,
                1,
                &row,
                columns.len() as Index,
                columns.as_ptr(),
                values.as_ptr(),
                ffi::InsertMode::INSERT_VALUES,
            )
        };
        check("MatSetValues", code)
    }

    /// Finishes assembly (collective).
    pub fn assemble(&mut self) -> Result<()> {
        let final_assembly = ffi::MatAssemblyType::MAT_FINAL_ASSEMBLY;
        // SAFETY: `self.raw` is valid; begin/end are paired.
        check("MatAssemblyBegin", unsafe {
            ffi::MatAssemblyBegin(self.raw, final_assembly)
        })?;
        // SAFETY: as above.
        check("MatAssemblyEnd", unsafe {
            ffi::MatAssemblyEnd(self.raw, final_assembly)
        })
    }

    /// Attaches the constant vector as the matrix's null space (MatSetNullSpace).
    pub fn set_constant_null_space(&mut self, comm: super::Comm) -> Result<()> {
        let mut space: ffi::MatNullSpace = std::ptr::null_mut();
        // SAFETY: creates a null space holding only the constant; the matrix takes its
        // own reference, so ours is destroyed right after.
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
            let attached = check("MatSetNullSpace", ffi::MatSetNullSpace(self.raw, space));
            ffi::MatNullSpaceDestroy(&mut space);
            attached
        }
    }
}

impl Drop for Matrix {
    fn drop(&mut self) {
        // SAFETY: the guard owns the matrix; destroyed once.
        unsafe {
            ffi::MatDestroy(&mut self.raw);
        }
    }
}
