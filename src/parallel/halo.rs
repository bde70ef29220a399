//! The halo: the ghosts of a rank, copies of the particles other ranks own within the
//! kernel support of its own (made by the decomposition's exchange), and their refresh
//! from the owners, field by field.
use crate::parallel::comm::exchange;
use crate::physics::particles::{FieldValue, FieldVisitor, Particles};
use mpi::topology::SimpleCommunicator;
use nalgebra::SVector;

/// Which owned particles go to which rank as ghosts, and how many come back.
#[derive(Debug, Clone, Default)]
pub struct Halo {
    send: Vec<Vec<u32>>,
    receive_counts: Vec<usize>,
    /// The ghosts that are images across a periodic face, by index among the ghosts, and
    /// the move from their owner's position to theirs (D of the three words used).
    image_shifts: Vec<(u32, [f64; 3])>,
}

impl Halo {
    /// The halo that sends, to each rank, the owned particles `send[rank]` lists, and
    /// receives `receive_counts[rank]` ghosts from it, in rank order after the owned
    /// particles ([`super::decomposition::Decomposition::exchange_halo`] makes it).
    pub fn new(send: Vec<Vec<u32>>, receive_counts: Vec<usize>) -> Self {
        Halo {
            send,
            receive_counts,
            image_shifts: Vec::new(),
        }
    }

    /// The same halo with the ghosts `image_shifts` lists moved to their images.
    pub fn with_image_shifts(mut self, image_shifts: Vec<(u32, [f64; 3])>) -> Self {
        self.image_shifts = image_shifts;
        self
    }

    /// Moves the ghosts that are images from their owners' positions to theirs.
    pub fn move_images<const D: usize>(&self, particles: &mut Particles<D>) {
        let owned = particles.owned();
        for &(ghost, shift) in &self.image_shifts {
            let x = &mut particles.position[owned + ghost as usize];
            for axis in 0..D {
                x[axis] += shift[axis];
            }
        }
    }
}

impl Halo {
    /// Number of ghosts this halo fills.
    pub fn ghosts(&self) -> usize {
        self.receive_counts.iter().sum()
    }

    /// Refreshes the ghost entries of a per-particle field from their owners
    /// (collective): `field[..owned]` is sent, `field[owned..]` is overwritten.
    pub fn update<const K: usize>(&self, comm: &SimpleCommunicator, field: &mut [[f64; K]]) {
        let outgoing: Vec<Vec<f64>> = self
            .send
            .iter()
            .map(|indices| indices.iter().flat_map(|&i| field[i as usize]).collect())
            .collect();
        let (incoming, _) = exchange(comm, &outgoing);
        let owned = field.len() - self.ghosts();
        for (slot, words) in field[owned..].iter_mut().zip(incoming.chunks_exact(K)) {
            slot.copy_from_slice(words);
        }
    }

    /// Refreshes the ghosts of every field the particles mark for it (collective).
    pub fn refresh<const D: usize>(&self, comm: &SimpleCommunicator, particles: &mut Particles<D>) {
        struct Refresh<'a> {
            halo: &'a Halo,
            comm: &'a SimpleCommunicator,
        }
        impl FieldVisitor for Refresh<'_> {
            fn visit<T: FieldValue>(&mut self, field: &mut [T]) {
                self.halo.update_field(self.comm, field);
            }
        }
        particles.visit_refreshed_fields(&mut Refresh { halo: self, comm });
        self.move_images(particles);
    }

    /// [`Halo::update`] for any particle field, through its packed form.
    pub fn update_field<T: FieldValue>(&self, comm: &SimpleCommunicator, field: &mut [T]) {
        let outgoing: Vec<Vec<f64>> = self
            .send
            .iter()
            .map(|indices| {
                let mut words = Vec::with_capacity(indices.len() * T::WORDS);
                for &i in indices {
                    field[i as usize].pack(&mut words);
                }
                words
            })
            .collect();
        let (incoming, _) = exchange(comm, &outgoing);
        let owned = field.len() - self.ghosts();
        for (slot, words) in field[owned..]
            .iter_mut()
            .zip(incoming.chunks_exact(T::WORDS))
        {
            *slot = T::unpack(words);
        }
    }

    /// [`Halo::update`] for a scalar field.
    pub fn update_scalars(&self, comm: &SimpleCommunicator, field: &mut [f64]) {
        let mut wrapped: Vec<[f64; 1]> = field.iter().map(|&v| [v]).collect();
        self.update(comm, &mut wrapped);
        for (value, [w]) in field.iter_mut().zip(wrapped) {
            *value = w;
        }
    }

    /// [`Halo::update`] for a vector field.
    pub fn update_vectors<const D: usize>(
        &self,
        comm: &SimpleCommunicator,
        field: &mut [SVector<f64, D>],
    ) {
        let mut wrapped: Vec<[f64; D]> = field.iter().map(|v| (*v).into()).collect();
        self.update(comm, &mut wrapped);
        for (value, w) in field.iter_mut().zip(wrapped) {
            *value = SVector::<f64, D>::from(w);
        }
    }
}
