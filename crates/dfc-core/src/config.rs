//! The registration configuration: one serde struct, sections in pipeline order, every field with
//! its meaning, unit and default. Round-trips through TOML (and JSON); [`Config::to_toml_commented`]
//! (what `dfc config` prints) writes every field with its documentation above it.
//!
//! Lengths that scale with the data are given in voxels (`*_voxels`) and turned into metres with
//! the voxel size in use; the few absolute lengths end in `_m`. Each solver's own settings sit in
//! their own section (`[solver.sc2]`, `[solver.geometric]`, `[solver.ransac]`; the learned method's
//! in `[model]`); `[solver]` holds what the consistency solvers share.
//!
//! Every section is declared once with the `section!` macro: the field, its documentation and its default
//! together. The struct's `Default`, the rustdoc line "Default: ..." and the comments of
//! [`Config::to_toml_commented`] all come from that one declaration.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::NormalOrientation;
use crate::refine::IcpMethod;

/// Declares one configuration section: a serde struct (missing fields take their defaults,
/// unknown fields are errors), its `Default` from the `= default` of each field, and
/// `FIELDS`, each field's name and documentation in declaration order.
macro_rules! section {
    (
        $(#[doc = $sdoc:literal])*
        pub struct $name:ident {
            $(
                $(#[doc = $doc:literal])*
                pub $field:ident : $ty:ty = $default:expr,
            )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct $name {
            $(
                $(#[doc = $doc])*
                #[doc = ""]
                #[doc = concat!("Default: `", stringify!($default), "`.")]
                pub $field: $ty,
            )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $($field: $default,)* }
            }
        }

        impl $name {
            /// Each field's name and documentation (its doc comment, one line per source line),
            /// in declaration order: the comments `dfc config` prints.
            pub const FIELDS: &'static [(&'static str, &'static str)] =
                &[$((stringify!($field), concat!($($doc, "\n"),*)),)*];
        }
    };
}

section! {
    /// The whole configuration of a [`crate::Registrar`].
    pub struct Config {
        /// Seed of every random choice (correspondence subsampling, RANSAC).
        pub seed: u64 = 0,
        /// Downsampling.
        pub preprocess: PreprocessConfig = PreprocessConfig::default(),
        /// Normals and FPFH.
        pub features: FeatureConfig = FeatureConfig::default(),
        /// Descriptor matching.
        pub matching: MatchingConfig = MatchingConfig::default(),
        /// The robust estimator.
        pub solver: SolverConfig = SolverConfig::default(),
        /// Deciding whether the result can be trusted.
        pub verify: VerifyConfig = VerifyConfig::default(),
        /// ICP refinement.
        pub refine: RefineConfig = RefineConfig::default(),
        /// The DFC network (method `dfc` only).
        pub model: ModelConfig = ModelConfig::default(),
        /// Multiway registration.
        pub multiway: MultiwayConfig = MultiwayConfig::default(),
    }
}

section! {
    /// Downsampling settings.
    pub struct PreprocessConfig {
        /// Voxel edge, metres. Unset: chosen from the clouds so that the larger one keeps about
        /// `auto_voxel_target_points` points, and reported in the result.
        pub voxel_size_m: Option<f64> = None,
        /// Target point count after downsampling when the voxel is chosen automatically.
        pub auto_voxel_target_points: usize = 20_000,
        /// Fewest points a cloud may have after downsampling.
        pub min_points: usize = 30,
    }
}

section! {
    /// Normal and FPFH settings (the 3DMatch protocol's by default).
    pub struct FeatureConfig {
        /// Normal estimation radius, voxels.
        pub normal_radius_voxels: f64 = 2.0,
        /// Most neighbours for a normal.
        pub normal_max_neighbors: usize = 30,
        /// How normals are oriented: `{ rule = "towards_centroid" }` (of the whole cloud:
        /// rigid-invariant), `{ rule = "towards_point", point = [x, y, z] }` (a viewpoint in the
        /// cloud's frame, metres) or `{ rule = "none" }` (the sign PCA gives).
        pub normal_orientation: NormalOrientation = NormalOrientation::TowardsCentroid,
        /// FPFH radius, voxels.
        pub fpfh_radius_voxels: f64 = 5.0,
        /// Most neighbours for FPFH.
        pub fpfh_max_neighbors: usize = 100,
    }
}

section! {
    /// Descriptor-matching settings.
    pub struct MatchingConfig {
        /// Keep only mutual nearest neighbours.
        pub mutual: bool = false,
        /// At most this many correspondences, chosen by `selection`.
        pub max_correspondences: usize = 5000,
        /// Match in both directions (every source descriptor to its nearest target descriptor and
        /// every target descriptor to its nearest source descriptor) and keep the union.
        pub both_directions: bool = false,
        /// How the cap chooses: `random` (a seeded uniform subsample) or `ratio` (the lowest
        /// nearest / second-nearest descriptor distance ratios).
        pub selection: crate::matching::Selection = crate::matching::Selection::Random,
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

section! {
    /// Robust-estimator settings: the method, what the consistency solvers (`sc2`, `geometric`
    /// and `dfc`'s spatial half) share, and each method's own section.
    pub struct SolverConfig {
        /// The estimator: `sc2`, `geometric`, `dfc` or `ransac`.
        pub method: Method = Method::Sc2,
        /// Consistency solvers: seeds `N_S`.
        pub num_seeds: usize = 200,
        /// Consistency solvers: correspondences per seed, k.
        pub k: usize = 40,
        /// Consistency solvers: length-consistency scale sigma, in units of the inlier threshold.
        pub sigma_tau: f64 = 1.0,
        /// Consistency solvers: seed non-maximum-suppression radius, in units of the inlier
        /// threshold (0 disables it).
        pub nms_radius_tau: f64 = 1.0,
        /// Consistency solvers: power iterations for each principal vector.
        pub power_iterations: usize = 20,
        /// Consistency solvers: reweighted refinement steps of the best hypothesis.
        pub refine_iterations: usize = 20,
        /// Method `sc2`'s own settings.
        pub sc2: Sc2Config = Sc2Config::default(),
        /// Method `geometric`'s own settings.
        pub geometric: GeometricConfig = GeometricConfig::default(),
        /// Method `ransac`'s settings.
        pub ransac: RansacConfig = RansacConfig::default(),
    }
}

section! {
    /// The second-order solver's own settings (method `sc2`).
    pub struct Sc2Config {
        /// Seed candidates (the highest first-order degrees) re-ranked by their second-order
        /// degree before seeds are chosen.
        pub candidates: usize = 1000,
        /// Search again, wider, when the first answer is not clearly trusted: not verified, or
        /// its runner-up ratio above `wide_search_above_ratio`. The wide search's answer (and its
        /// verification) replaces the first. It runs on hard pairs only (low overlap), where the
        /// true pose's few inliers hold none of the first search's seeds (BENCHMARKS.md).
        pub wide_search: bool = true,
        /// The runner-up ratio (see `verify.max_runner_up_ratio`) above which a verified first
        /// answer still gets the wide search.
        pub wide_search_above_ratio: f64 = 0.5,
        /// Seeds of the wide search.
        pub wide_num_seeds: usize = 1000,
        /// Seed candidates of the wide search.
        pub wide_candidates: usize = 5000,
    }
}

section! {
    /// The first-order consistency solver's own settings (method `geometric`).
    pub struct GeometricConfig {
        /// Seed scores (compatibility degrees) estimated from every n-th correspondence
        /// (n*n/stride pairs instead of n*n/2), then exact for the 3 x `num_seeds` best
        /// estimates (1: exact for all). Faster, but loses pairs (BENCHMARKS.md).
        pub degree_stride: usize = 1,
    }
}

section! {
    /// RANSAC's settings (method `ransac`).
    pub struct RansacConfig {
        /// Most samples.
        pub max_iterations: usize = 100_000,
        /// Early-stop confidence.
        pub confidence: f64 = 0.999,
        /// Edge-length similarity a sample needs.
        pub edge_ratio: f64 = 0.9,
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
            degree_stride: self.geometric.degree_stride,
        }
    }

    /// The second-order solver's wide-search parameters at inlier threshold `tau_m` (more seeds
    /// and candidates, see [`Sc2Config::wide_search`]).
    #[must_use]
    pub fn sc2_wide_params(&self, tau_m: f64) -> crate::solver::sc2::Sc2Params {
        crate::solver::sc2::Sc2Params {
            num_seeds: self.sc2.wide_num_seeds,
            candidates: self.sc2.wide_candidates,
            ..self.sc2_params(tau_m)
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
            candidates: self.sc2.candidates,
        }
    }
}

section! {
    /// Verification settings.
    pub struct VerifyConfig {
        /// Inlier threshold tau, metres. Unset: 2 x the voxel size (0.10 m at the indoor 0.05 m
        /// voxel, 0.60 m at the outdoor 0.30 m voxel, as the paper).
        pub inlier_threshold_m: Option<f64> = None,
        /// Fewest inlier correspondences for a verified result.
        pub min_inliers: usize = 12,
        /// Largest ratio of the runner-up's inliers (the most correspondences another hypothesis
        /// explains beyond the winner's) to the winner's for a verified result: above it the
        /// correspondences support two answers about equally (a symmetric or repetitive scene, or
        /// a winner no clearer of chance than a second answer). Calibrated on the visible real and
        /// cropped-real sets (BENCHMARKS.md).
        pub max_runner_up_ratio: f64 = 0.65,
        /// Methods `dfc` and `ransac`: also solve with `sc2` on the same correspondences and
        /// count its answer's inliers outside the winner's as a runner-up. Their own hypotheses
        /// are too alike (`dfc`: neighbourhoods in feature space) or not kept (`ransac`) to show
        /// a second answer; without this their `verified` is far less precise at low overlap
        /// (ARCHITECTURE.md, "Verified").
        pub second_opinion: bool = true,
    }
}

section! {
    /// Multiway registration (`dfc multiway`): the stages after pairwise registration.
    pub struct MultiwayConfig {
        /// A triangle of edges is consistent when composing two of them moves the third fragment's
        /// points within this many inlier thresholds (RMS) of where the third edge puts them.
        pub triangle_tolerance_taus: f64 = 3.0,
        /// The line process's scale: an edge whose residual moves its overlap points by this many
        /// inlier thresholds (RMS) gets weight 1/4.
        pub line_process_taus: f64 = 1.0,
        /// Edges whose line-process weight ends below this are pruned (`Open3D`'s
        /// `edge_prune_threshold`).
        pub prune_weight: f64 = 0.25,
        /// Information matrices count the target points with a moved source point within this many
        /// voxels (`Open3D` uses 1.5).
        pub information_distance_voxels: f64 = 1.5,
        /// Levenberg-Marquardt iterations per optimisation, at most.
        pub max_iterations: usize = 100,
        /// Pairwise registration runs the `sc2` wide search (`solver.sc2.wide_search`) too. Off:
        /// most pairs of a sequence do not overlap, so it would run on most of them.
        pub wide_search: bool = false,
        /// The final refinement: every kept edge re-measured by ICP between the fragments
        /// downsampled with this fraction of the voxel size, from the pose graph's relative pose,
        /// then the graph optimised once more (0: no refinement).
        pub refine_voxel_ratio: f64 = 0.5,
    }
}

section! {
    /// ICP refinement settings.
    pub struct RefineConfig {
        /// Run ICP after the solver.
        pub enabled: bool = true,
        /// Error metric: `point_to_plane` or `point_to_point`.
        pub method: IcpMethod = IcpMethod::PointToPlane,
        /// Pairs farther apart are ignored, voxels.
        pub max_correspondence_distance_voxels: f64 = 1.5,
        /// Most ICP iterations.
        pub max_iterations: usize = 30,
        /// ICP stops when an update rotates by less than this, radians ...
        pub tolerance_rad: f64 = 1e-6,
        /// ... and translates by less than this, metres.
        pub tolerance_m: f64 = 1e-6,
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

section! {
    /// The DFC network and how deep feature matching uses it (method `dfc`'s section).
    pub struct ModelConfig {
        /// The ONNX model file. Unset: the shipped model for the data, `dfc_indoor.onnx` when the
        /// inlier threshold is under 0.3 m and `dfc_outdoor.onnx` otherwise, looked for in
        /// `DFC_MODEL_DIR`, next to the executable (and its `models/` folder), the repository's
        /// `models/`, and the Python package's `models/`.
        pub path: Option<std::path::PathBuf> = None,
        /// The ONNX Runtime shared library (a file or a folder). Unset: searched
        /// (`ORT_DYLIB_PATH`, next to the executable, `third_party/onnxruntime`, the
        /// `onnxruntime` Python package; see `dfc_core::model::find_onnxruntime`).
        pub onnxruntime_path: Option<std::path::PathBuf> = None,
        /// ONNX Runtime intra-op threads; 0: all cores.
        pub threads: usize = 0,
        /// How each seed's consistency matrix becomes weights: `power` (power iteration) or
        /// `eigenvector` (the exact eigenvector, f64).
        pub weighting: crate::solver::dfm::Weighting = crate::solver::dfm::Weighting::Power,
        /// Feature-consistency scale sigma on unit features (`e = max(0, 1 - d^2 / sigma^2)`).
        pub feature_sigma: f64 = 1.0,
        /// Spatial non-maximum suppression of the network's seeds, in units of the inlier
        /// threshold (0: none, the paper's one-shot top-N_S).
        pub seed_nms_radius_tau: f64 = 0.0,
        /// Where each seed's local set and consistency come from: `feature` (the paper: its k
        /// nearest in the network's feature space, feature consistency), `spatial` (the
        /// learning-free solver's spatial compatibility, with the network's seeds) or `both`
        /// (both hypotheses per seed, verified together; see ARCHITECTURE.md).
        pub local_sets: LocalSets = LocalSets::Both,
    }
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

    /// The configuration as TOML with every field's documentation above it, sections in
    /// pipeline order; unset optional fields (chosen from the data) appear commented out. Parses
    /// back to the same configuration (`dfc config` prints this).
    ///
    /// # Errors
    /// [`Error::Config`] if serialisation fails (it does not for valid configs).
    pub fn to_toml_commented(&self) -> Result<String> {
        let value = toml::Value::try_from(self).map_err(|e| Error::Config(e.to_string()))?;
        let toml::Value::Table(table) = value else {
            return Err(Error::Config("the configuration is not a table".into()));
        };
        let mut out = String::new();
        write_section(&mut out, "", &table);
        while out.ends_with("\n\n") {
            out.pop();
        }
        Ok(out)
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
        if !(0.0..=1.0).contains(&self.solver.sc2.wide_search_above_ratio) {
            return Err(Error::Config("`solver.sc2.wide_search_above_ratio` must be in [0, 1]".into()));
        }
        if !(0.0..=1.0).contains(&self.verify.max_runner_up_ratio) {
            return Err(Error::Config("`verify.max_runner_up_ratio` must be in [0, 1]".into()));
        }
        if !(0.0..1.0).contains(&self.solver.ransac.confidence) {
            return Err(Error::Config("`solver.ransac.confidence` must be in [0, 1)".into()));
        }
        if !(0.0..=1.0).contains(&self.solver.ransac.edge_ratio) {
            return Err(Error::Config("`solver.ransac.edge_ratio` must be in [0, 1]".into()));
        }
        for (name, v) in [
            ("preprocess.auto_voxel_target_points", self.preprocess.auto_voxel_target_points),
            ("features.normal_max_neighbors", self.features.normal_max_neighbors),
            ("features.fpfh_max_neighbors", self.features.fpfh_max_neighbors),
            ("matching.max_correspondences", self.matching.max_correspondences),
            ("solver.num_seeds", self.solver.num_seeds),
            ("solver.k", self.solver.k),
            ("solver.geometric.degree_stride", self.solver.geometric.degree_stride),
            ("solver.sc2.candidates", self.solver.sc2.candidates),
            ("solver.sc2.wide_num_seeds", self.solver.sc2.wide_num_seeds),
            ("solver.sc2.wide_candidates", self.solver.sc2.wide_candidates),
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
            ("solver.geometric.degree_stride", self.solver.geometric.degree_stride, 1_000_000),
            ("solver.sc2.candidates", self.solver.sc2.candidates, 10_000_000),
            ("solver.sc2.wide_num_seeds", self.solver.sc2.wide_num_seeds, 100_000),
            ("solver.sc2.wide_candidates", self.solver.sc2.wide_candidates, 10_000_000),
            ("solver.ransac.max_iterations", self.solver.ransac.max_iterations, 1_000_000_000),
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

/// The documented fields of the section at `path` (`""` for the top level, `"solver.sc2"` for a
/// nested one), if `path` is a section.
fn section_fields(path: &str) -> Option<&'static [(&'static str, &'static str)]> {
    Some(match path {
        "" => Config::FIELDS,
        "preprocess" => PreprocessConfig::FIELDS,
        "features" => FeatureConfig::FIELDS,
        "matching" => MatchingConfig::FIELDS,
        "solver" => SolverConfig::FIELDS,
        "solver.sc2" => Sc2Config::FIELDS,
        "solver.geometric" => GeometricConfig::FIELDS,
        "solver.ransac" => RansacConfig::FIELDS,
        "verify" => VerifyConfig::FIELDS,
        "refine" => RefineConfig::FIELDS,
        "model" => ModelConfig::FIELDS,
        "multiway" => MultiwayConfig::FIELDS,
        _ => return None,
    })
}

/// `doc` as TOML comment lines (rustdoc's leading space and link brackets dropped).
fn write_comment(out: &mut String, doc: &str) {
    for line in doc.lines() {
        let line = line.strip_prefix(' ').unwrap_or(line).replace("[`", "`").replace("`]", "`");
        if line.is_empty() {
            out.push_str("#\n");
        } else {
            out.push_str("# ");
            out.push_str(&line);
            out.push('\n');
        }
    }
}

/// A TOML value on one line (tables inline).
fn inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Array(a) => format!("[{}]", a.iter().map(inline).collect::<Vec<_>>().join(", ")),
        toml::Value::Table(t) => {
            let kv: Vec<String> = t.iter().map(|(k, x)| format!("{k} = {}", inline(x))).collect();
            format!("{{ {} }}", kv.join(", "))
        }
        other => other.to_string(),
    }
}

/// Writes the section at `path` (its values, then its sub-sections), every field under its
/// documentation; an unset optional field as a commented-out line.
fn write_section(out: &mut String, path: &str, table: &toml::Table) {
    use std::fmt::Write as _;
    let Some(fields) = section_fields(path) else { return };
    let child = |name: &str| if path.is_empty() { name.to_owned() } else { format!("{path}.{name}") };
    let mut subsections = Vec::new();
    for (name, doc) in fields {
        match table.get(*name) {
            Some(toml::Value::Table(t)) if section_fields(&child(name)).is_some() => {
                subsections.push((*name, *doc, t));
            }
            Some(v) => {
                write_comment(out, doc);
                let _ = write!(out, "{name} = {}\n\n", inline(v));
            }
            None => {
                write_comment(out, doc);
                let _ = write!(out, "# {name} =\n\n");
            }
        }
    }
    for (name, doc, t) in subsections {
        write_comment(out, doc);
        let _ = write!(out, "[{}]\n\n", child(name));
        write_section(out, &child(name), t);
    }
}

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
    fn commented_toml_parses_back_and_documents_every_field() {
        let mut custom = Config::preset(Preset::Outdoor);
        custom.model.path = Some("m.onnx".into());
        custom.features.normal_orientation = NormalOrientation::TowardsPoint([1.0, 2.0, 3.5]);
        custom.refine.tolerance_m = 1e-9;
        for c in [Config::default(), Config::preset(Preset::Indoor), Config::preset(Preset::Object), custom] {
            let text = c.to_toml_commented().unwrap();
            assert_eq!(Config::from_toml(&text).unwrap(), c, "{text}");
        }
        // Every field of every section is printed under its comment, the unset ones commented out.
        let text = Config::default().to_toml_commented().unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let mut sections = vec![("", Config::FIELDS)];
        while let Some((path, fields)) = sections.pop() {
            let header = format!("[{path}]");
            let start = if path.is_empty() { 0 } else { lines.iter().position(|l| *l == header).unwrap() };
            let end = lines[start + 1..]
                .iter()
                .position(|l| l.starts_with('['))
                .map_or(lines.len(), |e| start + 1 + e);
            for (name, doc) in fields {
                let child = if path.is_empty() { (*name).to_owned() } else { format!("{path}.{name}") };
                assert!(!doc.trim().is_empty(), "{child} has no documentation");
                if let Some(sub) = section_fields(&child) {
                    sections.push((Box::leak(child.into_boxed_str()), sub));
                    continue;
                }
                let at = lines[start..end]
                    .iter()
                    .position(|l| l.starts_with(&format!("{name} = ")) || *l == format!("# {name} ="))
                    .unwrap_or_else(|| panic!("{child} not printed:\n{text}"));
                assert!(lines[start + at - 1].starts_with('#'), "{child} has no comment above it");
            }
        }
        assert!(text.contains("# voxel_size_m =\n"), "{text}");
        assert!(text.contains("[solver.sc2]\n"), "{text}");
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
