//! The halo and neighbour lists a step works on, kept over several steps: rebuilt (with
//! migration, the particles' order and the scheme's rebuild hook) only when a particle
//! has moved more than half the skin since the last build, or the build has served its
//! lifetime; in between the halo's ghosts and the lists' kernel values are refreshed.
use crate::parallel::comm;
use crate::parallel::decomposition::{Decomposition, Halo, ParticleOrder};
use crate::physics::kernel::Kernel;
use crate::physics::neighbors::{NeighborList, PairSet};
use crate::physics::particles::Particles;
use mpi::topology::SimpleCommunicator;
use nalgebra::SVector;
use std::time::Instant;

/// The halo and neighbour lists of the current step.
pub struct Lists {
    pub halo: Halo,
    pub neighbors: NeighborList,
    /// Number of this build: while it stays the same, no particle migrated or was
    /// reordered.
    pub generation: usize,
}

/// How the lists of a cache are made: their kernel, skin, pairs and lifetime, the
/// particles' order after a rebuild, and the rebuilds between load re-balancing.
#[derive(Debug, Clone, Copy)]
pub struct ListSettings<const D: usize> {
    pub kernel: Kernel<D>,
    /// Extra search radius beyond the kernel support (0: rebuilt every step).
    pub skin: f64,
    pub pairs: PairSet,
    pub order: ParticleOrder,
    /// Steps one build may serve at most.
    pub lifetime: usize,
    /// Builds between re-balancing the decomposition.
    pub rebalance_interval: usize,
}

/// Wall seconds a [`NeighborListCache::prepare`] spent on the decomposition (migration,
/// order, halo) and on the neighbour lists.
#[derive(Debug, Clone, Copy, Default)]
pub struct ListSeconds {
    pub decomposition: f64,
    pub neighbors: f64,
}

/// Keeps halo and neighbour lists across steps while no particle has moved more than half
/// the skin since they were built; rebuilds them (migration, the particles' order, the
/// scheme's numbering, halo, lists) otherwise. With no skin they are rebuilt every step.
pub struct NeighborListCache<const D: usize> {
    kernel: Kernel<D>,
    rebalance_interval: usize,
    skin: f64,
    pairs: PairSet,
    order: ParticleOrder,
    /// Steps one build may serve at most, and the steps the current one has served.
    lifetime: usize,
    age: usize,
    lists: Option<Lists>,
    /// Owned positions when the lists were built.
    built_at: Vec<SVector<f64, D>>,
    builds: usize,
}

impl<const D: usize> NeighborListCache<D> {
    /// Builds of the lists so far.
    pub fn builds(&self) -> usize {
        self.builds
    }

    pub fn new(settings: ListSettings<D>) -> Self {
        NeighborListCache {
            kernel: settings.kernel,
            rebalance_interval: settings.rebalance_interval,
            skin: settings.skin,
            pairs: settings.pairs,
            order: settings.order,
            lifetime: settings.lifetime,
            age: 0,
            lists: None,
            built_at: Vec::new(),
            builds: 0,
        }
    }

    /// Makes the next step build new lists, as a run resumed from the snapshot just
    /// written does: both then rebuild lists and preconditioner on the same steps, so on
    /// one rank a resumed run repeats the uninterrupted one bit for bit, with a skin and
    /// preconditioner reuse too. Costs at most one extra build per output interval.
    pub fn expire(&mut self) {
        self.age = self.lifetime;
    }

    /// Largest distance an owned particle of any rank moved since the last build (collective).
    fn moved(&self, comm: &SimpleCommunicator, particles: &Particles<D>) -> f64 {
        let local = self
            .built_at
            .iter()
            .zip(&particles.position)
            .map(|(old, new)| (new - old).norm())
            .fold(0.0, f64::max);
        comm::max(comm, local)
    }

    /// Makes the lists valid for the particles' current positions (collective).
    /// `after_reorder` runs after a rebuild's migration and reordering, before the halo
    /// exchange (where a scheme numbers what follows the particles' order).
    pub fn prepare(
        &mut self,
        comm: &SimpleCommunicator,
        decomposition: &mut Decomposition<D>,
        particles: &mut Particles<D>,
        after_reorder: &mut dyn FnMut(&SimpleCommunicator, &mut Particles<D>),
    ) -> ListSeconds {
        let mut seconds = ListSeconds::default();
        let moved = if self.lists.is_some() && self.skin > 0.0 {
            self.moved(comm, particles)
        } else {
            f64::INFINITY
        };
        let reusable = 2.0 * moved < self.skin && self.age < self.lifetime;
        log::debug!(
            "neighbour lists: moved {moved:.3e}, skin {:.3e}, reuse {reusable}",
            self.skin
        );
        if reusable {
            self.age += 1;
            let lists = self.lists.as_mut().expect("checked");
            let started = Instant::now();
            lists.halo.refresh(comm, particles);
            seconds.decomposition += started.elapsed().as_secs_f64();
            let started = Instant::now();
            lists.neighbors.refresh(&self.kernel, &particles.position);
            seconds.neighbors += started.elapsed().as_secs_f64();
            return seconds;
        }
        let started = Instant::now();
        self.lists = None;
        particles.drop_ghosts();
        if self.builds.is_multiple_of(self.rebalance_interval) {
            decomposition.rebalance(comm, particles);
        }
        decomposition.migrate(comm, particles);
        decomposition.sort(particles, self.order);
        after_reorder(comm, particles);
        let halo = decomposition.exchange_halo(comm, particles);
        seconds.decomposition += started.elapsed().as_secs_f64();
        let started = Instant::now();
        let neighbors = NeighborList::build_with_skin(
            decomposition.grid(),
            &self.kernel,
            &particles.position,
            particles.owned(),
            self.skin,
            self.pairs,
        );
        seconds.neighbors += started.elapsed().as_secs_f64();
        self.built_at = particles.position[..particles.owned()].to_vec();
        self.builds += 1;
        self.age = 1;
        self.lists = Some(Lists {
            halo,
            neighbors,
            generation: self.builds,
        });
        seconds
    }

    /// The lists [`NeighborListCache::prepare`] made valid.
    pub fn lists(&self) -> &Lists {
        self.lists.as_ref().expect("prepared")
    }
}
