//! Reading and writing point clouds: PLY, PCD, XYZ/TXT, NPY, KITTI `.bin` and LAS/LAZ are read,
//! PLY and PCD written.
//!
//! [`read_cloud`] picks the reader and [`write_cloud`] the writer from the file's extension.
//! Every reader checks counts given in headers against the file's size before allocating, so a
//! corrupt header cannot trigger a huge allocation, and every error names the file.

pub mod correspondences;
pub mod kitti;
pub mod las;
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

/// The extensions [`read_cloud`] reads, lower case, in the order the docs list them.
pub const READ_EXTENSIONS: [&str; 8] = ["ply", "pcd", "xyz", "txt", "npy", "bin", "las", "laz"];

/// The extensions [`write_cloud`] writes, lower case.
pub const WRITE_EXTENSIONS: [&str; 2] = ["ply", "pcd"];

/// The file's extension, lower case (empty if it has none).
fn extension(path: &Path) -> String {
    path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default()
}

/// Reads a point cloud, choosing the format from the extension (`.ply`, `.pcd`, `.xyz`, `.txt`,
/// `.npy`, `.bin` for a KITTI velodyne scan, `.las`, `.laz`; case-insensitive). The result is
/// validated: non-empty, finite coordinates.
///
/// # Errors
/// [`Error::Io`] if the file cannot be read, [`Error::UnknownFormat`] for another extension,
/// [`Error::Format`] for malformed content, [`Error::InvalidInput`] for an empty cloud or
/// non-finite coordinates.
pub fn read_cloud(path: impl AsRef<Path>) -> Result<PointCloud> {
    let path = path.as_ref();
    let ext = extension(path);
    if !READ_EXTENSIONS.contains(&ext.as_str()) {
        return Err(Error::UnknownFormat { path: path.to_path_buf() });
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let cloud = match ext.as_str() {
        "ply" => ply::parse_ply(&bytes, path)?,
        "pcd" => pcd::parse_pcd(&bytes, path)?,
        "xyz" | "txt" => xyz::parse_xyz(&bytes, path)?,
        "npy" => npy::parse_npy(&bytes, path)?,
        "bin" => kitti::parse_kitti_bin(&bytes, path)?,
        _ => las::parse_las(bytes, path)?,
    };
    cloud.validate(&path.display().to_string())?;
    Ok(cloud)
}

/// Checks before writing `path` that [`write_cloud`] knows its extension, so that a command can
/// refuse a bad `--output` before it does any work.
///
/// # Errors
/// [`Error::UnknownOutputFormat`] naming the extension and the file.
pub fn check_output_path(path: &Path) -> Result<()> {
    let ext = extension(path);
    if WRITE_EXTENSIONS.contains(&ext.as_str()) {
        Ok(())
    } else {
        Err(Error::UnknownOutputFormat { path: path.to_path_buf(), extension: ext })
    }
}

/// Writes a point cloud, choosing the format from the extension: `.ply` (binary little-endian,
/// [`ply::encode_ply`]) or `.pcd` (`DATA binary`, [`pcd::encode_pcd`]), case-insensitive. Both
/// keep normals and colours, and doubles for a cloud far from zero.
///
/// # Errors
/// [`Error::UnknownOutputFormat`] for another extension, [`Error::InvalidInput`] if the cloud has
/// normals or colours but not one per point, [`Error::Io`] if the file cannot be written.
pub fn write_cloud(path: impl AsRef<Path>, cloud: &PointCloud) -> Result<()> {
    let path = path.as_ref();
    check_output_path(path)?;
    let bytes = match extension(path).as_str() {
        "pcd" => pcd::encode_pcd(cloud)?,
        _ => ply::encode_ply(cloud)?,
    };
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

/// Checks that normals and colours, where present, number one per point (what every writer
/// needs); `format` names the format in the message.
fn check_attributes(cloud: &PointCloud, format: &str) -> Result<()> {
    let n = cloud.points.len();
    if let Some(normals) = &cloud.normals
        && normals.len() != n
    {
        return Err(Error::InvalidInput(format!(
            "cannot write {format}: {} normals for {n} points",
            normals.len()
        )));
    }
    if let Some(colors) = &cloud.colors
        && colors.len() != n
    {
        return Err(Error::InvalidInput(format!(
            "cannot write {format}: {} colours for {n} points",
            colors.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        PointCloud::new(vec![[1.0, 2.0, 3.0], [-4.5, 0.25, 1e3]])
            .with_colors(Some(vec![[255, 0, 7], [1, 2, 3]]))
    }

    #[test]
    fn writes_by_extension_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let mut cloud = sample();
        cloud.normals = Some(vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]]);
        for name in ["a.ply", "a.pcd", "UPPER.PCD"] {
            let path = dir.path().join(name);
            write_cloud(&path, &cloud).unwrap();
            assert_eq!(read_cloud(&path).unwrap(), cloud, "{name}");
        }
        let ply = std::fs::read(dir.path().join("a.ply")).unwrap();
        let pcd = std::fs::read(dir.path().join("a.pcd")).unwrap();
        assert!(ply.starts_with(b"ply\n") && pcd.starts_with(b"# .PCD"));
    }

    #[test]
    fn far_from_zero_round_trips_through_both_writers() {
        let dir = tempfile::tempdir().unwrap();
        let world = [[455_012.345_6, 5_430_001.987_6, 251.5], [455_013.0, 5_430_002.5, 249.25]];
        let cloud = PointCloud::from_f64(&world, None);
        for name in ["far.ply", "far.pcd"] {
            let path = dir.path().join(name);
            write_cloud(&path, &cloud).unwrap();
            let back = read_cloud(&path).unwrap();
            for (got, want) in back.coordinates_m().zip(world) {
                for k in 0..3 {
                    assert!((got[k] - want[k]).abs() < 1e-4, "{name}: {got:?} vs {want:?}");
                }
            }
        }
    }

    #[test]
    fn unknown_extensions_are_errors_naming_them() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["out.xyz", "out", "out.las"] {
            let path = dir.path().join(name);
            let e = write_cloud(&path, &sample()).unwrap_err();
            let m = e.to_string();
            assert!(matches!(e, Error::UnknownOutputFormat { .. }), "{m}");
            assert!(m.contains(name) && m.contains(".ply, .pcd"), "{m}");
            assert!(!path.exists());
        }
        let m = write_cloud(dir.path().join("out.xyz"), &sample()).unwrap_err().to_string();
        assert!(m.contains("`.xyz`"), "{m}");
        let m = read_cloud(dir.path().join("cloud.obj")).unwrap_err().to_string();
        assert!(m.contains(".bin") && m.contains(".laz") && m.contains("cloud.obj"), "{m}");
    }

    #[test]
    fn writers_reject_mismatched_attributes() {
        let mut cloud = sample();
        cloud.colors = Some(vec![[0; 3]]);
        for name in ["x.ply", "x.pcd"] {
            let m = write_cloud(Path::new(name), &cloud).unwrap_err().to_string();
            assert!(m.contains("1 colours for 2 points"), "{m}");
        }
    }
}
