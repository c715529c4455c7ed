//! Fast Point Feature Histograms (Rusu, Blodow and Beetz, ICRA 2009), 33 bins, with exactly the
//! definition `Open3D` uses (`ComputeFPFHFeature`), so that descriptors agree bin for bin:
//!
//! 1. Neighbours of a point: its `max_neighbors` nearest points within `radius_m`, the point
//!    itself first.
//! 2. SPFH: for each neighbour, the Darboux-frame triple (alpha, phi, theta) of the pair, the
//!    source of the frame being the end whose normal makes the smaller angle with the line joining
//!    them; each of the three values is binned into 11 bins, and every pair adds
//!    `100 / (neighbours - 1)` to its bins.
//! 3. FPFH = own SPFH + the neighbours' SPFH weighted by 1 / squared distance, each of the three
//!    11-bin sub-histograms of the weighted sum normalised to sum to 100.
//!
//! Everything is computed in f64 and stored as f32; rayon-parallel over points.

use rayon::prelude::*;

use crate::cloud::Point;
use crate::geometry::PointIndex;

/// One 33-bin FPFH descriptor.
pub type Fpfh = [f32; FPFH_DIM];

/// Dimension of an FPFH descriptor (three 11-bin histograms).
pub const FPFH_DIM: usize = 33;

const BINS: usize = 11;

#[inline]
fn v3(p: Point) -> [f64; 3] {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}

#[inline]
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The pair feature `(alpha, phi, theta)` of `Open3D`'s `ComputePairFeatures`, or `None` where it
/// is undefined (coincident points, or a normal parallel to the joining line).
#[inline]
fn pair_features(p1: [f64; 3], n1: [f64; 3], p2: [f64; 3], n2: [f64; 3]) -> Option<[f64; 3]> {
    let mut d = [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]];
    let len = dot(d, d).sqrt();
    if len == 0.0 {
        return None;
    }
    let angle1 = dot(n1, d) / len;
    let angle2 = dot(n2, d) / len;
    let (a, b, theta);
    // Open3D's test is acos(|angle1|) > acos(|angle2|): acos falls strictly on [0, 1], so it is
    // |angle1| < |angle2| (false, as there, where |angle2| > 1 by rounding makes acos NaN).
    if angle1.abs() < angle2.abs() && angle2.abs() <= 1.0 {
        a = n2;
        b = n1;
        d = d.map(|x| -x);
        theta = -angle2;
    } else {
        a = n1;
        b = n2;
        theta = angle1;
    }
    let v = cross(d, a);
    let vn = dot(v, v).sqrt();
    if vn == 0.0 {
        return None;
    }
    let v = v.map(|x| x / vn);
    let w = cross(a, v);
    let phi = dot(v, b);
    let alpha = dot(w, b).atan2(dot(a, b));
    Some([alpha, phi, theta])
}

#[inline]
fn bin(x: f64) -> usize {
    let h = x.floor();
    if h < 0.0 {
        0
    } else if h >= BINS as f64 {
        BINS - 1
    } else {
        h as usize
    }
}

/// Computes FPFH descriptors for every point.
///
/// `normals` must hold one unit normal per point; `index` must index `points`.
///
/// # Examples
/// ```
/// use dfc_core::features::compute_fpfh;
/// use dfc_core::geometry::PointIndex;
/// let pts: Vec<[f32; 3]> = (0..200).map(|i| [(i % 10) as f32 * 0.1, (i / 10) as f32 * 0.1, ((i % 7) as f32 * 0.3).sin() * 0.05]).collect();
/// let normals = vec![[0.0, 0.0, 1.0]; pts.len()];
/// let index = PointIndex::new(&pts).unwrap();
/// let f = compute_fpfh(&pts, &normals, &index, 0.25, 100);
/// assert_eq!(f.len(), pts.len());
/// ```
#[must_use]
pub fn compute_fpfh(
    points: &[Point],
    normals: &[Point],
    index: &PointIndex,
    radius_m: f64,
    max_neighbors: usize,
) -> Vec<Fpfh> {
    let n = points.len();
    // Neighbourhoods, kept for the second pass: (index, squared distance).
    let search = crate::geometry::index::RadiusSearch::new(points, index, radius_m as f32);
    let neighborhoods: Vec<Vec<(u32, f32)>> = points
        .par_iter()
        .map(|p| {
            let mut nb = Vec::new();
            search.knn_within(p, max_neighbors, &mut nb);
            nb
        })
        .collect();
    let spfh: Vec<[f64; FPFH_DIM]> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut h = [0.0f64; FPFH_DIM];
            let nb = &neighborhoods[i];
            if nb.len() > 1 {
                let incr = 100.0 / (nb.len() - 1) as f64;
                let (p, nrm) = (v3(points[i]), v3(normals[i]));
                for &(j, _) in &nb[1..] {
                    let j = j as usize;
                    let f = pair_features(p, nrm, v3(points[j]), v3(normals[j])).unwrap_or([0.0; 3]);
                    h[bin(BINS as f64 * (f[0] + std::f64::consts::PI) / (2.0 * std::f64::consts::PI))] +=
                        incr;
                    h[BINS + bin(BINS as f64 * (f[1] + 1.0) * 0.5)] += incr;
                    h[2 * BINS + bin(BINS as f64 * (f[2] + 1.0) * 0.5)] += incr;
                }
            }
            h
        })
        .collect();
    (0..n)
        .into_par_iter()
        .map(|i| {
            let mut out = [0.0f32; FPFH_DIM];
            let nb = &neighborhoods[i];
            if nb.len() > 1 {
                let mut acc = [0.0f64; FPFH_DIM];
                let mut sum = [0.0f64; 3];
                for &(j, d2) in &nb[1..] {
                    if d2 == 0.0 {
                        continue;
                    }
                    // Open3D weights by the squared distance from its kd-tree; recompute it in f64.
                    let dist2 = {
                        let (a, b) = (v3(points[i]), v3(points[j as usize]));
                        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
                        dot(d, d)
                    };
                    if dist2 == 0.0 {
                        continue;
                    }
                    let s = &spfh[j as usize];
                    // One division per neighbour instead of one per bin (Open3D divides each
                    // bin: the products differ from its quotients by at most an f64 ulp).
                    let w = 1.0 / dist2;
                    for k in 0..FPFH_DIM {
                        let v = s[k] * w;
                        sum[k / BINS] += v;
                        acc[k] += v;
                    }
                }
                for s in &mut sum {
                    if *s != 0.0 {
                        *s = 100.0 / *s;
                    }
                }
                for k in 0..FPFH_DIM {
                    out[k] = (acc[k] * sum[k / BINS] + spfh[i][k]) as f32;
                }
            }
            out
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{NormalOrientation, Transform, estimate_normals};

    fn wavy_surface() -> Vec<Point> {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (i as f32 * 0.05, j as f32 * 0.05);
                pts.push([x, y, 0.2 * (3.0 * x).sin() * (2.0 * y).cos()]);
            }
        }
        pts
    }

    #[test]
    fn invariant_under_rigid_motion() {
        let pts = wavy_surface();
        let idx = PointIndex::new(&pts).unwrap();
        let nrm = estimate_normals(&pts, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let f0 = compute_fpfh(&pts, &nrm, &idx, 0.25, 100);
        let t = Transform::from_axis_angle([0.3, -1.0, 0.4], 2.1, [4.0, -1.0, 0.5]);
        let moved: Vec<Point> = pts.iter().map(|p| t.apply(*p)).collect();
        let midx = PointIndex::new(&moved).unwrap();
        let mnrm = estimate_normals(&moved, &midx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let f1 = compute_fpfh(&moved, &mnrm, &midx, 0.25, 100);
        let mut max_diff = 0.0f32;
        let mut total = 0.0f32;
        for (a, b) in f0.iter().zip(&f1) {
            for k in 0..FPFH_DIM {
                max_diff = max_diff.max((a[k] - b[k]).abs());
                total += (a[k] - b[k]).abs();
            }
        }
        let mean = total / (f0.len() * FPFH_DIM) as f32;
        // f32 rounding of moved points can flip a point across a bin edge or a radius boundary,
        // which moves a few histogram units; on average the descriptors agree closely.
        assert!(mean < 0.05, "mean abs diff {mean}, max {max_diff}");
    }

    #[test]
    fn subhistograms_sum_to_200() {
        let pts = wavy_surface();
        let idx = PointIndex::new(&pts).unwrap();
        let nrm = estimate_normals(&pts, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let f = compute_fpfh(&pts, &nrm, &idx, 0.25, 100);
        for h in &f {
            for s in 0..3 {
                let sum: f32 = h[s * BINS..(s + 1) * BINS].iter().sum();
                // Own SPFH (100) plus normalised neighbour sum (100).
                assert!((sum - 200.0).abs() < 1e-2, "{sum}");
            }
        }
    }
}
