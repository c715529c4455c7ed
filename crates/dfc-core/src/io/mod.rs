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

/// Reads a text file (a manifest, a sequence, a `gt.log`, a transform, a config file) for a
/// reader that splits it into lines; `what` says what the file should be, for the messages.
///
/// # Errors
/// [`Error::Io`] if it cannot be read; [`Error::Format`] naming the file if it is not text (a NUL
/// byte or invalid UTF-8: a binary file given by mistake), or if its lines end in CR alone
/// ([`check_line_endings`]).
pub fn read_text(path: &Path, what: &str) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let binary = |at: usize| {
        Error::format(path, format!("not a text file (binary data at byte {at}); expected {what}"))
    };
    if let Some(at) = bytes.iter().position(|&c| c == 0) {
        return Err(binary(at));
    }
    let text = String::from_utf8(bytes).map_err(|e| binary(e.utf8_error().valid_up_to()))?;
    check_line_endings(text.as_bytes(), path)?;
    Ok(text)
}

/// Rejects text whose lines end in CR alone (classic Mac OS): every reader here splits lines
/// at LF (CRLF is fine), so such a file would be one long line, misread or rejected for the
/// wrong reason. The test: the first line (up to the first LF, less one trailing CR) holds a CR.
///
/// # Errors
/// [`Error::Format`] naming the file and the fix.
pub fn check_line_endings(text: &[u8], path: &Path) -> Result<()> {
    let first = text.split(|&c| c == b'\n').next().unwrap_or_default();
    let first = first.strip_suffix(b"\r").unwrap_or(first);
    if first.contains(&b'\r') {
        return Err(Error::format(
            path,
            "the file uses CR line endings (classic Mac OS), expected LF or CRLF; convert it, e.g. with `tr '\\r' '\\n'`",
        ));
    }
    Ok(())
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

    /// Issue 14, item 8: CR-only line endings and binary files given for text are named as such.
    #[test]
    fn cr_line_endings_and_binary_text_files() {
        let dir = tempfile::tempdir().unwrap();
        let cr = "ply\rformat ascii 1.0\relement vertex 1\rproperty float x\rproperty float y\rproperty float z\rend_header\r0 0 0\r";
        for (name, bytes) in
            [("cr.ply", cr), ("cr.xyz", "0 0 0\r1 0 0\r0 1 0\r"), ("cr.pcd", "# .PCD v0.7\rVERSION 0.7\r")]
        {
            let path = dir.path().join(name);
            std::fs::write(&path, bytes).unwrap();
            let m = read_cloud(&path).unwrap_err().to_string();
            assert!(m.contains("the file uses CR line endings") && m.contains(name), "{m}");
        }
        // CRLF and a last line ending in CR are fine.
        let path = dir.path().join("crlf.xyz");
        std::fs::write(&path, "0 0 0\r\n1 0 0\r\n0 1 0\r").unwrap();
        assert_eq!(read_cloud(&path).unwrap().len(), 3);
        let path = dir.path().join("pairs.tsv");
        std::fs::write(&path, b"name\tsource\x00\xff\n").unwrap();
        let m = read_text(&path, "a manifest").unwrap_err().to_string();
        assert!(
            m.contains("not a text file (binary data at byte 11); expected a manifest")
                && m.contains("pairs.tsv"),
            "{m}"
        );
        std::fs::write(&path, b"name\xff\n").unwrap();
        let m = read_text(&path, "a manifest").unwrap_err().to_string();
        assert!(m.contains("binary data at byte 4"), "{m}");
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
