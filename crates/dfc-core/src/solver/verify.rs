//! Hypothesis verification: inlier counting under a transform, and degeneracy checks that keep a
//! solver from being confidently wrong on geometry that does not determine the pose.

use crate::cloud::{Correspondences, Point};
use crate::geometry::Transform;
use crate::geometry::eigen::sym_eigen3;
use crate::geometry::normals::centroid;
use crate::geometry::transform::{apply_f32, dist2};

/// Number of correspondences whose residual `||T x_i - y_i||` is below `tau_m`, and a truncated
/// score `sum_i max(0, 1 - r_i^2 / tau^2)` that breaks ties between equal counts in favour of the
/// tighter fit.
#[must_use]
pub fn count_inliers(c: &Correspondences, t: &Transform, tau_m: f64) -> (usize, f64) {
    let m = t.to_f32();
    let tau2 = (tau_m * tau_m) as f32;
    let mut count = 0usize;
    let mut score = 0.0f64;
    for (x, y) in c.source.iter().zip(&c.target) {
        let r2 = dist2(apply_f32(&m, *x), *y);
        if r2 < tau2 {
            count += 1;
            score += f64::from(1.0 - r2 / tau2);
        }
    }
    (count, score)
}

/// Per correspondence: residual below `tau_m`.
#[must_use]
pub fn inlier_mask(c: &Correspondences, t: &Transform, tau_m: f64) -> Vec<bool> {
    let m = t.to_f32();
    let tau2 = (tau_m * tau_m) as f32;
    c.source.iter().zip(&c.target).map(|(x, y)| dist2(apply_f32(&m, *x), *y) < tau2).collect()
}

/// Standard deviations of `points` along their principal axes, ascending, in metres.
#[must_use]
pub fn principal_spreads(points: &[Point]) -> [f64; 3] {
    if points.len() < 2 {
        return [0.0; 3];
    }
    let c = centroid(points);
    let mut cov = [[0.0f64; 3]; 3];
    for p in points {
        let d = [f64::from(p[0]) - c[0], f64::from(p[1]) - c[1], f64::from(p[2]) - c[2]];
        for r in 0..3 {
            for k in r..3 {
                cov[r][k] += d[r] * d[k];
            }
        }
    }
    let n = points.len() as f64;
    for row in &mut cov {
        for v in row.iter_mut() {
            *v /= n;
        }
    }
    sym_eigen3(&cov).values.map(|v| v.max(0.0).sqrt())
}

/// Why a cloud's geometry cannot determine a rigid pose, if it cannot: all points within
/// `tolerance_m` of one point, of a line, or of a plane.
#[must_use]
pub fn degeneracy(points: &[Point], tolerance_m: f64) -> Option<String> {
    let s = principal_spreads(points);
    if s[2] < tolerance_m {
        Some(format!("all points lie within {:.3} m of a single point", s[2]))
    } else if s[1] < tolerance_m {
        Some(format!("the points lie on a line (spread {:.3} m across it)", s[1]))
    } else if s[0] < tolerance_m {
        Some(format!(
            "the points lie on a plane (thickness {:.3} m), so rotations and translations within it are not determined",
            s[0]
        ))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detects_point_line_plane() {
        let point = vec![[1.0f32, 2.0, 3.0]; 10];
        assert!(degeneracy(&point, 0.01).unwrap().contains("single point"));
        let line: Vec<Point> = (0..100).map(|i| [i as f32 * 0.1, 0.0, 0.0]).collect();
        assert!(degeneracy(&line, 0.01).unwrap().contains("line"));
        let plane: Vec<Point> =
            (0..100).map(|i| [(i % 10) as f32 * 0.1, (i / 10) as f32 * 0.1, 0.0]).collect();
        assert!(degeneracy(&plane, 0.01).unwrap().contains("plane"));
        let cube: Vec<Point> = (0..1000)
            .map(|i| [(i % 10) as f32 * 0.1, ((i / 10) % 10) as f32 * 0.1, (i / 100) as f32 * 0.1])
            .collect();
        assert!(degeneracy(&cube, 0.01).is_none());
    }
}
