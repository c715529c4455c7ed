//! Geometry: rigid transforms, voxel-grid downsampling, normal estimation, small eigen solvers.

pub mod eigen;
pub mod normals;
pub mod transform;
pub mod voxel;

pub use normals::{NormalOrientation, estimate_normals};
pub use transform::Transform;
pub use voxel::voxel_down;
