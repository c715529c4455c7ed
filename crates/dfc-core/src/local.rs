//! Local registration: refining a pose you already have ([`refine`]) and measuring how well a
//! pose aligns two clouds ([`evaluate`]). The library's second entry point beside
//! [`crate::pipeline`] (global registration, no initial guess): what `Open3D`'s
//! `registration_icp` and `evaluate_registration` and `small_gicp`'s `align` do, run after a
//! global step or from odometry.
//!
//! [`refine`], in order:
//!
//! 1. Both clouds are checked ([`PointCloud::validate`]) and, far from zero, moved (in f64) to
//!    one working frame near zero, by the rule of [`crate::pipeline`] (`working_origin`); the
//!    initial pose moves with them, and the answer is turned back into the clouds' own
//!    coordinates.
//! 2. With `voxel_size_m`, each cloud is downsampled ([`crate::geometry::voxel_down`]).
//! 3. What the metric needs, from each point's `num_neighbors` nearest neighbours
//!    ([`crate::refine::gicp::neighbourhood_shapes`]): point-to-plane the target's normals,
//!    generalized ICP both clouds' plane covariances; point-to-point nothing.
//! 4. ICP ([`crate::refine::icp()`]) or generalized ICP ([`crate::refine::gicp()`]) from the
//!    initial pose (in the working frame, its rotation made orthonormal there: the nearest
//!    rotation, so that a matrix printed with few digits moves the clouds least), pairing points
//!    closer than the threshold.
//! 5. The refined pose is measured by [`evaluate`]'s definitions on the clouds it was refined
//!    on, at the same threshold (as `registration_icp` reports its result).
//!
//! [`evaluate`] has `Open3D`'s definitions (`evaluate_registration` and
//! `get_information_matrix_from_point_clouds`): each source point moved by the pose is paired
//! with its nearest target point if that lies closer than the threshold (strictly);
//! `fitness` is the paired fraction of the source points, `inlier_rmse_m` the RMS distance of the
//! pairs, and the information matrix `sum G^T G` over the pairs' target points `q`, with
//! `G = [-[q]x | I]` (twists `[omega; v]`, rotation first). It works in f64 throughout (the
//! nearest neighbours too), so that the counts are `Open3D`'s (`tests/local_registration.rs`
//! checks them against `Open3D`'s numbers). The information matrix is about the clouds' own
//! origin, as `Open3D`'s; far from zero it is computed in the working frame and moved there
//! exactly (`A^T I A`, `A` the change of twist coordinates).

use std::time::Instant;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::{Point, PointCloud};
use crate::config::{Config, MAX_NEIGHBORS, one_of};
use crate::error::{Error, Result};
use crate::geometry::{PointIndex, Transform, voxel_down};
use crate::pipeline::{Registrar, working_origin};
use crate::refine::gicp::{
    GicpParams, Mat3, gicp, inverse3, neighbourhood_shapes, plane_covariances, shape_normals,
};
use crate::refine::{IcpMethod, IcpParams, icp};

/// A 6x6 matrix, row-major (the information matrix, twists `[omega; v]`).
pub type Matrix6 = [[f64; 6]; 6];

/// The error metric of [`refine`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RefineMethod {
    /// Distances between paired points (Besl & `McKay` 1992).
    PointToPoint,
    /// Distances from the source points to the target's tangent planes (Chen & Medioni 1991):
    /// the default, fast to converge on surfaces.
    #[default]
    PointToPlane,
    /// Generalized ICP, plane-to-plane (Segal et al. 2009): both clouds' local shape.
    Gicp,
}

impl RefineMethod {
    /// Every method, in a stable order.
    pub const ALL: [Self; 3] = [Self::PointToPoint, Self::PointToPlane, Self::Gicp];

    /// The name used in configs, reports and the Python API: `point_to_point`,
    /// `point_to_plane` or `gicp`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::PointToPoint => "point_to_point",
            Self::PointToPlane => "point_to_plane",
            Self::Gicp => "gicp",
        }
    }
}

impl std::fmt::Display for RefineMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for RefineMethod {
    type Err = Error;

    /// The method named `s`: [`RefineMethod::name`], with `-` or `_` between words
    /// (`point-to-plane` as the CLI spells it).
    fn from_str(s: &str) -> Result<Self> {
        let want = s.replace('-', "_");
        Self::ALL.into_iter().find(|m| m.name() == want).ok_or_else(|| {
            Error::Config(format!(
                "unknown refinement method `{s}` (expected {})",
                one_of(Self::ALL.map(Self::name), '`')
            ))
        })
    }
}

/// Settings of [`refine`]: one flat struct, every default documented (see [`Default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineParams {
    /// The error metric. Default: [`RefineMethod::PointToPlane`].
    pub method: RefineMethod,
    /// Points farther apart than this are not paired, metres; also the threshold of the final
    /// evaluation. `None` (the default): twice the voxel size, `voxel_size_m` if given, else the
    /// one `dfc register` chooses for these clouds (about 20000 points): register's inlier
    /// threshold.
    pub threshold_m: Option<f64>,
    /// Most iterations. Default: 30.
    pub max_iterations: usize,
    /// Converged when an update rotates by less than this, radians ... Default: 1e-6.
    pub tolerance_rad: f64,
    /// ... and translates by less than this, metres. Default: 1e-6.
    pub tolerance_m: f64,
    /// Downsample both clouds first to one point per voxel of this edge, metres. `None` (the
    /// default): the clouds as given.
    pub voxel_size_m: Option<f64>,
    /// Nearest neighbours (the point included) of each point for normals (point-to-plane) and
    /// covariances (generalized ICP). Default: 20 (Segal et al.).
    pub num_neighbors: usize,
    /// Generalized ICP: the plane covariances' smallest eigenvalue, against 1 along the surface.
    /// Default: 1e-3 (Segal et al.).
    pub gicp_epsilon: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            method: RefineMethod::PointToPlane,
            threshold_m: None,
            max_iterations: 30,
            tolerance_rad: 1e-6,
            tolerance_m: 1e-6,
            voxel_size_m: None,
            num_neighbors: 20,
            gicp_epsilon: 1e-3,
        }
    }
}

/// The most iterations [`refine`] accepts.
pub const MAX_ITERATIONS: usize = 10_000;

fn positive(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(Error::Config(format!("`{name}` must be a positive number, got {v}")))
    }
}

impl RefineParams {
    /// Checks every value.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        if let Some(v) = self.threshold_m {
            positive("threshold_m", v)?;
        }
        if let Some(v) = self.voxel_size_m {
            positive("voxel_size_m", v)?;
        }
        if !(1..=MAX_ITERATIONS).contains(&self.max_iterations) {
            return Err(Error::Config(format!(
                "`max_iterations` must be from 1 to {MAX_ITERATIONS}, got {}",
                self.max_iterations
            )));
        }
        for (name, v) in [("tolerance_rad", self.tolerance_rad), ("tolerance_m", self.tolerance_m)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!("`{name}` must be a number >= 0, got {v}")));
            }
        }
        if !(3..=MAX_NEIGHBORS).contains(&self.num_neighbors) {
            return Err(Error::Config(format!(
                "`num_neighbors` must be from 3 to {MAX_NEIGHBORS}, got {}",
                self.num_neighbors
            )));
        }
        if !(self.gicp_epsilon > 0.0 && self.gicp_epsilon <= 1.0) {
            return Err(Error::Config(format!(
                "`gicp_epsilon` must be in (0, 1], got {}",
                self.gicp_epsilon
            )));
        }
        Ok(())
    }
}

/// How well a pose aligns two clouds ([`evaluate`]; `Open3D`'s definitions, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// The pose measured, `p_target = T * p_source`, in the clouds' own coordinates.
    pub target_from_source: Transform,
    /// Pairs are closer than this, metres.
    pub threshold_m: f64,
    /// `num_correspondences / num_source_points`.
    pub fitness: f64,
    /// RMS distance of the pairs, metres (0 without pairs).
    pub inlier_rmse_m: f64,
    /// Source points with a target point closer than the threshold.
    pub num_correspondences: usize,
    /// Points of the source (as measured: after downsampling in [`refine`]).
    pub num_source_points: usize,
    /// Points of the target.
    pub num_target_points: usize,
    /// `sum G^T G` over the pairs' target points, about the clouds' origin (module docs).
    pub information: Matrix6,
}

/// Wall time of each stage of [`refine`], milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RefineTimings {
    /// Validation, the working frame and downsampling.
    pub downsample_ms: f64,
    /// The k-d trees, normals or covariances.
    pub normals_ms: f64,
    /// The ICP iterations.
    pub refine_ms: f64,
    /// The evaluation of the result.
    pub evaluate_ms: f64,
    /// Everything above.
    pub total_ms: f64,
}

/// The result of [`refine`]: a value whether or not it converged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refinement {
    /// The refined pose, `p_target = T * p_source`, in the clouds' own coordinates.
    pub target_from_source: Transform,
    /// The pose it started from.
    pub init_target_from_source: Transform,
    /// The metric used.
    pub method: RefineMethod,
    /// Whether it settled within `max_iterations`: an update fell below the tolerances, or the
    /// pose came back within them to one of the last four poses (ICP cycling among a few
    /// pairings, each as good as the others). False also when fewer than six points could be
    /// paired, or the equations were singular.
    pub converged: bool,
    /// Iterations run.
    pub iterations: usize,
    /// The pairing (and evaluation) threshold used, metres.
    pub threshold_m: f64,
    /// Whether it was chosen from the clouds.
    pub threshold_auto: bool,
    /// The voxel size the clouds were downsampled with, metres (`None`: as given).
    pub voxel_size_m: Option<f64>,
    /// The working frame's origin, metres (zero unless the clouds lie far from zero).
    pub origin_m: [f64; 3],
    /// The refined pose measured on the clouds it was refined on, at `threshold_m`.
    pub evaluation: Evaluation,
    /// Wall time per stage.
    pub timings: RefineTimings,
}

/// What each metric needs besides the points.
enum Prepared {
    /// Point-to-point: nothing.
    Points,
    /// Point-to-plane: the target's normals.
    Plane(Vec<Point>),
    /// Generalized ICP: the source's and the target's plane covariances.
    Gicp(Vec<Mat3>, Vec<Mat3>),
}

/// How many earlier poses a new one is compared with to find a cycle.
const CYCLE_WINDOW: usize = 4;

/// Runs `step` (one ICP iteration from a pose) from `start` until an update falls below the
/// tolerances, the pose comes back within them to one of the last [`CYCLE_WINDOW`] poses (ICP
/// cycling among a few pairings, each as good as the others: more iterations only repeat them),
/// no update can be made, or `max_iterations` have run. Returns the pose, the iterations run and
/// whether it converged (the first two stops).
fn iterate(
    start: Transform,
    params: &RefineParams,
    step: impl Fn(&Transform) -> crate::refine::IcpResult,
) -> (Transform, usize, bool) {
    let close = |a: &Transform, b: &Transform| {
        let d = *a * b.inverse();
        let dt = d.translation.iter().map(|v| v * v).sum::<f64>().sqrt();
        d.angle_rad() < params.tolerance_rad && dt < params.tolerance_m
    };
    let mut pose = start;
    let mut recent: std::collections::VecDeque<Transform> = std::collections::VecDeque::new();
    for it in 1..=params.max_iterations {
        let r = step(&pose);
        if r.converged {
            return (r.target_from_source, it, true);
        }
        if r.target_from_source == pose {
            return (pose, it, false); // too few pairs, or singular equations
        }
        let next = r.target_from_source;
        if recent.iter().any(|earlier| close(&next, earlier)) {
            return (next, it, true);
        }
        if recent.len() == CYCLE_WINDOW {
            recent.pop_front();
        }
        recent.push_back(pose);
        pose = next;
    }
    (pose, params.max_iterations, false)
}

/// `t` with its rotation replaced by the nearest rotation (the orthogonal factor of its polar
/// decomposition, by Newton's iteration `X <- (X + X^-T) / 2`, quadratic near a rotation). A
/// matrix printed with few digits is a rotation to 1e-5 only (the demo's `gt.txt`), and ICP keeps
/// whatever scale it starts from: the refined pose should be a rotation.
fn with_nearest_rotation(t: &Transform) -> Transform {
    let mut x = t.rotation;
    for _ in 0..8 {
        let Some(inv) = inverse3(&x) else { return *t };
        let mut next = [[0.0f64; 3]; 3];
        let mut change = 0.0f64;
        for r in 0..3 {
            for c in 0..3 {
                next[r][c] = 0.5 * (x[r][c] + inv[c][r]);
                change = change.max((next[r][c] - x[r][c]).abs());
            }
        }
        x = next;
        if change < 1e-15 {
            break;
        }
    }
    Transform { rotation: x, translation: t.translation }
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// A cloud's points in f64 relative to `origin_m` (exact: f32 values plus a whole-metre shift).
fn coordinates_from(cloud: &PointCloud, origin_m: [f64; 3]) -> Vec<[f64; 3]> {
    let d = [0, 1, 2].map(|k| cloud.origin_m[k] - origin_m[k]);
    cloud.points.iter().map(|p| [0, 1, 2].map(|k| f64::from(p[k]) + d[k])).collect()
}

/// Both clouds relative to one working origin (no copy when they already are).
fn in_frame<'a>(
    cloud: &'a PointCloud,
    origin_m: [f64; 3],
    store: &'a mut Option<PointCloud>,
) -> &'a PointCloud {
    if cloud.origin_m == origin_m { cloud } else { store.insert(cloud.relative_to(origin_m)) }
}

/// `A^T m A` with `A = [[I, 0], [-[o]x, I]]`: an information matrix of points measured from `o`
/// made one of the same points measured from zero (`G(q + o) = G(q) A`).
fn information_about_zero(m: &Matrix6, o: [f64; 3]) -> Matrix6 {
    if o == [0.0; 3] {
        return *m;
    }
    let mut a = [[0.0f64; 6]; 6];
    for i in 0..6 {
        a[i][i] = 1.0;
    }
    // -[o]x in the lower-left block.
    let skew = [[0.0, -o[2], o[1]], [o[2], 0.0, -o[0]], [-o[1], o[0], 0.0]];
    for r in 0..3 {
        for c in 0..3 {
            a[3 + r][c] = -skew[r][c];
        }
    }
    let mut ma = [[0.0f64; 6]; 6];
    for r in 0..6 {
        for c in 0..6 {
            ma[r][c] = (0..6).map(|k| m[r][k] * a[k][c]).sum();
        }
    }
    let mut out = [[0.0f64; 6]; 6];
    for r in 0..6 {
        for c in 0..6 {
            out[r][c] = (0..6).map(|k| a[k][r] * ma[k][c]).sum();
        }
    }
    out
}

/// [`evaluate`] on f64 points in one frame (`t` in that frame); the information matrix is
/// moved to be about the clouds' origin, `origin_m` being the frame's.
fn evaluate_points(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    t: &Transform,
    threshold_m: f64,
    origin_m: [f64; 3],
) -> Result<(usize, f64, Matrix6)> {
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(target)
        .map_err(|e| Error::InvalidInput(format!("cannot index the target's points: {e:?}")))?;
    let max2 = threshold_m * threshold_m;
    // Per fixed chunk, then added in order: the same sums on every thread count.
    let parts: Vec<(usize, f64, Matrix6)> = source
        .par_chunks(4096)
        .map(|chunk| {
            let mut count = 0usize;
            let mut sse = 0.0f64;
            let mut m = [[0.0f64; 6]; 6];
            for p in chunk {
                let q = t.apply_f64(*p);
                let nn = tree.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute();
                let y = target[nn.item as usize];
                let d2 = (q[0] - y[0]).powi(2) + (q[1] - y[1]).powi(2) + (q[2] - y[2]).powi(2);
                if d2 >= max2 {
                    continue;
                }
                count += 1;
                sse += d2;
                let (x, yy, z) = (y[0], y[1], y[2]);
                // Rows of G: the displacement of y under the twist [w; v] is w x y + v.
                let g =
                    [[0.0, z, -yy, 1.0, 0.0, 0.0], [-z, 0.0, x, 0.0, 1.0, 0.0], [yy, -x, 0.0, 0.0, 0.0, 1.0]];
                for row in &g {
                    for a in 0..6 {
                        for b in 0..6 {
                            m[a][b] += row[a] * row[b];
                        }
                    }
                }
            }
            (count, sse, m)
        })
        .collect();
    let mut count = 0;
    let mut sse = 0.0;
    let mut m = [[0.0f64; 6]; 6];
    for (c, s, pm) in &parts {
        count += c;
        sse += s;
        for a in 0..6 {
            for b in 0..6 {
                m[a][b] += pm[a][b];
            }
        }
    }
    Ok((count, sse, information_about_zero(&m, origin_m)))
}

fn evaluation_of(
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    working: &Transform,
    in_clouds_frame: Transform,
    threshold_m: f64,
    origin_m: [f64; 3],
) -> Result<Evaluation> {
    let (count, sse, information) = evaluate_points(source, target, working, threshold_m, origin_m)?;
    Ok(Evaluation {
        target_from_source: in_clouds_frame,
        threshold_m,
        fitness: if source.is_empty() { 0.0 } else { count as f64 / source.len() as f64 },
        inlier_rmse_m: if count == 0 { 0.0 } else { (sse / count as f64).sqrt() },
        num_correspondences: count,
        num_source_points: source.len(),
        num_target_points: target.len(),
        information,
    })
}

/// Measures how well `target_from_source` (in the clouds' own coordinates) aligns `source` with
/// `target`: fitness, inlier RMSE, correspondence count and information matrix, with
/// `Open3D`'s definitions (module docs) at `threshold_m` metres.
///
/// # Errors
/// [`Error::InvalidInput`] for an empty cloud or a non-finite coordinate; [`Error::Config`] for a
/// threshold that is not a positive number.
///
/// # Examples
/// ```
/// use dfc_core::{PointCloud, Transform, local::evaluate};
///
/// let target = PointCloud::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
/// let source = PointCloud::new(vec![[0.0, 0.0, 0.05], [1.0, 0.0, 0.5]]);
/// let e = evaluate(&source, &target, &Transform::IDENTITY, 0.1).unwrap();
/// assert_eq!((e.num_correspondences, e.fitness), (1, 0.5));
/// assert!((e.inlier_rmse_m - 0.05).abs() < 1e-9);
/// assert_eq!(e.information[5][5], 1.0); // one pair: one unit of translation information
/// ```
pub fn evaluate(
    source: &PointCloud,
    target: &PointCloud,
    target_from_source: &Transform,
    threshold_m: f64,
) -> Result<Evaluation> {
    let threshold_m = positive("threshold_m", threshold_m)?;
    source.validate("source")?;
    target.validate("target")?;
    let origin = working_origin(target, &[source, target]);
    let (s, t) = (coordinates_from(source, origin), coordinates_from(target, origin));
    evaluation_of(&s, &t, &target_from_source.relative_to(origin), *target_from_source, threshold_m, origin)
}

/// Refines `init` (`target_from_source` in the clouds' own coordinates) by ICP or generalized
/// ICP (module docs, `params` for the settings). Not converging is a value
/// (`converged: false`), not an error.
///
/// # Errors
/// [`Error::Config`] for a bad setting ([`RefineParams::validate`]); [`Error::InvalidInput`] for
/// an empty cloud, a non-finite coordinate, or clouds whose threshold cannot be chosen (every
/// point identical).
///
/// # Examples
/// ```
/// use dfc_core::local::{RefineMethod, RefineParams, refine};
/// use dfc_core::{PointCloud, Transform};
///
/// // Three perpendicular wavy walls, and the same moved by a few centimetres.
/// let mut pts = Vec::new();
/// for i in 0..30 {
///     for j in 0..30 {
///         let (a, b) = (i as f32 * 0.05, j as f32 * 0.05);
///         let w = 0.05 * (5.0 * a).sin() * (4.0 * b).cos();
///         pts.extend([[a, b, w], [a, w, b], [w, a, b]]);
///     }
/// }
/// let truth = Transform::from_axis_angle([0.2, 1.0, 0.1], 0.05, [0.03, -0.02, 0.01]);
/// let target = PointCloud::new(pts.clone());
/// let source = PointCloud::new(pts.iter().map(|p| truth.inverse().apply(*p)).collect());
///
/// let params = RefineParams { method: RefineMethod::Gicp, threshold_m: Some(0.2), ..RefineParams::default() };
/// let r = refine(&source, &target, &Transform::IDENTITY, &params).unwrap();
/// assert!(r.converged && r.evaluation.fitness > 0.99);
/// let e = dfc_core::metrics::pose_error(&r.target_from_source, &truth);
/// assert!(e.rotation_deg < 0.01 && e.translation_m < 1e-3);
/// ```
pub fn refine(
    source: &PointCloud,
    target: &PointCloud,
    init: &Transform,
    params: &RefineParams,
) -> Result<Refinement> {
    let t0 = Instant::now();
    params.validate()?;
    source.validate("source")?;
    target.validate("target")?;
    let origin = working_origin(target, &[source, target]);
    let (mut s_store, mut t_store) = (None, None);
    let (src, tgt) = (in_frame(source, origin, &mut s_store), in_frame(target, origin, &mut t_store));
    let (src, tgt) = match params.voxel_size_m {
        Some(v) => {
            let (s, t) = rayon::join(|| voxel_down(src, v), || voxel_down(tgt, v));
            (std::borrow::Cow::Owned(s?), std::borrow::Cow::Owned(t?))
        }
        None => (std::borrow::Cow::Borrowed(src), std::borrow::Cow::Borrowed(tgt)),
    };
    let (threshold_m, threshold_auto) = match (params.threshold_m, params.voxel_size_m) {
        (Some(v), _) => (v, false),
        (None, Some(v)) => (2.0 * v, true),
        (None, None) => {
            let (voxel, _) = Registrar::new(Config::default())?.voxel_size(&src, &tgt)?;
            (2.0 * voxel, true)
        }
    };
    let mut timings = RefineTimings { downsample_ms: ms(t0), ..RefineTimings::default() };

    let t = Instant::now();
    let target_index = PointIndex::new(&tgt.points)?;
    let k = params.num_neighbors;
    let prepared = match params.method {
        RefineMethod::PointToPoint => Prepared::Points,
        RefineMethod::PointToPlane => {
            Prepared::Plane(shape_normals(&neighbourhood_shapes(&tgt.points, &target_index, k)))
        }
        RefineMethod::Gicp => {
            let source_index = PointIndex::new(&src.points)?;
            let (sc, tc) = rayon::join(
                || {
                    plane_covariances(
                        &neighbourhood_shapes(&src.points, &source_index, k),
                        params.gicp_epsilon,
                    )
                },
                || {
                    plane_covariances(
                        &neighbourhood_shapes(&tgt.points, &target_index, k),
                        params.gicp_epsilon,
                    )
                },
            );
            Prepared::Gicp(sc, tc)
        }
    };
    timings.normals_ms = ms(t);

    let t = Instant::now();
    let one_step = |method| IcpParams {
        method,
        max_correspondence_distance_m: threshold_m,
        max_iterations: 1,
        tolerance_rad: params.tolerance_rad,
        tolerance_m: params.tolerance_m,
    };
    let step = |pose: &Transform| match &prepared {
        Prepared::Points => {
            icp(&src.points, &tgt.points, None, &target_index, pose, &one_step(IcpMethod::PointToPoint))
        }
        Prepared::Plane(normals) => icp(
            &src.points,
            &tgt.points,
            Some(normals),
            &target_index,
            pose,
            &one_step(IcpMethod::PointToPlane),
        ),
        Prepared::Gicp(sc, tc) => gicp(
            &src.points,
            sc,
            &tgt.points,
            tc,
            &target_index,
            pose,
            &GicpParams {
                max_correspondence_distance_m: threshold_m,
                max_iterations: 1,
                tolerance_rad: params.tolerance_rad,
                tolerance_m: params.tolerance_m,
            },
        ),
    };
    // In the working frame first, then a rotation: the nearest rotation moves the points near
    // the frame's origin least, and those are the clouds (made one about a zero 5000 km away,
    // a rotation printed with 6 digits would move the clouds by metres).
    let (pose, iterations, converged) =
        iterate(with_nearest_rotation(&init.relative_to(origin)), params, step);
    timings.refine_ms = ms(t);

    let t = Instant::now();
    let in_clouds_frame = if origin == [0.0; 3] { pose } else { pose.from_relative(origin) };
    let evaluation = evaluation_of(
        &coordinates_from(&src, origin),
        &coordinates_from(&tgt, origin),
        &pose,
        in_clouds_frame,
        threshold_m,
        origin,
    )?;
    timings.evaluate_ms = ms(t);
    timings.total_ms = ms(t0);
    Ok(Refinement {
        target_from_source: in_clouds_frame,
        init_target_from_source: *init,
        method: params.method,
        converged,
        iterations,
        threshold_m,
        threshold_auto,
        voxel_size_m: params.voxel_size_m,
        origin_m: origin,
        evaluation,
        timings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fitness, SSE and information matrix by brute force over every pair of points.
    fn brute(source: &[[f64; 3]], target: &[[f64; 3]], t: &Transform, thr: f64) -> (usize, f64, Matrix6) {
        let mut count = 0;
        let mut sse = 0.0;
        let mut m = [[0.0f64; 6]; 6];
        for p in source {
            let q = t.apply_f64(*p);
            let (d2, y) = target
                .iter()
                .map(|y| ((q[0] - y[0]).powi(2) + (q[1] - y[1]).powi(2) + (q[2] - y[2]).powi(2), *y))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            if d2 < thr * thr {
                count += 1;
                sse += d2;
                let g = [
                    [0.0, y[2], -y[1], 1.0, 0.0, 0.0],
                    [-y[2], 0.0, y[0], 0.0, 1.0, 0.0],
                    [y[1], -y[0], 0.0, 0.0, 0.0, 1.0],
                ];
                for row in &g {
                    for a in 0..6 {
                        for b in 0..6 {
                            m[a][b] += row[a] * row[b];
                        }
                    }
                }
            }
        }
        (count, sse, m)
    }

    fn wavy(n: usize, seed: f32) -> Vec<Point> {
        (0..n)
            .map(|i| {
                let f = i as f32 + seed;
                [(f * 0.37).sin() * 2.0, (f * 0.71).cos() * 1.5, (f * 0.13).sin() + 0.01 * f.sqrt()]
            })
            .collect()
    }

    fn assert_close(a: &Matrix6, b: &Matrix6, rel: f64) {
        for r in 0..6 {
            for c in 0..6 {
                let scale = b[r][c].abs().max(1.0);
                assert!((a[r][c] - b[r][c]).abs() <= rel * scale, "[{r}][{c}]: {} vs {}", a[r][c], b[r][c]);
            }
        }
    }

    #[test]
    fn evaluation_matches_a_brute_force_oracle() {
        let (target, source) = (wavy(700, 0.0), wavy(500, 0.3));
        let t = Transform::from_axis_angle([0.1, 0.3, 1.0], 0.02, [0.01, -0.02, 0.0]);
        let e =
            evaluate(&PointCloud::new(source.clone()), &PointCloud::new(target.clone()), &t, 0.15).unwrap();
        let f64s = |p: &[Point]| p.iter().map(|q| q.map(f64::from)).collect::<Vec<_>>();
        let (count, sse, m) = brute(&f64s(&source), &f64s(&target), &t, 0.15);
        assert!(count > 50 && count < 500, "{count}");
        assert_eq!((e.num_correspondences, e.num_source_points, e.num_target_points), (count, 500, 700));
        assert_eq!(e.fitness, count as f64 / 500.0);
        assert!((e.inlier_rmse_m - (sse / count as f64).sqrt()).abs() < 1e-12);
        assert_close(&e.information, &m, 1e-12);
        assert_eq!(e.information[5][5], count as f64);
    }

    #[test]
    fn far_from_zero_the_information_matrix_is_about_the_clouds_origin() {
        // The same clouds moved 3 km out (stored as f64 relative to an origin): the same pairs,
        // and the information matrix of the far coordinates themselves.
        let (target, source) = (wavy(600, 0.0), wavy(400, 0.2));
        let t = Transform::from_axis_angle([0.0, 0.3, 1.0], 0.01, [0.02, 0.0, -0.01]);
        let by = [3000.0, -2000.0, 50.0];
        let far = |p: &[Point]| -> Vec<[f64; 3]> {
            p.iter().map(|q| [0, 1, 2].map(|k| f64::from(q[k]) + by[k])).collect()
        };
        let (fs, ft) = (PointCloud::from_f64(&far(&source), None), PointCloud::from_f64(&far(&target), None));
        assert_ne!(ft.origin_m, [0.0; 3]);
        let t_far = t.from_relative(by);
        let e_far = evaluate(&fs, &ft, &t_far, 0.2).unwrap();
        let e_near =
            evaluate(&PointCloud::new(source.clone()), &PointCloud::new(target.clone()), &t, 0.2).unwrap();
        assert_eq!(e_far.num_correspondences, e_near.num_correspondences);
        // The far points are stored as f32 offsets from a whole-metre origin: 1e-8 m apart.
        assert!((e_far.inlier_rmse_m - e_near.inlier_rmse_m).abs() < 1e-6);
        assert_eq!(e_far.target_from_source, t_far);
        let coordinates = |c: &PointCloud| c.coordinates_m().collect::<Vec<_>>();
        let (count, _, direct) = brute(&coordinates(&fs), &coordinates(&ft), &t_far, 0.2);
        assert_eq!(count, e_far.num_correspondences);
        // Entries up to 1e7 x count: agreement to 1e-9 of each entry's size.
        assert_close(&e_far.information, &direct, 1e-9);
    }

    #[test]
    fn a_cycle_among_a_few_poses_is_settled_and_a_stuck_step_is_not() {
        use crate::refine::IcpResult;
        let poses: Vec<Transform> = (0..3)
            .map(|k| Transform::from_axis_angle([0.0, 0.0, 1.0], 1e-4 * f64::from(k), [0.0; 3]))
            .collect();
        let result = |t: Transform, converged: bool| IcpResult {
            target_from_source: t,
            iterations: 1,
            converged,
            fitness: 1.0,
            rmse_m: 0.0,
        };
        let which = |t: &Transform| poses.iter().position(|p| p == t).unwrap();
        let params = RefineParams::default();
        // 0 -> 1 -> 2 -> 0: back to the first pose on the third step.
        let (pose, iterations, converged) =
            iterate(poses[0], &params, |t| result(poses[(which(t) + 1) % 3], false));
        assert_eq!((pose, iterations, converged), (poses[0], 3, true));
        // A step that cannot move (too few pairs): stops at once, not converged.
        assert_eq!(iterate(poses[1], &params, |t| result(*t, false)), (poses[1], 1, false));
        // Every step moves on (never back): max_iterations, not converged.
        let drift = |t: &Transform| {
            result(Transform { translation: [t.translation[0] + 1.0, 0.0, 0.0], ..*t }, false)
        };
        let (_, iterations, converged) =
            iterate(poses[0], &RefineParams { max_iterations: 7, ..params }, drift);
        assert_eq!((iterations, converged), (7, false));
    }

    #[test]
    fn the_initial_rotation_is_made_a_rotation() {
        let mut t = Transform::from_axis_angle([0.3, -1.0, 0.5], 0.7, [1.0, 2.0, 3.0]);
        let exact = t;
        // Nine printed digits and a 1e-5 scale, as a rounded ground-truth file has.
        for row in &mut t.rotation {
            for v in row.iter_mut() {
                *v = (*v * 1e9).round() / 1e9 * (1.0 - 1e-5);
            }
        }
        let fixed = with_nearest_rotation(&t);
        for a in 0..3 {
            for b in 0..3 {
                let dot: f64 = (0..3).map(|k| fixed.rotation[k][a] * fixed.rotation[k][b]).sum();
                assert!((dot - f64::from(u8::from(a == b))).abs() < 1e-14, "{a}{b}: {dot}");
                assert!((fixed.rotation[a][b] - exact.rotation[a][b]).abs() < 1e-8);
            }
        }
        assert_eq!(fixed.translation, t.translation);
        assert_eq!(with_nearest_rotation(&Transform::IDENTITY), Transform::IDENTITY);
    }

    #[test]
    fn settings_are_checked_by_name() {
        let c = PointCloud::new(wavy(50, 0.0));
        for (p, want) in [
            (RefineParams { threshold_m: Some(-1.0), ..RefineParams::default() }, "threshold_m"),
            (RefineParams { voxel_size_m: Some(f64::NAN), ..RefineParams::default() }, "voxel_size_m"),
            (RefineParams { max_iterations: 0, ..RefineParams::default() }, "max_iterations"),
            (RefineParams { num_neighbors: 2, ..RefineParams::default() }, "num_neighbors"),
            (RefineParams { gicp_epsilon: 0.0, ..RefineParams::default() }, "gicp_epsilon"),
            (RefineParams { tolerance_m: -1.0, ..RefineParams::default() }, "tolerance_m"),
        ] {
            let e = refine(&c, &c, &Transform::IDENTITY, &p).unwrap_err().to_string();
            assert!(e.contains(want), "{e}");
        }
        let e = evaluate(&c, &PointCloud::default(), &Transform::IDENTITY, 0.1).unwrap_err().to_string();
        assert!(e.contains("no points") && e.contains("target"), "{e}");
        let e = evaluate(&c, &c, &Transform::IDENTITY, 0.0).unwrap_err().to_string();
        assert!(e.contains("threshold_m"), "{e}");
        for name in ["point_to_point", "point-to-plane", "gicp"] {
            assert!(name.parse::<RefineMethod>().is_ok(), "{name}");
        }
        let e = "icp".parse::<RefineMethod>().unwrap_err().to_string();
        assert!(e.contains("`point_to_point`, `point_to_plane` or `gicp`"), "{e}");
    }

    #[test]
    fn every_method_converges_and_far_from_zero_gives_the_same_pose() {
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let (a, b) = (i as f32 * 0.05, j as f32 * 0.05);
                let w = 0.05 * (5.0 * a).sin() * (4.0 * b).cos();
                pts.extend([[a, b, w], [a, w, b], [w, a, b]]);
            }
        }
        let truth = Transform::from_axis_angle([0.2, 1.0, 0.1], 0.05, [0.03, -0.02, 0.01]);
        let target = PointCloud::new(pts.clone());
        let source = PointCloud::new(pts.iter().map(|p| truth.inverse().apply(*p)).collect());
        let by = [400_000.0, 5_000_000.0, 20.0];
        let far = |c: &PointCloud| {
            PointCloud::from_f64(
                &c.coordinates_m().map(|p| [0, 1, 2].map(|k| p[k] + by[k])).collect::<Vec<_>>(),
                None,
            )
        };
        for method in RefineMethod::ALL {
            let params = RefineParams { method, threshold_m: Some(0.2), ..RefineParams::default() };
            let r = refine(&source, &target, &Transform::IDENTITY, &params).unwrap();
            let e = crate::metrics::pose_error(&r.target_from_source, &truth);
            assert!(r.converged && r.evaluation.fitness > 0.99, "{method}: {r:?}");
            assert!(e.rotation_deg < 0.02 && e.translation_m < 1e-3, "{method}: {e:?}");
            let rf = refine(&far(&source), &far(&target), &Transform::IDENTITY.from_relative(by), &params)
                .unwrap();
            assert_ne!(rf.origin_m, [0.0; 3]);
            let ef = crate::metrics::pose_error(&rf.target_from_source.relative_to(by), &truth);
            assert!(
                rf.converged && ef.rotation_deg < 0.02 && ef.translation_m < 1e-3,
                "{method} far: {ef:?}"
            );
            assert!((rf.evaluation.fitness - r.evaluation.fitness).abs() < 0.01, "{method}");
        }
    }
}
