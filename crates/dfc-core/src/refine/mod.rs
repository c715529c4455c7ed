//! Local refinement of a pose: ICP (point-to-point, point-to-plane) and generalized ICP.

pub mod gicp;
pub mod icp;

pub use gicp::{GicpParams, gicp};
pub use icp::{IcpMethod, IcpParams, IcpResult, icp};
