//! Voxel-grid downsampling: one point per occupied voxel, at the centroid of its points.
//!
//! Output order is deterministic: voxels sorted by their integer (x, y, z) key, lexicographically.
//! Normals, when present, are averaged per voxel and renormalised.

use rayon::prelude::*;

use crate::cloud::{Point, PointCloud};
use crate::error::{Error, Result};

/// The integer key of a voxel, packed so that packed order equals (x, y, z) lexicographic order.
fn voxel_keys(points: &[Point], voxel_size_m: f64) -> Result<Vec<(u64, u32)>> {
    let (lo, hi) = bounds(points);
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
    // is the floor from 0 up, and everything below 0 (NaN too) is cell 0.
    let cell = |p: &Point, k: usize| {
        let x = (f64::from(p[k]) - lo[k]) * inv;
        if x >= 0.0 { x as u64 } else { 0 }
    };
    // Every cell coordinate lies in `0..=span` (the maximum's is `span`, by the same operations),
    // so the mixed-radix key `(x * ny + y) * nz + z` orders voxels as the 21-bit fields do.
    let n = span.map(|s| s as u64 + 1);
    if let Some(cells) = n[0].checked_mul(n[1]).and_then(|c| c.checked_mul(n[2])).filter(|&c| c <= 1 << 32) {
        let keys: Vec<(u32, u32)> = points
            .par_iter()
            .enumerate()
            .map(|(i, p)| {
                let key = (cell(p, 0).min(n[0] - 1) * n[1] + cell(p, 1).min(n[1] - 1)) * n[2]
                    + cell(p, 2).min(n[2] - 1);
                (key as u32, i as u32)
            })
            .collect();
        let bits = 64 - (cells - 1).leading_zeros();
        return Ok(radix_sort_by_key(keys, bits).into_iter().map(|(k, i)| (u64::from(k), i)).collect());
    }
    let mut keys: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let mut key = 0u64;
            for k in 0..3 {
                key = (key << 21) | cell(p, k).min((1 << 21) - 1);
            }
            (key, i as u32)
        })
        .collect();
    keys.par_sort_unstable();
    Ok(keys)
}

/// Sorts `(key, index)` pairs by keys below `1 << bits`, stably (least significant digit first):
/// pairs in index order come out in `(key, index)` order, as a comparison sort of the pairs
/// would give them, in a few linear passes.
fn radix_sort_by_key(mut v: Vec<(u32, u32)>, bits: u32) -> Vec<(u32, u32)> {
    const DIGIT: u32 = 11;
    const MASK: u32 = (1 << DIGIT) - 1;
    let mut out = vec![(0, 0); v.len()];
    let mut shift = 0;
    while shift < bits {
        let mut start = vec![0usize; 1 << DIGIT];
        for &(k, _) in &v {
            start[((k >> shift) & MASK) as usize] += 1;
        }
        let mut sum = 0;
        for s in &mut start {
            (*s, sum) = (sum, sum + *s);
        }
        for &e in &v {
            let d = ((e.0 >> shift) & MASK) as usize;
            out[start[d]] = e;
            start[d] += 1;
        }
        std::mem::swap(&mut v, &mut out);
        shift += DIGIT;
    }
    v
}

/// The bounding box `(min, max)` of `points` (infinite, inverted, for none).
pub(crate) fn bounds(points: &[Point]) -> (Point, Point) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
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
    let keys = voxel_keys(&cloud.points, voxel_size_m)?;
    // Run boundaries of equal keys.
    let mut starts = Vec::with_capacity(keys.len() / 4 + 1);
    for i in 0..keys.len() {
        if i == 0 || keys[i].0 != keys[i - 1].0 {
            starts.push(i);
        }
    }
    starts.push(keys.len());
    let runs: Vec<(usize, usize)> = starts.windows(2).map(|w| (w[0], w[1])).collect();
    let points: Vec<Point> = runs
        .par_iter()
        .map(|&(a, b)| {
            let mut s = [0.0f64; 3];
            for &(_, i) in &keys[a..b] {
                let p = cloud.points[i as usize];
                for k in 0..3 {
                    s[k] += f64::from(p[k]);
                }
            }
            let n = (b - a) as f64;
            [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
        })
        .collect();
    let normals = cloud.normals.as_ref().map(|normals| {
        runs.par_iter()
            .map(|&(a, b)| {
                let mut s = [0.0f64; 3];
                for &(_, i) in &keys[a..b] {
                    let p = normals[i as usize];
                    for k in 0..3 {
                        s[k] += f64::from(p[k]);
                    }
                }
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
    let colors = cloud.colors.as_ref().map(|colors| {
        runs.par_iter()
            .map(|&(a, b)| {
                let mut s = [0u64; 3];
                for &(_, i) in &keys[a..b] {
                    for (sk, &c) in s.iter_mut().zip(&colors[i as usize]) {
                        *sk += u64::from(c);
                    }
                }
                let n = (b - a) as u64;
                s.map(|sk| ((2 * sk + n) / (2 * n)) as u8)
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
    let keys = voxel_keys(points, voxel_size_m)?;
    Ok(1 + keys.windows(2).filter(|w| w[0].0 != w[1].0).count())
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

    #[test]
    fn radix_keys_order_as_the_bit_fields() {
        // The compact keys and their radix sort against the 21-bit fields and a comparison sort,
        // on clouds whose cells need one, two and three radix passes.
        for (scale, voxel) in [(0.5f32, 0.1), (3.0, 0.05), (6.0, 0.016)] {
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
            let got = voxel_keys(&pts, voxel).unwrap();
            let (lo, _) = bounds(&pts);
            let inv = 1.0 / voxel;
            let mut want: Vec<(u64, u32)> = pts
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let mut key = 0u64;
                    for k in 0..3 {
                        let c = ((f64::from(p[k]) - f64::from(lo[k])) * inv).floor().max(0.0) as u64;
                        key = (key << 21) | c.min((1 << 21) - 1);
                    }
                    (key, i as u32)
                })
                .collect();
            want.sort_unstable();
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(g.1, w.1);
            }
            let runs = |k: &[(u64, u32)]| k.windows(2).filter(|w| w[0].0 != w[1].0).count();
            assert_eq!(runs(&got), runs(&want));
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
