//! Small collective helpers on top of rsmpi: all-to-all exchange, reductions, and
//! agreement on errors so that no rank waits for one that failed.
use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::Count;

/// Sends `outgoing[r]` to rank r and returns what every rank sent here, in rank order,
/// with the per-rank counts (MPI_Alltoall of counts, then MPI_Alltoallv).
pub fn exchange<T: Equivalence + Default + Clone>(
    comm: &SimpleCommunicator,
    outgoing: &[Vec<T>],
) -> (Vec<T>, Vec<usize>) {
    let send_counts: Vec<Count> = outgoing.iter().map(|v| v.len() as Count).collect();
    let mut receive_counts = vec![0 as Count; outgoing.len()];
    comm.all_to_all_into(&send_counts[..], &mut receive_counts[..]);
    let send_displs = displacements(&send_counts);
    let receive_displs = displacements(&receive_counts);
    let flat: Vec<T> = outgoing.concat();
    let total: usize = receive_counts.iter().map(|&c| c as usize).sum();
    let mut incoming = vec![T::default(); total];
    {
        let send = Partition::new(&flat[..], &send_counts[..], &send_displs[..]);
        let mut receive =
            PartitionMut::new(&mut incoming[..], &receive_counts[..], &receive_displs[..]);
        comm.all_to_all_varcount_into(&send, &mut receive);
    }
    (
        incoming,
        receive_counts.iter().map(|&c| c as usize).collect(),
    )
}

/// Start offsets of consecutive blocks of the given sizes.
pub fn displacements(counts: &[Count]) -> Vec<Count> {
    counts
        .iter()
        .scan(0, |acc, &c| {
            let start = *acc;
            *acc += c;
            Some(start)
        })
        .collect()
}

/// Global sum.
pub fn sum(comm: &SimpleCommunicator, value: f64) -> f64 {
    let mut out = 0.0;
    comm.all_reduce_into(&value, &mut out, SystemOperation::sum());
    out
}

/// Global maximum.
pub fn max(comm: &SimpleCommunicator, value: f64) -> f64 {
    let mut out = 0.0;
    comm.all_reduce_into(&value, &mut out, SystemOperation::max());
    out
}

/// Global minimum.
pub fn min(comm: &SimpleCommunicator, value: f64) -> f64 {
    let mut out = 0.0;
    comm.all_reduce_into(&value, &mut out, SystemOperation::min());
    out
}

/// Element-wise global sums of a few values.
pub fn sums<const N: usize>(comm: &SimpleCommunicator, values: [f64; N]) -> [f64; N] {
    let mut out = [0.0; N];
    comm.all_reduce_into(&values[..], &mut out[..], SystemOperation::sum());
    out
}

/// Makes a result that only some ranks saw (typically rank 0's file I/O) everyone's:
/// if any rank failed, every rank returns an error, the failing rank's own message on
/// the lowest failing rank and on rank 0 (collective).
pub fn agree<T>(comm: &SimpleCommunicator, local: anyhow::Result<T>) -> anyhow::Result<T> {
    let failed = local.is_err() as i32;
    let mut first_failed = 0i32;
    let mine = if failed == 1 { comm.rank() } else { i32::MAX };
    comm.all_reduce_into(&mine, &mut first_failed, SystemOperation::min());
    if first_failed == i32::MAX {
        return local;
    }
    // Share the message of the lowest failing rank so rank 0 can print it.
    let message = match &local {
        Err(e) if comm.rank() == first_failed => format!("{e:#}"),
        _ => String::new(),
    };
    let mut length = message.len() as u64;
    let root = comm.process_at_rank(first_failed);
    root.broadcast_into(&mut length);
    let mut bytes = message.into_bytes();
    bytes.resize(length as usize, 0);
    root.broadcast_into(&mut bytes[..]);
    match local {
        Err(e) => Err(e),
        Ok(_) => Err(anyhow::anyhow!("{}", String::from_utf8_lossy(&bytes))),
    }
}
