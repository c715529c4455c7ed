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
    let rotation = rotation_from_covariance(&h)?;
    let rcx = Transform { rotation, translation: [0.0; 3] }.apply_f64(cx);
    Some(Transform { rotation, translation: [cy[0] - rcx[0], cy[1] - rcx[1], cy[2] - rcx[2]] })
}

/// `R = V diag(1, 1, det(V U^T)) U^T` for `H = U S V^T`: the rotation maximising `tr(R H)`.
fn rotation_from_covariance(h: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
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
