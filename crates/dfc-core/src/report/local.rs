//! The output schema of local registration ([`crate::local`]): [`RefineReport`] (`dfc refine
//! --json`, `Refinement.to_dict()`) and [`EvaluationReport`] (`dfc evaluate --json`,
//! `Evaluation.to_dict()`), with the names of [`super::RegistrationReport`] for what they share.

use serde::{Deserialize, Serialize};

use super::{Matrix4, SCHEMA_VERSION};
use crate::geometry::Transform;
use crate::local::{Evaluation, Matrix6, RefineMethod, RefineTimings, Refinement};

/// The schema of a pose's evaluation ([`crate::local::evaluate`]), fields in the order written:
/// - `schema_version`: [`SCHEMA_VERSION`].
/// - `target_from_source`: the 4x4 pose measured, `p_target = T * p_source`, metres.
/// - `threshold_m`: pairs are closer than this.
/// - `fitness`: `num_correspondences / num_source_points`; `inlier_rmse_m`: the RMS distance of
///   the pairs (0 without pairs); `num_correspondences`: source points with a target point
///   closer than the threshold.
/// - `num_source_points`, `num_target_points`: the clouds' points.
/// - `information_matrix`: 6 rows of 6, `sum G^T G` over the pairs' target points `q`,
///   `G = [-[q]x | I]`, twists `[omega; v]` (`Open3D`'s `get_information_matrix_from_point_clouds`),
///   about the clouds' origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationReport {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The pose measured.
    pub target_from_source: Matrix4,
    /// The pairing threshold, metres.
    pub threshold_m: f64,
    /// Paired fraction of the source points.
    pub fitness: f64,
    /// RMS distance of the pairs, metres.
    pub inlier_rmse_m: f64,
    /// Source points paired.
    pub num_correspondences: usize,
    /// Source points.
    pub num_source_points: usize,
    /// Target points.
    pub num_target_points: usize,
    /// The 6x6 information matrix.
    pub information_matrix: Matrix6,
}

impl EvaluationReport {
    /// The report of `e`.
    #[must_use]
    pub fn new(e: &Evaluation) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            target_from_source: e.target_from_source.to_matrix(),
            threshold_m: e.threshold_m,
            fitness: e.fitness,
            inlier_rmse_m: e.inlier_rmse_m,
            num_correspondences: e.num_correspondences,
            num_source_points: e.num_source_points,
            num_target_points: e.num_target_points,
            information_matrix: e.information,
        }
    }

    /// The evaluation this report describes.
    #[must_use]
    pub fn to_evaluation(&self) -> Evaluation {
        Evaluation {
            target_from_source: Transform::from_matrix(&self.target_from_source),
            threshold_m: self.threshold_m,
            fitness: self.fitness,
            inlier_rmse_m: self.inlier_rmse_m,
            num_correspondences: self.num_correspondences,
            num_source_points: self.num_source_points,
            num_target_points: self.num_target_points,
            information: self.information_matrix,
        }
    }
}

/// Wall time per stage of a refinement, milliseconds (the object `timings_ms`): `load` (reading
/// the files; written by the CLI only), `downsample` (validation, the working frame,
/// downsampling), `normals` (k-d trees, normals or covariances), `refine` (the iterations),
/// `evaluate` (measuring the result), `total` (`load` excluded).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RefineTimingsReport {
    /// Reading the input files (the CLI's; absent elsewhere).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load: Option<f64>,
    /// Validation, the working frame and downsampling.
    pub downsample: f64,
    /// The k-d trees, normals or covariances.
    pub normals: f64,
    /// The iterations.
    pub refine: f64,
    /// The evaluation of the result.
    pub evaluate: f64,
    /// Everything but `load`.
    pub total: f64,
}

/// The schema of a refinement ([`crate::local::refine`]), fields in the order written:
/// - `schema_version`: [`SCHEMA_VERSION`].
/// - `target_from_source`: the refined 4x4 pose, `p_target = T * p_source`, metres;
///   `init_target_from_source`: the pose it started from.
/// - `method`: `point_to_point`, `point_to_plane` or `gicp`.
/// - `converged`: whether an update fell below the tolerances within the iteration limit;
///   `iterations`: iterations run.
/// - `fitness`, `inlier_rmse_m`, `num_correspondences`, `information_matrix`: the refined pose
///   evaluated ([`EvaluationReport`]) on the clouds it was refined on, at `threshold_m`.
/// - `threshold_m`: the pairing threshold; `threshold_auto`: whether it was chosen from the
///   clouds; `voxel_size_m`: the downsampling voxel (`null`: the clouds as given).
/// - `num_source_points`, `num_target_points`: after downsampling.
/// - `origin_m`: the working frame's origin (zero unless the clouds lie far from zero).
/// - `timings_ms`: [`RefineTimingsReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefineReport {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The refined pose.
    pub target_from_source: Matrix4,
    /// The initial pose.
    pub init_target_from_source: Matrix4,
    /// The metric.
    pub method: RefineMethod,
    /// Whether it converged.
    pub converged: bool,
    /// Iterations run.
    pub iterations: usize,
    /// Paired fraction of the source points under the refined pose.
    pub fitness: f64,
    /// RMS distance of those pairs, metres.
    pub inlier_rmse_m: f64,
    /// Source points paired.
    pub num_correspondences: usize,
    /// The pairing threshold, metres.
    pub threshold_m: f64,
    /// Whether it was chosen from the clouds.
    pub threshold_auto: bool,
    /// The downsampling voxel, metres (`None`: none).
    pub voxel_size_m: Option<f64>,
    /// Source points (after downsampling).
    pub num_source_points: usize,
    /// Target points (after downsampling).
    pub num_target_points: usize,
    /// The working frame's origin, metres.
    pub origin_m: [f64; 3],
    /// The 6x6 information matrix of the refined pose.
    pub information_matrix: Matrix6,
    /// Wall time per stage.
    pub timings_ms: RefineTimingsReport,
}

impl RefineReport {
    /// The report of `r`; `load_ms` is the time the caller took to read the inputs, if any.
    #[must_use]
    pub fn new(r: &Refinement, load_ms: Option<f64>) -> Self {
        let e = &r.evaluation;
        let t = &r.timings;
        Self {
            schema_version: SCHEMA_VERSION,
            target_from_source: r.target_from_source.to_matrix(),
            init_target_from_source: r.init_target_from_source.to_matrix(),
            method: r.method,
            converged: r.converged,
            iterations: r.iterations,
            fitness: e.fitness,
            inlier_rmse_m: e.inlier_rmse_m,
            num_correspondences: e.num_correspondences,
            threshold_m: r.threshold_m,
            threshold_auto: r.threshold_auto,
            voxel_size_m: r.voxel_size_m,
            num_source_points: e.num_source_points,
            num_target_points: e.num_target_points,
            origin_m: r.origin_m,
            information_matrix: e.information,
            timings_ms: RefineTimingsReport {
                load: load_ms,
                downsample: t.downsample_ms,
                normals: t.normals_ms,
                refine: t.refine_ms,
                evaluate: t.evaluate_ms,
                total: t.total_ms,
            },
        }
    }

    /// The refinement this report describes (`timings_ms.load` dropped).
    #[must_use]
    pub fn to_refinement(&self) -> Refinement {
        let t = &self.timings_ms;
        let target_from_source = Transform::from_matrix(&self.target_from_source);
        Refinement {
            target_from_source,
            init_target_from_source: Transform::from_matrix(&self.init_target_from_source),
            method: self.method,
            converged: self.converged,
            iterations: self.iterations,
            threshold_m: self.threshold_m,
            threshold_auto: self.threshold_auto,
            voxel_size_m: self.voxel_size_m,
            origin_m: self.origin_m,
            evaluation: Evaluation {
                target_from_source,
                threshold_m: self.threshold_m,
                fitness: self.fitness,
                inlier_rmse_m: self.inlier_rmse_m,
                num_correspondences: self.num_correspondences,
                num_source_points: self.num_source_points,
                num_target_points: self.num_target_points,
                information: self.information_matrix,
            },
            timings: RefineTimings {
                downsample_ms: t.downsample,
                normals_ms: t.normals,
                refine_ms: t.refine,
                evaluate_ms: t.evaluate,
                total_ms: t.total,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PointCloud;
    use crate::local::{RefineParams, evaluate, refine};

    fn cloud(shift: f32) -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let (a, b) = (i as f32 * 0.05, j as f32 * 0.05);
                let w = 0.05 * (5.0 * a).sin() * (4.0 * b).cos();
                pts.extend([[a + shift, b, w], [a + shift, w, b], [w + shift, a, b]]);
            }
        }
        PointCloud::new(pts)
    }

    #[test]
    fn reports_round_trip_and_use_the_schema_names() {
        let (s, t) = (cloud(0.01), cloud(0.0));
        let r = refine(&s, &t, &Transform::IDENTITY, &RefineParams::default()).unwrap();
        let v = serde_json::to_value(RefineReport::new(&r, None)).unwrap();
        assert_eq!(v["schema_version"], SCHEMA_VERSION);
        assert_eq!(v["method"], "point_to_plane");
        assert!(v["voxel_size_m"].is_null() && v["threshold_auto"] == true, "{v}");
        assert!(v["timings_ms"].get("load").is_none(), "{v}");
        assert_eq!(v["information_matrix"].as_array().unwrap().len(), 6);
        let back: RefineReport = serde_json::from_value(v).unwrap();
        assert_eq!(back.to_refinement(), r);

        let e = evaluate(&s, &t, &r.target_from_source, 0.05).unwrap();
        let v = serde_json::to_value(EvaluationReport::new(&e)).unwrap();
        assert_eq!(v["num_source_points"], s.len());
        let back: EvaluationReport = serde_json::from_value(v).unwrap();
        assert_eq!(back.to_evaluation(), e);
    }
}
