//! The Krylov operator y = A x of a symmetric matrix stored once, as a PETSc shell matrix
//! (MATSHELL).
//!
//! CG needs only products with A. PETSc's AIJ MatMult reads every entry of A, both aᵢⱼ
//! and aⱼᵢ; this operator keeps the upper triangle of each rank's diagonal block (its
//! own rows and columns) and uses each stored entry twice, for aᵢⱼ xⱼ and aⱼᵢ xᵢ, plus the
//! full (small) block coupling the rank to the others' columns. It reads about half the
//! bytes per product, which is what a bandwidth-bound MatMult costs. The preconditioner
//! is still built from the assembled AIJ matrix ([`super::Matrix`]), handed to the KSP as
//! the preconditioning matrix.
use super::error::{check, Result};
use super::mat::{attach_constant_null_space, Rows};
use super::upper_triangle::{
    add_product, multiply_upper_symmetric, CouplingRows, UpperTriangle, UpperTriangleBuilder,
};
use super::{ffi, Comm, Index, Vector};
use std::marker::PhantomData;
use std::os::raw::c_void;

/// y = A x for a symmetric A whose rows are distributed like the particles (a MATSHELL).
pub struct SymmetricOperator<'a> {
    pub(crate) raw: ffi::Mat,
    alive: PhantomData<Comm<'a>>,
}

impl<'a> SymmetricOperator<'a> {
    /// Creates the operator from this rank's `rows` (collective). A is taken to be
    /// symmetric: of this rank's own columns only the upper triangle (`column >= row`) is
    /// read, the rest is implied.
    pub fn from_rows(comm: Comm<'a>, rows: Rows) -> Result<SymmetricOperator<'a>> {
        let (local_rows, owned) = (rows.local_rows(), rows.owned_range(comm)?);
        let (global_rows, offsets, columns, values) =
            (rows.global_rows, rows.offsets, rows.columns, rows.values);
        // Whole rows put about half their entries in the upper triangle, rows cut to it
        // nearly all (only the capacity used is touched).
        let mut upper = UpperTriangleBuilder::with_capacity(local_rows, columns.len());
        let mut coupling = CouplingRows::default();
        for (local_row, row) in offsets.windows(2).enumerate() {
            let row_column = owned.start + local_row as Index;
            let range = row[0]..row[1];
            for (&column, &value) in columns[range.clone()].iter().zip(&values[range]) {
                if !owned.contains(&column) {
                    coupling.columns.push(column);
                    coupling.values.push(value);
                } else if column >= row_column {
                    upper.push(column - owned.start, value);
                }
            }
            upper.end_row();
            coupling.end_row(local_row);
        }
        // The coupling block's columns are numbered in the order of the ghost vector.
        let mut ghost_columns = coupling.columns.clone();
        ghost_columns.sort_unstable();
        ghost_columns.dedup();
        for column in &mut coupling.columns {
            *column = ghost_columns
                .binary_search(column)
                .expect("every coupling column is a ghost") as Index;
        }
        let exchange = if comm.size() > 1 {
            Some(GhostExchange::new(
                comm,
                local_rows,
                global_rows,
                &ghost_columns,
            )?)
        } else {
            None
        };
        let product = Box::new(Product {
            upper: upper.finish(),
            coupling,
            exchange,
        });
        let (n, big_n) = (local_rows as Index, global_rows as Index);
        let context = Box::into_raw(product) as *mut c_void;
        let mut raw: ffi::Mat = std::ptr::null_mut();
        // SAFETY: creates a shell matrix holding `context`; the destroy hook set next takes
        // it back, so the product lives exactly as long as the matrix (also when a KSP
        // holds the last reference).
        let created = check("MatCreateShell", unsafe {
            ffi::MatCreateShell(comm.raw(), n, n, big_n, big_n, context, &mut raw)
        });
        if let Err(error) = created {
            // SAFETY: PETSc did not take the context; it is still ours.
            drop(unsafe { Box::from_raw(context as *mut Product) });
            return Err(error);
        }
        let operator = SymmetricOperator {
            raw,
            alive: PhantomData,
        };
        // SAFETY: `raw` is the shell created above; `drop_product` frees its context once.
        let hooked = check("MatShellSetContextDestroy", unsafe {
            ffi::MatShellSetContextDestroy(raw, Some(drop_product))
        });
        if let Err(error) = hooked {
            drop(operator);
            // SAFETY: without the hook PETSc does not free the context, and the shell that
            // held it is destroyed: it is ours again.
            drop(unsafe { Box::from_raw(context as *mut Product) });
            return Err(error);
        }
        // SAFETY: PETSc calls a shell's MATOP_MULT (and, A being symmetric,
        // MATOP_MULT_TRANSPOSE) through its `(Mat, Vec, Vec)` signature; the cast only
        // erases that signature for MatShellSetOperation, as PETSc's own API does.
        unsafe {
            let multiply = std::mem::transmute::<
                unsafe extern "C" fn(ffi::Mat, ffi::Vec, ffi::Vec) -> ffi::PetscErrorCode,
                unsafe extern "C" fn(),
            >(multiply);
            for operation in [
                ffi::MatOperation_MATOP_MULT,
                ffi::MatOperation_MATOP_MULT_TRANSPOSE,
            ] {
                check(
                    "MatShellSetOperation",
                    ffi::MatShellSetOperation(raw, operation, Some(multiply)),
                )?;
            }
        }
        Ok(operator)
    }

    /// Attaches the constant vector as the operator's null space (MatSetNullSpace): CG
    /// then keeps its iterates free of the constant.
    pub fn set_constant_null_space(&mut self, comm: Comm) -> Result<()> {
        attach_constant_null_space(self.raw, comm)
    }
}

impl Drop for SymmetricOperator<'_> {
    fn drop(&mut self) {
        // SAFETY: the guard owns one reference to the matrix; released once.
        unsafe {
            ffi::MatDestroy(&mut self.raw);
        }
    }
}

/// What the shell's MatMult needs: the stored blocks and the ghost exchange.
struct Product {
    /// Upper triangle of the diagonal block, diagonal included, in local columns.
    upper: UpperTriangle,
    /// This rank's rows in the other ranks' columns, numbered as the ghost vector.
    coupling: CouplingRows,
    /// Scatter of x's ghost entries (none on one rank).
    exchange: Option<GhostExchange>,
}

impl Product {
    /// y = A x: starts the ghost scatter, multiplies the diagonal block meanwhile, then
    /// adds the coupling to the ghosts, as PETSc's MPIAIJ MatMult overlaps them.
    ///
    /// # Safety
    /// `x` and `y` are distinct vectors with this operator's row layout.
    unsafe fn apply(&self, x: ffi::Vec, y: ffi::Vec) -> std::result::Result<(), i32> {
        let code = |code: ffi::PetscErrorCode| if code == 0 { Ok(()) } else { Err(code) };
        let rows = self.upper.rows();
        // SAFETY: the caller passes valid vectors of `rows` local entries; the scatter was
        // created for this layout and writes only the ghost vector, which nothing else
        // reads until VecScatterEnd. The arrays are released before returning.
        unsafe {
            let mut x_data: *const f64 = std::ptr::null();
            let mut y_data: *mut f64 = std::ptr::null_mut();
            code(ffi::VecGetArrayRead(x, &mut x_data))?;
            if let Err(error) = code(ffi::VecGetArrayWrite(y, &mut y_data)) {
                ffi::VecRestoreArrayRead(x, &mut x_data);
                return Err(error);
            }
            // Everything between getting and restoring the arrays; they are restored
            // whatever it returns. The scatter starts here, once nothing before its end
            // can fail, so no error leaves it in progress for the next product.
            let product = || -> std::result::Result<(), i32> {
                if let Some(exchange) = &self.exchange {
                    code(ffi::VecScatterBegin(
                        exchange.scatter,
                        x,
                        exchange.ghosts,
                        ffi::InsertMode::INSERT_VALUES,
                        ffi::ScatterMode_SCATTER_FORWARD,
                    ))?;
                }
                let x_local = slice(x_data, rows);
                let y_local = slice_mut(y_data, rows);
                multiply_upper_symmetric(&self.upper, x_local, y_local);
                if let Some(exchange) = &self.exchange {
                    code(ffi::VecScatterEnd(
                        exchange.scatter,
                        x,
                        exchange.ghosts,
                        ffi::InsertMode::INSERT_VALUES,
                        ffi::ScatterMode_SCATTER_FORWARD,
                    ))?;
                    let mut ghost_data: *const f64 = std::ptr::null();
                    code(ffi::VecGetArrayRead(exchange.ghosts, &mut ghost_data))?;
                    let ghosts = slice(ghost_data, exchange.count);
                    add_product(&self.coupling, ghosts, y_local);
                    code(ffi::VecRestoreArrayRead(exchange.ghosts, &mut ghost_data))?;
                }
                Ok(())
            };
            let result = product();
            let restored_y = code(ffi::VecRestoreArrayWrite(y, &mut y_data));
            let restored_x = code(ffi::VecRestoreArrayRead(x, &mut x_data));
            result.and(restored_y).and(restored_x)
        }
    }
}

/// The shell's MATOP_MULT: y = A x.
///
/// # Safety
/// `matrix` is a shell made by [`SymmetricOperator::from_rows`] (its context a live
/// `Product`), and `x`, `y` are distinct vectors of its row layout: PETSc's MatMult
/// guarantees both when it calls this.
unsafe extern "C" fn multiply(matrix: ffi::Mat, x: ffi::Vec, y: ffi::Vec) -> ffi::PetscErrorCode {
    let mut context: *mut c_void = std::ptr::null_mut();
    // SAFETY: PETSc calls this only for our shell, whose context is a live `Product`
    // (freed only when the matrix is destroyed); x and y are distinct vectors of its layout
    // (MatMult checks both).
    unsafe {
        let code = ffi::MatShellGetContext(matrix, &mut context as *mut *mut c_void as _);
        if code != 0 {
            return code;
        }
        let product = &*(context as *const Product);
        product.apply(x, y).err().unwrap_or(0)
    }
}

/// The shell's context destroy hook.
///
/// # Safety
/// `context` is the `Box::into_raw` of a `Product`, and this is called once for it (PETSc
/// calls it when the shell is destroyed).
unsafe extern "C" fn drop_product(context: *mut c_void) -> ffi::PetscErrorCode {
    // SAFETY: `context` is the `Box::into_raw` of `from_rows`; PETSc calls this once.
    drop(unsafe { Box::from_raw(context as *mut Product) });
    0
}

/// `len` entries at `data` (PETSc may return null for none).
///
/// # Safety
/// For `len > 0`, `data` points to `len` readable entries for the returned lifetime.
unsafe fn slice<'a>(data: *const f64, len: usize) -> &'a [f64] {
    if len == 0 {
        &[]
    } else {
        // SAFETY: by the caller's guarantee.
        unsafe { std::slice::from_raw_parts(data, len) }
    }
}

/// As [`slice`], writable.
///
/// # Safety
/// For `len > 0`, `data` points to `len` writable entries that nothing else reads or
/// writes for the returned lifetime.
unsafe fn slice_mut<'a>(data: *mut f64, len: usize) -> &'a mut [f64] {
    if len == 0 {
        &mut []
    } else {
        // SAFETY: by the caller's guarantee.
        unsafe { std::slice::from_raw_parts_mut(data, len) }
    }
}

/// The forward scatter of x's entries in `ghost_columns` (global, sorted) into a
/// sequential ghost vector.
struct GhostExchange {
    scatter: ffi::VecScatter,
    ghosts: ffi::Vec,
    count: usize,
}

impl GhostExchange {
    /// Collective over `comm`.
    fn new(
        comm: Comm,
        local_rows: usize,
        global_rows: usize,
        ghost_columns: &[Index],
    ) -> Result<GhostExchange> {
        let layout = Vector::new(comm, local_rows, global_rows)?;
        let mut exchange = GhostExchange {
            scatter: std::ptr::null_mut(),
            ghosts: std::ptr::null_mut(),
            count: ghost_columns.len(),
        };
        let mut index_set: ffi::IS = std::ptr::null_mut();
        // SAFETY: the ghost vector and index set live on this process only
        // (MPI_COMM_SELF); the index set copies `ghost_columns` and is destroyed here,
        // the scatter keeps what it needs. Partial results are freed by `Drop`.
        unsafe {
            check(
                "VecCreateSeq",
                ffi::VecCreateSeq(
                    comm.self_comm().raw(),
                    exchange.count as Index,
                    &mut exchange.ghosts,
                ),
            )?;
            check(
                "ISCreateGeneral",
                ffi::ISCreateGeneral(
                    comm.self_comm().raw(),
                    exchange.count as Index,
                    ghost_columns.as_ptr(),
                    ffi::PetscCopyMode_PETSC_COPY_VALUES,
                    &mut index_set,
                ),
            )?;
            let created = check(
                "VecScatterCreate",
                ffi::VecScatterCreate(
                    layout.raw,
                    index_set,
                    exchange.ghosts,
                    std::ptr::null_mut(),
                    &mut exchange.scatter,
                ),
            );
            let destroyed = check("ISDestroy", ffi::ISDestroy(&mut index_set));
            created?;
            destroyed?;
        }
        Ok(exchange)
    }
}

impl Drop for GhostExchange {
    fn drop(&mut self) {
        // SAFETY: both objects are owned here (or null, which PETSc's destroys accept).
        unsafe {
            ffi::VecScatterDestroy(&mut self.scatter);
            ffi::VecDestroy(&mut self.ghosts);
        }
    }
}
