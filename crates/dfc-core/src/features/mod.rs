//! Local 3-D descriptors.

pub mod fpfh;

pub use fpfh::{FPFH_DIM, Fpfh, compute_fpfh};
