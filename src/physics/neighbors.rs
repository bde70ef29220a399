//! Neighbour search with cell lists (cells at least as wide as the kernel support).
//!
//! The same [`CellGrid`] serves the domain decomposition (cells are ordered along a
//! Hilbert curve, see [`crate::parallel::decomposition`]) and the search here. Lists are built in
//! parallel with rayon (every step, or with a skin for several steps) and hold every
//! neighbour, no cap on their number: each pair from both ends, or each pair once
//! ([`PairSet`]).
use crate::physics::kernel::Kernel;
use nalgebra::SVector;
use rayon::prelude::*;

/// A uniform grid of cubic cells covering an axis-aligned box.
#[derive(Debug, Clone, PartialEq)]
pub struct CellGrid<const D: usize> {
    origin: SVector<f64, D>,
    cell_size: f64,
    dims: [usize; D],
}

impl<const D: usize> CellGrid<D> {
    /// Cells of width at least `min_cell_size` covering `[lower, upper]`.
    pub fn new(lower: SVector<f64, D>, upper: SVector<f64, D>, min_cell_size: f64) -> Self {
        assert!(min_cell_size > 0.0);
        let mut dims = [1usize; D];
        for axis in 0..D {
            let extent = (upper[axis] - lower[axis]).max(min_cell_size);
            dims[axis] = ((extent / min_cell_size).floor() as usize).max(1);
        }
        // Widen the cells so they tile the box exactly along the longest axis.
        let cell_size = (0..D)
            .map(|axis| (upper[axis] - lower[axis]).max(min_cell_size) / dims[axis] as f64)
            .fold(min_cell_size, f64::max);
        CellGrid {
            origin: lower,
            cell_size,
            dims,
        }
    }

    /// The grid over the box `[lower, upper]` of a lattice's sites and the kernel's
    /// support beyond it, with cells no smaller than the support plus `skin`.
    pub fn around(
        (lower, upper): (SVector<f64, D>, SVector<f64, D>),
        kernel: &Kernel<D>,
        skin: f64,
    ) -> Self {
        let margin = SVector::<f64, D>::repeat(kernel.support_radius());
        CellGrid::new(
            lower - margin,
            upper + margin,
            kernel.support_radius() + skin,
        )
    }

    pub fn dims(&self) -> [usize; D] {
        self.dims
    }

    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    pub fn cell_count(&self) -> usize {
        self.dims.iter().product()
    }

    /// Integer cell coordinates of `x` (points outside the box go to the border cells).
    pub fn cell_of(&self, x: &SVector<f64, D>) -> [usize; D] {
        let mut cell = [0usize; D];
        for axis in 0..D {
            let c = ((x[axis] - self.origin[axis]) / self.cell_size).floor();
            cell[axis] = (c.max(0.0) as usize).min(self.dims[axis] - 1);
        }
        cell
    }

    /// Row-major linear index of a cell.
    pub fn linear(&self, cell: [usize; D]) -> usize {
        let mut index = 0;
        for axis in (0..D).rev() {
            index = index * self.dims[axis] + cell[axis];
        }
        index
    }

    /// The cell and its 3^D - 1 neighbours that exist in the grid.
    pub fn stencil(&self, cell: [usize; D]) -> impl Iterator<Item = [usize; D]> + '_ {
        (0..3usize.pow(D as u32)).filter_map(move |code| self.shifted(cell, 0, code))
    }

    /// The cells of [`CellGrid::stencil`], in the same order, as runs of consecutive
    /// linear indices: the cells along axis 0 (the fastest in [`CellGrid::linear`]) for
    /// each offset of the other axes.
    pub fn stencil_runs(
        &self,
        cell: [usize; D],
    ) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let first = cell[0].saturating_sub(1);
        let last = (cell[0] + 1).min(self.dims[0] - 1);
        (0..3usize.pow(D as u32 - 1)).filter_map(move |code| {
            let mut start = self.shifted(cell, 1, code)?;
            start[0] = first;
            let start = self.linear(start);
            Some(start..start + last - first + 1)
        })
    }

    /// `cell` moved by -1, 0 or +1 along each axis from `first_axis` on, the moves being
    /// the base-3 digits of `code` (0 for -1); `None` if that leaves the grid.
    fn shifted(&self, mut cell: [usize; D], first_axis: usize, code: usize) -> Option<[usize; D]> {
        let mut rest = code;
        for (coordinate, &dim) in cell.iter_mut().zip(&self.dims).skip(first_axis) {
            let shifted = *coordinate as isize + (rest % 3) as isize - 1;
            rest /= 3;
            if shifted < 0 || shifted >= dim as isize {
                return None;
            }
            *coordinate = shifted as usize;
        }
        Some(cell)
    }
}

/// Particles binned by cell (counting sort): the particles of cell `c` are
/// `order[start[c]..start[c + 1]]`, in increasing index, and `positions` holds their
/// positions alongside, so a search streams them instead of gathering.
struct CellList<const D: usize> {
    start: Vec<u32>,
    order: Vec<u32>,
    positions: Vec<SVector<f64, D>>,
}

impl<const D: usize> CellList<D> {
    fn new(grid: &CellGrid<D>, positions: &[SVector<f64, D>]) -> Self {
        let cells: Vec<u32> = positions
            .par_iter()
            .map(|x| grid.linear(grid.cell_of(x)) as u32)
            .collect();
        let mut start = vec![0u32; grid.cell_count() + 1];
        for &c in &cells {
            start[c as usize + 1] += 1;
        }
        for c in 0..grid.cell_count() {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut order = vec![0u32; positions.len()];
        for (i, &c) in cells.iter().enumerate() {
            order[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        let positions = order.iter().map(|&i| positions[i as usize]).collect();
        CellList {
            start,
            order,
            positions,
        }
    }

    /// Indices into `order` and `positions` of the particles in the cells `cells`
    /// (linear indices).
    fn particles_in(&self, cells: std::ops::Range<usize>) -> std::ops::Range<usize> {
        self.start[cells.start] as usize..self.start[cells.end] as usize
    }

    /// Calls `scan` with the ranges of `order` that hold the candidate neighbours of the
    /// owned particle `a` at `x_a` (of `owned`): for [`PairSet::Both`] every particle of
    /// the cells around a's (a itself among them); for [`PairSet::Once`] the other of
    /// each pair of owned particles in the row of the one whose cell comes first in
    /// [`CellGrid::linear`] order (in one cell, the lower index), and every ghost. So a
    /// row scans the particles of the cells after its own, those after a in its own, and
    /// only the ghosts of the cells before: half of the stencil's candidates.
    fn candidates(
        &self,
        grid: &CellGrid<D>,
        (a, x_a): (usize, &SVector<f64, D>),
        owned: usize,
        pairs: PairSet,
        mut scan: impl FnMut(std::ops::Range<usize>),
    ) {
        let cell = grid.cell_of(x_a);
        if pairs == PairSet::Both {
            grid.stencil_runs(cell)
                .for_each(|run| scan(self.particles_in(run)));
            return;
        }
        let own = grid.linear(cell);
        for run in grid.stencil_runs(cell) {
            // A cell's particles are in increasing index, so its ghosts are its last ones.
            for before in run.start..run.end.min(own) {
                let found_in = self.particles_in(before..before + 1);
                let owned_here =
                    self.order[found_in.clone()].partition_point(|&b| (b as usize) < owned);
                scan(found_in.start + owned_here..found_in.end);
            }
            if run.contains(&own) {
                let found_in = self.particles_in(own..own + 1);
                let up_to_a = self.order[found_in.clone()].partition_point(|&b| b as usize <= a);
                scan(found_in.start + up_to_a..found_in.end);
            }
            let after = run.start.max(own + 1)..run.end;
            if !after.is_empty() {
                scan(self.particles_in(after));
            }
        }
    }
}

/// Which pairs a [`NeighborList`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PairSet {
    /// Every neighbour b of each owned a: each pair of owned particles twice.
    #[default]
    Both,
    /// Each pair once: a pair of owned particles in the row of the one whose cell comes
    /// first (in one cell, the lower index), a pair with a ghost in its owned particle's
    /// row; for a sum that evaluates a pair from both sides and computes G
    /// itself from the current positions ([`crate::physics::operators::sum_over_pairs_once`]), so
    /// no G is stored and [`NeighborList::refresh`] has nothing to do.
    Once,
}

/// For each owned particle a, every particle b ≠ a with |rₐ - rᵦ| < 3h + skin, stored as
/// compressed rows; for [`PairSet::Both`] also the pairs inside the kernel support
/// (|rₐ - rᵦ| < 3h) at the last build or [`NeighborList::refresh`], with
/// G(rₐᵦ) = W'(rₐᵦ)/rₐᵦ, so ∇ₐWₐᵦ = G rₐᵦ; with [`PairSet::Once`], each pair once
/// and no G.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    /// Every listed pair, the skin's included.
    listed: CompressedRows,
    /// The listed pairs inside the support, in listed order, with their G: what the sums
    /// visit. With a skin of 1.65 h (4 steps at CFL 1/4) the lists hold 2.4 times as
    /// many pairs as the support, and a pair in the skin would only add a zero term.
    interacting: CompressedRows,
    pairs: PairSet,
}

/// Rows of neighbour indices (and, where stored, each pair's G), compressed.
#[derive(Debug, Clone, Default)]
struct CompressedRows {
    offsets: Vec<usize>,
    neighbors: Vec<u32>,
    gradient_factors: Vec<f64>,
}

/// Rows handled by one rayon task when searching.
const ROWS_PER_TASK: usize = 1024;

/// What one task found for its block of rows.
#[derive(Default)]
struct Block {
    counts: Vec<usize>,
    neighbors: Vec<u32>,
    gradient_factors: Vec<f64>,
}

impl Block {
    fn with_capacity(rows: usize, entries: usize) -> Self {
        Block {
            counts: Vec::with_capacity(rows),
            neighbors: Vec::with_capacity(entries),
            gradient_factors: Vec::with_capacity(entries),
        }
    }

    /// Closes the row whose entries were pushed since the row before.
    fn finish_row(&mut self, entries_before: usize) {
        self.counts.push(self.neighbors.len() - entries_before);
    }
}

impl CompressedRows {
    /// The blocks' rows, one after the other (copied in parallel), in this set's buffers
    /// (a refresh each step reuses them).
    fn fill_from(&mut self, blocks: &[Block]) {
        self.offsets.clear();
        self.offsets.push(0);
        for count in blocks.iter().flat_map(|block| &block.counts) {
            self.offsets.push(self.offsets.last().unwrap() + count);
        }
        let factors: usize = blocks
            .iter()
            .map(|block| block.gradient_factors.len())
            .sum();
        self.neighbors.resize(*self.offsets.last().unwrap(), 0);
        self.gradient_factors.resize(factors, 0.0);
        let mut targets = Vec::with_capacity(blocks.len());
        let (mut rest_n, mut rest_g) = (&mut self.neighbors[..], &mut self.gradient_factors[..]);
        for block in blocks {
            let (n, tail_n) = rest_n.split_at_mut(block.neighbors.len());
            let (g, tail_g) = rest_g.split_at_mut(block.gradient_factors.len());
            targets.push((block, n, g));
            rest_n = tail_n;
            rest_g = tail_g;
        }
        targets.into_par_iter().for_each(|(block, n, g)| {
            n.copy_from_slice(&block.neighbors);
            g.copy_from_slice(&block.gradient_factors);
        });
    }

    /// The blocks' rows in new buffers.
    fn concatenate(blocks: &[Block]) -> Self {
        let mut rows = CompressedRows::default();
        rows.fill_from(blocks);
        rows
    }

    fn row(&self, a: usize) -> std::ops::Range<usize> {
        self.offsets[a]..self.offsets[a + 1]
    }
}

impl NeighborList {
    /// Neighbours of particles `0..rows` among all of `positions` (owned and ghosts).
    ///
    /// Blocks of rows are searched in parallel, each into its own buffers; the blocks are
    /// then copied, also in parallel, into the compressed rows.
    pub fn build<const D: usize>(
        grid: &CellGrid<D>,
        kernel: &Kernel<D>,
        positions: &[SVector<f64, D>],
        rows: usize,
    ) -> Self {
        Self::build_with_skin(grid, kernel, positions, rows, 0.0, PairSet::Both)
    }

    /// As [`NeighborList::build`], listing every pair closer than 3h + `skin`, so the list
    /// stays complete while no particle has moved more than `skin`/2 (pairs beyond 3h
    /// are listed, but not interacting until [`NeighborList::refresh`] finds them
    /// inside). The grid's cells must be at least 3h + `skin` wide.
    pub fn build_with_skin<const D: usize>(
        grid: &CellGrid<D>,
        kernel: &Kernel<D>,
        positions: &[SVector<f64, D>],
        rows: usize,
        skin: f64,
        pairs: PairSet,
    ) -> Self {
        debug_assert!(grid.cell_size() >= kernel.support_radius() + skin);
        let cells = CellList::new(grid, positions);
        let radius2 = (kernel.support_radius() + skin).powi(2);
        let blocks: Vec<(Block, Block)> = (0..rows.div_ceil(ROWS_PER_TASK))
            .into_par_iter()
            .map(|block| {
                let range = block * ROWS_PER_TASK..((block + 1) * ROWS_PER_TASK).min(rows);
                let (mut listed, mut interacting) = (Block::default(), Block::default());
                for a in range {
                    let (listed_before, interacting_before) =
                        (listed.neighbors.len(), interacting.neighbors.len());
                    let xa = positions[a];
                    cells.candidates(grid, (a, &xa), rows, pairs, |found_in| {
                        let candidates = cells.order[found_in.clone()]
                            .iter()
                            .zip(&cells.positions[found_in]);
                        for (&b, xb) in candidates {
                            let r2 = (xa - xb).norm_squared();
                            if r2 < radius2 && b as usize != a {
                                listed.neighbors.push(b);
                                if pairs == PairSet::Both {
                                    let factor = kernel.gradient_factor_from_squared(r2);
                                    if factor != 0.0 {
                                        interacting.neighbors.push(b);
                                        interacting.gradient_factors.push(factor);
                                    }
                                }
                            }
                        }
                    });
                    listed.finish_row(listed_before);
                    interacting.finish_row(interacting_before);
                }
                (listed, interacting)
            })
            .collect();
        let (listed, interacting): (Vec<Block>, Vec<Block>) = blocks.into_iter().unzip();
        NeighborList {
            listed: CompressedRows::concatenate(&listed),
            interacting: match pairs {
                PairSet::Both => CompressedRows::concatenate(&interacting),
                PairSet::Once => CompressedRows::default(),
            },
            pairs,
        }
    }

    /// Finds the listed pairs inside the kernel support for the current `positions`, and
    /// their G (same listed pairs; nothing to do for [`PairSet::Once`], which stores none).
    pub fn refresh<const D: usize>(&mut self, kernel: &Kernel<D>, positions: &[SVector<f64, D>]) {
        if self.pairs == PairSet::Once {
            return;
        }
        let rows = self.rows();
        let listed = &self.listed;
        let blocks: Vec<Block> = (0..rows.div_ceil(ROWS_PER_TASK))
            .into_par_iter()
            .map(|block| {
                let range = block * ROWS_PER_TASK..((block + 1) * ROWS_PER_TASK).min(rows);
                // As many as at the last refresh, and room for those moving in.
                let expected = self.interacting_pairs_of(range.clone());
                let mut interacting = Block::with_capacity(range.len(), expected + expected / 8);
                for a in range {
                    let before = interacting.neighbors.len();
                    for &b in &listed.neighbors[listed.row(a)] {
                        let r2 = (positions[a] - positions[b as usize]).norm_squared();
                        let factor = kernel.gradient_factor_from_squared(r2);
                        if factor != 0.0 {
                            interacting.neighbors.push(b);
                            interacting.gradient_factors.push(factor);
                        }
                    }
                    interacting.finish_row(before);
                }
                interacting
            })
            .collect();
        self.interacting.fill_from(&blocks);
    }

    /// Which pairs are listed.
    pub fn pair_set(&self) -> PairSet {
        self.pairs
    }

    /// Number of rows (owned particles).
    pub fn rows(&self) -> usize {
        self.listed.offsets.len().saturating_sub(1)
    }

    /// The neighbours b of particle a inside the kernel support, and their G(rₐᵦ), in
    /// listed order (lists of [`PairSet::Both`]).
    pub fn of(&self, a: usize) -> (&[u32], &[f64]) {
        assert_eq!(
            self.pairs,
            PairSet::Both,
            "a list of each pair once stores no G"
        );
        let range = self.interacting.row(a);
        (
            &self.interacting.neighbors[range.clone()],
            &self.interacting.gradient_factors[range],
        )
    }

    /// Listed neighbours b of particle a (the skin's included).
    pub fn neighbors_of(&self, a: usize) -> &[u32] {
        &self.listed.neighbors[self.listed.row(a)]
    }

    /// Total number of listed pairs (the skin's included).
    pub fn pairs(&self) -> usize {
        self.listed.neighbors.len()
    }

    /// Number of pairs inside the kernel support of the particles `rows`.
    pub fn interacting_pairs_of(&self, rows: std::ops::Range<usize>) -> usize {
        self.interacting.offsets[rows.end] - self.interacting.offsets[rows.start]
    }

    /// Number of pairs inside the kernel support, those [`NeighborList::of`] gives
    /// ([`PairSet::Both`]; 0 for [`PairSet::Once`]).
    pub fn interacting_pairs(&self) -> usize {
        self.interacting.neighbors.len()
    }
}

/// Skin of the neighbour lists, in units of h, for a preconditioner reused over
/// `reuse_steps` steps at CFL number `cfl`: 2 · 1.1 (k - 1) CFL (see [`crate::schemes::isph::Isph::new`]).
pub fn list_skin_in_h(reuse_steps: usize, cfl: f64) -> f64 {
    2.0 * 1.1 * reuse_steps.saturating_sub(1) as f64 * cfl
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` quasi-random points in [-1.5, 1.5] × [0, 2] (additive recurrence).
    fn scattered_positions(n: usize) -> Vec<SVector<f64, 2>> {
        (0..n)
            .map(|i| {
                let t = i as f64;
                SVector::<f64, 2>::new(
                    (t * 0.7548776662).fract() * 3.0 - 1.5,
                    (t * 0.5698402910).fract() * 2.0,
                )
            })
            .collect()
    }

    /// A kernel, 700 of [`scattered_positions`] and a grid of cells as wide as its support.
    fn scattered_particles() -> (Kernel<2>, Vec<SVector<f64, 2>>, CellGrid<2>) {
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 0.13);
        let grid = CellGrid::new(
            SVector::<f64, 2>::new(-1.5, 0.0),
            SVector::<f64, 2>::new(1.5, 2.0),
            kernel.support_radius(),
        );
        (kernel, scattered_positions(700), grid)
    }

    #[test]
    fn matches_brute_force() {
        let (kernel, positions, grid) = scattered_particles();
        let list = NeighborList::build(&grid, &kernel, &positions, 500);
        assert_eq!(list.rows(), 500);
        for a in 0..500 {
            let mut found: Vec<u32> = list.of(a).0.to_vec();
            found.sort();
            let expected: Vec<u32> = (0..positions.len() as u32)
                .filter(|&b| {
                    b as usize != a
                        && (positions[a] - positions[b as usize]).norm() < kernel.support_radius()
                })
                .collect();
            assert_eq!(found, expected, "particle {a}");
        }
    }

    #[test]
    fn a_list_of_each_pair_once_holds_every_pair_once() {
        // 500 owned particles and 200 ghosts (the last ones, as a halo puts them).
        let (kernel, positions, grid) = scattered_particles();
        let (owned, support) = (500, kernel.support_radius());
        let once =
            NeighborList::build_with_skin(&grid, &kernel, &positions, owned, 0.0, PairSet::Once);
        let mut found: Vec<(u32, u32)> = (0..owned)
            .flat_map(|a| once.neighbors_of(a).iter().map(move |&b| (a as u32, b)))
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        found.sort();
        let expected: Vec<(u32, u32)> = (0..owned as u32)
            .flat_map(|a| (a + 1..positions.len() as u32).map(move |b| (a, b)))
            .filter(|&(a, b)| (positions[a as usize] - positions[b as usize]).norm() < support)
            .collect();
        assert_eq!(found, expected);
        // And no particle is its own neighbour.
        assert!((0..owned).all(|a| once.neighbors_of(a).iter().all(|&b| b as usize != a)));
    }

    #[test]
    fn a_list_with_skin_refreshed_after_small_moves_matches_a_new_one() {
        let kernel = Kernel::<2>::new(crate::physics::kernel::KernelKind::Gaussian, 0.13);
        let mut positions = scattered_positions(600);
        let skin = 0.05;
        let grid = CellGrid::new(
            SVector::<f64, 2>::new(-1.6, -0.1),
            SVector::<f64, 2>::new(1.6, 2.1),
            kernel.support_radius() + skin,
        );
        let mut list =
            NeighborList::build_with_skin(&grid, &kernel, &positions, 400, skin, PairSet::Both);
        for (i, x) in positions.iter_mut().enumerate() {
            let angle = i as f64;
            *x += SVector::<f64, 2>::new(angle.cos(), angle.sin()) * (0.49 * skin);
        }
        list.refresh(&kernel, &positions);
        let fresh = NeighborList::build(&grid, &kernel, &positions, 400);
        for a in 0..400 {
            // Only the pairs inside the support, with the same G as a new list's.
            let mut with_skin: Vec<(u32, u64)> = list
                .of(a)
                .0
                .iter()
                .zip(list.of(a).1)
                .map(|(b, g)| (*b, g.to_bits()))
                .collect();
            let mut new: Vec<(u32, u64)> = fresh
                .of(a)
                .0
                .iter()
                .zip(fresh.of(a).1)
                .map(|(b, g)| (*b, g.to_bits()))
                .collect();
            with_skin.sort();
            new.sort();
            assert_eq!(with_skin, new, "particle {a}");
        }
        assert_eq!(list.interacting_pairs(), fresh.pairs());
        assert!(
            list.pairs() > list.interacting_pairs(),
            "the skin's pairs stay listed"
        );
    }

    #[test]
    fn stencil_stays_inside() {
        let grid = CellGrid::new(
            SVector::<f64, 3>::zeros(),
            SVector::<f64, 3>::repeat(3.0),
            1.0,
        );
        assert_eq!(grid.dims(), [3, 3, 3]);
        assert_eq!(grid.stencil([0, 0, 0]).count(), 8);
        assert_eq!(grid.stencil([1, 1, 1]).count(), 27);
        // The runs cover the same cells in the same order.
        for cell in [[0, 0, 0], [1, 1, 1], [2, 0, 1], [2, 2, 2]] {
            let cells: Vec<usize> = grid.stencil(cell).map(|c| grid.linear(c)).collect();
            let runs: Vec<usize> = grid.stencil_runs(cell).flatten().collect();
            assert_eq!(runs, cells, "cell {cell:?}");
        }
    }
}
