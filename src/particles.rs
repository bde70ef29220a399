//! Particle storage, structure of arrays: owned particles first, then ghosts.
//!
//! Ghosts are copies of particles owned by other ranks that lie within the kernel support
//! of this rank's particles (see [`crate::decomp`]); they are read, never integrated.
use nalgebra::SVector;

/// Fields of every particle, one `Vec` each, indexed alike.
#[derive(Debug, Clone, Default)]
pub struct Particles<const D: usize> {
    pub position: Vec<SVector<f64, D>>,
    pub velocity: Vec<SVector<f64, D>>,
    pub density: Vec<f64>,
    pub mass: Vec<f64>,
    pub pressure: Vec<f64>,
    /// Global particle id, fixed for the whole run (0 is the initial centre particle).
    pub id: Vec<u64>,
    /// Fixed dummy (boundary) particle: never moved, zero velocity.
    pub boundary: Vec<bool>,
    /// Global row of the particle in the pressure matrix (valid after a halo exchange).
    pub row: Vec<u64>,
    /// dv/dt of the last step (the WCSPH leapfrog's half-step kick uses it).
    pub acceleration: Vec<SVector<f64, D>>,
    /// dρ/dt of the last step (WCSPH continuity equation).
    pub density_rate: Vec<f64>,
    owned: usize,
}

/// One particle's fields, for building, packing and migrating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Particle<const D: usize> {
    pub position: SVector<f64, D>,
    pub velocity: SVector<f64, D>,
    pub density: f64,
    pub mass: f64,
    pub pressure: f64,
    pub id: u64,
    pub boundary: bool,
    pub row: u64,
    pub acceleration: SVector<f64, D>,
    pub density_rate: f64,
}

impl<const D: usize> Particle<D> {
    /// Number of f64 words in the packed form.
    pub const PACKED_LEN: usize = 3 * D + 7;

    /// Appends the particle to `buffer` as f64 words (integers by bit pattern).
    pub fn pack(&self, buffer: &mut Vec<f64>) {
        buffer.extend_from_slice(self.position.as_slice());
        buffer.extend_from_slice(self.velocity.as_slice());
        buffer.extend_from_slice(self.acceleration.as_slice());
        buffer.extend_from_slice(&[
            self.density,
            self.mass,
            self.pressure,
            f64::from_bits(self.id),
            if self.boundary { 1.0 } else { 0.0 },
            f64::from_bits(self.row),
            self.density_rate,
        ]);
    }

    /// Reads a particle packed by [`Particle::pack`].
    pub fn unpack(words: &[f64]) -> Self {
        let position = SVector::<f64, D>::from_column_slice(&words[..D]);
        let velocity = SVector::<f64, D>::from_column_slice(&words[D..2 * D]);
        let acceleration = SVector::<f64, D>::from_column_slice(&words[2 * D..3 * D]);
        let rest = &words[3 * D..];
        Particle {
            position,
            velocity,
            density: rest[0],
            mass: rest[1],
            pressure: rest[2],
            id: rest[3].to_bits(),
            boundary: rest[4] != 0.0,
            row: rest[5].to_bits(),
            acceleration,
            density_rate: rest[6],
        }
    }
}

impl<const D: usize> Particles<D> {
    /// Owned particles from a list (no ghosts).
    pub fn from_particles(list: impl IntoIterator<Item = Particle<D>>) -> Self {
        let mut particles = Particles::default();
        for particle in list {
            particles.push(particle);
        }
        particles.owned = particles.len();
        particles
    }

    /// Owned plus ghost particles.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Number of particles owned by this rank (indices `0..owned()`).
    pub fn owned(&self) -> usize {
        self.owned
    }

    /// Number of ghost particles (indices `owned()..len()`).
    pub fn ghosts(&self) -> usize {
        self.len() - self.owned
    }

    pub fn get(&self, i: usize) -> Particle<D> {
        Particle {
            position: self.position[i],
            velocity: self.velocity[i],
            density: self.density[i],
            mass: self.mass[i],
            pressure: self.pressure[i],
            id: self.id[i],
            boundary: self.boundary[i],
            row: self.row[i],
            acceleration: self.acceleration[i],
            density_rate: self.density_rate[i],
        }
    }

    fn push(&mut self, p: Particle<D>) {
        self.position.push(p.position);
        self.velocity.push(p.velocity);
        self.density.push(p.density);
        self.mass.push(p.mass);
        self.pressure.push(p.pressure);
        self.id.push(p.id);
        self.boundary.push(p.boundary);
        self.row.push(p.row);
        self.acceleration.push(p.acceleration);
        self.density_rate.push(p.density_rate);
    }

    /// Appends particles received from other ranks as owned (no ghosts may be present).
    pub fn push_owned(&mut self, p: Particle<D>) {
        debug_assert_eq!(
            self.ghosts(),
            0,
            "drop ghosts before adding owned particles"
        );
        self.push(p);
        self.owned += 1;
    }

    /// Appends a ghost copy.
    pub fn push_ghost(&mut self, p: Particle<D>) {
        self.push(p);
    }

    /// Removes every ghost.
    pub fn drop_ghosts(&mut self) {
        self.truncate(self.owned);
    }

    fn truncate(&mut self, n: usize) {
        self.position.truncate(n);
        self.velocity.truncate(n);
        self.density.truncate(n);
        self.mass.truncate(n);
        self.pressure.truncate(n);
        self.id.truncate(n);
        self.boundary.truncate(n);
        self.row.truncate(n);
        self.acceleration.truncate(n);
        self.density_rate.truncate(n);
    }

    /// Keeps the owned particles for which `keep[i]` holds, in order (no ghosts present).
    pub fn retain_owned(&mut self, keep: &[bool]) {
        debug_assert_eq!(self.ghosts(), 0);
        let order: Vec<usize> = (0..self.owned).filter(|&i| keep[i]).collect();
        self.reorder(&order);
    }

    /// Replaces the owned particles by `old[order[k]]` for k = 0.. (no ghosts present).
    pub fn reorder(&mut self, order: &[usize]) {
        debug_assert_eq!(self.ghosts(), 0);
        fn gather<T: Copy>(field: &mut Vec<T>, order: &[usize]) {
            *field = order.iter().map(|&i| field[i]).collect();
        }
        gather(&mut self.position, order);
        gather(&mut self.velocity, order);
        gather(&mut self.density, order);
        gather(&mut self.mass, order);
        gather(&mut self.pressure, order);
        gather(&mut self.id, order);
        gather(&mut self.boundary, order);
        gather(&mut self.row, order);
        gather(&mut self.acceleration, order);
        gather(&mut self.density_rate, order);
        self.owned = order.len();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(id: u64) -> Particle<2> {
        Particle {
            position: SVector::<f64, 2>::new(1.0, -2.0),
            velocity: SVector::<f64, 2>::new(0.5, 0.25),
            density: 1.0,
            mass: 0.1,
            pressure: -3.0,
            id,
            boundary: id % 2 == 1,
            row: 7,
            acceleration: SVector::<f64, 2>::new(-1.0, 2.0),
            density_rate: 0.5,
        }
    }

    #[test]
    fn pack_round_trip() {
        let mut buffer = Vec::new();
        sample(123_456_789_012).pack(&mut buffer);
        assert_eq!(buffer.len(), Particle::<2>::PACKED_LEN);
        assert_eq!(Particle::<2>::unpack(&buffer), sample(123_456_789_012));
    }

    #[test]
    fn owned_and_ghosts() {
        let mut particles = Particles::from_particles((0..4).map(sample));
        particles.push_ghost(sample(9));
        assert_eq!((particles.owned(), particles.ghosts()), (4, 1));
        particles.drop_ghosts();
        particles.retain_owned(&[true, false, true, false]);
        assert_eq!(particles.id, vec![0, 2]);
        particles.reorder(&[1, 0]);
        assert_eq!(particles.id, vec![2, 0]);
    }
}
