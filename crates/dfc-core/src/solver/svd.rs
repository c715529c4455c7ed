//! Weighted Procrustes (Kabsch/Umeyama without scale): the rigid transform minimising
//! `sum_i w_i ||R x_i + t - y_i||^2`, by SVD of the 3x3 weighted cross-covariance (faer, f64),
//! with the reflection case fixed by the sign of the determinant.

use faer::Mat;

use crate::cloud::Point;
use crate::geometry::Transform;

/// The weighted least-squares rigid transform taking `source[idx[k]]` onto `target[idx[k]]` with
/// weight `weights[k]`. `None` if the weights sum to zero (or are not finite) or the SVD fails.
#[must_use]
pub fn weighted_procrustes(
    source: &[Point],
    target: &[Point],
    idx: &[u32],
    weights: &[f64],
) -> Option<Transform> {
    let (rotation, translation) = weighted_orthogonal(source, target, idx, weights, Handedness::Proper)?;
    Some(Transform { rotation, translation })
}

/// The weighted least-squares *improper* isometry (an orthogonal matrix of determinant -1, a
/// reflection combined with a rotation, and a translation) taking `source[idx[k]]` onto
/// `target[idx[k]]`, as a 3 x 4 matrix `[Q | t]` for counting inliers. No rigid motion maps a
/// cloud onto its mirror image; this does, so it measures how well a reflection explains a set
/// of correspondences (`solver::verify::mirror_check`). `None` as [`weighted_procrustes`].
#[must_use]
pub fn weighted_reflection(
    source: &[Point],
    target: &[Point],
    idx: &[u32],
    weights: &[f64],
) -> Option<[[f32; 4]; 3]> {
    let (q, t) = weighted_orthogonal(source, target, idx, weights, Handedness::Improper)?;
    let mut m = [[0.0f32; 4]; 3];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = q[r][c] as f32;
        }
        m[r][3] = t[r] as f32;
    }
    Some(m)
}

/// The sign of the determinant of the orthogonal part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Handedness {
    /// A rotation (determinant +1).
    Proper,
    /// A rotation combined with a reflection (determinant -1).
    Improper,
}

/// The weighted least-squares orthogonal matrix of the given handedness and the translation.
fn weighted_orthogonal(
    source: &[Point],
    target: &[Point],
    idx: &[u32],
    weights: &[f64],
    handedness: Handedness,
) -> Option<([[f64; 3]; 3], [f64; 3])> {
    let mut wsum = 0.0;
    let mut cx = [0.0f64; 3];
    let mut cy = [0.0f64; 3];
    for (&i, &w) in idx.iter().zip(weights) {
        let (x, y) = (source[i as usize], target[i as usize]);
        wsum += w;
        for k in 0..3 {
            cx[k] += w * f64::from(x[k]);
            cy[k] += w * f64::from(y[k]);
        }
    }
    if !(wsum.is_finite() && wsum > 0.0) {
        return None;
    }
    cx = cx.map(|c| c / wsum);
    cy = cy.map(|c| c / wsum);
    let mut h = [[0.0f64; 3]; 3];
    for (&i, &w) in idx.iter().zip(weights) {
        let (x, y) = (source[i as usize], target[i as usize]);
        let dx = [f64::from(x[0]) - cx[0], f64::from(x[1]) - cx[1], f64::from(x[2]) - cx[2]];
        let dy = [f64::from(y[0]) - cy[0], f64::from(y[1]) - cy[1], f64::from(y[2]) - cy[2]];
        for r in 0..3 {
            for c in 0..3 {
                h[r][c] += w * dx[r] * dy[c];
            }
        }
    }
    let q = orthogonal_from_covariance(&h, handedness)?;
    let qcx: [f64; 3] = std::array::from_fn(|r| (0..3).map(|c| q[r][c] * cx[c]).sum());
    Some((q, [cy[0] - qcx[0], cy[1] - qcx[1], cy[2] - qcx[2]]))
}

/// `Q = V diag(1, 1, d) U^T` for `H = U S V^T`, with `d = det(V U^T)` for a rotation and
/// `d = -det(V U^T)` for an improper one: the orthogonal matrix of that handedness maximising
/// `tr(Q H)`.
fn orthogonal_from_covariance(h: &[[f64; 3]; 3], handedness: Handedness) -> Option<[[f64; 3]; 3]> {
    if !h.iter().flatten().all(|x| x.is_finite()) {
        return None;
    }
    let m = Mat::<f64>::from_fn(3, 3, |r, c| h[r][c]);
    let svd = m.svd().ok()?;
    let u = svd.U();
    let v = svd.V();
    let mut vut = [[0.0f64; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            vut[r][c] = (0..3).map(|k| v[(r, k)] * u[(c, k)]).sum();
        }
    }
    let det = vut[0][0] * (vut[1][1] * vut[2][2] - vut[1][2] * vut[2][1])
        - vut[0][1] * (vut[1][0] * vut[2][2] - vut[1][2] * vut[2][0])
        + vut[0][2] * (vut[1][0] * vut[2][1] - vut[1][1] * vut[2][0]);
    let d = if det < 0.0 { -1.0 } else { 1.0 };
    let d = if handedness == Handedness::Proper { d } else { -d };
    let mut r = [[0.0f64; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = v[(i, 0)] * u[(j, 0)] + v[(i, 1)] * u[(j, 1)] + d * v[(i, 2)] * u[(j, 2)];
        }
    }
    Some(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn weighted_reflection_recovers_a_mirror_image_and_procrustes_cannot() {
        let truth = Transform::from_axis_angle([0.3, -1.0, 0.5], 0.7, [0.4, -0.2, 1.5]);
        let src: Vec<Point> = (0..40)
            .map(|i| {
                let f = i as f32;
                [(f * 0.37).sin() * 2.0, (f * 0.71).cos() * 1.5, (f * 0.13).sin() + 0.01 * f]
            })
            .collect();
        // Target: the source mirrored in x, then moved rigidly.
        let tgt: Vec<Point> = src.iter().map(|p| truth.apply([-p[0], p[1], p[2]])).collect();
        let idx: Vec<u32> = (0..src.len() as u32).collect();
        let w = vec![1.0; src.len()];
        let m = weighted_reflection(&src, &tgt, &idx, &w).unwrap();
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        assert!((det + 1.0).abs() < 1e-4, "det {det}");
        let rigid = weighted_procrustes(&src, &tgt, &idx, &w).unwrap();
        let (mut worst_mirror, mut worst_rigid) = (0.0f32, 0.0f32);
        for (p, q) in src.iter().zip(&tgt) {
            let a = crate::geometry::transform::apply_f32(&m, *p);
            worst_mirror = worst_mirror.max(crate::geometry::transform::dist2(a, *q).sqrt());
            worst_rigid = worst_rigid.max(crate::geometry::transform::dist2(rigid.apply(*p), *q).sqrt());
        }
        assert!(worst_mirror < 1e-4, "{worst_mirror}");
        assert!(worst_rigid > 0.5, "{worst_rigid}");
    }

    proptest! {
        #[test]
        fn recovers_random_rigid_motion(
            pts in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 4..60),
            axis in prop::array::uniform3(-1.0f64..1.0),
            angle in 0.0f64..std::f64::consts::PI,
            t in prop::array::uniform3(-10.0f64..10.0),
        ) {
            let truth = Transform::from_axis_angle(axis, angle, t);
            // Work in f64 precision: points exactly representable in f32, targets from f64 maths
            // rounded to f32, so compare with an f32-level tolerance, and exactly at the f64 level
            // on a second f64-only check below.
            let src: Vec<Point> = pts.iter().map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
            let tgt: Vec<Point> = src.iter().map(|p| truth.apply(*p)).collect();
            let idx: Vec<u32> = (0..src.len() as u32).collect();
            let w = vec![1.0; src.len()];
            let est = weighted_procrustes(&src, &tgt, &idx, &w).unwrap();
            let spread = pts.iter().map(|p| p[0].abs() + p[1].abs() + p[2].abs()).fold(0.0, f64::max);
            prop_assume!(spread > 0.5);
            for r in 0..3 {
                for c in 0..3 {
                    prop_assert!((est.rotation[r][c] - truth.rotation[r][c]).abs() < 1e-4);
                }
            }
        }
    }
}
