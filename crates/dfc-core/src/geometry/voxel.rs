//! Voxel-grid downsampling: one point per occupied voxel, at the centroid of its points.
//!
//! Output order is deterministic: voxels sorted by their integer (x, y, z) key, lexicographically.
//! Normals, when present, are averaged per voxel and renormalised.

use crate::cloud::{Point, PointCloud, bounds_of};
use crate::error::{Error, Result};

/// The integer key of a point's voxel: its cell coordinates from the cloud's minimum corner in
/// 21-bit fields, so that key order is (x, y, z) lexicographic order.
fn voxel_key_of(points: &[Point], voxel_size_m: f64) -> Result<impl Fn(&Point) -> u64> {
    let ((lo, hi), _) = bounds_of(points);
    let inv = 1.0 / voxel_size_m;
    let mut span = [0i64; 3];
    for k in 0..3 {
        span[k] = ((f64::from(hi[k]) - f64::from(lo[k])) * inv).floor() as i64;
    }
    if span.iter().any(|&s| s >= (1 << 21)) {
        return Err(Error::InvalidInput(format!(
            "voxel size {voxel_size_m} m is too small for a cloud spanning {:.3} x {:.3} x {:.3} m (more than 2^21 voxels per axis)",
            hi[0] - lo[0],
            hi[1] - lo[1],
            hi[2] - lo[2]
        )));
    }
    let lo = lo.map(f64::from);
    // `floor(x).max(0) as u64` without `floor` (a library call on baseline x86-64): truncation
    // is the floor from 0 up, and everything below 0 (NaN too) is cell 0. Every cell coordinate
    // lies in `0..=span` (the maximum's is `span`, by the same operations), below 2^21.
    Ok(move |p: &Point| {
        let mut key = 0u64;
        for k in 0..3 {
            let x = (f64::from(p[k]) - lo[k]) * inv;
            key = (key << 21) | if x >= 0.0 { (x as u64).min((1 << 21) - 1) } else { 0 };
        }
        key
    })
}

/// The occupied voxels of a cloud, numbered in the order their first point comes: an open
/// addressing hash table from voxel key to voxel number.
///
/// Points are added in index order, one pass, so each voxel's sums add its points in index order
/// (the order a stable sort by key would give them) and touch a few kilobytes per thousand
/// voxels instead of sorting the whole cloud.
struct VoxelTable {
    /// Voxel number + 1 per slot, 0 for empty; a power-of-two length, at most half full.
    slots: Vec<u32>,
    /// The key of each voxel, by number.
    keys: Vec<u64>,
    /// The last key looked up and its voxel: consecutive points of a scan share voxels.
    last: Option<(u64, usize)>,
}

impl VoxelTable {
    fn with_capacity(points: usize) -> Self {
        let slots = (points / 16).max(64).next_power_of_two();
        Self { slots: vec![0; slots], keys: Vec::with_capacity(slots / 2), last: None }
    }

    fn slot_of(&self, key: u64) -> usize {
        // Fibonacci hashing: the top bits of the key times 2^64 / phi.
        let bits = self.slots.len().trailing_zeros();
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - bits)) as usize
    }

    /// The number of `key`'s voxel, and whether it is new.
    fn voxel(&mut self, key: u64) -> (usize, bool) {
        if let Some((k, v)) = self.last
            && k == key
        {
            return (v, false);
        }
        let mask = self.slots.len() - 1;
        let mut s = self.slot_of(key);
        let (v, new) = loop {
            match self.slots[s] {
                0 => {
                    let v = self.keys.len();
                    self.keys.push(key);
                    self.slots[s] = v as u32 + 1;
                    break (v, true);
                }
                e if self.keys[e as usize - 1] == key => break (e as usize - 1, false),
                _ => s = (s + 1) & mask,
            }
        };
        if 2 * self.keys.len() > self.slots.len() {
            self.grow();
        }
        self.last = Some((key, v));
        (v, new)
    }

    fn grow(&mut self) {
        self.slots = vec![0; 2 * self.slots.len()];
        let mask = self.slots.len() - 1;
        for (v, &key) in self.keys.iter().enumerate() {
            let mut s = self.slot_of(key);
            while self.slots[s] != 0 {
                s = (s + 1) & mask;
            }
            self.slots[s] = v as u32 + 1;
        }
    }

    /// Voxel numbers in key order.
    fn sorted(&self) -> Vec<u32> {
        let mut order: Vec<u32> = (0..self.keys.len() as u32).collect();
        order.sort_unstable_by_key(|&v| self.keys[v as usize]);
        order
    }
}

fn check_voxel(voxel_size_m: f64) -> Result<()> {
    if !(voxel_size_m.is_finite() && voxel_size_m > 0.0) {
        return Err(Error::Config(format!(
            "voxel size must be a positive number of metres, got {voxel_size_m}"
        )));
    }
    Ok(())
}

/// Downsamples `cloud` to one point per occupied voxel of edge `voxel_size_m` metres: the
/// centroid of its points, their normals' normalised sum and their colours' rounded mean.
///
/// # Errors
/// [`Error::Config`] for a non-positive voxel size, [`Error::InvalidInput`] if the voxel is so
/// small that the grid would exceed 2^21 cells per axis.
///
/// # Examples
/// ```
/// use dfc_core::{PointCloud, geometry::voxel_down};
/// let cloud = PointCloud::new(vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [1.0, 0.0, 0.0]]);
/// let down = voxel_down(&cloud, 0.1).unwrap();
/// assert_eq!(down.len(), 2);
/// ```
pub fn voxel_down(cloud: &PointCloud, voxel_size_m: f64) -> Result<PointCloud> {
    check_voxel(voxel_size_m)?;
    if cloud.is_empty() {
        return Ok(PointCloud::default());
    }
    let key_of = voxel_key_of(&cloud.points, voxel_size_m)?;
    if cloud.len() >= u32::MAX as usize {
        return Err(Error::InvalidInput(format!("{} points are more than a voxel grid holds", cloud.len())));
    }
    let mut table = VoxelTable::with_capacity(cloud.len());
    let mut sums: Vec<[f64; 3]> = Vec::new();
    let mut counts: Vec<u32> = Vec::new();
    let mut normal_sums: Vec<[f64; 3]> = Vec::new();
    let mut color_sums: Vec<[u64; 3]> = Vec::new();
    for (i, p) in cloud.points.iter().enumerate() {
        let (v, new) = table.voxel(key_of(p));
        if new {
            sums.push([0.0; 3]);
            counts.push(0);
            if cloud.normals.is_some() {
                normal_sums.push([0.0; 3]);
            }
            if cloud.colors.is_some() {
                color_sums.push([0; 3]);
            }
        }
        for k in 0..3 {
            sums[v][k] += f64::from(p[k]);
        }
        counts[v] += 1;
        if let Some(normals) = &cloud.normals {
            for k in 0..3 {
                normal_sums[v][k] += f64::from(normals[i][k]);
            }
        }
        if let Some(colors) = &cloud.colors {
            for k in 0..3 {
                color_sums[v][k] += u64::from(colors[i][k]);
            }
        }
    }
    let order = table.sorted();
    let points: Vec<Point> = order
        .iter()
        .map(|&v| {
            let (s, n) = (sums[v as usize], f64::from(counts[v as usize]));
            [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
        })
        .collect();
    let normals = cloud.normals.as_ref().map(|_| {
        order
            .iter()
            .map(|&v| {
                let s = normal_sums[v as usize];
                let n = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt();
                if n > 0.0 {
                    [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
                } else {
                    [0.0, 0.0, 0.0]
                }
            })
            .collect()
    });
    // Colours are averaged per channel (rounded), as Open3D's voxel_down_sample does.
    let colors = cloud.colors.as_ref().map(|_| {
        order
            .iter()
            .map(|&v| {
                let n = u64::from(counts[v as usize]);
                color_sums[v as usize].map(|sk| ((2 * sk + n) / (2 * n)) as u8)
            })
            .collect()
    });
    Ok(PointCloud { points, normals, colors, origin_m: cloud.origin_m })
}

/// Number of occupied voxels of edge `voxel_size_m`, without building the cloud.
///
/// # Errors
/// As [`voxel_down`].
pub fn count_voxels(points: &[Point], voxel_size_m: f64) -> Result<usize> {
    check_voxel(voxel_size_m)?;
    if points.is_empty() {
        return Ok(0);
    }
    let key_of = voxel_key_of(points, voxel_size_m)?;
    let mut table = VoxelTable::with_capacity(points.len());
    for p in points {
        table.voxel(key_of(p));
    }
    Ok(table.keys.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroids_and_order() {
        let cloud =
            PointCloud::new(vec![[1.05, 0.0, 0.0], [0.01, 0.01, 0.0], [0.03, 0.05, 0.0], [1.03, 0.0, 0.0]]);
        let d = voxel_down(&cloud, 0.1).unwrap();
        assert_eq!(d.len(), 2);
        assert!((d.points[0][0] - 0.02).abs() < 1e-6 && (d.points[0][1] - 0.03).abs() < 1e-6);
        assert!((d.points[1][0] - 1.04).abs() < 1e-6);
        assert_eq!(count_voxels(&cloud.points, 0.1).unwrap(), 2);
    }

    #[test]
    fn colours_are_averaged_per_voxel() {
        let cloud = PointCloud::new(vec![[1.05, 0.0, 0.0], [0.01, 0.01, 0.0], [0.03, 0.05, 0.0]])
            .with_colors(Some(vec![[9, 8, 7], [10, 0, 255], [13, 1, 254]]));
        let d = voxel_down(&cloud, 0.1).unwrap();
        // (10 + 13) / 2 = 11.5 rounds up, (0 + 1) / 2 too, (255 + 254) / 2 = 254.5 too.
        assert_eq!(d.colors, Some(vec![[12, 1, 255], [9, 8, 7]]));
        assert!(voxel_down(&PointCloud::new(vec![[0.0; 3]]), 0.1).unwrap().colors.is_none());
    }

    #[test]
    fn rejects_bad_voxel() {
        let cloud = PointCloud::new(vec![[0.0; 3]]);
        assert!(voxel_down(&cloud, 0.0).is_err());
        assert!(voxel_down(&cloud, f64::NAN).is_err());
        let wide = PointCloud::new(vec![[0.0; 3], [1.0e6, 0.0, 0.0]]);
        assert!(voxel_down(&wide, 1e-3).is_err());
    }

    /// The definition: points sorted by (21-bit field key, index), runs of equal keys averaged
    /// in that order.
    fn reference(cloud: &PointCloud, voxel: f64) -> PointCloud {
        let ((lo, _), _) = bounds_of(&cloud.points);
        let inv = 1.0 / voxel;
        let mut keys: Vec<(u64, usize)> = cloud
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut key = 0u64;
                for k in 0..3 {
                    let c = ((f64::from(p[k]) - f64::from(lo[k])) * inv).floor().max(0.0) as u64;
                    key = (key << 21) | c.min((1 << 21) - 1);
                }
                (key, i)
            })
            .collect();
        keys.sort_unstable();
        let mut out = PointCloud::default();
        let (mut normals, mut colors) = (Vec::new(), Vec::new());
        for run in keys.chunk_by(|a, b| a.0 == b.0) {
            let n = run.len() as f64;
            let mut s = [0.0f64; 3];
            let mut m = [0.0f64; 3];
            let mut c = [0u64; 3];
            for &(_, i) in run {
                for k in 0..3 {
                    s[k] += f64::from(cloud.points[i][k]);
                    m[k] += f64::from(cloud.normals.as_ref().unwrap()[i][k]);
                    c[k] += u64::from(cloud.colors.as_ref().unwrap()[i][k]);
                }
            }
            out.points.push(s.map(|x| (x / n) as f32));
            let len = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
            normals.push(if len > 0.0 { m.map(|x| (x / len) as f32) } else { [0.0; 3] });
            let r = run.len() as u64;
            colors.push(c.map(|x| ((2 * x + r) / (2 * r)) as u8));
        }
        out.normals = Some(normals);
        out.colors = Some(colors);
        out
    }

    #[test]
    fn voxels_are_the_sorted_definition_bit_for_bit() {
        // A few hundred voxels up to nearly one per point (the table grows many times), and a
        // scan-like order where consecutive points share voxels.
        for (scale, voxel) in [(0.5f32, 0.1), (3.0, 0.05), (6.0, 0.016), (6.0, 0.002)] {
            let pts: Vec<Point> = (0..20_000)
                .map(|i| {
                    let t = i as f32;
                    [
                        scale * (t * 0.37).sin(),
                        scale * (t * 0.011).cos(),
                        scale * ((t * 0.7).sin() * 0.5 + 0.5),
                    ]
                })
                .collect();
            let normals: Vec<Point> =
                (0..pts.len()).map(|i| [(i as f32).sin(), 1.0, (i as f32).cos()]).collect();
            let colors: Vec<[u8; 3]> =
                (0..pts.len()).map(|i| [i as u8, (i / 7) as u8, 255 - (i / 3) as u8]).collect();
            let mut cloud = PointCloud::new(pts).with_colors(Some(colors));
            cloud.normals = Some(normals);
            let got = voxel_down(&cloud, voxel).unwrap();
            let want = reference(&cloud, voxel);
            assert!(want.len() > 100, "{}", want.len());
            assert_eq!(got.points, want.points);
            assert_eq!(got.normals, want.normals);
            assert_eq!(got.colors, want.colors);
            assert_eq!(count_voxels(&cloud.points, voxel).unwrap(), want.len());
        }
    }

    #[test]
    fn independent_of_input_order() {
        let mut pts: Vec<Point> =
            (0..500).map(|i| [(i as f32 * 0.37).sin(), (i as f32 * 0.11).cos(), i as f32 * 0.002]).collect();
        let a = voxel_down(&PointCloud::new(pts.clone()), 0.2).unwrap();
        pts.reverse();
        let b = voxel_down(&PointCloud::new(pts), 0.2).unwrap();
        assert_eq!(a.len(), b.len());
        for (p, q) in a.points.iter().zip(&b.points) {
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-5);
            }
        }
    }
}
