//! Geometry: rigid transforms, voxel-grid downsampling, the 3-D point index and the fixed-radius
//! grid, normal estimation, small eigen solvers.

pub mod eigen;
pub mod grid;
pub mod index;
pub mod lie;
pub mod normals;
pub mod transform;
pub mod voxel;

pub use grid::RadiusGrid;
pub use index::PointIndex;
pub use normals::{NormalOrientation, estimate_normals};
pub use transform::Transform;
pub use voxel::voxel_down;
