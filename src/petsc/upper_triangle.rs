//! The pure-Rust kernel of [`super::SymmetricOperator`]'s product, apart from its PETSc
//! shell: the upper triangle of a symmetric block, the coupling block to other ranks'
//! columns, and y = A x from them. Tested on its own, without PETSc objects.
use super::Index;

/// The upper triangle of a symmetric block in local columns: the diagonal apart, and
/// the strictly upper entries row by row. A column j of row i is stored as the distance
/// j - i in 16 bits when every row's fit (rows numbered in sweep order couple only
/// particles a few thousand rows apart), else as j in 32 bits: 10 instead of 12 bytes per
/// entry for the bandwidth-bound product. Checked on construction that every column
/// lies in `row + 1..rows`, increasing along each row ([`UpperTriangleBuilder::finish`]),
/// which lets [`multiply_upper_symmetric`] index without bounds checks.
pub(super) struct UpperTriangle {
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
pub(super) struct UpperTriangleBuilder {
    offsets: Vec<usize>,
    diagonal: Vec<f64>,
    columns: Vec<u32>,
    values: Vec<f64>,
}

impl UpperTriangleBuilder {
    pub(super) fn with_capacity(rows: usize, entries: usize) -> Self {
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
    pub(super) fn push(&mut self, column: Index, value: f64) {
        let row = self.offsets.len() - 1;
        if column as usize == row {
            self.diagonal.push(value);
        } else {
            self.columns.push(column as u32);
            self.values.push(value);
        }
    }

    /// Closes the open row (a missing diagonal is 0).
    pub(super) fn end_row(&mut self) {
        let row = self.offsets.len() - 1;
        self.diagonal.resize(row + 1, 0.0);
        self.offsets.push(self.columns.len());
    }

    /// Checks the triangle and picks the column encoding.
    pub(super) fn finish(self) -> UpperTriangle {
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
    pub(super) fn rows(&self) -> usize {
        self.diagonal.len()
    }
}

/// y = A x for the symmetric A whose upper triangle is `upper`: each off-diagonal aᵢⱼ
/// adds aᵢⱼ xⱼ to yᵢ and aᵢⱼ xᵢ to yⱼ.
pub(super) fn multiply_upper_symmetric(upper: &UpperTriangle, x: &[f64], y: &mut [f64]) {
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
pub(super) struct CouplingRows {
    /// Local index of each stored row.
    pub(super) rows: Vec<usize>,
    /// Stored row k is `columns[offsets[k]..offsets[k + 1]]`.
    pub(super) offsets: Vec<usize>,
    pub(super) columns: Vec<Index>,
    pub(super) values: Vec<f64>,
}

impl CouplingRows {
    /// Closes local row `row`: stores it if entries were pushed since the last one.
    pub(super) fn end_row(&mut self, row: usize) {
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
pub(super) fn add_product(block: &CouplingRows, g: &[f64], y: &mut [f64]) {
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
