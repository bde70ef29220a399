//! MPI between ranks: reductions and agreement ([`comm`]), the Hilbert-curve
//! decomposition with migration and the halo exchange ([`decomposition`]), the ghosts and
//! their refresh ([`halo`]), and the halo and neighbour lists a step works on, kept over
//! several steps while they hold ([`list_cache`]). rayon works inside a rank, MPI between
//! ranks.
//!
//! Imports [`crate::physics`].
pub mod comm;
pub mod decomposition;
pub mod halo;
pub mod list_cache;
