//! KITTI velodyne scans (`.bin`): a header-less array of little-endian float32 records
//! `x y z intensity`, 16 bytes per point, metres in the sensor's frame, as the KITTI odometry and
//! raw data sets ship them (`velodyne/000000.bin`, ...). The intensity (reflectance) is not kept.

use std::path::Path;

use crate::cloud::{Point, PointCloud};
use crate::error::{Error, Result};

/// Bytes per point: four float32.
const RECORD: usize = 16;

/// Parses a KITTI velodyne `.bin` held in memory: x, y and z of every 16-byte record.
///
/// # Errors
/// [`Error::Format`] naming `path` if the size is not a multiple of 16 bytes (not a KITTI scan,
/// or a truncated one).
///
/// # Examples
/// ```
/// use std::path::Path;
/// let bytes: Vec<u8> = [1.0f32, 2.0, 3.0, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect();
/// let cloud = dfc_core::io::kitti::parse_kitti_bin(&bytes, Path::new("000000.bin")).unwrap();
/// assert_eq!(cloud.points, vec![[1.0, 2.0, 3.0]]);
/// ```
pub fn parse_kitti_bin(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    if !bytes.len().is_multiple_of(RECORD) {
        return Err(Error::format(
            path,
            format!(
                "a KITTI velodyne .bin holds 16-byte records (float32 x y z intensity), but the file \
                 has {} bytes ({} points and {} bytes left over)",
                bytes.len(),
                bytes.len() / RECORD,
                bytes.len() % RECORD
            ),
        ));
    }
    let f = |b: &[u8]| -> f32 { b.try_into().map_or(f32::NAN, f32::from_le_bytes) };
    let points: Vec<Point> = bytes
        .chunks_exact(RECORD)
        .map(|r| {
            [
                f(r.get(0..4).unwrap_or_default()),
                f(r.get(4..8).unwrap_or_default()),
                f(r.get(8..12).unwrap_or_default()),
            ]
        })
        .collect();
    Ok(PointCloud::new(points))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encode(records: &[[f32; 4]]) -> Vec<u8> {
        records.iter().flatten().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn reads_xyz_and_skips_intensity() {
        let b = encode(&[[1.5, -2.0, 0.25, 0.9], [60.0, 5.5, -1.75, 0.0]]);
        let c = parse_kitti_bin(&b, Path::new("s.bin")).unwrap();
        assert_eq!(c.points, vec![[1.5, -2.0, 0.25], [60.0, 5.5, -1.75]]);
        assert!(c.normals.is_none() && c.colors.is_none());
        assert_eq!(c.origin_m, [0.0; 3]);
    }

    #[test]
    fn a_size_not_a_multiple_of_16_names_the_file() {
        let b = encode(&[[1.0, 2.0, 3.0, 4.0]; 3]);
        let Err(Error::Format { message, path }) = parse_kitti_bin(&b[..40], Path::new("cut.bin")) else {
            panic!("expected a format error");
        };
        assert_eq!(path, Path::new("cut.bin"));
        assert!(message.contains("40 bytes (2 points and 8 bytes left over)"), "{message}");
    }

    #[test]
    fn empty_file_is_an_empty_cloud() {
        // `read_cloud` then rejects it through `PointCloud::validate`.
        assert!(parse_kitti_bin(&[], Path::new("e.bin")).unwrap().is_empty());
    }
}
