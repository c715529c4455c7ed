//! Local 3-D descriptors.

pub mod fpfh;

pub use fpfh::{Fpfh, compute_fpfh};
