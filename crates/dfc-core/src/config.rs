//! The registration configuration: one serde struct, sections in pipeline order, every field with
//! its meaning, unit and default. Round-trips through TOML (and JSON).
//!
//! Lengths that scale with the data are given in voxels (`*_voxels`) and turned into metres with
//! the voxel size in use; the few absolute lengths end in `_m`.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::NormalOrientation;
use crate::refine::IcpMethod;

/// The whole configuration of a [`crate::Registrar`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Seed of every random choice (correspondence subsampling, RANSAC). Default 0.
    pub seed: u64,
    /// Downsampling.
    pub preprocess: PreprocessConfig,
    /// Normals and FPFH.
    pub features: FeatureConfig,
    /// Descriptor matching.
    pub matching: MatchingConfig,
    /// The robust estimator.
    pub solver: SolverConfig,
    /// Deciding whether the result can be trusted.
    pub verify: VerifyConfig,
    /// ICP refinement.
    pub refine: RefineConfig,
    /// The DFC network (method `dfc` only).
    pub model: ModelConfig,
    /// Multiway registration.
    pub multiway: MultiwayConfig,
}

/// Downsampling settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PreprocessConfig {
    /// Voxel edge, metres. `None` (default): chosen from the clouds so that the larger one keeps
    /// about `auto_voxel_target_points` points, and reported in the result.
    pub voxel_size_m: Option<f64>,
    /// Target point count after downsampling when the voxel is chosen automatically. Default 20000.
    pub auto_voxel_target_points: usize,
    /// Fewest points a cloud may have after downsampling. Default 30.
    pub min_points: usize,
}

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self { voxel_size_m: None, auto_voxel_target_points: 20_000, min_points: 30 }
    }
}

/// Normal and FPFH settings (the 3DMatch protocol's by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureConfig {
    /// Normal estimation radius, voxels. Default 2.
    pub normal_radius_voxels: f64,
    /// Most neighbours for a normal. Default 30.
    pub normal_max_neighbors: usize,
    /// How normals are oriented. Default: towards the cloud's centroid (rigid-invariant).
    pub normal_orientation: NormalOrientation,
    /// FPFH radius, voxels. Default 5.
    pub fpfh_radius_voxels: f64,
    /// Most neighbours for FPFH. Default 100.
    pub fpfh_max_neighbors: usize,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            normal_radius_voxels: 2.0,
            normal_max_neighbors: 30,
            normal_orientation: NormalOrientation::TowardsCentroid,
            fpfh_radius_voxels: 5.0,
            fpfh_max_neighbors: 100,
        }
    }
}

/// Descriptor-matching settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MatchingConfig {
    /// Keep only mutual nearest neighbours. Default false.
    pub mutual: bool,
    /// At most this many correspondences, chosen by `selection`. Default 5000.
    pub max_correspondences: usize,
    /// Match in both directions (every source descriptor to its nearest target descriptor and
    /// every target descriptor to its nearest source descriptor) and keep the union. Default false.
    pub both_directions: bool,
    /// How the cap chooses: `random` (a seeded uniform subsample) or `ratio` (the lowest
    /// nearest / second-nearest descriptor distance ratios). Default `random`.
    pub selection: crate::matching::Selection,
}

impl Default for MatchingConfig {
    fn default() -> Self {
        Self {
            mutual: false,
            max_correspondences: 5000,
            both_directions: false,
            selection: crate::matching::Selection::Random,
        }
    }
}

impl MatchingConfig {
    /// The matcher's options for these settings and the pipeline's `seed`.
    #[must_use]
    pub fn options(&self, seed: u64) -> crate::matching::MatchOptions {
        crate::matching::MatchOptions {
            mutual: self.mutual,
            max_correspondences: self.max_correspondences,
            seed,
            both_directions: self.both_directions,
            selection: self.selection,
        }
    }
}

/// Which robust estimator runs on the correspondences.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The learning-free consistency solver (seeds, local consistency, weighted SVD).
    Geometric,
    /// RANSAC on correspondences.
    Ransac,
    /// The second-order consistency solver for low-overlap pairs (SC2-PCR's compatibility on
    /// the same seeds / local sets / weighted SVD skeleton; see `solver::sc2`). The default: it
    /// registers the most pairs on every visible set (BENCHMARKS.md).
    #[default]
    Sc2,
    /// Deep feature consistency: the trained network's confidences and features, then deep
    /// feature matching (needs a model and the ONNX Runtime library, see [`ModelConfig`]).
    Dfc,
}

impl Method {
    /// Every method, in the order error messages list them.
    pub const ALL: [Self; 4] = [Self::Geometric, Self::Sc2, Self::Ransac, Self::Dfc];

    /// The method's name as the CLI, the config file and the Python `method=` spell it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Geometric => "geometric",
            Self::Ransac => "ransac",
            Self::Sc2 => "sc2",
            Self::Dfc => "dfc",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = Error;

    /// The method named `s`, spelled exactly as [`Method::name`] gives it.
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            Error::Config(format!(
                "unknown method `{s}` (expected {})",
                one_of(Self::ALL.map(Self::name), '`')
            ))
        })
    }
}

/// `names` as a list for a message, each quoted with `quote`: "`a`, `b` or `c`".
#[must_use]
pub fn one_of<const N: usize>(names: [&str; N], quote: char) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("{quote}{n}{quote}")).collect();
    match quoted.split_last() {
        None => String::new(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// Robust-estimator settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverConfig {
    /// The estimator: `sc2`, `geometric`, `dfc` or `ransac`. Default `sc2`.
    pub method: Method,
    /// Consistency solver: seeds `N_S`. Default 200.
    pub num_seeds: usize,
    /// Consistency solver: correspondences per seed, k. Default 40.
    pub k: usize,
    /// Consistency solver: length-consistency scale sigma, in units of the inlier threshold. Default 1.
    pub sigma_tau: f64,
    /// Consistency solver: seed non-maximum-suppression radius, in units of the inlier threshold
    /// (0 disables it). Default 1.
    pub nms_radius_tau: f64,
    /// Consistency solver: power iterations for each principal vector. Default 20.
    pub power_iterations: usize,
    /// Consistency solver: reweighted refinement steps of the best hypothesis. Default 20.
    pub refine_iterations: usize,
    /// Consistency solver: seed scores (compatibility degrees) estimated from every n-th
    /// correspondence (n*n/stride pairs instead of n*n/2), then exact for the 3 x `num_seeds`
    /// best estimates (1: exact for all). Faster, but loses pairs (BENCHMARKS.md). Default 1.
    pub degree_stride: usize,
    /// Second-order solver: seed candidates (the highest first-order degrees) re-ranked by their
    /// second-order degree before seeds are chosen. Default 1000.
    pub sc2_candidates: usize,
    /// RANSAC: most samples. Default 100000.
    pub ransac_max_iterations: usize,
    /// RANSAC: early-stop confidence. Default 0.999.
    pub ransac_confidence: f64,
    /// RANSAC: edge-length similarity a sample needs. Default 0.9.
    pub ransac_edge_ratio: f64,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            method: Method::Sc2,
            num_seeds: 200,
            k: 40,
            sigma_tau: 1.0,
            nms_radius_tau: 1.0,
            power_iterations: 20,
            refine_iterations: 20,
            degree_stride: 1,
            sc2_candidates: 1000,
            ransac_max_iterations: 100_000,
            ransac_confidence: 0.999,
            ransac_edge_ratio: 0.9,
        }
    }
}

impl SolverConfig {
    /// The consistency solver's parameters at inlier threshold `tau_m`, with seed
    /// non-maximum suppression at `nms_radius_tau` thresholds.
    #[must_use]
    pub fn consistency_params(
        &self,
        tau_m: f64,
        nms_radius_tau: f64,
    ) -> crate::solver::consistency::ConsistencyParams {
        crate::solver::consistency::ConsistencyParams {
            num_seeds: self.num_seeds,
            k: self.k,
            sigma_m: self.sigma_tau * tau_m,
            nms_radius_m: nms_radius_tau * tau_m,
            inlier_threshold_m: tau_m,
            power_iterations: self.power_iterations,
            refine_iterations: self.refine_iterations,
            degree_stride: self.degree_stride,
        }
    }

    /// The second-order solver's parameters at inlier threshold `tau_m`.
    #[must_use]
    pub fn sc2_params(&self, tau_m: f64) -> crate::solver::sc2::Sc2Params {
        crate::solver::sc2::Sc2Params {
            num_seeds: self.num_seeds,
            k: self.k,
            sigma_m: self.sigma_tau * tau_m,
            nms_radius_m: self.nms_radius_tau * tau_m,
            inlier_threshold_m: tau_m,
            power_iterations: self.power_iterations,
            refine_iterations: self.refine_iterations,
            candidates: self.sc2_candidates,
        }
    }
}

/// Verification settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VerifyConfig {
    /// Inlier threshold tau, metres. `None` (default): 2 x the voxel size (0.10 m at the indoor
    /// 0.05 m voxel, 0.60 m at the outdoor 0.30 m voxel, as the paper).
    pub inlier_threshold_m: Option<f64>,
    /// Fewest inlier correspondences for a verified result. Default 12.
    pub min_inliers: usize,
    /// Largest ratio of the inliers of the best distinct runner-up pose to the winner's for a
    /// verified result (above it the correspondences support two answers about equally: a
    /// symmetric or repetitive scene, or a winner no clearer of chance than a second answer).
    /// Default 0.65, calibrated on the visible real and cropped-real sets (BENCHMARKS.md).
    pub max_runner_up_ratio: f64,
}

impl Default for VerifyConfig {
    fn default() -> Self {
        Self { inlier_threshold_m: None, min_inliers: 12, max_runner_up_ratio: 0.65 }
    }
}

/// Multiway registration (`dfc multiway`): the stages after pairwise registration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultiwayConfig {
    /// A triangle of edges is consistent when composing two of them moves the third fragment's
    /// points within this many inlier thresholds (RMS) of where the third edge puts them.
    pub triangle_tolerance_taus: f64,
    /// The line process's scale: an edge whose residual moves its overlap points by this many
    /// inlier thresholds (RMS) gets weight 1/4.
    pub line_process_taus: f64,
    /// Edges whose line-process weight ends below this are pruned (`Open3D`'s
    /// `edge_prune_threshold`).
    pub prune_weight: f64,
    /// Information matrices count the target points with a moved source point within this many
    /// voxels (`Open3D` uses 1.5).
    pub information_distance_voxels: f64,
    /// Levenberg-Marquardt iterations per optimisation, at most.
    pub max_iterations: usize,
    /// The final refinement: every kept edge re-measured by ICP between the fragments
    /// downsampled with this fraction of the voxel size, from the pose graph's relative pose,
    /// then the graph optimised once more (0: no refinement).
    pub refine_voxel_ratio: f64,
}

impl Default for MultiwayConfig {
    fn default() -> Self {
        Self {
            triangle_tolerance_taus: 3.0,
            line_process_taus: 1.0,
            prune_weight: 0.25,
            information_distance_voxels: 1.5,
            max_iterations: 100,
            refine_voxel_ratio: 0.5,
        }
    }
}

/// ICP refinement settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Run ICP after the solver. Default true.
    pub enabled: bool,
    /// Error metric. Default point-to-plane.
    pub method: IcpMethod,
    /// Pairs farther apart are ignored, voxels. Default 1.5.
    pub max_correspondence_distance_voxels: f64,
    /// Most ICP iterations. Default 30.
    pub max_iterations: usize,
    /// ICP stops when an update rotates by less than this, radians. Default 1e-6.
    pub tolerance_rad: f64,
    /// ... and translates by less than this, metres. Default 1e-6.
    pub tolerance_m: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            method: IcpMethod::PointToPlane,
            max_correspondence_distance_voxels: 1.5,
            max_iterations: 30,
            tolerance_rad: 1e-6,
            tolerance_m: 1e-6,
        }
    }
}

impl RefineConfig {
    /// ICP's parameters at voxel size `voxel_m`.
    #[must_use]
    pub fn params(&self, voxel_m: f64) -> crate::refine::IcpParams {
        crate::refine::IcpParams {
            method: self.method,
            max_correspondence_distance_m: self.max_correspondence_distance_voxels * voxel_m,
            max_iterations: self.max_iterations,
            tolerance_rad: self.tolerance_rad,
            tolerance_m: self.tolerance_m,
        }
    }
}

/// The DFC network and how deep feature matching uses it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    /// The ONNX model file. `None` (default): the shipped model for the data, `dfc_indoor.onnx`
    /// when the inlier threshold is under 0.3 m and `dfc_outdoor.onnx` otherwise, looked for in
    /// `DFC_MODEL_DIR`, next to the executable (and its `models/` folder), the repository's
    /// `models/`, and the Python package's `models/`.
    pub path: Option<std::path::PathBuf>,
    /// The ONNX Runtime shared library (a file or a folder). `None` (default): searched (see
    /// [`crate::model::find_onnxruntime`]).
    pub onnxruntime_path: Option<std::path::PathBuf>,
    /// ONNX Runtime intra-op threads; 0 (default): all cores.
    pub threads: usize,
    /// How each seed's consistency matrix becomes weights. Default power iteration.
    pub weighting: crate::solver::dfm::Weighting,
    /// Feature-consistency scale sigma on unit features (`e = max(0, 1 - d^2 / sigma^2)`). Default 1.
    pub feature_sigma: f64,
    /// Spatial non-maximum suppression of the network's seeds, in units of the inlier threshold
    /// (0: none, the paper's one-shot top-N_S). Default 0.
    pub seed_nms_radius_tau: f64,
    /// Where each seed's local set and consistency come from: `feature` (the paper: its k
    /// nearest in the network's feature space, feature consistency), `spatial` (the learning-free
    /// solver's spatial compatibility, with the network's seeds) or `both` (default: both
    /// hypotheses per seed, verified together; see ARCHITECTURE.md).
    pub local_sets: LocalSets,
}

/// Where a seed's local set comes from under method `dfc` (see [`ModelConfig::local_sets`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LocalSets {
    /// Nearest neighbours in feature space, feature consistency (deep feature matching).
    Feature,
    /// Spatial compatibility (the learning-free solver's), seeds from the network.
    Spatial,
    /// Both, from the same seeds: the verified hypothesis with more inliers (ties: feature).
    #[default]
    Both,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            path: None,
            onnxruntime_path: None,
            threads: 0,
            weighting: crate::solver::dfm::Weighting::Power,
            feature_sigma: 1.0,
            seed_nms_radius_tau: 0.0,
            local_sets: LocalSets::Both,
        }
    }
}

/// A built-in starting configuration for a kind of data (see [`Config::preset`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// RGB-D fragments: voxel 0.05 m, tau 0.10 m.
    Indoor,
    /// LiDAR sweeps: voxel 0.30 m, tau 0.60 m.
    Outdoor,
    /// Small scanned objects: voxel chosen from the clouds for about 5000 points, tau 2 voxels.
    Object,
}

impl Preset {
    /// Every preset, in the order error messages list them.
    pub const ALL: [Self; 3] = [Self::Indoor, Self::Outdoor, Self::Object];

    /// The preset's name as the CLI and the Python `preset=` spell it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Indoor => "indoor",
            Self::Outdoor => "outdoor",
            Self::Object => "object",
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = Error;

    /// The preset named `s`, spelled exactly as [`Preset::name`] gives it.
    fn from_str(s: &str) -> Result<Self> {
        Self::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| {
            Error::Config(format!(
                "unknown preset `{s}` (expected one of {})",
                Self::ALL.map(Self::name).join(", ")
            ))
        })
    }
}

impl Config {
    /// The configuration of a built-in [`Preset`]: the defaults with the preset's voxel size and
    /// inlier threshold (for [`Preset::Object`], the automatic voxel's target point count).
    #[must_use]
    pub fn preset(preset: Preset) -> Self {
        let mut c = Self::default();
        match preset {
            Preset::Indoor => {
                c.preprocess.voxel_size_m = Some(0.05);
                c.verify.inlier_threshold_m = Some(0.10);
            }
            Preset::Outdoor => {
                c.preprocess.voxel_size_m = Some(0.30);
                c.verify.inlier_threshold_m = Some(0.60);
            }
            Preset::Object => {
                c.preprocess.auto_voxel_target_points = 5000;
            }
        }
        c
    }

    /// Parses a TOML document; missing fields take their defaults, unknown fields are errors.
    ///
    /// # Errors
    /// [`Error::Config`] with the parser's message.
    pub fn from_toml(text: &str) -> Result<Self> {
        let c: Self = toml::from_str(text).map_err(|e| Error::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// The configuration as TOML.
    ///
    /// # Errors
    /// [`Error::Config`] if serialisation fails (it does not for valid configs).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|e| Error::Config(e.to_string()))
    }

    /// Checks every value's range.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::Config(format!("`{name}` must be a positive number, got {v}")))
            }
        };
        if let Some(v) = self.preprocess.voxel_size_m {
            positive("preprocess.voxel_size_m", v)?;
        }
        if let Some(v) = self.verify.inlier_threshold_m {
            positive("verify.inlier_threshold_m", v)?;
        }
        positive("features.normal_radius_voxels", self.features.normal_radius_voxels)?;
        positive("features.fpfh_radius_voxels", self.features.fpfh_radius_voxels)?;
        positive("solver.sigma_tau", self.solver.sigma_tau)?;
        positive("model.feature_sigma", self.model.feature_sigma)?;
        positive(
            "refine.max_correspondence_distance_voxels",
            self.refine.max_correspondence_distance_voxels,
        )?;
        if !(self.solver.nms_radius_tau.is_finite() && self.solver.nms_radius_tau >= 0.0) {
            return Err(Error::Config("`solver.nms_radius_tau` must be >= 0".into()));
        }
        if !(self.model.seed_nms_radius_tau.is_finite() && self.model.seed_nms_radius_tau >= 0.0) {
            return Err(Error::Config("`model.seed_nms_radius_tau` must be >= 0".into()));
        }
        if !(0.0..=1.0).contains(&self.verify.max_runner_up_ratio) {
            return Err(Error::Config("`verify.max_runner_up_ratio` must be in [0, 1]".into()));
        }
        if !(0.0..1.0).contains(&self.solver.ransac_confidence) {
            return Err(Error::Config("`solver.ransac_confidence` must be in [0, 1)".into()));
        }
        if !(0.0..=1.0).contains(&self.solver.ransac_edge_ratio) {
            return Err(Error::Config("`solver.ransac_edge_ratio` must be in [0, 1]".into()));
        }
        for (name, v) in [
            ("preprocess.auto_voxel_target_points", self.preprocess.auto_voxel_target_points),
            ("features.normal_max_neighbors", self.features.normal_max_neighbors),
            ("features.fpfh_max_neighbors", self.features.fpfh_max_neighbors),
            ("matching.max_correspondences", self.matching.max_correspondences),
            ("solver.num_seeds", self.solver.num_seeds),
            ("solver.k", self.solver.k),
            ("solver.degree_stride", self.solver.degree_stride),
            ("solver.sc2_candidates", self.solver.sc2_candidates),
        ] {
            if v == 0 {
                return Err(Error::Config(format!("`{name}` must be at least 1")));
            }
        }
        if self.preprocess.min_points < 3 {
            return Err(Error::Config("`preprocess.min_points` must be at least 3".into()));
        }
        // Upper bounds: every count below sizes an allocation or a loop, so an unchecked user
        // number could abort the process or run for hours.
        for (name, v, max) in [
            ("preprocess.auto_voxel_target_points", self.preprocess.auto_voxel_target_points, 100_000_000),
            ("preprocess.min_points", self.preprocess.min_points, 100_000_000),
            ("features.normal_max_neighbors", self.features.normal_max_neighbors, MAX_NEIGHBORS),
            ("features.fpfh_max_neighbors", self.features.fpfh_max_neighbors, MAX_NEIGHBORS),
            ("matching.max_correspondences", self.matching.max_correspondences, 10_000_000),
            ("solver.num_seeds", self.solver.num_seeds, 100_000),
            ("solver.k", self.solver.k, 10_000),
            ("solver.power_iterations", self.solver.power_iterations, 10_000),
            ("solver.refine_iterations", self.solver.refine_iterations, 10_000),
            ("solver.degree_stride", self.solver.degree_stride, 1_000_000),
            ("solver.sc2_candidates", self.solver.sc2_candidates, 10_000_000),
            ("solver.ransac_max_iterations", self.solver.ransac_max_iterations, 1_000_000_000),
            ("refine.max_iterations", self.refine.max_iterations, 10_000),
            ("model.threads", self.model.threads, MAX_THREADS),
        ] {
            if v > max {
                return Err(Error::Config(format!("`{name}` must be at most {max}, got {v}")));
            }
        }
        let m = &self.multiway;
        positive("multiway.triangle_tolerance_taus", m.triangle_tolerance_taus)?;
        positive("multiway.line_process_taus", m.line_process_taus)?;
        positive("multiway.information_distance_voxels", m.information_distance_voxels)?;
        if !(0.0..=1.0).contains(&m.prune_weight) {
            return Err(Error::Config(format!(
                "`multiway.prune_weight` must be in [0, 1], got {}",
                m.prune_weight
            )));
        }
        if !(0.0..=1.0).contains(&m.refine_voxel_ratio) {
            return Err(Error::Config(format!(
                "`multiway.refine_voxel_ratio` must be in [0, 1] (0: no refinement), got {}",
                m.refine_voxel_ratio
            )));
        }
        if m.max_iterations > 10_000 {
            return Err(Error::Config(format!(
                "`multiway.max_iterations` must be at most 10000, got {}",
                m.max_iterations
            )));
        }
        for (name, v) in [
            ("refine.tolerance_rad", self.refine.tolerance_rad),
            ("refine.tolerance_m", self.refine.tolerance_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!("`{name}` must be a finite number >= 0, got {v}")));
            }
        }
        Ok(())
    }
}

/// The most neighbours a normal or an FPFH descriptor may gather (`features.*_max_neighbors`).
pub const MAX_NEIGHBORS: usize = 10_000;

/// The most threads a setting may ask for (`model.threads`, the CLI's `--threads`).
pub const MAX_THREADS: usize = 1024;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_presets() {
        for preset in Preset::ALL {
            let c = Config::preset(preset);
            let text = c.to_toml().unwrap();
            assert_eq!(Config::from_toml(&text).unwrap(), c, "{text}");
        }
    }

    #[test]
    fn methods_and_presets_parse_their_names_only() {
        for m in Method::ALL {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
            assert_eq!(m.to_string(), m.name());
            // The config file's spelling is the same.
            assert_eq!(serde_json::to_value(m).unwrap(), m.name());
        }
        for p in Preset::ALL {
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
            assert_eq!(p.to_string(), p.name());
            assert_eq!(serde_json::to_value(p).unwrap(), p.name());
        }
        let e = "icp".parse::<Method>().unwrap_err().to_string();
        assert!(e.ends_with("unknown method `icp` (expected `geometric`, `sc2`, `ransac` or `dfc`)"), "{e}");
        let e = "underwater".parse::<Preset>().unwrap_err().to_string();
        assert!(e.ends_with("unknown preset `underwater` (expected one of indoor, outdoor, object)"), "{e}");
        assert!("SC2".parse::<Method>().is_err() && " sc2".parse::<Method>().is_err());
        assert!("Indoor".parse::<Preset>().is_err());
    }

    #[test]
    fn partial_toml_and_errors() {
        let c = Config::from_toml("seed = 7\n[solver]\nmethod = \"ransac\"\n").unwrap();
        assert_eq!(c.seed, 7);
        assert_eq!(c.solver.method, Method::Ransac);
        assert_eq!(c.solver.num_seeds, 200);
        assert!(
            Config::from_toml("[solver]\nnum_seedz = 3\n").unwrap_err().to_string().contains("num_seedz")
        );
        assert!(Config::from_toml("[preprocess]\nvoxel_size_m = -1.0\n").is_err());
    }

    #[test]
    fn settings_out_of_range_are_refused_by_name() {
        for (toml, field) in [
            ("[solver]\nnum_seeds = 1000000000000\n", "solver.num_seeds"),
            ("[solver]\nnum_seeds = 6148914691236517206\n", "solver.num_seeds"),
            ("[features]\nnormal_max_neighbors = 1000000000000\n", "features.normal_max_neighbors"),
            ("[features]\nfpfh_max_neighbors = 1000000000000\n", "features.fpfh_max_neighbors"),
            ("[refine]\nmax_iterations = 100000000\n", "refine.max_iterations"),
            ("[refine]\ntolerance_m = -1.0\n", "refine.tolerance_m"),
            ("[refine]\ntolerance_rad = nan\n", "refine.tolerance_rad"),
            ("[model]\nthreads = 1000000\n", "model.threads"),
            ("[verify]\nmax_runner_up_ratio = 1.5\n", "verify.max_runner_up_ratio"),
        ] {
            let e = Config::from_toml(toml).unwrap_err().to_string();
            assert!(e.contains(field), "{toml}: {e}");
        }
    }
}
