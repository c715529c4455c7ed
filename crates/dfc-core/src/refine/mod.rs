//! Local refinement of a pose: ICP.

pub mod icp;

pub use icp::{IcpMethod, IcpParams, IcpResult, icp};
