//! Neighbour lists and halos that last several steps: rebuilt (with migration, the
//! particles' order and the scheme's rebuild hook) only when a particle has moved more
//! than half the skin since the last build, or the build has served its lifetime.
use crate::parallel::comm;
use crate::parallel::decomposition::{Decomposition, Halo, ParticleOrder};
use crate::io::PhaseSeconds;
use crate::physics::neighbors::{NeighborList, PairSet};
use crate::physics::particles::Particles;
use crate::schemes::{Context, Scheme};
use mpi::topology::SimpleCommunicator;
use nalgebra::SVector;
use std::time::Instant;

/// The halo and neighbour lists of the current step.
pub struct Lists {
    pub halo: Halo,
    pub neighbors: NeighborList,
    /// Number of this build (see [`crate::schemes::StepView::generation`]).
    pub generation: usize,
}

/// Keeps halo and neighbour lists across steps while no particle has moved more than half
/// the skin since they were built; rebuilds them (migration, the particles' order, the
/// scheme's numbering, halo, lists) otherwise. With no skin they are rebuilt every step.
pub struct Neighborhood<const D: usize> {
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

impl<const D: usize> Neighborhood<D> {
    /// Builds of the lists so far.
    pub fn builds(&self) -> usize {
        self.builds
    }

    pub fn new(skin: f64, pairs: PairSet, order: ParticleOrder, lifetime: usize) -> Self {
        Neighborhood {
            skin,
            pairs,
            order,
            lifetime,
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
    pub fn prepare(
        &mut self,
        context: &Context<D>,
        scheme: &mut dyn Scheme<D>,
        decomposition: &mut Decomposition<D>,
        particles: &mut Particles<D>,
        seconds: &mut PhaseSeconds,
    ) {
        let comm = context.comm;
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
            lists
                .neighbors
                .refresh(&context.kernel, &particles.position);
            seconds.neighbors += started.elapsed().as_secs_f64();
            return;
        }
        let started = Instant::now();
        self.lists = None;
        particles.drop_ghosts();
        if self
            .builds
            .is_multiple_of(context.case.parallel.rebalance_interval)
        {
            decomposition.rebalance(comm, particles);
        }
        decomposition.migrate(comm, particles);
        decomposition.sort(particles, self.order);
        scheme.after_reorder(comm, particles);
        let halo = decomposition.exchange_halo(comm, particles);
        seconds.decomposition += started.elapsed().as_secs_f64();
        let started = Instant::now();
        let neighbors = NeighborList::build_with_skin(
            decomposition.grid(),
            &context.kernel,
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
    }

    /// The lists [`Neighborhood::prepare`] made valid.
    pub fn lists(&self) -> &Lists {
        self.lists.as_ref().expect("prepared")
    }
}
