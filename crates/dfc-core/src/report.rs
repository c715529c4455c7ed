//! The output schema: what a registration and a multiway registration report, as serde types.
//!
//! `dfc register --json`, every `dfc eval --json` pair line, `dfc solve --json` and the Python
//! `Registration.to_dict()` write a [`RegistrationReport`]; `dfc multiway --json` and
//! `Multiway.to_dict()` write a [`MultiwayReport`]; `dfc refine` and `dfc evaluate` write a
//! [`RefineReport`] and an [`EvaluationReport`] ([`local`]). One set of names for one set of things:
//! lengths end in `_m`, angles in `_deg`, times in `_ms` (or sit in an object named
//! `timings_ms`), counts begin with `num_`, and a 4x4 transform is 4 rows of 4 numbers, named
//! `a_from_b` by the frames it connects. Every report carries [`SCHEMA_VERSION`].
//!
//! Numbers are not rounded. A value that was not measured (a NaN in [`Registration`]) is `null`
//! (`None`), so that the JSON stays strict.

use serde::{Deserialize, Serialize};

use crate::cloud::Correspondences;
use crate::config::Method;
use crate::geometry::Transform;
use crate::metrics::supported_correspondences;
use crate::multiway::{EdgeStatus, Multiway, MultiwayTimings};
use crate::pipeline::{Registration, Timings};

pub mod local;
pub use local::{EvaluationReport, RefineReport, RefineTimingsReport};

/// The version of the output schema, in every report as `schema_version`. It changes when a
/// field is renamed, removed or changes meaning (a new field alone does not change it).
pub const SCHEMA_VERSION: u32 = 1;

/// A 4x4 homogeneous matrix, row-major: 4 rows of 4 numbers, the last row `[0, 0, 0, 1]`.
pub type Matrix4 = [[f64; 4]; 4];

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The schema of one registration's result (see the module documentation).
///
/// Fields, in the order they are written:
/// - `schema_version`: [`SCHEMA_VERSION`].
/// - `target_from_source`: the 4x4 transform `T` with `p_target = T * p_source`, metres.
/// - `verified`: whether it passed verification (enough inliers, an unambiguous winner,
///   non-degenerate geometry); `reason`: why not, `null` when verified.
/// - `method`: the solver that ran (`geometric`, `sc2`, `ransac` or `dfc`).
/// - `num_correspondences`: putative correspondences the solver saw; `num_inliers`: those within
///   the inlier threshold under the solver's transform; `inlier_ratio`: their ratio;
///   `runner_up_inliers`: the most correspondences another hypothesis explains outside the
///   winner's inliers (0 for RANSAC); `num_hypotheses`: hypotheses the solver scored;
///   `wide_search`: whether `sc2` searched a second time, wider (the answer is that search's);
///   `origin_m`: the working frame's origin, the correspondences being relative to it (zero
///   unless the clouds lie farther than 1 km from zero).
/// - `fitness`: fraction of the downsampled source points within the inlier threshold of the
///   target after alignment; `rmse_m`: their RMS distance; `overlap_inlier_ratio`: of the
///   correspondences whose source point lands within the threshold of the target cloud, the
///   fraction that lands within it of its own match. All three `null` without clouds
///   (`dfc solve`, `register_correspondences`).
/// - `voxel_size_m` (`null` without clouds), `voxel_auto` (whether it was chosen from the
///   clouds), `inlier_threshold_m` (tau).
/// - `num_source_points`, `num_target_points`: after downsampling (without clouds: the number of
///   correspondences).
/// - `solver_target_from_source`: the solver's transform before ICP; `icp_iterations`: ICP
///   iterations run (0 when refinement is off or skipped).
/// - `timings_ms`: wall time per stage, [`TimingsReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegistrationReport {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// `p_target = T * p_source`, metres.
    pub target_from_source: Matrix4,
    /// Whether the transform passed verification.
    pub verified: bool,
    /// Why it did not, when it did not.
    pub reason: Option<String>,
    /// The solver that ran.
    pub method: Method,
    /// Putative correspondences the solver saw.
    pub num_correspondences: usize,
    /// Correspondences within the inlier threshold under the solver's transform.
    pub num_inliers: usize,
    /// `num_inliers / num_correspondences` (0 without correspondences).
    pub inlier_ratio: f64,
    /// The most correspondences another hypothesis explains outside the winner's inliers.
    pub runner_up_inliers: usize,
    /// Hypotheses the solver scored.
    pub num_hypotheses: usize,
    /// Whether the second-order solver searched a second time, wider (its answer is reported).
    pub wide_search: bool,
    /// The working frame's origin, metres: the correspondences are relative to it (zero unless
    /// the clouds lie far from zero).
    pub origin_m: [f64; 3],
    /// Fraction of the downsampled source points within the inlier threshold of the target
    /// after alignment (`None` without clouds).
    pub fitness: Option<f64>,
    /// RMS distance of those points to their nearest target points, metres (`None` without
    /// clouds).
    pub rmse_m: Option<f64>,
    /// Of the correspondences whose source point lands within the inlier threshold of the target
    /// cloud, the fraction within it of its own match (`None` without clouds).
    pub overlap_inlier_ratio: Option<f64>,
    /// The voxel size used, metres (`None` without clouds).
    pub voxel_size_m: Option<f64>,
    /// Whether that voxel size was chosen from the clouds.
    pub voxel_auto: bool,
    /// The inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Source points after downsampling.
    pub num_source_points: usize,
    /// Target points after downsampling.
    pub num_target_points: usize,
    /// The solver's transform before ICP.
    pub solver_target_from_source: Matrix4,
    /// ICP iterations run.
    pub icp_iterations: usize,
    /// Wall time per stage.
    pub timings_ms: TimingsReport,
}

/// Wall time per stage of a registration, milliseconds (the object `timings_ms`): `load`
/// (reading the files; written by the CLI only), `downsample`, `normals`, `features`,
/// `matching`, `network` and `model_load` (method `dfc`; 0 otherwise), `solver` (the robust
/// solver and verification), `refine` (ICP), `total` (the registration, `load` excluded).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TimingsReport {
    /// Reading the input files (the CLI's; absent elsewhere).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load: Option<f64>,
    /// Validation, voxel choice and downsampling.
    pub downsample: f64,
    /// Normal estimation.
    pub normals: f64,
    /// FPFH.
    pub features: f64,
    /// Descriptor matching.
    pub matching: f64,
    /// The DFC network's forward pass.
    pub network: f64,
    /// Loading the network's model (its first use in the process).
    pub model_load: f64,
    /// The robust solver, verification included.
    pub solver: f64,
    /// ICP.
    pub refine: f64,
    /// Everything but `load`.
    pub total: f64,
}

impl TimingsReport {
    /// The report of `t`, with `load_ms` (the time to read the inputs) if the caller has one.
    #[must_use]
    pub fn new(t: &Timings, load_ms: Option<f64>) -> Self {
        Self {
            load: load_ms,
            downsample: t.downsample_ms,
            normals: t.normals_ms,
            features: t.features_ms,
            matching: t.matching_ms,
            network: t.network_ms,
            model_load: t.model_load_ms,
            solver: t.solver_ms,
            refine: t.refine_ms,
            total: t.total_ms,
        }
    }

    /// Back to the pipeline's timings (`load` dropped).
    #[must_use]
    pub fn to_timings(&self) -> Timings {
        Timings {
            downsample_ms: self.downsample,
            normals_ms: self.normals,
            features_ms: self.features,
            matching_ms: self.matching,
            network_ms: self.network,
            model_load_ms: self.model_load,
            solver_ms: self.solver,
            refine_ms: self.refine,
            total_ms: self.total,
        }
    }
}

impl RegistrationReport {
    /// The report of `r`; `load_ms` is the time the caller took to read the inputs, if any.
    #[must_use]
    pub fn new(r: &Registration, load_ms: Option<f64>) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            target_from_source: r.target_from_source.to_matrix(),
            verified: r.verified,
            reason: r.reason.clone(),
            method: r.method,
            num_correspondences: r.num_correspondences,
            num_inliers: r.num_inliers,
            inlier_ratio: r.inlier_ratio,
            runner_up_inliers: r.runner_up_inliers,
            num_hypotheses: r.num_hypotheses,
            wide_search: r.wide_search,
            origin_m: r.origin_m,
            fitness: finite(r.fitness),
            rmse_m: finite(r.rmse_m),
            overlap_inlier_ratio: finite(r.overlap_inlier_ratio),
            voxel_size_m: finite(r.voxel_size_m),
            voxel_auto: r.voxel_auto,
            inlier_threshold_m: r.inlier_threshold_m,
            num_source_points: r.num_source_points,
            num_target_points: r.num_target_points,
            solver_target_from_source: r.solver_target_from_source.to_matrix(),
            icp_iterations: r.icp_iterations,
            timings_ms: TimingsReport::new(&r.timings, load_ms),
        }
    }

    /// The registration this report describes, with the per-correspondence data the report
    /// leaves out (`None` fields become NaN; `timings_ms.load` is dropped).
    #[must_use]
    pub fn into_registration(self, inlier_mask: Vec<bool>, correspondences: Correspondences) -> Registration {
        let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
        Registration {
            target_from_source: Transform::from_matrix(&self.target_from_source),
            verified: self.verified,
            reason: self.reason,
            fitness: nan(self.fitness),
            rmse_m: nan(self.rmse_m),
            overlap_inlier_ratio: nan(self.overlap_inlier_ratio),
            num_correspondences: self.num_correspondences,
            num_inliers: self.num_inliers,
            inlier_ratio: self.inlier_ratio,
            voxel_size_m: nan(self.voxel_size_m),
            voxel_auto: self.voxel_auto,
            inlier_threshold_m: self.inlier_threshold_m,
            method: self.method,
            num_source_points: self.num_source_points,
            num_target_points: self.num_target_points,
            solver_target_from_source: Transform::from_matrix(&self.solver_target_from_source),
            icp_iterations: self.icp_iterations,
            num_hypotheses: self.num_hypotheses,
            runner_up_inliers: self.runner_up_inliers,
            wide_search: self.wide_search,
            origin_m: self.origin_m,
            inlier_mask,
            correspondences,
            timings: self.timings_ms.to_timings(),
        }
    }
}

/// A registration against a known transform (the object `gt`): `re_deg` (rotation error,
/// degrees), `te_m` (translation error, metres), `num_inliers` (the correspondences within the
/// inlier threshold under the known transform: what the front end gave the solver).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthReport {
    /// Rotation error, degrees: `acos((trace(R_est^T R_gt) - 1) / 2)`.
    pub re_deg: f64,
    /// Translation error, metres: `|t_est - t_gt|` (in the working frame, see
    /// [`Registration::error_against`]).
    pub te_m: f64,
    /// Correspondences within the inlier threshold under the known transform.
    pub num_inliers: usize,
}

impl GroundTruthReport {
    /// `r` against the known `target_from_source`.
    #[must_use]
    pub fn new(r: &Registration, truth: &Transform) -> Self {
        let e = r.error_against(truth);
        Self {
            re_deg: e.rotation_deg,
            te_m: e.translation_m,
            // The correspondences are in the working frame.
            num_inliers: supported_correspondences(
                &r.correspondences,
                &truth.relative_to(r.origin_m),
                r.inlier_threshold_m,
            ),
        }
    }
}

/// The schema of a multiway registration's result: `schema_version`, `fragments`
/// ([`FragmentReport`], in input order), `edges` ([`EdgeRecord`], every pair tried), the counts
/// `pairs` (pairs tried), `verified`, `inconsistent`, `pruned` and `kept` (edges by outcome),
/// `unregistered` (the names of the fragments not connected to the first by trusted pairs),
/// `voxel_size_m`, `inlier_threshold_m`, `graph_iterations` (Levenberg-Marquardt iterations of
/// the pose-graph optimisations) and `timings_ms` ([`MultiwayTimingsReport`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MultiwayReport {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Per fragment, in input order.
    pub fragments: Vec<FragmentReport>,
    /// Every pair tried.
    pub edges: Vec<EdgeRecord>,
    /// Pairs tried.
    pub pairs: usize,
    /// Pairs whose registration verified.
    pub verified: usize,
    /// Verified pairs dropped by the cycle-consistency test.
    pub inconsistent: usize,
    /// Edges pruned by the pose graph's line process.
    pub pruned: usize,
    /// Edges of the final pose graph.
    pub kept: usize,
    /// Names of the fragments not connected to the first by trusted pairs.
    pub unregistered: Vec<String>,
    /// The voxel size used for every fragment, metres.
    pub voxel_size_m: f64,
    /// The inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Levenberg-Marquardt iterations, all optimisations together.
    pub graph_iterations: usize,
    /// Wall time per stage.
    pub timings_ms: MultiwayTimingsReport,
}

/// One fragment of a multiway registration: `name`, `cloud` (its file; written by the CLI
/// only), `registered` (connected to the first fragment by trusted pairs), `guessed` (not
/// registered, its pose chained from its best-supported untrusted pair), `world_from_fragment`
/// (4x4, `p_world = T * p_fragment`; the identity for the first fragment and for one no pair
/// reaches).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FragmentReport {
    /// The fragment's label.
    pub name: String,
    /// Its file (the CLI's; absent elsewhere).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloud: Option<String>,
    /// Whether trusted pairs connect it to the first fragment.
    pub registered: bool,
    /// Whether its pose is a guess through an untrusted pair.
    pub guessed: bool,
    /// `p_world = T * p_fragment`, metres.
    pub world_from_fragment: Matrix4,
}

/// One pair of a multiway registration, with the names of [`RegistrationReport`] for what the
/// two share: `target` and `source` (fragment names; target before source in input order),
/// `target_from_source` (the pairwise 4x4), `verified`, `reason`, `num_inliers`, `fitness`,
/// then `status` (`unverified`, `inconsistent`, `pruned` or `kept`) and `weight` (the final
/// line-process weight, `null` outside the pose graph).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeRecord {
    /// The target fragment's name.
    pub target: String,
    /// The source fragment's name.
    pub source: String,
    /// The pairwise `target_from_source`.
    pub target_from_source: Matrix4,
    /// Whether the pairwise registration verified.
    pub verified: bool,
    /// Why it did not.
    pub reason: Option<String>,
    /// Its inlier correspondences.
    pub num_inliers: usize,
    /// Its fitness.
    pub fitness: f64,
    /// What the multiway stages made of it.
    pub status: EdgeStatus,
    /// Its final line-process weight.
    pub weight: Option<f64>,
}

/// Wall time per multiway stage, milliseconds (the object `timings_ms`): `load` (reading the
/// files; written by the CLI only), `describe`, `pairwise`, `graph` (edge selection and the pose
/// graph), `optimize` (of `graph`, the optimisations alone), `refine`, `total` (`load`
/// excluded).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MultiwayTimingsReport {
    /// Reading the input files (the CLI's; absent elsewhere).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load: Option<f64>,
    /// Describing every fragment.
    pub describe: f64,
    /// Registering every pair.
    pub pairwise: f64,
    /// Edge selection, information matrices and the pose graph.
    pub graph: f64,
    /// Of `graph`, the Levenberg-Marquardt optimisations alone.
    pub optimize: f64,
    /// The final refinement.
    pub refine: f64,
    /// Everything but `load`.
    pub total: f64,
}

impl MultiwayTimingsReport {
    /// The report of `t`, with `load_ms` if the caller has one.
    #[must_use]
    pub fn new(t: &MultiwayTimings, load_ms: Option<f64>) -> Self {
        Self {
            load: load_ms,
            describe: t.describe_ms,
            pairwise: t.pairwise_ms,
            graph: t.graph_ms,
            optimize: t.optimize_ms,
            refine: t.refine_ms,
            total: t.total_ms,
        }
    }
}

impl MultiwayReport {
    /// The report of `m`, whose fragments are labelled `names` (a missing label reads
    /// `fragment K`); `clouds`, if given, names each fragment's file; `load_ms` is the time the
    /// caller took to read them, if any.
    #[must_use]
    pub fn new(m: &Multiway, names: &[String], clouds: Option<&[String]>, load_ms: Option<f64>) -> Self {
        let name = |k: usize| names.get(k).cloned().unwrap_or_else(|| format!("fragment {k}"));
        let count = |s: EdgeStatus| m.edges.iter().filter(|e| e.status == s).count();
        let fragments = (0..m.world_from_fragment.len())
            .map(|k| FragmentReport {
                name: name(k),
                cloud: clouds.and_then(|c| c.get(k).cloned()),
                registered: m.registered.get(k).copied().unwrap_or(false),
                guessed: m.guessed.get(k).copied().unwrap_or(false),
                world_from_fragment: m.world_from_fragment[k].to_matrix(),
            })
            .collect::<Vec<_>>();
        let edges = m
            .edges
            .iter()
            .map(|e| EdgeRecord {
                target: name(e.target),
                source: name(e.source),
                target_from_source: e.target_from_source.to_matrix(),
                verified: e.verified,
                reason: e.reason.clone(),
                num_inliers: e.num_inliers,
                fitness: e.fitness,
                status: e.status,
                weight: e.weight,
            })
            .collect();
        Self {
            schema_version: SCHEMA_VERSION,
            unregistered: fragments.iter().filter(|f| !f.registered).map(|f| f.name.clone()).collect(),
            fragments,
            edges,
            pairs: m.edges.len(),
            verified: m.edges.iter().filter(|e| e.verified).count(),
            inconsistent: count(EdgeStatus::Inconsistent),
            pruned: count(EdgeStatus::Pruned),
            kept: count(EdgeStatus::Kept),
            voxel_size_m: m.voxel_size_m,
            inlier_threshold_m: m.inlier_threshold_m,
            graph_iterations: m.graph_iterations,
            timings_ms: MultiwayTimingsReport::new(&m.timings, load_ms),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Registrar;
    use crate::config::Config;

    fn corr() -> Correspondences {
        let source: Vec<[f32; 3]> = (0..40u8)
            .map(|i| {
                let f = f32::from(i);
                [(f * 0.37).sin(), (f * 0.71).cos(), f * 0.05]
            })
            .collect();
        let target = source.iter().map(|p| [p[0] + 0.5, p[1], p[2] - 0.25]).collect();
        let n = source.len() as u32;
        Correspondences { source, target, source_index: (0..n).collect(), target_index: (0..n).collect() }
    }

    #[test]
    fn a_registration_round_trips_through_its_report() {
        let registrar = Registrar::new(Config::default()).unwrap();
        let r = registrar.register_correspondences(corr(), 0.05).unwrap();
        assert!(r.verified, "{:?}", r.reason);
        let v = serde_json::to_value(RegistrationReport::new(&r, None)).unwrap();
        // Not measured without clouds: null, so the JSON stays strict.
        assert!(v["fitness"].is_null() && v["voxel_size_m"].is_null(), "{v}");
        assert_eq!(v["schema_version"], SCHEMA_VERSION);
        assert_eq!(v["method"], r.method.name());
        assert!(v["timings_ms"].get("load").is_none(), "{v}");
        assert_eq!(v, serde_json::to_value(&r).unwrap(), "Registration serialises as its report");
        let back: RegistrationReport = serde_json::from_value(v).unwrap();
        let back = back.into_registration(r.inlier_mask.clone(), r.correspondences.clone());
        assert_eq!(back.target_from_source, r.target_from_source);
        assert_eq!((back.num_inliers, back.timings), (r.num_inliers, r.timings));
        assert!(back.fitness.is_nan() && back.voxel_size_m.is_nan());
    }

    #[test]
    fn timings_keep_their_load_only_when_given() {
        let t = Timings { total_ms: 2.5, ..Timings::default() };
        let v = serde_json::to_value(TimingsReport::new(&t, Some(1.25))).unwrap();
        assert_eq!(v["load"], 1.25);
        assert_eq!(v["total"], 2.5);
        assert_eq!(TimingsReport::new(&t, Some(1.25)).to_timings(), t);
    }
}
