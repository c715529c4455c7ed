//! Reading and writing point clouds: PLY, PCD, XYZ/TXT and NPY.
//!
//! [`read_cloud`] picks the reader from the file's extension. Every reader checks counts given in
//! headers against the file's size before allocating, so a corrupt header cannot trigger a huge
//! allocation, and every error names the file.

pub mod correspondences;
pub mod manifest;
pub mod npy;
pub mod pcd;
pub mod ply;
pub mod sequence;
pub mod transform;
pub mod xyz;

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};

pub use ply::write_ply;

/// Reads a point cloud, choosing the format from the extension (`.ply`, `.pcd`, `.xyz`, `.txt`,
/// `.npy`, case-insensitive). The result is validated: non-empty, finite coordinates.
///
/// # Errors
/// [`Error::Io`] if the file cannot be read, [`Error::UnknownFormat`] for another extension,
/// [`Error::Format`] for malformed content, [`Error::InvalidInput`] for an empty cloud or
/// non-finite coordinates.
pub fn read_cloud(path: impl AsRef<Path>) -> Result<PointCloud> {
    let path = path.as_ref();
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let cloud = match ext.as_str() {
        "ply" => ply::parse_ply(&bytes, path)?,
        "pcd" => pcd::parse_pcd(&bytes, path)?,
        "xyz" | "txt" => xyz::parse_xyz(&bytes, path)?,
        "npy" => npy::parse_npy(&bytes, path)?,
        _ => return Err(Error::UnknownFormat { path: path.to_path_buf() }),
    };
    cloud.validate(&path.display().to_string())?;
    Ok(cloud)
}
