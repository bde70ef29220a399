//! What the boundary particles do in a step.
//!
//! Imports [`crate::physics`] and [`crate::parallel`].
pub mod far_field;
