//! The pressure matrix of eq. (9): the SPH Laplacian of every owned particle's row,
//! assembled in the PETSc global numbering the decomposition assigned
//! ([`crate::parallel::decomposition::Decomposition::assign_rows`]), with the pinned particle eliminated
//! and, on request, the rows of the near pairs the preconditioner is built from.
use crate::petsc::Index;
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::NeighborList;
use crate::physics::operators;
use crate::physics::particles::{Particles, SchemeField};

/// Each particle's global row of the pressure matrix (an integer, exact in f64), numbered
/// after every rebuild of the lists ([`number_rows`]) and carried to ghosts with them.
pub const ROW: SchemeField = SchemeField {
    name: "row",
    snapshot: false,
};

/// Numbers the owned particles' rows consecutively after those of the lower ranks, in
/// their order (collective). Returns (first row here, global row count).
pub fn number_rows<const D: usize>(
    comm: &mpi::topology::SimpleCommunicator,
    particles: &mut Particles<D>,
) -> (u64, u64) {
    use mpi::traits::*;
    let owned = particles.owned() as u64;
    let mut counts = vec![0u64; comm.size() as usize];
    comm.all_gather_into(&owned, &mut counts[..]);
    let first: u64 = counts[..comm.rank() as usize].iter().sum();
    let total: u64 = counts.iter().sum();
    let owned = particles.owned();
    let field = particles
        .field_id(ROW.name)
        .expect("ISPH declares its row field");
    for (k, row) in particles.field_mut(field)[..owned].iter_mut().enumerate() {
        *row = (first + k as u64) as f64;
    }
    (first, total)
}

/// The rows of every particle, owned and ghosts ([`ROW`]).
fn rows_of<const D: usize>(particles: &Particles<D>) -> &[f64] {
    particles.field(
        particles
            .field_id(ROW.name)
            .expect("ISPH declares its row field"),
    )
}

/// Global id of the particle whose pressure is pinned to 0 (the initial centre).
pub const PINNED_PARTICLE: u64 = 0;

/// `values` (one per owned particle) at [`PINNED_PARTICLE`], wherever it is owned
/// (collective): the constant to take off a pressure so that it is 0 there.
pub fn value_at_pinned_particle<const D: usize>(
    comm: &mpi::topology::SimpleCommunicator,
    particles: &Particles<D>,
    values: &[f64],
) -> f64 {
    let local: f64 = (0..particles.owned())
        .filter(|&a| particles.id[a] == PINNED_PARTICLE)
        .map(|a| values[a])
        .sum();
    crate::parallel::comm::sum(comm, local)
}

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

/// The matrix the preconditioner is built from when it is not A itself: which pairs and
/// which pin it has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreconditioningRows {
    /// Keep only the pairs with |G(rₐᵦ)| > g (see [`preconditioner_cutoff`]); None keeps
    /// every pair of A.
    pub cutoff: Option<f64>,
    /// The particle whose row and column are eliminated here, as `pinned` does in A. It
    /// must be A's pinned particle when A has one; with an unpinned (singular) A it makes
    /// this matrix definite while A keeps its null space.
    pub pinned: Option<u64>,
}

/// Assembles [`PoissonRows`] for the owned particles. With `pinned = Some(id)` the row
/// and column of that particle are eliminated symmetrically (as MatZeroRowsColumns with
/// p = 0 would): its row keeps only its diagonal, other rows drop its column. `entries`
/// says which entries are stored; the diagonal always sums the whole row.
///
/// With `preconditioning = Some(..)` it also returns, from the same pass, the rows of the
/// same Laplacian over the pairs it keeps, with its pin: over the nearer pairs only,
/// those with |G(rₐᵦ)| > g, the rows are symmetric with zero row sums too, so the dropped
/// couplings are in effect lumped into the diagonal and the constant stays in their null
/// space until a pin removes it. The diagonal sums the kept pairs whether pinned or not.
/// Those are whole rows: they need `entries = RowEntries::All`.
pub fn assemble_poisson_rows<const D: usize>(
    particles: &Particles<D>,
    neighbors: &NeighborList,
    pinned: Option<u64>,
    preconditioning: Option<PreconditioningRows>,
    entries: RowEntries,
) -> (PoissonRows, Option<PoissonRows>) {
    assert!(
        preconditioning.is_none() || entries == RowEntries::All,
        "the preconditioning rows are taken from whole rows"
    );
    assert!(
        pinned.is_none() || preconditioning.is_none_or(|p| p.pinned == pinned),
        "a pin in A is a pin in the preconditioning matrix"
    );
    let owned = particles.owned();
    let pairs = neighbors.interacting_pairs();
    let stored_pairs = match entries {
        RowEntries::All => pairs,
        // Half the pairs, and a little more for those with ghosts.
        RowEntries::UpperAndCoupling => pairs / 2 + pairs / 16,
    };
    let mut rows = PoissonRows::with_capacity(owned, stored_pairs + owned);
    // At c = 2 about half the pairs are near ones.
    let mut near_rows = preconditioning.map(|p| {
        let kept = if p.cutoff.is_some() { pairs / 2 } else { pairs };
        PoissonRows::with_capacity(owned, kept + owned)
    });
    let cutoff = preconditioning.and_then(|p| p.cutoff);
    let preconditioning_pin = preconditioning.and_then(|p| p.pinned);
    let mut scratch = SortScratch::default();
    // Which of the open row's entries (in pushed order, diagonal first) are near pairs.
    let mut near_entries: Vec<bool> = Vec::new();
    let row = rows_of(particles);
    let volumes: Vec<f64> = (0..particles.len())
        .map(|b| operators::volume(particles, b))
        .collect();
    for a in 0..owned {
        rows.start_row(row[a] as Index);
        near_entries.clear();
        near_entries.push(true);
        let is_pinned_row = pinned == Some(particles.id[a]);
        let is_preconditioning_pinned_row = preconditioning_pin == Some(particles.id[a]);
        let (mut diagonal, mut near_diagonal) = (0.0, 0.0);
        let (others, factors) = neighbors.of(a);
        for (&b, &gradient_factor) in others.iter().zip(factors) {
            let b = b as usize;
            let weight =
                operators::laplacian_weight_of_volumes(volumes[a], volumes[b], gradient_factor);
            let within = cutoff.is_none_or(|cutoff| gradient_factor.abs() > cutoff);
            diagonal -= weight;
            if within {
                near_diagonal -= weight;
            }
            if is_pinned_row || pinned == Some(particles.id[b]) {
                continue;
            }
            let near = within
                && !is_preconditioning_pinned_row
                && preconditioning_pin != Some(particles.id[b]);
            rows.nonzeros += 1;
            let stored = entries == RowEntries::All || b >= owned || row[b] > row[a];
            if !stored {
                continue;
            }
            rows.push(row[b] as Index, weight);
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
/// that are kept (`preconditioner_support` of the solver). None for the whole kernel support.
pub fn preconditioner_cutoff<const D: usize>(kernel: &Kernel<D>, support_in_h: f64) -> Option<f64> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::kernel::{Kernel, KernelKind};
    use crate::physics::lattice::RingLattice;
    use crate::physics::neighbors::CellGrid;
    use crate::physics::particles::Particle;
    use nalgebra::SVector;
    use std::collections::HashMap;

    /// A one-rank ring lattice with its neighbour list (rows = local indices).
    fn lattice(rings: usize, h_over_dx: f64) -> (Particles<2>, NeighborList, f64) {
        let lattice = RingLattice {
            radius: 5.0,
            rings,
            boundary_rows: 3,
        };
        let dp = lattice.spacing();
        let mut particles = Particles::from_particles(lattice.sites().map(|site| Particle {
            boundary: site.boundary,
            ..Particle::at_rest(site.id, site.position, 1.0, dp * dp)
        }));
        particles.declare(&[ROW]);
        let ids = particles.id.clone();
        let rows = particles.field_mut(particles.field_id(ROW.name).unwrap());
        for (row, id) in rows.iter_mut().zip(ids) {
            *row = id as f64;
        }
        let kernel = Kernel::<2>::new(KernelKind::Gaussian, h_over_dx * dp);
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
        // In the continuum the truncated Gaussian gives 4 (1 - 9e^{-9}/(1 - e^{-9})) =
        // 3.9956 (its second moment within 3h); the rest is the ring lattice's
        // irregularity, worst near the centre's short rings, which has no closed form: a
        // regression guard, measured mean -0.0132 and worst 0.134, bounds 0.016 and 0.16.
        assert!((mean - 4.0).abs() < 0.016, "mean {mean}");
        assert!(worst < 0.16, "worst deviation {worst}");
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
                let row = rows_of(&particles)[a] as Index;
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
        let kernel = Kernel::<2>::new(KernelKind::Gaussian, h);
        assert_eq!(preconditioner_cutoff(&kernel, 3.0), None);
        let cutoff = preconditioner_cutoff(&kernel, 2.0);
        assert_eq!(
            cutoff,
            Some(kernel.gradient_factor_from_squared(4.0 * h * h).abs())
        );
        let (full, _) = assemble_poisson_rows(&particles, &neighbors, None, None, RowEntries::All);
        let near_pairs = PreconditioningRows {
            cutoff,
            pinned: None,
        };
        let (rows, near) = assemble_poisson_rows(
            &particles,
            &neighbors,
            None,
            Some(near_pairs),
            RowEntries::All,
        );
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
        // The pairs within 2h of those within 3h: (2/3)² = 4/9 of them by area, to the
        // lattice points near the two circles and the dummies' missing neighbours
        // (measured 0.4532, 0.0088 above 4/9).
        let off_diagonal = full_entries.len() - full.offsets.len() + 1;
        let fraction = kept as f64 / off_diagonal as f64;
        assert!(
            (fraction - 4.0 / 9.0).abs() < 0.015,
            "{kept} of {off_diagonal}"
        );
        // The pin eliminates the centre's row and column from both.
        let near_pinned = PreconditioningRows {
            cutoff,
            pinned: Some(PINNED_PARTICLE),
        };
        let (_, pinned) = assemble_poisson_rows(
            &particles,
            &neighbors,
            Some(PINNED_PARTICLE),
            Some(near_pinned),
            RowEntries::All,
        );
        let pinned = pinned.expect("asked for");
        assert_eq!(pinned.offsets[1] - pinned.offsets[0], 1);
        assert_eq!(pinned.values[0], diagonal(&near, 0));
        assert!(!pinned.columns[pinned.offsets[1]..].contains(&0));
    }

    #[test]
    fn a_pin_in_the_preconditioning_rows_alone_leaves_a_singular() {
        let (particles, neighbors, support) = lattice(20, 1.33);
        let kernel = Kernel::<2>::new(KernelKind::Gaussian, support / 3.0);
        let (free, _) = assemble_poisson_rows(&particles, &neighbors, None, None, RowEntries::All);
        for cutoff in [None, preconditioner_cutoff(&kernel, 2.0)] {
            let pinned_here = PreconditioningRows {
                cutoff,
                pinned: Some(PINNED_PARTICLE),
            };
            let (rows, preconditioning) = assemble_poisson_rows(
                &particles,
                &neighbors,
                None,
                Some(pinned_here),
                RowEntries::All,
            );
            // A keeps its zero row sums, to the bit; the other matrix is the one a pinned
            // A would be built with, to the bit.
            assert_eq!((&rows.columns, &rows.values), (&free.columns, &free.values));
            assert_symmetric_laplacian(&rows);
            let (pinned_a, pinned_preconditioning) = assemble_poisson_rows(
                &particles,
                &neighbors,
                Some(PINNED_PARTICLE),
                cutoff.map(|_| pinned_here),
                RowEntries::All,
            );
            let expected = pinned_preconditioning.unwrap_or(pinned_a);
            let preconditioning = preconditioning.expect("asked for");
            assert_eq!(preconditioning.offsets, expected.offsets, "{cutoff:?}");
            assert_eq!(preconditioning.columns, expected.columns, "{cutoff:?}");
            assert_eq!(preconditioning.values, expected.values, "{cutoff:?}");
            assert_eq!(preconditioning.nonzeros, expected.columns.len());
        }
    }
}
