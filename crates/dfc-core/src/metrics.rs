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

#[cfg(test)]
mod tests {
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
