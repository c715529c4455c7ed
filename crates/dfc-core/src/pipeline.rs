//! The whole registration pipeline, in order, and its result. This is the only module that knows
//! the order of the stages.

use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::cloud::{Correspondences, FAR_FROM_ZERO_M, PointCloud};
use crate::config::{Config, LocalSets, Method};
use crate::error::{Error, Result};
use crate::features::{Fpfh, compute_fpfh};
use crate::geometry::PointIndex;
use crate::geometry::index::NearestSearch;
use crate::geometry::voxel::count_voxels;
use crate::geometry::{Transform, estimate_normals, voxel_down};
use crate::matching::match_features;
use crate::model::Network;
use crate::model::onnx::MIN_CORRESPONDENCES;
use crate::refine::icp;
use crate::report::RegistrationReport;
use crate::solver::SolverResult;
use crate::solver::compatibility::SoaCorrespondences;
use crate::solver::consistency;
use crate::solver::dfm::{self, DfmParams};
use crate::solver::ransac::{self, RansacParams};
use crate::solver::sc2;
use crate::solver::verify::{
    VerifyPolicy, degeneracy, flat_at_threshold, mirror_check, refinement_leaves_evidence, verify,
};

/// Wall time of each stage, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Timings {
    /// Validation, voxel choice and downsampling of both clouds.
    pub downsample_ms: f64,
    /// Normal estimation, both clouds.
    pub normals_ms: f64,
    /// FPFH, both clouds.
    pub features_ms: f64,
    /// Descriptor matching.
    pub matching_ms: f64,
    /// The DFC network's forward pass (method `dfc` only; 0 otherwise).
    pub network_ms: f64,
    /// Creating the network's ONNX Runtime session, the first time a process needs that model
    /// (method `dfc` only; 0 once it is loaded).
    #[serde(default)]
    pub model_load_ms: f64,
    /// The robust solver, verification included (the network and its loading excluded).
    pub solver_ms: f64,
    /// ICP.
    pub refine_ms: f64,
    /// Everything above.
    pub total_ms: f64,
}

/// The result of a registration: a value, whether or not a reliable transform was found.
///
/// It serialises as its [`RegistrationReport`] (the output schema of `dfc register --json` and
/// of the Python `Registration.to_dict()`; the per-correspondence fields are left out).
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// `p_target = T * p_source`.
    pub target_from_source: Transform,
    /// Whether the transform passed verification (enough inliers, non-degenerate support).
    pub verified: bool,
    /// Why it did not, when it did not.
    pub reason: Option<String>,
    /// Fraction of the downsampled source points with a target point within the inlier
    /// threshold after alignment (`Open3D`'s `fitness`).
    pub fitness: f64,
    /// RMS distance of those points to their nearest target points, metres.
    pub rmse_m: f64,
    /// Of the correspondences whose source point the final transform brings within the inlier
    /// threshold of the target cloud, the fraction it brings within that threshold of its own
    /// match: how well the pose explains the matches where it claims overlap (NaN without clouds).
    pub overlap_inlier_ratio: f64,
    /// Putative correspondences the solver saw.
    pub num_correspondences: usize,
    /// Correspondences within the inlier threshold under the solver's transform.
    pub num_inliers: usize,
    /// `num_inliers / num_correspondences`.
    pub inlier_ratio: f64,
    /// The voxel size used, metres.
    pub voxel_size_m: f64,
    /// Whether that voxel size was chosen automatically.
    pub voxel_auto: bool,
    /// The inlier threshold tau used, metres.
    pub inlier_threshold_m: f64,
    /// The solver that ran.
    pub method: Method,
    /// Source points after downsampling.
    pub num_source_points: usize,
    /// Target points after downsampling.
    pub num_target_points: usize,
    /// The solver's transform before ICP.
    pub solver_target_from_source: Transform,
    /// ICP iterations run (0 when refinement is off or skipped).
    pub icp_iterations: usize,
    /// Hypotheses the solver scored.
    pub num_hypotheses: usize,
    /// The most correspondences another hypothesis explains among those the winner does not
    /// (see `solver::verify::runner_up_inliers`; 0 for RANSAC, which keeps no hypotheses).
    pub runner_up_inliers: usize,
    /// Whether the second-order solver searched a second time, wider, because its first answer
    /// was not clearly trusted (`solver.sc2.wide_search`; the answer is the wide search's).
    pub wide_search: bool,
    /// The origin of the working frame, metres: the correspondences' (and the downsampled
    /// clouds') coordinates are relative to it. Zero unless the clouds lie farther than
    /// [`crate::cloud::FAR_FROM_ZERO_M`] from zero; `target_from_source` is always in the
    /// clouds' own coordinates.
    pub origin_m: [f64; 3],
    /// Per correspondence: inlier under the solver's transform.
    pub inlier_mask: Vec<bool>,
    /// The correspondences themselves.
    pub correspondences: Correspondences,
    /// Wall time per stage.
    pub timings: Timings,
}

impl Registration {
    /// `RE` and `TE` against a known `target_from_source`, the translation measured in the working
    /// frame (about `origin_m`): far from zero, the clouds' own frame would turn every hundredth of a
    /// degree into metres of `TE`. The same as [`crate::metrics::pose_error`] when `origin_m` is zero.
    #[must_use]
    pub fn error_against(&self, truth: &Transform) -> crate::metrics::PoseError {
        crate::metrics::pose_error(
            &self.target_from_source.relative_to(self.origin_m),
            &truth.relative_to(self.origin_m),
        )
    }
}

impl Serialize for Registration {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        RegistrationReport::new(self, None).serialize(serializer)
    }
}

/// A configured, reusable registration pipeline. Immutable and `Sync`: share it between threads.
#[derive(Debug, Clone)]
pub struct Registrar {
    config: Config,
    network: Option<Arc<Network>>,
}

/// ICP's pose is kept when its fitness is at least this fraction of the solver pose's.
pub const ICP_KEEP_FITNESS: f64 = 0.9;

/// The front half of a registration ([`Registrar::correspondences`]): both clouds downsampled,
/// with normals, and their putative correspondences; [`Registrar::register_prepared`] finishes it.
#[derive(Debug)]
pub struct Prepared {
    /// The source after downsampling, with normals.
    pub source: PointCloud,
    /// The target after downsampling, with normals.
    pub target: PointCloud,
    /// A k-d tree over the target's points (for ICP and fitness).
    pub target_index: PointIndex,
    /// The putative correspondences.
    pub correspondences: Correspondences,
    /// The voxel size used, metres.
    pub voxel_size_m: f64,
    /// Whether it was chosen automatically.
    pub voxel_auto: bool,
    /// The inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Times of the stages so far.
    pub timings: Timings,
}

/// One cloud downsampled, with normals, a k-d tree and FPFH descriptors ([`Registrar::describe`]).
#[derive(Debug)]
pub struct Described {
    /// The cloud after downsampling, with normals.
    pub cloud: PointCloud,
    /// A k-d tree over its points.
    pub index: PointIndex,
    /// One FPFH descriptor per point.
    pub features: Vec<Fpfh>,
    /// The voxel size used, metres.
    pub voxel_size_m: f64,
    /// Times of its stages (downsampling, normals, features).
    pub timings: Timings,
}

/// What the back half reads of the front half's output.
struct Parts<'a> {
    source: &'a PointCloud,
    target: &'a PointCloud,
    target_index: &'a PointIndex,
    voxel_size_m: f64,
    voxel_auto: bool,
    inlier_threshold_m: f64,
    icp: IcpWhen,
    search: Search,
}

/// Whether the second-order solver may search a second time, wider (see
/// [`crate::config::Sc2Config::wide_search`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// As the configuration says.
    Configured,
    /// The first search only.
    FirstOnly,
}

/// When [`Registrar::register_described`] runs ICP (if `refine.enabled`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IcpWhen {
    /// On every result (as [`Registrar::register`]).
    Always,
    /// On verified results only.
    Verified,
    /// Never: the solver's pose is the answer.
    Never,
}

/// A downsampled cloud may keep at most this many points when it also keeps more than half of
/// the cloud's points (checked right after downsampling, before normals).
pub const MAX_UNREDUCED_POINTS: usize = 500_000;

/// Refuses a voxel so small for the cloud that downsampling would keep more than
/// [`MAX_UNREDUCED_POINTS`] points and more than half of them: the voxel is then below the
/// points' spacing, so it merges (almost) nothing, the radii measured in voxels (normals, FPFH,
/// the inlier threshold) hold no neighbours, and every later stage would run on all the points,
/// for minutes, to give nothing (`voxel_size_m = 1e-6` on a 1 m cube of a million points). A
/// voxel that keeps many points but still merges most of them (a large scan downsampled
/// tenfold) is a big job, not a mistake, and is allowed. The check costs nothing: downsampling
/// has counted the points already.
///
/// # Errors
/// [`Error::InvalidInput`] naming the voxel, the cloud's extent and both counts.
fn check_downsampled(cloud: &PointCloud, kept: usize, voxel_size_m: f64) -> Result<()> {
    let n = cloud.len();
    if kept <= MAX_UNREDUCED_POINTS || kept * 2 <= n {
        return Ok(());
    }
    let extent = cloud.bounds().map_or([0.0; 3], |(lo, hi)| [0, 1, 2].map(|k| hi[k] - lo[k]));
    Err(Error::InvalidInput(format!(
        "voxel size {voxel_size_m} m is too small for a cloud spanning {:.3} x {:.3} x {:.3} m: it keeps {kept} of its {n} points (more than {MAX_UNREDUCED_POINTS} and more than half: the voxel is below the points' spacing, so downsampling merges almost nothing and every later stage would run on all of them); use a larger voxel size, or none to choose one from the data",
        extent[0], extent[1], extent[2]
    )))
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The solver's view of a correspondence set: the transform, inliers, and verification.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveOutcome {
    /// The solver's result, `None` with fewer than three correspondences.
    pub result: Option<SolverResult>,
    /// Whether the result passed verification.
    pub verified: bool,
    /// Why it did not.
    pub reason: Option<String>,
    /// Time of the network's forward pass, milliseconds (0 unless the method is `dfc`).
    pub network_ms: f64,
    /// Time spent loading the model (its first use in the process), milliseconds.
    pub model_load_ms: f64,
    /// Whether the second-order solver searched a second time, wider (its answer is `result`).
    pub wide_search: bool,
}

impl Registrar {
    /// A registrar for `config`. With method `dfc` this finds the ONNX Runtime library (and
    /// checks an explicit model file); the model itself is loaded on first use.
    ///
    /// # Errors
    /// [`Error::Config`] if a value is out of range; [`Error::Runtime`] if method `dfc` finds no
    /// runtime library; [`Error::Io`] for a missing `model.path`.
    pub fn new(config: Config) -> Result<Self> {
        config.validate()?;
        let network = if config.solver.method == Method::Dfc {
            Some(Arc::new(Network::new(&config.model)?))
        } else {
            None
        };
        Ok(Self { config, network })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The voxel size for a pair of clouds: the configured one, or one chosen so that the larger
    /// cloud keeps about `auto_voxel_target_points` points. Returns `(voxel_size_m, auto)`.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a cloud with no extent.
    pub fn voxel_size(&self, source: &PointCloud, target: &PointCloud) -> Result<(f64, bool)> {
        if let Some(v) = self.config.preprocess.voxel_size_m {
            return Ok((v, false));
        }
        let big = if source.len() >= target.len() { source } else { target };
        let (lo, hi) = big.bounds().ok_or_else(|| Error::InvalidInput("point cloud has no points".into()))?;
        let diag = (0..3).map(|k| f64::from(hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
        if diag.is_nan() || diag <= 0.0 {
            return Err(Error::InvalidInput(
                "cannot choose a voxel size: all points are identical (give --voxel-size-m)".into(),
            ));
        }
        let want = self.config.preprocess.auto_voxel_target_points as f64;
        // Surfaces: the occupied-voxel count scales like 1 / v^2; a few fixed-point steps.
        let mut v = diag / 100.0;
        for _ in 0..4 {
            let count = count_voxels(&big.points, v)? as f64;
            let next = v * (count / want).sqrt();
            let next = next.clamp(v / 8.0, v * 8.0).max(diag * 1e-6);
            if ((next - v) / v).abs() < 0.02 {
                break;
            }
            v = next;
        }
        // Two significant digits, so the reported value is readable.
        let mag = 10f64.powf(v.log10().floor() - 1.0);
        Ok(((v / mag).round() * mag, true))
    }

    /// Registers `source` onto `target`: returns `target_from_source` and how far to trust it.
    /// The two halves, [`Self::correspondences`] then [`Self::register_prepared`].
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for an empty cloud, non-finite coordinates, or too few points
    /// after downsampling. A registration that finds no reliable transform is not an error: it
    /// returns `verified = false`.
    pub fn register(&self, source: &PointCloud, target: &PointCloud) -> Result<Registration> {
        self.register_prepared(self.correspondences(source, target)?)
    }

    /// The front half of [`Self::register`]: validation, voxel choice, downsampling, normals,
    /// FPFH and descriptor matching.
    ///
    /// # Errors
    /// As [`Self::register`].
    pub fn correspondences(&self, source: &PointCloud, target: &PointCloud) -> Result<Prepared> {
        let t0 = Instant::now();
        // Far from zero, both clouds move (in f64) to a working frame near zero first.
        let origin = working_origin(target, &[source, target]);
        let moved;
        let (source, target) = if origin == source.origin_m && origin == target.origin_m {
            (source, target)
        } else {
            moved = (source.relative_to(origin), target.relative_to(origin));
            (&moved.0, &moved.1)
        };
        let (voxel, voxel_auto) = self.voxel_size(source, target)?;
        let (src, tgt) =
            rayon::join(|| self.describe(source, voxel, "source"), || self.describe(target, voxel, "target"));
        let (src, tgt) = (src?, tgt?);
        let mut timings = Timings {
            downsample_ms: src.timings.downsample_ms.max(tgt.timings.downsample_ms),
            normals_ms: src.timings.normals_ms.max(tgt.timings.normals_ms),
            features_ms: src.timings.features_ms.max(tgt.timings.features_ms),
            ..Timings::default()
        };
        let t = Instant::now();
        let corr = self.match_described(&src, &tgt)?;
        timings.matching_ms = ms(t);
        timings.total_ms = ms(t0);
        Ok(Prepared {
            source: src.cloud,
            target: tgt.cloud,
            target_index: tgt.index,
            correspondences: corr,
            voxel_size_m: voxel,
            voxel_auto,
            inlier_threshold_m: self.inlier_threshold(voxel),
            timings,
        })
    }

    /// The inlier threshold tau for a voxel size: the configured one, or twice the voxel.
    #[must_use]
    pub fn inlier_threshold(&self, voxel_size_m: f64) -> f64 {
        self.config.verify.inlier_threshold_m.unwrap_or(2.0 * voxel_size_m)
    }

    /// One cloud's share of the front half: validation, downsampling with `voxel_size_m`,
    /// normals and FPFH. `name` labels the cloud in error messages. Multiway registration
    /// describes each fragment once and matches the descriptions pairwise.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for an empty cloud, non-finite coordinates, or too few points
    /// after downsampling.
    pub fn describe(&self, cloud: &PointCloud, voxel_size_m: f64, name: &str) -> Result<Described> {
        let cfg = &self.config;
        let voxel = voxel_size_m;
        cloud.validate(name)?;
        let (down, index, mut timings) = self.downsample_with_normals(cloud, voxel).map_err(|e| match e {
            Error::InvalidInput(m) => Error::InvalidInput(format!("the {name} cloud: {m}")),
            e => e,
        })?;
        if down.len() < cfg.preprocess.min_points {
            return Err(Error::InvalidInput(format!(
                "the {name} cloud has {} points after downsampling with a {voxel} m voxel; at least {} are needed (use a smaller voxel size)",
                down.len(),
                cfg.preprocess.min_points
            )));
        }
        let t = Instant::now();
        let f = &cfg.features;
        let normals = down.normals.as_deref().unwrap_or_default();
        let features =
            compute_fpfh(&down.points, normals, &index, f.fpfh_radius_voxels * voxel, f.fpfh_max_neighbors);
        timings.features_ms = ms(t);
        timings.total_ms = timings.downsample_ms + timings.normals_ms + timings.features_ms;
        Ok(Described { cloud: down, index, features, voxel_size_m: voxel, timings })
    }

    /// The first two stages alone: `cloud` downsampled with voxel `voxel_size_m`, a k-d tree
    /// over it and its normals (in the returned cloud), with their times. What ICP needs (the
    /// refinement of multiway registration runs it at a finer voxel).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for a voxel the grid cannot hold, or an empty cloud.
    pub fn downsample_with_normals(
        &self,
        cloud: &PointCloud,
        voxel_size_m: f64,
    ) -> Result<(PointCloud, PointIndex, Timings)> {
        let t = Instant::now();
        let mut down = voxel_down(cloud, voxel_size_m)?;
        check_downsampled(cloud, down.len(), voxel_size_m)?;
        let mut timings = Timings { downsample_ms: ms(t), ..Timings::default() };
        let t = Instant::now();
        let index = PointIndex::new(&down.points)?;
        let f = &self.config.features;
        down.normals = Some(estimate_normals(
            &down.points,
            &index,
            f.normal_radius_voxels * voxel_size_m,
            f.normal_max_neighbors,
            f.normal_orientation,
        ));
        timings.normals_ms = ms(t);
        Ok((down, index, timings))
    }

    /// Descriptor matching between two described clouds: the putative correspondences.
    ///
    /// # Errors
    /// Propagates index construction errors.
    pub fn match_described(&self, source: &Described, target: &Described) -> Result<Correspondences> {
        let cfg = &self.config;
        match_features(
            &source.cloud.points,
            &source.features,
            &target.cloud.points,
            &target.features,
            &cfg.matching.options(cfg.seed),
        )
    }

    /// Registers two described clouds (both described with the same voxel size): matching, then
    /// as [`Self::register_prepared`], without copying either cloud; `icp` says when ICP runs
    /// (multiway registration skips it: it refines the edges it keeps itself, and ICP from a wrong
    /// pose is the slowest, running to its iteration limit).
    ///
    /// # Errors
    /// As [`Self::register_prepared`].
    pub fn register_described(
        &self,
        source: &Described,
        target: &Described,
        icp: IcpWhen,
        search: Search,
    ) -> Result<Registration> {
        let t = Instant::now();
        let corr = self.match_described(source, target)?;
        let voxel = target.voxel_size_m;
        let timings = Timings {
            downsample_ms: source.timings.downsample_ms + target.timings.downsample_ms,
            normals_ms: source.timings.normals_ms + target.timings.normals_ms,
            features_ms: source.timings.features_ms + target.timings.features_ms,
            matching_ms: ms(t),
            total_ms: ms(t),
            ..Timings::default()
        };
        let parts = Parts {
            source: &source.cloud,
            target: &target.cloud,
            target_index: &target.index,
            voxel_size_m: voxel,
            voxel_auto: false,
            inlier_threshold_m: self.inlier_threshold(voxel),
            icp,
            search,
        };
        self.finish(&parts, corr, timings)
    }

    /// The back half of [`Self::register`]: the solver, verification, ICP and the re-check of
    /// the refined pose, on the output of [`Self::correspondences`].
    ///
    /// # Errors
    /// Method `dfc` only: [`Error::Model`] if the model cannot be found or used,
    /// [`Error::Io`] if its file cannot be read, [`Error::Runtime`] if ONNX Runtime fails.
    /// Method `sc2`: [`Error::InvalidInput`] with more than
    /// [`crate::solver::sc2::MAX_CORRESPONDENCES`] correspondences.
    pub fn register_prepared(&self, prepared: Prepared) -> Result<Registration> {
        let Prepared {
            source,
            target,
            target_index,
            correspondences,
            voxel_size_m,
            voxel_auto,
            inlier_threshold_m,
            timings,
        } = prepared;
        let parts = Parts {
            source: &source,
            target: &target,
            target_index: &target_index,
            voxel_size_m,
            voxel_auto,
            inlier_threshold_m,
            icp: IcpWhen::Always,
            search: Search::Configured,
        };
        self.finish(&parts, correspondences, timings)
    }

    /// The solver, verification, ICP and the re-check of the refined pose.
    fn finish(&self, parts: &Parts<'_>, corr: Correspondences, mut timings: Timings) -> Result<Registration> {
        let cfg = &self.config;
        let t0 = Instant::now();
        let (src, tgt, ti) = (parts.source, parts.target, parts.target_index);
        let (voxel, voxel_auto, tau) = (parts.voxel_size_m, parts.voxel_auto, parts.inlier_threshold_m);

        let t = Instant::now();
        let mut outcome = self.solve_with(&corr, tau, parts.search)?;
        timings.network_ms = outcome.network_ms;
        timings.model_load_ms = outcome.model_load_ms;
        timings.solver_ms = ms(t) - outcome.network_ms - outcome.model_load_ms;
        // Geometry that cannot determine a pose makes any answer unreliable.
        for (name, c) in [("source", &src), ("target", &tgt)] {
            if let Some(why) =
                degeneracy(&c.points, 0.5 * voxel).or_else(|| flat_at_threshold(&c.points, tau))
            {
                outcome.verified = false;
                outcome.reason = Some(format!("degenerate {name} geometry: {why}"));
            }
        }

        let solver_t = outcome.result.as_ref().map_or(Transform::IDENTITY, |r| r.target_from_source);
        let mut final_t = solver_t;
        let mut icp_iterations = 0;
        let t = Instant::now();
        let near = NearestSearch::new(&tgt.points, ti, tau);
        let (mut fitness, mut rmse_m) = overlap(&src.points, &near, &solver_t, tau);
        let wanted = match parts.icp {
            IcpWhen::Always => true,
            IcpWhen::Verified => outcome.verified,
            IcpWhen::Never => false,
        };
        if cfg.refine.enabled && outcome.result.is_some() && wanted {
            let r = icp(
                &src.points,
                &tgt.points,
                tgt.normals.as_deref(),
                ti,
                &solver_t,
                &cfg.refine.params(voxel),
            );
            // A refined pose is kept unless it explains clearly fewer points than the solver's
            // (ICP that slides away, on thin structure or far from the origin, loses most of
            // them; a converging one may lose a few at the threshold's edge while getting closer).
            let (f, e) = overlap(&src.points, &near, &r.target_from_source, tau);
            // A verified answer's refinement must keep to the correspondences that verified it;
            // if it leaves them, the dense clouds disagree with the evidence: the answer is no
            // longer trusted and the solver's pose (the hypothesis the evidence supports) stays.
            let left = match (&outcome.result, outcome.verified) {
                (Some(s), true) => refinement_leaves_evidence(&corr, s, &r.target_from_source, tau),
                _ => None,
            };
            if let Some(why) = left {
                outcome.verified = false;
                outcome.reason = Some(why);
            } else if f >= ICP_KEEP_FITNESS * fitness {
                (final_t, fitness, rmse_m, icp_iterations) = (r.target_from_source, f, e, r.iterations);
            }
        }
        timings.refine_ms = ms(t);
        let overlap_inlier_ratio = overlap_inlier_ratio(&corr, &near, &final_t, tau);
        // Back from the working frame to the clouds' own coordinates.
        let origin_m = tgt.origin_m;
        let in_clouds_frame = |t: Transform| if origin_m == [0.0; 3] { t } else { t.from_relative(origin_m) };

        let wide_search = outcome.wide_search;
        let (num_inliers, inlier_mask, num_hypotheses, runner_up_inliers) =
            outcome.result.map_or((0, Vec::new(), 0, 0), |r| {
                (r.num_inliers, r.inlier_mask, r.num_hypotheses, r.runner_up_inliers)
            });
        timings.total_ms += ms(t0);
        Ok(Registration {
            target_from_source: in_clouds_frame(final_t),
            verified: outcome.verified,
            reason: outcome.reason,
            fitness,
            rmse_m,
            overlap_inlier_ratio,
            num_correspondences: corr.len(),
            num_inliers,
            inlier_ratio: if corr.is_empty() { 0.0 } else { num_inliers as f64 / corr.len() as f64 },
            voxel_size_m: voxel,
            voxel_auto,
            inlier_threshold_m: tau,
            method: cfg.solver.method,
            num_source_points: src.len(),
            num_target_points: tgt.len(),
            solver_target_from_source: in_clouds_frame(solver_t),
            origin_m,
            icp_iterations,
            num_hypotheses,
            runner_up_inliers,
            wide_search,
            inlier_mask,
            correspondences: corr,
            timings,
        })
    }

    /// The solver and verification on correspondences the caller brings (no clouds: no
    /// downsampling, features or ICP; `fitness`, `rmse_m` and `voxel_size_m` are NaN), as a
    /// [`Registration`]. `tau_m` is the inlier threshold.
    ///
    /// # Errors
    /// Method `dfc` only: [`Error::Model`] if the model cannot be found or used,
    /// [`Error::Io`] if its file cannot be read, [`Error::Runtime`] if ONNX Runtime fails.
    /// Method `sc2`: [`Error::InvalidInput`] with more than
    /// [`crate::solver::sc2::MAX_CORRESPONDENCES`] correspondences.
    pub fn register_correspondences(&self, corr: Correspondences, tau_m: f64) -> Result<Registration> {
        let t0 = Instant::now();
        let outcome = self.solve_correspondences(&corr, tau_m)?;
        Ok(self.registration_of(outcome, corr, tau_m, ms(t0)))
    }

    /// The [`Registration`] of an outcome of [`Self::solve_correspondences`] on `corr` with
    /// inlier threshold `tau_m`, as [`Self::register_correspondences`] returns it; `solver_ms`
    /// is the time that call took, milliseconds.
    #[must_use]
    pub fn registration_of(
        &self,
        outcome: SolveOutcome,
        corr: Correspondences,
        tau_m: f64,
        solver_ms: f64,
    ) -> Registration {
        let n = corr.len();
        let wide_search = outcome.wide_search;
        let (t, num_inliers, inlier_mask, num_hypotheses, runner_up_inliers) =
            outcome.result.map_or((Transform::IDENTITY, 0, vec![false; n], 0, 0), |r| {
                (r.target_from_source, r.num_inliers, r.inlier_mask, r.num_hypotheses, r.runner_up_inliers)
            });
        Registration {
            target_from_source: t,
            verified: outcome.verified,
            reason: outcome.reason,
            fitness: f64::NAN,
            rmse_m: f64::NAN,
            overlap_inlier_ratio: f64::NAN,
            num_correspondences: n,
            num_inliers,
            inlier_ratio: if n == 0 { 0.0 } else { num_inliers as f64 / n as f64 },
            voxel_size_m: f64::NAN,
            voxel_auto: false,
            inlier_threshold_m: tau_m,
            method: self.config.solver.method,
            num_source_points: n,
            num_target_points: n,
            solver_target_from_source: t,
            icp_iterations: 0,
            num_hypotheses,
            runner_up_inliers,
            wide_search,
            origin_m: [0.0; 3],
            inlier_mask,
            correspondences: corr,
            timings: Timings {
                network_ms: outcome.network_ms,
                model_load_ms: outcome.model_load_ms,
                solver_ms: solver_ms - outcome.network_ms - outcome.model_load_ms,
                total_ms: solver_ms,
                ..Timings::default()
            },
        }
    }

    /// Runs the configured solver and verification on given correspondences, with inlier
    /// threshold `tau_m` metres (for callers that bring their own correspondences).
    ///
    /// # Errors
    /// Method `dfc` only: [`Error::Model`] if the model cannot be found or used,
    /// [`Error::Io`] if its file cannot be read, [`Error::Runtime`] if ONNX Runtime fails.
    /// Method `sc2`: [`Error::InvalidInput`] with more than
    /// [`crate::solver::sc2::MAX_CORRESPONDENCES`] correspondences.
    pub fn solve_correspondences(&self, corr: &Correspondences, tau_m: f64) -> Result<SolveOutcome> {
        self.solve_with(corr, tau_m, Search::Configured)
    }

    /// [`Self::solve_correspondences`], with the wide search allowed or not.
    fn solve_with(&self, corr: &Correspondences, tau_m: f64, search: Search) -> Result<SolveOutcome> {
        let s = &self.config.solver;
        if s.method == Method::Sc2 && corr.len() > sc2::MAX_CORRESPONDENCES {
            return Err(Error::InvalidInput(format!(
                "{} correspondences: method sc2 takes at most {} (its compatibility bit matrix is N^2 / 8 bytes); use --method geometric (memory linear in N) or fewer correspondences",
                corr.len(),
                sc2::MAX_CORRESPONDENCES
            )));
        }
        let mut network_ms = 0.0;
        let mut model_load_ms = 0.0;
        // The bit matrix, kept for the wide search (the same threshold).
        let prepared = (s.method == Method::Sc2)
            .then(|| sc2::Prepared::new(corr, s.sc2_params(tau_m).sigma_m))
            .flatten();
        let result = match s.method {
            Method::Geometric => consistency::solve(corr, &s.consistency_params(tau_m, s.nms_radius_tau)),
            Method::Sc2 => prepared.as_ref().and_then(|p| p.solve(&s.sc2_params(tau_m))),
            Method::Ransac => ransac::solve(
                corr,
                &RansacParams {
                    max_iterations: s.ransac.max_iterations,
                    confidence: s.ransac.confidence,
                    edge_ratio: s.ransac.edge_ratio,
                    inlier_threshold_m: tau_m,
                    seed: self.config.seed,
                },
            ),
            Method::Dfc => {
                let network = self.network.as_ref().ok_or_else(|| {
                    Error::Config(
                        "method `dfc` without a network (build the Registrar with Registrar::new)".into(),
                    )
                })?;
                if corr.len() < MIN_CORRESPONDENCES {
                    None
                } else {
                    // Loading (once per process) is timed apart from the forward.
                    let t = Instant::now();
                    let model = network.model(tau_m)?;
                    model_load_ms = ms(t);
                    let t = Instant::now();
                    let rows: Vec<[f32; 6]> = corr
                        .source
                        .iter()
                        .zip(&corr.target)
                        .map(|(a, b)| [a[0], a[1], a[2], b[0], b[1], b[2]])
                        .collect();
                    // One structure of arrays for the network's degree input and the spatial half.
                    let soa = SoaCorrespondences::new(corr);
                    let degree = model.takes_degree().then(|| {
                        // sigma = tau in f32, as the network's training computed it.
                        let tau = tau_m as f32;
                        soa.degrees(1.0 / (tau * tau))
                    });
                    let out = model.run(&rows, tau_m as f32, degree.as_deref())?;
                    network_ms = ms(t);
                    let spatial = || {
                        let params = s.consistency_params(tau_m, self.config.model.seed_nms_radius_tau);
                        consistency::solve_with_scores(corr, &soa, &out.confidence, &params)
                    };
                    let feature = || {
                        dfm::solve(
                            corr,
                            &out.features,
                            crate::model::onnx::FEATURE_DIM,
                            &out.confidence,
                            &DfmParams {
                                num_seeds: s.num_seeds,
                                k: s.k,
                                sigma: self.config.model.feature_sigma as f32,
                                inlier_threshold_m: tau_m,
                                power_iterations: s.power_iterations,
                                weighting: self.config.model.weighting,
                                refine_iterations: s.refine_iterations,
                                nms_radius_m: self.config.model.seed_nms_radius_tau * tau_m,
                            },
                        )
                    };
                    match self.config.model.local_sets {
                        LocalSets::Feature => feature(),
                        LocalSets::Spatial => spatial(),
                        // Both hypothesis sets, verified together: more inliers wins, ties to DFM.
                        LocalSets::Both => match (feature(), spatial()) {
                            (Some(f), Some(g)) => Some(if g.num_inliers > f.num_inliers { g } else { f }),
                            (f, g) => f.or(g),
                        },
                    }
                }
            }
        };
        let mut result = result;
        if self.config.verify.second_opinion
            && matches!(s.method, Method::Dfc | Method::Ransac)
            && let Some(r) = result.as_mut()
        {
            let (second, mirror) = sc2::runner_up_outside(corr, &r.inlier_mask, &s.sc2_params(tau_m));
            r.runner_up_inliers = r.runner_up_inliers.max(second);
            r.mirror_inliers = r.mirror_inliers.max(mirror);
        }
        let policy = VerifyPolicy {
            min_inliers: self.config.verify.min_inliers,
            max_runner_up_ratio: self.config.verify.max_runner_up_ratio,
            min_correspondences: if s.method == Method::Dfc { MIN_CORRESPONDENCES } else { 3 },
        };
        // The verification rule, then whether a reflection explains the correspondences better.
        let check = |result: Option<&SolverResult>| {
            let (verified, reason) = verify(result, corr, tau_m, &policy);
            match result.filter(|_| verified).and_then(mirror_check) {
                Some(why) => (false, Some(why)),
                None => (verified, reason),
            }
        };
        let (mut verified, mut reason) = check(result.as_ref());
        let mut wide_search = false;
        if s.method == Method::Sc2 && s.sc2.wide_search && search == Search::Configured {
            let clear = result.as_ref().is_some_and(|r| {
                verified && r.runner_up_inliers as f64 <= s.sc2.wide_search_above_ratio * r.num_inliers as f64
            });
            if !clear && corr.len() >= 3 {
                result = prepared.as_ref().and_then(|p| p.solve(&s.sc2_wide_params(tau_m)));
                (verified, reason) = check(result.as_ref());
                wide_search = true;
            }
        }
        Ok(SolveOutcome { result, verified, reason, network_ms, model_load_ms, wide_search })
    }
}

/// Of the correspondences whose source point `t` moves within `tau_m` of an indexed (target)
/// point, the fraction it moves within `tau_m` of its own target point (0 if none is near).
fn overlap_inlier_ratio(corr: &Correspondences, index: &NearestSearch<'_>, t: &Transform, tau_m: f64) -> f64 {
    use rayon::prelude::*;
    let tau2 = (tau_m * tau_m) as f32;
    let m = t.to_f32();
    let (near, inliers) = corr
        .source
        .par_iter()
        .zip(&corr.target)
        .map(|(x, y)| {
            let p = crate::geometry::transform::apply_f32(&m, *x);
            let inlier = crate::geometry::transform::dist2(p, *y) < tau2;
            let near = inlier || index.nearest(&p).is_some_and(|r| r.1 < tau2);
            (usize::from(near), usize::from(inlier))
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    if near == 0 { 0.0 } else { inliers as f64 / near as f64 }
}

/// Fraction of `points` (moved by `t`) with an indexed point within `tau_m`, and their RMS
/// distance.
fn overlap(
    points: &[crate::cloud::Point],
    index: &NearestSearch<'_>,
    t: &Transform,
    tau_m: f64,
) -> (f64, f64) {
    use rayon::prelude::*;
    let tau2 = (tau_m * tau_m) as f32;
    let d: Vec<f32> = points
        .par_iter()
        .filter_map(|p| index.nearest(&t.apply(*p)).map(|r| r.1).filter(|&d2| d2 < tau2))
        .collect();
    if points.is_empty() || d.is_empty() {
        return (0.0, 0.0);
    }
    let sse: f64 = d.iter().map(|&x| f64::from(x)).sum();
    (d.len() as f64 / points.len() as f64, (sse / d.len() as f64).sqrt())
}

/// The origin of the working frame of [`Registrar::register`] (and of multiway registration):
/// zero for clouds near zero (nothing moves, the common case), else the `reference` cloud's
/// centroid rounded to whole metres, so that the clouds are near zero in f32 (f32 spacing at
/// 5 km: 0.5 mm, at 5000 km: 0.5 m).
pub(crate) fn working_origin(reference: &PointCloud, clouds: &[&PointCloud]) -> [f64; 3] {
    let zero = [0.0; 3];
    if reference.points.is_empty() {
        return zero; // refused later, with its own message
    }
    working_origin_of(world_centroid(reference), clouds.iter().all(|c| c.origin_m == zero))
}

/// A cloud's centroid in its own (f64) coordinates.
pub(crate) fn world_centroid(cloud: &PointCloud) -> [f64; 3] {
    let c = crate::geometry::normals::centroid(&cloud.points);
    let o = cloud.origin_m;
    [o[0] + c[0], o[1] + c[1], o[2] + c[2]]
}

/// [`working_origin`] from the reference cloud's [`world_centroid`] `w` and whether every cloud's
/// `origin_m` is zero (what batch registration keeps of a cloud it has dropped).
pub(crate) fn working_origin_of(w: [f64; 3], origins_zero: bool) -> [f64; 3] {
    if origins_zero && w.iter().all(|v| v.abs() <= FAR_FROM_ZERO_M) {
        [0.0; 3]
    } else {
        w.map(|v| v.round() + 0.0) // + 0.0: no -0 in the report
    }
}
