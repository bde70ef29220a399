//! MPI domain decomposition: Hilbert-curve partition of the cell grid, migration of
//! particles between ranks as they move, and the exchange that makes the halo
//! ([`super::halo`]) of ghosts within the support.
//!
//! Every cell of the [`CellGrid`] (cells ≥ 3h) has a key: its index along a Hilbert
//! curve, with the grid centred in the curve's square. Keys are grouped into at most 2¹⁶
//! bins, and each rank owns a contiguous range of bins chosen so that all ranks hold
//! about the same number of particles ([`Decomposition::rebalance`]). A particle belongs to the owner of its cell; since the
//! cells are at least one support wide, its neighbours are in the 3^D stencil of cells,
//! and the owners of those cells are exactly the ranks that need it as a ghost.
//!
//! Across the periodic faces of a box ([`PeriodicBox`]) the ghosts are images: a particle
//! within a cell of a periodic face is sent, moved by the box's length, to the owners of
//! the cells around where its image lies, its own rank included; particles that left
//! the box come back into it when they migrate.
pub use super::halo::Halo;
use crate::parallel::comm::exchange;
use crate::physics::neighbors::CellGrid;
use crate::physics::particles::Particles;
use crate::physics::periodic::{ImageCode, PeriodicBox};
use mpi::collective::SystemOperation;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use nalgebra::SVector;
use rayon::prelude::*;

/// How the owned particles of a rank are ordered in memory (and so in the rows of the
/// pressure matrix).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParticleOrder {
    /// Along the Hilbert curve of the cells: compact blocks, the best memory locality
    /// for the neighbour loops.
    Curve,
    /// By the coordinate along the longest side of the rank's bounding box: a front
    /// sweeping across the rank, as reverse Cuthill-McKee would number a lattice. ICC(0)
    /// in this order needs ~30% fewer CG iterations than in curve order (nr = 186:
    /// 205 instead of 300), as many as in reverse Cuthill-McKee order, without PETSc
    /// reordering the matrix every step; the neighbour loops stay local (the front is a
    /// few thousand particles).
    Sweep,
}

/// The axis along which `positions` spread the most (0 if empty).
fn longest_axis<const D: usize>(positions: &[SVector<f64, D>]) -> usize {
    let mut lower = SVector::<f64, D>::repeat(f64::INFINITY);
    let mut upper = SVector::<f64, D>::repeat(f64::NEG_INFINITY);
    for x in positions {
        lower = lower.inf(x);
        upper = upper.sup(x);
    }
    let extent = upper - lower;
    (0..D)
        .max_by(|&i, &j| extent[i].total_cmp(&extent[j]))
        .filter(|_| !positions.is_empty())
        .unwrap_or(0)
}

/// The order of [`ParticleOrder::Sweep`]: indices of `positions` sorted by the coordinate
/// along their longest axis, ties by id.
fn sweep_permutation<const D: usize>(positions: &[SVector<f64, D>], ids: &[u64]) -> Vec<usize> {
    let axis = longest_axis(positions);
    let mut keyed: Vec<(f64, u64, usize)> = (0..positions.len())
        .into_par_iter()
        .map(|i| (positions[i][axis], ids[i], i))
        .collect();
    keyed.par_sort_unstable_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
    keyed.into_iter().map(|(_, _, i)| i).collect()
}

/// Index along the Hilbert curve of side 2^`bits` of a cell of a grid of `dims` cells,
/// with the grid centred in the curve's square. The curve's first halvings then cut
/// through the middle of the domain: two ranks split it along a straight line and four
/// into quadrants, instead of the L-shaped halves of a grid in the square's corner. A
/// shorter interface leaves fewer couplings for block Jacobi to drop (bjacobi+icc,
/// nr = 186, 2 ranks: 2% fewer CG iterations).
fn centred_hilbert_index<const D: usize>(cell: [usize; D], dims: [usize; D], bits: u32) -> u64 {
    let side = 1usize << bits;
    hilbert_index::<D>(
        std::array::from_fn(|i| cell[i] + (side - dims[i]) / 2),
        bits,
    )
}

/// The rank that holds particle `id` before the first partition (at the start, and when
/// a run resumes from a snapshot): ids dealt out in turn, so every rank reads its share
/// of the lattice or snapshot without talking to the others.
pub fn initial_rank(id: u64, ranks: usize) -> usize {
    (id % ranks as u64) as usize
}

/// Index of a cell along the D-dimensional Hilbert curve of side 2^`bits`
/// (Skilling, "Programming the Hilbert curve", AIP Conf. Proc. 707, 2004).
pub fn hilbert_index<const D: usize>(cell: [usize; D], bits: u32) -> u64 {
    let mut x = [0u64; D];
    for axis in 0..D {
        x[axis] = cell[axis] as u64;
    }
    if bits == 0 {
        return 0;
    }
    let top = 1u64 << (bits - 1);
    // Inverse undo of the excess work.
    let mut q = top;
    while q > 1 {
        let p = q - 1;
        for axis in 0..D {
            if x[axis] & q != 0 {
                x[0] ^= p;
            } else {
                let t = (x[0] ^ x[axis]) & p;
                x[0] ^= t;
                x[axis] ^= t;
            }
        }
        q >>= 1;
    }
    // Gray encode.
    for axis in 1..D {
        x[axis] ^= x[axis - 1];
    }
    let mut t = 0;
    let mut q = top;
    while q > 1 {
        if x[D - 1] & q != 0 {
            t ^= q - 1;
        }
        q >>= 1;
    }
    for value in x.iter_mut() {
        *value ^= t;
    }
    // Interleave the transposed bits, most significant first.
    let mut index = 0u64;
    for bit in (0..bits).rev() {
        for value in &x {
            index = (index << 1) | ((value >> bit) & 1);
        }
    }
    index
}

/// Largest number of bins the load balance works on.
const MAX_BIN_BITS: u32 = 16;

/// Which rank owns which part of space, and how to move particles there.
#[derive(Debug, Clone)]
pub struct Decomposition<const D: usize> {
    grid: CellGrid<D>,
    bits: u32,
    bin_shift: u32,
    /// Rank r owns bins `bounds[r]..bounds[r + 1]`.
    bounds: Vec<u64>,
    rank: usize,
    periodic: PeriodicBox<D>,
}

impl<const D: usize> Decomposition<D> {
    /// A decomposition of `grid` over the ranks of `comm`; all of space starts on rank 0
    /// until [`Decomposition::rebalance`] runs.
    pub fn new(grid: CellGrid<D>, comm: &SimpleCommunicator) -> Self {
        let largest = *grid.dims().iter().max().unwrap() as u64;
        let bits = 64 - (largest.max(2) - 1).leading_zeros();
        assert!(
            bits as usize * D <= 63,
            "cell grid too fine for 64-bit Hilbert keys"
        );
        let bin_shift = (bits * D as u32).saturating_sub(MAX_BIN_BITS);
        let bins = 1u64 << (bits * D as u32 - bin_shift);
        let size = comm.size() as usize;
        let mut bounds = vec![bins; size + 1];
        bounds[0] = 0;
        Decomposition {
            grid,
            bits,
            bin_shift,
            bounds,
            rank: comm.rank() as usize,
            periodic: PeriodicBox::none(),
        }
    }

    /// The same decomposition over a box with the periodic axes of `periodic`: ghosts
    /// include the images across its periodic faces, and migration wraps positions.
    pub fn with_periodic(mut self, periodic: PeriodicBox<D>) -> Self {
        self.periodic = periodic;
        self
    }

    pub fn grid(&self) -> &CellGrid<D> {
        &self.grid
    }

    fn bin_count(&self) -> usize {
        *self.bounds.last().unwrap() as usize
    }

    fn curve_index(&self, cell: [usize; D]) -> u64 {
        centred_hilbert_index(cell, self.grid.dims(), self.bits)
    }

    fn bin_of_cell(&self, cell: [usize; D]) -> u64 {
        self.curve_index(cell) >> self.bin_shift
    }

    fn owner_of_bin(&self, bin: u64) -> usize {
        self.bounds[1..].partition_point(|&upper| upper <= bin)
    }

    /// Rank that owns the cell containing `x`.
    pub fn owner(&self, x: &SVector<f64, D>) -> usize {
        self.owner_of_bin(self.bin_of_cell(self.grid.cell_of(x)))
    }

    /// Curve key of a position (for ordering particles along the curve).
    fn curve_key(&self, x: &SVector<f64, D>) -> u64 {
        self.curve_index(self.grid.cell_of(x))
    }

    /// Moves the rank boundaries so that every rank gets an equal share of the particles
    /// (collective). Only owned particles count; call with ghosts dropped or present.
    pub fn rebalance(&mut self, comm: &SimpleCommunicator, particles: &Particles<D>) {
        let mut local = vec![0u64; self.bin_count()];
        for x in &particles.position[..particles.owned()] {
            local[self.bin_of_cell(self.grid.cell_of(x)) as usize] += 1;
        }
        let mut global = vec![0u64; local.len()];
        comm.all_reduce_into(&local[..], &mut global[..], SystemOperation::sum());
        let total: u64 = global.iter().sum();
        let size = self.bounds.len() - 1;
        let mut bounds = vec![0u64; size + 1];
        bounds[size] = global.len() as u64;
        let mut below = 0u64;
        let mut next_rank = 1;
        for (bin, &count) in global.iter().enumerate() {
            while next_rank < size && below >= (total * next_rank as u64).div_ceil(size as u64) {
                bounds[next_rank] = bin as u64;
                next_rank += 1;
            }
            below += count;
        }
        for bound in &mut bounds[next_rank..size] {
            *bound = global.len() as u64;
        }
        self.bounds = bounds;
    }

    /// Sends every owned particle that left this rank's region to its new owner and
    /// takes in those that arrived (collective). Ghosts must have been dropped.
    /// Returns the number of particles that left.
    pub fn migrate(&self, comm: &SimpleCommunicator, particles: &mut Particles<D>) -> usize {
        assert_eq!(particles.ghosts(), 0, "drop ghosts before migrating");
        if self.periodic.any() {
            let periodic = self.periodic;
            particles
                .position
                .par_iter_mut()
                .for_each(|x| periodic.wrap(x));
        }
        let size = self.bounds.len() - 1;
        let owners: Vec<usize> = particles
            .position
            .par_iter()
            .map(|x| self.owner(x))
            .collect();
        let mut outgoing = vec![Vec::new(); size];
        let mut keep = vec![true; particles.owned()];
        for (i, &owner) in owners.iter().enumerate() {
            if owner != self.rank {
                particles.pack(i, &mut outgoing[owner]);
                keep[i] = false;
            }
        }
        let left = keep.iter().filter(|k| !**k).count();
        if left > 0 {
            particles.retain_owned(&keep);
        }
        let (incoming, _) = exchange(comm, &outgoing);
        particles.push_owned_packed(&incoming);
        left
    }

    /// Orders the owned particles as `order` says; ties keep their id order, so the
    /// order is reproducible.
    pub fn sort(&self, particles: &mut Particles<D>, order: ParticleOrder) {
        let owned = particles.owned();
        let permutation: Vec<usize> = match order {
            ParticleOrder::Curve => {
                let mut keyed: Vec<(u64, u64, usize)> = (0..owned)
                    .into_par_iter()
                    .map(|i| (self.curve_key(&particles.position[i]), particles.id[i], i))
                    .collect();
                keyed.par_sort_unstable();
                keyed.into_iter().map(|(_, _, i)| i).collect()
            }
            ParticleOrder::Sweep => {
                sweep_permutation(&particles.position[..owned], &particles.id[..owned])
            }
        };
        particles.reorder(&permutation);
    }

    /// Appends, as ghosts, copies of every particle of other ranks that lies in a cell
    /// next to one of this rank's cells, and the images across the periodic faces of the
    /// particles of every rank, this one's included (collective). Ghosts must have been
    /// dropped.
    pub fn exchange_halo(&self, comm: &SimpleCommunicator, particles: &mut Particles<D>) -> Halo {
        assert_eq!(
            particles.ghosts(),
            0,
            "drop ghosts before a new halo exchange"
        );
        let size = self.bounds.len() - 1;
        let mut send: Vec<Vec<u32>> = vec![Vec::new(); size];
        let mut images: Vec<Vec<(u32, ImageCode)>> = vec![Vec::new(); size];
        let mut cached_cell: Option<[usize; D]> = None;
        let mut foreign: Vec<usize> = Vec::new();
        let mut image_owners: Vec<usize> = Vec::new();
        let reach = self.grid.cell_size();
        for i in 0..particles.owned() {
            let x = particles.position[i];
            for code in self.periodic.images(&x, reach) {
                image_owners.clear();
                let image = x + self.periodic.shift(code);
                for neighbour in self.grid.stencil(self.grid.cell_of(&image)) {
                    let owner = self.owner_of_bin(self.bin_of_cell(neighbour));
                    if !image_owners.contains(&owner) {
                        image_owners.push(owner);
                    }
                }
                for &owner in &image_owners {
                    images[owner].push((i as u32, code));
                }
            }
            let cell = self.grid.cell_of(&x);
            if cached_cell != Some(cell) {
                foreign.clear();
                for neighbour in self.grid.stencil(cell) {
                    let owner = self.owner_of_bin(self.bin_of_cell(neighbour));
                    if owner != self.rank && !foreign.contains(&owner) {
                        foreign.push(owner);
                    }
                }
                cached_cell = Some(cell);
            }
            for &owner in &foreign {
                send[owner].push(i as u32);
            }
        }
        // Each rank's images follow its plain ghosts; their codes go with them only where
        // there are periodic faces.
        let periodic = self.periodic.any();
        let mut send_codes: Vec<Vec<ImageCode>> = vec![Vec::new(); size];
        for ((indices, codes), imaged) in send.iter_mut().zip(&mut send_codes).zip(images) {
            if periodic {
                codes.resize(indices.len(), PeriodicBox::<D>::IDENTITY);
                codes.extend(imaged.iter().map(|&(_, code)| code));
            }
            indices.extend(imaged.iter().map(|&(i, _)| i));
        }
        let outgoing: Vec<Vec<f64>> = send
            .iter()
            .map(|indices| {
                let mut words = Vec::with_capacity(indices.len() * particles.packed_len());
                for &i in indices {
                    particles.pack(i as usize, &mut words);
                }
                words
            })
            .collect();
        let (incoming, word_counts) = exchange(comm, &outgoing);
        particles.push_ghosts_packed(&incoming);
        let receive_counts = word_counts
            .iter()
            .map(|w| w / particles.packed_len())
            .collect();
        let shifts = if periodic {
            let (codes, _) = exchange(comm, &send_codes);
            self.image_shifts(&codes)
        } else {
            Vec::new()
        };
        let halo = Halo::new(send, receive_counts).with_image_shifts(shifts);
        halo.move_images(particles);
        halo
    }

    /// (ghost, move) of each ghost that is an image, from the image code of every ghost.
    fn image_shifts(&self, codes: &[ImageCode]) -> Vec<(u32, [f64; 3])> {
        codes
            .iter()
            .enumerate()
            .filter(|(_, &code)| code != PeriodicBox::<D>::IDENTITY)
            .map(|(ghost, &code)| {
                let shift = self.periodic.shift(code);
                let mut words = [0.0; 3];
                words[..D].copy_from_slice(shift.as_slice());
                (ghost as u32, words)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_order_follows_the_longest_side() {
        // A 4 x 1 strip of points, stored in a scrambled order.
        let positions: Vec<SVector<f64, 2>> = (0..40)
            .map(|i| {
                let k = (i * 17) % 40;
                SVector::<f64, 2>::new(0.1 * k as f64, 0.025 * ((k * 7) % 40) as f64)
            })
            .collect();
        assert_eq!(longest_axis(&positions), 0);
        let ids: Vec<u64> = (0..40).rev().collect();
        let order = sweep_permutation(&positions, &ids);
        assert!(order
            .windows(2)
            .all(|w| positions[w[0]][0] <= positions[w[1]][0]));
        let mut visited = order.clone();
        visited.sort();
        assert_eq!(visited, (0..40).collect::<Vec<usize>>());
        // Along y when the strip stands upright.
        let upright: Vec<SVector<f64, 2>> = positions
            .iter()
            .map(|x| SVector::<f64, 2>::new(x[1], x[0]))
            .collect();
        assert_eq!(longest_axis(&upright), 1);
    }

    #[test]
    fn two_halves_of_the_curve_split_the_grid_along_a_straight_line() {
        // 94 x 94 cells (nr = 186) in the curve's 128 x 128 square.
        let (dims, bits) = ([94, 94], 7);
        let half = 1u64 << (2 * bits - 1);
        let first_half = |cell: [usize; 2]| centred_hilbert_index(cell, dims, bits) < half;
        let split_along = |axis: usize| {
            (0..94).all(|x| (0..94).all(|y| first_half([x, y]) == ([x, y][axis] < 47)))
        };
        assert!(split_along(0) || split_along(1));
        // In the square's corner the first half would be an L-shape.
        let cornered = |cell: [usize; 2]| hilbert_index(cell, bits) < half;
        assert!((0..94).any(|x| (0..94).any(|y| cornered([x, y]) != (x < 47))));
    }

    #[test]
    fn hilbert_curve_visits_every_cell_through_neighbours() {
        for bits in 1..=4u32 {
            let side = 1usize << bits;
            let mut by_index = vec![None; side * side];
            for x in 0..side {
                for y in 0..side {
                    let h = hilbert_index([x, y], bits) as usize;
                    assert!(by_index[h].is_none());
                    by_index[h] = Some((x as i64, y as i64));
                }
            }
            for pair in by_index.windows(2) {
                let (a, b) = (pair[0].unwrap(), pair[1].unwrap());
                assert_eq!((a.0 - b.0).abs() + (a.1 - b.1).abs(), 1, "bits {bits}");
            }
        }
        let side = 4usize;
        let mut seen = std::collections::HashSet::new();
        let mut previous: Option<[i64; 3]> = None;
        let mut order = vec![[0i64; 3]; side.pow(3)];
        for x in 0..side {
            for y in 0..side {
                for z in 0..side {
                    let h = hilbert_index([x, y, z], 2) as usize;
                    assert!(seen.insert(h));
                    order[h] = [x as i64, y as i64, z as i64];
                }
            }
        }
        for cell in order {
            if let Some(p) = previous {
                assert_eq!((0..3).map(|k| (p[k] - cell[k]).abs()).sum::<i64>(), 1);
            }
            previous = Some(cell);
        }
    }
}
