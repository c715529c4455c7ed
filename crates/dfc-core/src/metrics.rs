//! Registration metrics, 3DMatch conventions: rotation error
//! `RE = acos((trace(R_est^T R_gt) - 1) / 2)` in degrees, translation error
//! `TE = ||t_est - t_gt||` in metres; a pair succeeds when both are under their thresholds;
//! registration recall is the fraction of successful pairs, and mean RE / TE are taken over the
//! successful pairs only.

use serde::{Deserialize, Serialize};

use crate::geometry::Transform;

/// Error of an estimated pose against the ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseError {
    /// Rotation error, degrees.
    pub rotation_deg: f64,
    /// Translation error, metres.
    pub translation_m: f64,
}

/// `RE` and `TE` of `estimate` against `truth` (both `target_from_source`).
#[must_use]
pub fn pose_error(estimate: &Transform, truth: &Transform) -> PoseError {
    let (a, b) = (&estimate.rotation, &truth.rotation);
    let mut trace = 0.0;
    for i in 0..3 {
        for k in 0..3 {
            trace += a[k][i] * b[k][i];
        }
    }
    let rotation_deg = ((trace - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees();
    let d = [0, 1, 2].map(|k| estimate.translation[k] - truth.translation[k]);
    PoseError { rotation_deg, translation_m: (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() }
}

impl PoseError {
    /// Whether the pose is a success under the thresholds (strictly below both).
    #[must_use]
    pub fn success(&self, re_max_deg: f64, te_max_m: f64) -> bool {
        self.rotation_deg < re_max_deg && self.translation_m < te_max_m
    }
}

/// Recall and mean errors over a set of pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct RecallSummary {
    /// Pairs evaluated.
    pub pairs: usize,
    /// Pairs that succeeded.
    pub successes: usize,
    /// `successes / pairs` (0 for no pairs).
    pub recall: f64,
    /// Mean rotation error over successes, degrees (`None` without successes).
    pub mean_re_deg: Option<f64>,
    /// Mean translation error over successes, metres.
    pub mean_te_m: Option<f64>,
}

/// Correspondences the ground truth `truth` supports: residual `||T x_i - y_i||` below
/// `tau_m` (what the front end gave the solver to find).
#[must_use]
pub fn supported_correspondences(c: &crate::cloud::Correspondences, truth: &Transform, tau_m: f64) -> usize {
    crate::solver::verify::count_inliers(c, truth, tau_m).0
}

/// Summarises `(error, success)` outcomes.
#[must_use]
pub fn summarize(outcomes: &[(PoseError, bool)]) -> RecallSummary {
    let ok: Vec<&PoseError> = outcomes.iter().filter(|o| o.1).map(|o| &o.0).collect();
    let n = ok.len() as f64;
    RecallSummary {
        pairs: outcomes.len(),
        successes: ok.len(),
        recall: if outcomes.is_empty() { 0.0 } else { n / outcomes.len() as f64 },
        mean_re_deg: (!ok.is_empty()).then(|| ok.iter().map(|e| e.rotation_deg).sum::<f64>() / n),
        mean_te_m: (!ok.is_empty()).then(|| ok.iter().map(|e| e.translation_m).sum::<f64>() / n),
    }
}

/// Errors of an estimated trajectory (fragment poses `world_from_fragment`) against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryError {
    /// Absolute trajectory error: RMS distance between the estimated and true fragment origins
    /// after the rigid alignment that best fits the first onto the second (Choi et al.; the DFC
    /// paper reports it in cm), metres.
    pub ate_m: f64,
    /// RMS rotation error of the fragments relative to the first one, degrees.
    pub rotation_rmse_deg: f64,
    /// Largest rotation error of a fragment relative to the first one, degrees.
    pub rotation_max_deg: f64,
}

/// [`TrajectoryError`] of `estimate` against `truth` (the same fragments in the same order).
/// `None` for empty or unequal lists.
#[must_use]
pub fn trajectory_error(estimate: &[Transform], truth: &[Transform]) -> Option<TrajectoryError> {
    if estimate.is_empty() || estimate.len() != truth.len() {
        return None;
    }
    let n = estimate.len() as f64;
    // Centre both sets of origins (f64) before the f32 Procrustes, so far-away frames keep
    // their precision.
    let centre = |ts: &[Transform]| {
        let mut c = [0.0f64; 3];
        for t in ts {
            for k in 0..3 {
                c[k] += t.translation[k] / n;
            }
        }
        c
    };
    let (ce, ct) = (centre(estimate), centre(truth));
    let pts = |ts: &[Transform], c: [f64; 3]| -> Vec<crate::cloud::Point> {
        ts.iter().map(|t| [0, 1, 2].map(|k| (t.translation[k] - c[k]) as f32)).collect()
    };
    let (pe, pt) = (pts(estimate, ce), pts(truth, ct));
    let idx: Vec<u32> = (0..pe.len() as u32).collect();
    let align = crate::solver::svd::weighted_procrustes(&pe, &pt, &idx, &vec![1.0; pe.len()])
        .unwrap_or(Transform::IDENTITY);
    let mut sse = 0.0;
    for (a, b) in pe.iter().zip(&pt) {
        let q = align.apply_f64([f64::from(a[0]), f64::from(a[1]), f64::from(a[2])]);
        sse += (0..3).map(|k| (q[k] - f64::from(b[k])).powi(2)).sum::<f64>();
    }
    let (e0, t0) = (estimate[0].inverse(), truth[0].inverse());
    let mut rsq = 0.0;
    let mut rmax = 0.0f64;
    for (e, t) in estimate.iter().zip(truth) {
        let r = pose_error(&(e0 * *e), &(t0 * *t)).rotation_deg;
        rsq += r * r;
        rmax = rmax.max(r);
    }
    Some(TrajectoryError {
        ate_m: (sse / n).sqrt(),
        rotation_rmse_deg: (rsq / n).sqrt(),
        rotation_max_deg: rmax,
    })
}

#[cfg(test)]
mod tests {

    #[test]
    fn trajectory_error_ignores_the_world_frame_and_sees_a_displaced_fragment() {
        let truth: Vec<Transform> = (0..5)
            .map(|k| {
                Transform::from_axis_angle(
                    [0.0, 0.0, 1.0],
                    0.3 * f64::from(k),
                    [f64::from(k), f64::from(k * k) * 0.1, 0.0],
                )
            })
            .collect();
        // The same trajectory in another world frame: no error.
        let g = Transform::from_axis_angle([1.0, 0.2, 0.0], 0.8, [100.0, -50.0, 3.0]);
        let moved: Vec<Transform> = truth.iter().map(|t| g * *t).collect();
        let e = trajectory_error(&moved, &truth).unwrap();
        assert!(e.ate_m < 1e-5 && e.rotation_rmse_deg < 1e-5, "{e:?}");
        // One fragment 10 cm off.
        let mut off = truth.clone();
        off[2].translation[0] += 0.1;
        let e = trajectory_error(&off, &truth).unwrap();
        assert!(e.ate_m > 0.02 && e.ate_m < 0.1, "{e:?}");
        assert!(trajectory_error(&off[..2], &truth).is_none());
    }
    use super::*;

    #[test]
    fn errors_and_recall() {
        let truth = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.3, [1.0, 0.0, 0.0]);
        let est = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.3 + 5f64.to_radians(), [1.0, 0.1, 0.0]);
        let e = pose_error(&est, &truth);
        assert!((e.rotation_deg - 5.0).abs() < 1e-9);
        assert!((e.translation_m - 0.1).abs() < 1e-12);
        assert!(e.success(15.0, 0.3) && !e.success(4.9, 0.3) && !e.success(15.0, 0.05));
        let s = summarize(&[(e, true), (e, false)]);
        assert_eq!(s.successes, 1);
        assert!((s.recall - 0.5).abs() < 1e-12);
        assert!((s.mean_re_deg.unwrap() - 5.0).abs() < 1e-9);
    }
}
