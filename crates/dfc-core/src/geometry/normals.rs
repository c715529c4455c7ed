//! Normal estimation by PCA over neighbours, with a rigid-motion-invariant orientation rule.
//!
//! For each point, the neighbours are its `max_neighbors` nearest points within `radius_m` (the
//! point itself included), as `Open3D`'s hybrid search; the normal is the eigenvector of their
//! covariance with the smallest eigenvalue. Points with fewer than three neighbours get `(0, 0, 1)`,
//! as in `Open3D`.
//!
//! Orientation: PCA gives a normal only up to sign. The default rule, [`NormalOrientation::TowardsCentroid`],
//! flips each normal to point towards the centroid of the whole cloud. It depends only on the
//! geometry, so it commutes with rigid motions (a moved cloud gets the moved normals, which FPFH
//! invariance needs); for a room scanned from inside, the centroid lies in the free space the
//! sensor saw, so normals point towards the sensor side of surfaces. [`NormalOrientation::TowardsPoint`]
//! orients towards a known viewpoint instead (the sensor origin of a scan in its own frame).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::Point;
use crate::geometry::PointIndex;
use crate::geometry::eigen::sym_eigen3;

/// How the sign of estimated normals is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", tag = "rule", content = "point")]
pub enum NormalOrientation {
    /// Towards the centroid of the cloud (invariant under rigid motion). The default.
    #[default]
    TowardsCentroid,
    /// Towards a fixed viewpoint, in the cloud's frame, metres.
    TowardsPoint([f64; 3]),
    /// Keep the sign PCA returns (as `Open3D` does without orientation).
    None,
}

/// Estimates unit normals for `points` (see the module docs for neighbourhood and orientation).
#[must_use]
pub fn estimate_normals(
    points: &[Point],
    index: &PointIndex,
    radius_m: f64,
    max_neighbors: usize,
    orientation: NormalOrientation,
) -> Vec<Point> {
    let viewpoint = match orientation {
        NormalOrientation::TowardsCentroid => Some(centroid(points)),
        NormalOrientation::TowardsPoint(p) => Some(p),
        NormalOrientation::None => None,
    };
    let search = crate::geometry::index::RadiusSearch::new(points, index, radius_m as f32);
    points
        .par_iter()
        .map_init(Vec::new, |nb, p| {
            search.knn_within(p, max_neighbors, nb);
            if nb.len() < 3 {
                return [0.0, 0.0, 1.0];
            }
            let mut mean = [0.0f64; 3];
            for &(j, _) in nb.iter() {
                let q = points[j as usize];
                for k in 0..3 {
                    mean[k] += f64::from(q[k]);
                }
            }
            let n = nb.len() as f64;
            mean = mean.map(|m| m / n);
            let mut cov = [[0.0f64; 3]; 3];
            for &(j, _) in nb.iter() {
                let q = points[j as usize];
                let d = [f64::from(q[0]) - mean[0], f64::from(q[1]) - mean[1], f64::from(q[2]) - mean[2]];
                for r in 0..3 {
                    for c in r..3 {
                        cov[r][c] += d[r] * d[c];
                    }
                }
            }
            let e = sym_eigen3(&cov);
            let mut normal = e.vectors[0];
            if let Some(v) = viewpoint {
                let to_v = [v[0] - f64::from(p[0]), v[1] - f64::from(p[1]), v[2] - f64::from(p[2])];
                if normal[0] * to_v[0] + normal[1] * to_v[1] + normal[2] * to_v[2] < 0.0 {
                    normal = normal.map(|x| -x);
                }
            }
            [normal[0] as f32, normal[1] as f32, normal[2] as f32]
        })
        .collect()
}

/// The centroid of `points` in f64 (the origin for an empty slice).
#[must_use]
pub fn centroid(points: &[Point]) -> [f64; 3] {
    let mut s = [0.0f64; 3];
    for p in points {
        for k in 0..3 {
            s[k] += f64::from(p[k]);
        }
    }
    let n = points.len().max(1) as f64;
    s.map(|x| x / n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_normals_point_to_centroid() {
        // A grid on z = 0 plus one point above it, so the centroid is above the plane.
        let mut pts: Vec<Point> = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                pts.push([i as f32 * 0.05, j as f32 * 0.05, 0.0]);
            }
        }
        pts.push([0.5, 0.5, 5.0]);
        let index = PointIndex::new(&pts).unwrap();
        let n = estimate_normals(&pts, &index, 0.12, 30, NormalOrientation::TowardsCentroid);
        for v in &n[..400] {
            assert!((v[2] - 1.0).abs() < 1e-5, "{v:?}");
        }
        let down =
            estimate_normals(&pts, &index, 0.12, 30, NormalOrientation::TowardsPoint([0.5, 0.5, -1.0]));
        assert!((down[0][2] + 1.0).abs() < 1e-5);
        // The isolated point has no neighbours: the Open3D default.
        assert_eq!(n[400], [0.0, 0.0, 1.0]);
    }
}
