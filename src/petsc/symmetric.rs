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

/// As [`slice`], writable and not aliased by anything else for the returned lifetime.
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

/// The upper triangle of a symmetric block in local columns: the diagonal apart, and
/// the strictly upper entries row by row. A column j of row i is stored as the distance
/// j - i in 16 bits when every row's fit (rows numbered in sweep order couple only
/// particles a few thousand rows apart), else as j in 32 bits: 10 instead of 12 bytes per
/// entry for the bandwidth-bound product. Checked on construction that every column
/// lies in `row + 1..rows`, increasing along each row ([`UpperTriangleBuilder::finish`]),
/// which lets [`multiply_upper_symmetric`] index without bounds checks.
struct UpperTriangle {
    /// Row i's strictly upper entries are `offsets[i]..offsets[i + 1]`.
    offsets: Vec<usize>,
    diagonal: Vec<f64>,
    columns: UpperColumns,
    values: Vec<f64>,
}

enum UpperColumns {
    /// j - i.
    Distances(Vec<u16>),
    /// j.
    Columns(Vec<u32>),
}

/// How [`UpperColumns`] encode a column of row `row`.
trait ColumnCode: Copy {
    fn column(self, row: usize) -> usize;
}

impl ColumnCode for u16 {
    fn column(self, row: usize) -> usize {
        row + self as usize
    }
}

impl ColumnCode for u32 {
    fn column(self, _row: usize) -> usize {
        self as usize
    }
}

/// Collects an [`UpperTriangle`] row by row, the diagonal apart as it comes.
struct UpperTriangleBuilder {
    offsets: Vec<usize>,
    diagonal: Vec<f64>,
    columns: Vec<u32>,
    values: Vec<f64>,
}

impl UpperTriangleBuilder {
    fn with_capacity(rows: usize, entries: usize) -> Self {
        let mut offsets = Vec::with_capacity(rows + 1);
        offsets.push(0);
        UpperTriangleBuilder {
            offsets,
            diagonal: Vec::with_capacity(rows),
            columns: Vec::with_capacity(entries),
            values: Vec::with_capacity(entries),
        }
    }

    /// An entry of the open row, in local columns (its diagonal, or one to its right).
    fn push(&mut self, column: Index, value: f64) {
        let row = self.offsets.len() - 1;
        if column as usize == row {
            self.diagonal.push(value);
        } else {
            self.columns.push(column as u32);
            self.values.push(value);
        }
    }

    /// Closes the open row (a missing diagonal is 0).
    fn end_row(&mut self) {
        let row = self.offsets.len() - 1;
        self.diagonal.resize(row + 1, 0.0);
        self.offsets.push(self.columns.len());
    }

    /// Checks the triangle and picks the column encoding.
    fn finish(self) -> UpperTriangle {
        let UpperTriangleBuilder {
            offsets,
            diagonal,
            columns,
            values,
        } = self;
        let n = diagonal.len();
        let mut narrow = true;
        for (i, row) in offsets.windows(2).enumerate() {
            let row_columns = &columns[row[0]..row[1]];
            assert!(
                row_columns
                    .iter()
                    .all(|&j| (i + 1..n).contains(&(j as usize)))
                    && row_columns.windows(2).all(|w| w[0] < w[1]),
                "row {i} of an upper triangle holds a column outside {}..{n} or out of order",
                i + 1
            );
            // The row's columns increase, so its last is its farthest.
            narrow &= row_columns
                .last()
                .is_none_or(|&j| j as usize - i <= u16::MAX as usize);
        }
        let columns = if narrow {
            let mut distances = Vec::with_capacity(columns.len());
            for (i, row) in offsets.windows(2).enumerate() {
                distances.extend(
                    columns[row[0]..row[1]]
                        .iter()
                        .map(|&j| (j as usize - i) as u16),
                );
            }
            UpperColumns::Distances(distances)
        } else {
            UpperColumns::Columns(columns)
        };
        UpperTriangle {
            offsets,
            diagonal,
            columns,
            values,
        }
    }
}

impl UpperTriangle {
    fn rows(&self) -> usize {
        self.diagonal.len()
    }
}

/// y = A x for the symmetric A whose upper triangle is `upper`: each off-diagonal aᵢⱼ
/// adds aᵢⱼ xⱼ to yᵢ and aᵢⱼ xᵢ to yⱼ.
fn multiply_upper_symmetric(upper: &UpperTriangle, x: &[f64], y: &mut [f64]) {
    let n = upper.rows();
    assert!(x.len() == n && y.len() == n, "vectors of {n} entries");
    match &upper.columns {
        UpperColumns::Distances(codes) => multiply_coded(upper, codes, x, y),
        UpperColumns::Columns(codes) => multiply_coded(upper, codes, x, y),
    }
}

/// [`multiply_upper_symmetric`] for one column encoding. Row sums run in four
/// interleaved partial sums, so consecutive additions do not wait on each other (one
/// chain made the product latency-bound: ~4 cycles per entry).
fn multiply_coded<C: ColumnCode>(upper: &UpperTriangle, codes: &[C], x: &[f64], y: &mut [f64]) {
    let UpperTriangle {
        offsets,
        diagonal,
        values,
        ..
    } = upper;
    y.fill(0.0);
    for (i, row) in offsets.windows(2).enumerate() {
        let (codes, values) = (&codes[row[0]..row[1]], &values[row[0]..row[1]]);
        let x_i = x[i];
        let mut sums = [0.0; 4];
        let mut code_chunks = codes.chunks_exact(4);
        let mut value_chunks = values.chunks_exact(4);
        for (c4, a4) in (&mut code_chunks).zip(&mut value_chunks) {
            for k in 0..4 {
                let (j, a) = (c4[k].column(i), a4[k]);
                // SAFETY: j < n = x.len() = y.len(), checked in `UpperTriangleBuilder::finish` (the
                // distances are those of checked columns) and in the caller.
                unsafe {
                    sums[k] += a * *x.get_unchecked(j);
                    *y.get_unchecked_mut(j) += a * x_i;
                }
            }
        }
        for (&c, &a) in code_chunks.remainder().iter().zip(value_chunks.remainder()) {
            let j = c.column(i);
            sums[0] += a * x[j];
            y[j] += a * x_i;
        }
        y[i] += diagonal[i] * x_i + ((sums[0] + sums[1]) + (sums[2] + sums[3]));
    }
}

/// The rows of a block that have entries (few: those near another rank's particles),
/// in compressed-row form.
#[derive(Debug, Default)]
struct CouplingRows {
    /// Local index of each stored row.
    rows: Vec<usize>,
    /// Stored row k is `columns[offsets[k]..offsets[k + 1]]`.
    offsets: Vec<usize>,
    columns: Vec<Index>,
    values: Vec<f64>,
}

impl CouplingRows {
    /// Closes local row `row`: stores it if entries were pushed since the last one.
    fn end_row(&mut self, row: usize) {
        if self.offsets.is_empty() {
            self.offsets.push(0);
        }
        if self.columns.len() > *self.offsets.last().expect("starts with 0") {
            self.rows.push(row);
            self.offsets.push(self.columns.len());
        }
    }
}

/// y += B g for the block `block` in the columns of `g`.
fn add_product(block: &CouplingRows, g: &[f64], y: &mut [f64]) {
    for (&i, range) in block.rows.iter().zip(block.offsets.windows(2)) {
        let range = range[0]..range[1];
        let sum: f64 = block.columns[range.clone()]
            .iter()
            .zip(&block.values[range])
            .map(|(&j, &a)| a * g[j as usize])
            .sum();
        y[i] += sum;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small symmetric matrix with an empty row and a row without diagonal, as full
    /// rows (dense) and as the upper triangle.
    #[test]
    fn the_upper_triangle_product_equals_the_full_symmetric_product() {
        let dense = [
            [4.0, -1.0, 0.0, -2.0, 0.0],
            [-1.0, 0.0, 0.5, 0.0, 0.0],
            [0.0, 0.5, 3.0, 0.0, -1.5],
            [-2.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, -1.5, 0.0, 0.0],
        ];
        let mut upper = UpperTriangleBuilder::with_capacity(5, 0);
        for (i, row) in dense.iter().enumerate() {
            for (j, &a) in row.iter().enumerate().skip(i) {
                if a != 0.0 {
                    upper.push(j as Index, a);
                }
            }
            upper.end_row();
        }
        let x = [1.0, -2.0, 0.25, 3.0, -0.5];
        let mut y = [f64::NAN; 5];
        multiply_upper_symmetric(&upper.finish(), &x, &mut y);
        for (i, row) in dense.iter().enumerate() {
            let exact: f64 = row.iter().zip(&x).map(|(a, x)| a * x).sum();
            assert_eq!(y[i], exact, "row {i}");
        }

        let mut coupling = CouplingRows::default();
        let rows = [
            vec![],
            vec![(1, 2.0)],
            vec![],
            vec![(0, -1.0), (1, 1.0)],
            vec![],
        ];
        for (row, entries) in rows.into_iter().enumerate() {
            for (column, value) in entries {
                coupling.columns.push(column);
                coupling.values.push(value);
            }
            coupling.end_row(row);
        }
        assert_eq!(coupling.rows, [1, 3], "only rows with entries are stored");
        let before = y;
        add_product(&coupling, &[10.0, 100.0], &mut y);
        assert_eq!(y[1], before[1] + 200.0);
        assert_eq!(y[3], before[3] - 10.0 + 100.0);
        assert_eq!([y[0], y[2], y[4]], [before[0], before[2], before[4]]);
    }

    /// Rows long enough for the four partial sums and their remainder, against the
    /// dense product.
    #[test]
    fn long_rows_give_the_dense_symmetric_product() {
        let n = 60;
        // A symmetric pattern: i and j coupled when (i + j) % 3 != 0 or |i - j| < 2,
        // with values that name their pair.
        let value = |i: usize, j: usize| {
            let (lo, hi) = (i.min(j), i.max(j));
            if (lo + hi) % 3 != 0 || hi - lo < 2 {
                1.0 + ((7 * lo + 13 * hi) % 17) as f64 / 8.0
            } else {
                0.0
            }
        };
        let mut upper = UpperTriangleBuilder::with_capacity(n, 0);
        for i in 0..n {
            for j in i..n {
                if value(i, j) != 0.0 {
                    upper.push(j as Index, value(i, j));
                }
            }
            upper.end_row();
        }
        let x: Vec<f64> = (0..n).map(|i| ((i * 37) % 11) as f64 - 5.25).collect();
        let mut y = vec![f64::NAN; n];
        multiply_upper_symmetric(&upper.finish(), &x, &mut y);
        for (i, &y_i) in y.iter().enumerate() {
            let exact: f64 = (0..n).map(|j| value(i, j) * x[j]).sum();
            assert!(
                (y_i - exact).abs() <= 1e-12 * exact.abs().max(1.0),
                "row {i}: {y_i} against {exact}"
            );
        }
    }

    /// A coupling farther than 16 bits reach stores 32-bit columns; both encodings give
    /// the product of the same triangle.
    #[test]
    fn far_couplings_store_full_columns_and_give_the_same_product() {
        let n = 70_000;
        // Row i couples to i + 1 and i + 7; row 0 also to n - 1, unless `near_only`.
        let build = |near_only: bool| {
            let mut upper = UpperTriangleBuilder::with_capacity(n, 0);
            for i in 0..n {
                upper.push(i as Index, 4.0 + (i % 3) as f64);
                for j in [i + 1, i + 7] {
                    if j < n {
                        upper.push(j as Index, -1.0 - (j % 5) as f64 / 4.0);
                    }
                }
                if i == 0 && !near_only {
                    upper.push((n - 1) as Index, -0.5);
                }
                upper.end_row();
            }
            upper.finish()
        };
        let (near, far) = (build(true), build(false));
        assert!(matches!(near.columns, UpperColumns::Distances(_)));
        assert!(matches!(far.columns, UpperColumns::Columns(_)));
        let x: Vec<f64> = (0..n).map(|i| ((i * 37) % 11) as f64 - 5.25).collect();
        let (mut y_near, mut y_far) = (vec![f64::NAN; n], vec![f64::NAN; n]);
        multiply_upper_symmetric(&near, &x, &mut y_near);
        multiply_upper_symmetric(&far, &x, &mut y_far);
        for i in 0..n {
            let mut expected = y_near[i];
            if i == 0 {
                expected += -0.5 * x[n - 1];
            }
            if i == n - 1 {
                expected += -0.5 * x[0];
            }
            assert!(
                (y_far[i] - expected).abs() <= 1e-12 * expected.abs().max(1.0),
                "row {i}: {} against {expected}",
                y_far[i]
            );
        }
        // And y_near is the product of its triangle, checked row by row.
        for i in [0, 1, 6, 7, 500, n - 8, n - 1] {
            let mut exact = (4.0 + (i % 3) as f64) * x[i];
            for j in [i + 1, i + 7] {
                if j < n {
                    exact += (-1.0 - (j % 5) as f64 / 4.0) * x[j];
                }
            }
            for j in [i.wrapping_sub(1), i.wrapping_sub(7)] {
                if j < n {
                    exact += (-1.0 - (i % 5) as f64 / 4.0) * x[j];
                }
            }
            assert!(
                (y_near[i] - exact).abs() <= 1e-12 * exact.abs().max(1.0),
                "row {i}"
            );
        }
    }

    #[test]
    #[should_panic(expected = "outside")]
    fn an_upper_triangle_refuses_a_column_below_the_diagonal() {
        let mut rows = UpperTriangleBuilder::with_capacity(2, 0);
        rows.end_row();
        rows.push(0, 1.0);
        rows.end_row();
        rows.finish();
    }
}
