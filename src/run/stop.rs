//! Stopping a run early on request, with nothing lost.
//!
//! `kill -USR1 <pid of mpirun>` (mpirun forwards SIGUSR1 to every rank) asks the time
//! loop to finish its step, write a snapshot and end. `isph --resume` then continues
//! from that snapshot as if the run had never stopped. Batch systems can send the signal
//! ahead of a job's time limit: with SLURM, `#SBATCH --signal=B:USR1@300` and a batch
//! script that ends in `exec mpirun ...`, so that the signalled shell is mpirun.
//!
//! SIGTERM and SIGINT keep their default meaning: mpirun kills the job a few seconds
//! after forwarding them, too soon to finish a long step, and being killed in the middle
//! of writing a snapshot would be worse than stopping at once.
use crate::parallel::comm;
use mpi::topology::SimpleCommunicator;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Whether a stop was asked for, as a flag set by the signal handler.
#[derive(Debug, Clone, Default)]
pub struct StopRequest {
    flag: Arc<AtomicBool>,
}

impl StopRequest {
    /// A request that SIGUSR1 sets.
    pub fn on_sigusr1() -> std::io::Result<Self> {
        let request = StopRequest::default();
        signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&request.flag))?;
        Ok(request)
    }

    /// True on every rank once any rank has been asked to stop (collective: the ranks
    /// may receive the signal during different steps, and must stop after the same one).
    pub fn agreed(&self, comm: &SimpleCommunicator) -> bool {
        let here = f64::from(u8::from(self.flag.load(Ordering::Relaxed)));
        comm::max(comm, here) > 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigusr1_sets_the_flag() {
        let request = StopRequest::on_sigusr1().unwrap();
        assert!(!request.flag.load(Ordering::Relaxed));
        signal_hook::low_level::raise(signal_hook::consts::SIGUSR1).unwrap();
        assert!(request.flag.load(Ordering::Relaxed));
    }
}
