//! Lower-overlap pairs cut out of real ones (`dfc synth --from-real MANIFEST`).
//!
//! Real 3DLoMatch-style pairs (10-30 % overlap) are whole fragments that happen to share little.
//! From a real pair with ground truth, this module makes such pairs by cropping the source
//! and/or the target, so that the shared region shrinks while each cloud keeps most of its
//! points, then moving the cropped source by a random rigid motion:
//!
//! - **Crops** ([`CropShape`]), all defined in the target's frame (the source is mapped there by
//!   the ground truth): a *plane cut* (the signed distance to a random plane through the shared
//!   region), a *view cone* (the angle to the axis of a cone from a random viewpoint) and a
//!   *partial sweep* (the azimuth around the cloud's vertical axis, that of least spread). Each
//!   is a scalar field `f`; the source keeps `f <= source_max`, the target `f >= target_min`
//!   ([`Cut`]): both cropped with a shared band between the two thresholds ([`CropMode::Both`]),
//!   or only one of them cropped.
//! - **Steering**: for each attempt (random shape, mode and placement) the thresholds are
//!   scanned on the clouds voxelised at the pair's `voxel_m`, and the candidate whose overlap is
//!   nearest a goal drawn in the requested range, with both clouds keeping at least
//!   [`CropOptions::min_keep`] of their points, is cut from the full clouds. Its overlap is then
//!   measured exactly as the synthetic generator measures it ([`crate::stats::overlap_ratio`],
//!   on the clouds as written, under the written ground truth) and the crop is accepted if it
//!   lies in range; otherwise the next attempt runs, up to [`CropOptions::max_attempts`], after
//!   which the crop is skipped with a reason.
//! - **Motion**: the cropped source is moved by a rotation uniform on SO(3) and a translation
//!   uniform in the cube of half side the source's RMS radius; the ground truth becomes
//!   `target_from_source * inverse(motion)` exactly.
//! - **Downsampling**: both clouds are first voxelised at [`CropOptions::downsample_voxels`]
//!   times `voxel_m` (default 0.5: finer than the protocol voxel, so registration sees the same
//!   clouds, and far fewer bytes on disk).
//!
//! Crop `k` of pair `i` uses the sub-seed `pair_seed(pair_seed(seed, i), k)`: the output does not
//! depend on the thread count or on the other crops.

use std::fmt::Write as _;
use std::path::Path;

use dfc_core::geometry::PointIndex;
use dfc_core::geometry::eigen::sym_eigen3;
use dfc_core::geometry::voxel_down;
use dfc_core::io::manifest::{PairSpec, format_pairs_tsv};
use dfc_core::{Error, Point, PointCloud, Result, Transform};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::math::{V3, add, cross, dot, norm, normalize, scale, sub};
use crate::{gauss, pair_seed, random_motion, stats};

/// Everything that decides the cropped pairs. Equal options give identical output.
#[derive(Debug, Clone, PartialEq)]
pub struct CropOptions {
    /// Master seed.
    pub seed: u64,
    /// Crops made from each manifest row.
    pub crops_per_pair: usize,
    /// Per-dataset overrides of `crops_per_pair`: `(dataset label of the input row, crops)`;
    /// 0 leaves that dataset out.
    pub dataset_crops: Vec<(String, usize)>,
    /// Accepted overlap range `[lo, hi]` (fractions, see [`crate::stats::overlap_ratio`]).
    pub overlap: (f64, f64),
    /// The least fraction of its (downsampled) points each cropped cloud keeps.
    pub min_keep: f64,
    /// Attempts (shape, mode, placement) per crop before it is skipped.
    pub max_attempts: usize,
    /// Voxelise both clouds at this many protocol voxels before cropping; 0 keeps every point.
    pub downsample_voxels: f64,
}

impl Default for CropOptions {
    fn default() -> Self {
        Self {
            seed: 0,
            crops_per_pair: 4,
            dataset_crops: Vec::new(),
            overlap: (0.1, 0.3),
            min_keep: 0.3,
            max_attempts: 64,
            downsample_voxels: 0.5,
        }
    }
}

impl CropOptions {
    /// The crops made from a row labelled `dataset`.
    #[must_use]
    pub fn crops_for(&self, dataset: &str) -> usize {
        self.dataset_crops.iter().rev().find(|(d, _)| d == dataset).map_or(self.crops_per_pair, |(_, n)| *n)
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Config`] for an empty overlap range or a parameter out of its domain.
    pub fn validate(&self) -> Result<()> {
        crate::validate_overlap(self.overlap)?;
        if self.crops_per_pair == 0 {
            return Err(Error::Config("--crops-per-pair must be at least 1".into()));
        }
        if !(0.0..1.0).contains(&self.min_keep) {
            return Err(Error::Config(format!("min_keep must lie in [0, 1), got {}", self.min_keep)));
        }
        if self.max_attempts == 0 {
            return Err(Error::Config("max_attempts must be at least 1".into()));
        }
        if !(self.downsample_voxels.is_finite() && self.downsample_voxels >= 0.0) {
            return Err(Error::Config(format!(
                "downsample_voxels must be >= 0, got {}",
                self.downsample_voxels
            )));
        }
        Ok(())
    }
}

/// A scalar field over the target's frame whose level sets cut the clouds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CropShape {
    /// Signed distance to the plane through `origin` with unit `normal`, metres.
    Plane {
        /// A point of the plane.
        origin: V3,
        /// Unit normal.
        normal: V3,
    },
    /// Angle between `p - apex` and the unit `axis`, radians (0 on the axis): a view cone.
    Cone {
        /// The viewpoint.
        apex: V3,
        /// Unit viewing direction.
        axis: V3,
    },
    /// Azimuth of `p` around the line through `center` along the unit `axis`, radians in
    /// (-pi, pi], measured from the unit direction `reference` (perpendicular to `axis`).
    Sweep {
        /// A point of the axis.
        center: V3,
        /// Unit (vertical) axis.
        axis: V3,
        /// Unit direction of azimuth 0.
        reference: V3,
    },
}

impl CropShape {
    /// The field at `p` (target frame).
    #[must_use]
    pub fn value(&self, p: V3) -> f64 {
        match *self {
            CropShape::Plane { origin, normal } => dot(sub(p, origin), normal),
            CropShape::Cone { apex, axis } => {
                let d = sub(p, apex);
                let n = norm(d);
                if n == 0.0 { 0.0 } else { (dot(d, axis) / n).clamp(-1.0, 1.0).acos() }
            }
            CropShape::Sweep { center, axis, reference } => {
                let d = sub(p, center);
                let y = cross(axis, reference);
                dot(d, y).atan2(dot(d, reference))
            }
        }
    }

    /// `plane`, `cone` or `sweep`.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            CropShape::Plane { .. } => "plane",
            CropShape::Cone { .. } => "cone",
            CropShape::Sweep { .. } => "sweep",
        }
    }
}

/// Which clouds a cut crops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CropMode {
    /// Both: the source keeps one side, the target the other, with a shared band.
    Both,
    /// Only the source.
    SourceOnly,
    /// Only the target.
    TargetOnly,
}

impl CropMode {
    /// `both`, `source` or `target`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            CropMode::Both => "both",
            CropMode::SourceOnly => "source",
            CropMode::TargetOnly => "target",
        }
    }
}

/// A cut: with `g = sign * shape.value(p)` in the target's frame, the source keeps
/// `g <= source_max` and the target keeps `g >= target_min` (infinite where not cropped).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cut {
    /// The field.
    pub shape: CropShape,
    /// +1 or -1: which side is whose.
    pub sign: f64,
    /// Which clouds are cropped.
    pub mode: CropMode,
    /// The source keeps `g <= source_max`.
    pub source_max: f64,
    /// The target keeps `g >= target_min`.
    pub target_min: f64,
}

impl Cut {
    fn g(&self, p: V3) -> f64 {
        self.sign * self.shape.value(p)
    }

    /// Whether the source point `p_target_frame` (already mapped by the ground truth) is kept.
    #[must_use]
    pub fn keeps_source(&self, p_target_frame: V3) -> bool {
        self.g(p_target_frame) <= self.source_max
    }

    /// Whether the target point `p` is kept.
    #[must_use]
    pub fn keeps_target(&self, p: V3) -> bool {
        self.g(p) >= self.target_min
    }
}

/// A cropped, moved pair.
#[derive(Debug, Clone)]
pub struct CroppedPair {
    /// The cropped source, moved by `motion`.
    pub source: PointCloud,
    /// The cropped target (its frame unchanged).
    pub target: PointCloud,
    /// For each source point, its index in [`PreparedPair::source_points`].
    pub source_indices: Vec<u32>,
    /// Ground truth: `original target_from_source * inverse(motion)`.
    pub target_from_source: Transform,
    /// The rigid motion applied to the cropped source.
    pub motion: Transform,
    /// Overlap as [`crate::stats::overlap_ratio`] measures it on these clouds.
    pub overlap: f64,
    /// Fraction of the (downsampled) source kept.
    pub source_kept: f64,
    /// Fraction of the (downsampled) target kept.
    pub target_kept: f64,
    /// The cut applied.
    pub cut: Cut,
    /// Attempts used (1 = the first placement worked).
    pub attempts: usize,
}

/// The outcome of one crop.
#[derive(Debug, Clone)]
pub enum CropResult {
    /// A pair in range.
    Made(Box<CroppedPair>),
    /// No attempt reached the range with enough points kept.
    Skipped {
        /// Why.
        reason: String,
    },
}

fn to_v3(p: Point) -> V3 {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}

fn to_point(p: V3) -> Point {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

fn centroid(points: &[V3]) -> V3 {
    let mut s = [0.0; 3];
    for p in points {
        s = add(s, *p);
    }
    scale(s, 1.0 / points.len().max(1) as f64)
}

fn rms_radius(points: &[V3], c: V3) -> f64 {
    (points.iter().map(|p| dot(sub(*p, c), sub(*p, c))).sum::<f64>() / points.len().max(1) as f64).sqrt()
}

fn random_unit(rng: &mut impl Rng) -> V3 {
    loop {
        let v = [gauss(rng), gauss(rng), gauss(rng)];
        if norm(v) > 1e-9 {
            return normalize(v);
        }
    }
}

/// Value at quantile `q` of sorted `v`.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted[i]
}

/// A real pair, downsampled and indexed once for all its crops.
#[derive(Debug)]
pub struct PreparedPair {
    /// The source the crops cut (downsampled), in its own frame.
    pub source_points: Vec<Point>,
    /// The same, mapped into the target's frame by the ground truth.
    source_t: Vec<V3>,
    /// The target the crops cut (downsampled).
    pub target_points: Vec<Point>,
    target_v: Vec<V3>,
    /// The ground truth of the real pair.
    pub target_from_source: Transform,
    /// The protocol voxel.
    pub voxel_m: f64,
    /// Overlap of the uncropped pair ([`crate::stats::overlap_ratio`]).
    pub overlap: f64,
    // Steering grid: both clouds voxelised at voxel_m (source in the target's frame), and for
    // each grid source point the grid target points within one voxel (CSR).
    grid_source: Vec<V3>,
    grid_target: Vec<V3>,
    nb_offsets: Vec<u32>,
    nb_indices: Vec<u32>,
    shared_centroid: V3,
    shared_radius: f64,
    source_centroid: V3,
    target_centroid: V3,
    up: V3,
    motion_translation_m: f64,
}

impl PreparedPair {
    /// Downsamples (see [`CropOptions::downsample_voxels`]) and indexes a real pair.
    ///
    /// # Errors
    /// [`Error::Config`] for a non-positive voxel or bad options; [`Error::InvalidInput`] for
    /// empty clouds or a pair that shares no point under its ground truth.
    pub fn new(
        source: &PointCloud,
        target: &PointCloud,
        target_from_source: &Transform,
        voxel_m: f64,
        options: &CropOptions,
    ) -> Result<Self> {
        options.validate()?;
        if !(voxel_m.is_finite() && voxel_m > 0.0) {
            return Err(Error::Config(format!("voxel_m must be positive, got {voxel_m}")));
        }
        let down = |c: &PointCloud| -> Result<Vec<Point>> {
            if options.downsample_voxels > 0.0 {
                Ok(voxel_down(&PointCloud::new(c.points.clone()), options.downsample_voxels * voxel_m)?
                    .points)
            } else {
                Ok(c.points.clone())
            }
        };
        let source_points = down(source)?;
        let target_points = down(target)?;
        if source_points.is_empty() || target_points.is_empty() {
            return Err(Error::InvalidInput("cannot crop an empty cloud".into()));
        }
        let source_t: Vec<V3> =
            source_points.iter().map(|p| target_from_source.apply_f64(to_v3(*p))).collect();
        let target_v: Vec<V3> = target_points.iter().map(|p| to_v3(*p)).collect();
        let overlap = stats::overlap_ratio(&source_points, &target_points, target_from_source, voxel_m)?;

        let gs = voxel_down(&PointCloud::new(source_t.iter().map(|p| to_point(*p)).collect()), voxel_m)?;
        let gt = voxel_down(&PointCloud::new(target_points.clone()), voxel_m)?;
        let index = PointIndex::new(&gt.points)?;
        let mut nb_offsets = vec![0u32];
        let mut nb_indices = Vec::new();
        let mut nb = Vec::new();
        let mut shared = Vec::new();
        for p in &gs.points {
            index.knn_within(p, 32, voxel_m as f32, &mut nb);
            nb_indices.extend(nb.iter().map(|(j, _)| *j));
            nb_offsets.push(nb_indices.len() as u32);
            if !nb.is_empty() {
                shared.push(to_v3(*p));
            }
        }
        if shared.is_empty() {
            return Err(Error::InvalidInput("the pair shares no point under its ground truth".into()));
        }
        let grid_source: Vec<V3> = gs.points.iter().map(|p| to_v3(*p)).collect();
        let grid_target: Vec<V3> = gt.points.iter().map(|p| to_v3(*p)).collect();
        let shared_centroid = centroid(&shared);
        let shared_radius = rms_radius(&shared, shared_centroid).max(voxel_m);
        let target_centroid = centroid(&grid_target);
        let mut cov = [[0.0; 3]; 3];
        for p in &grid_target {
            let d = sub(*p, target_centroid);
            for (r, row) in cov.iter_mut().enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    *v += d[r] * d[c];
                }
            }
        }
        let up = sym_eigen3(&cov).vectors[0];
        let src_own: Vec<V3> = source_points.iter().map(|p| to_v3(*p)).collect();
        let motion_translation_m = rms_radius(&src_own, centroid(&src_own)).max(voxel_m);
        Ok(Self {
            source_centroid: centroid(&grid_source),
            source_points,
            source_t,
            target_points,
            target_v,
            target_from_source: *target_from_source,
            voxel_m,
            overlap,
            grid_source,
            grid_target,
            nb_offsets,
            nb_indices,
            shared_centroid,
            shared_radius,
            target_centroid,
            up: normalize(up),
            motion_translation_m,
        })
    }

    fn random_cut_shape(&self, rng: &mut ChaCha8Rng) -> CropShape {
        let r = self.shared_radius;
        let jitter = |rng: &mut ChaCha8Rng, s: f64| [gauss(rng) * s, gauss(rng) * s, gauss(rng) * s];
        let c = add(self.shared_centroid, jitter(rng, 0.25 * r));
        match rng.random_range(0..3u32) {
            0 => {
                // Tilted towards the line from the source's centre to the target's, which
                // separates what each cloud sees alone.
                let bias = normalize(sub(self.target_centroid, self.source_centroid));
                let w: f64 = rng.random_range(0.0..1.5);
                let normal = normalize(add(random_unit(rng), scale(bias, w)));
                CropShape::Plane { origin: c, normal }
            }
            1 => {
                let dist: f64 = rng.random_range(1.5..3.0);
                let apex = add(c, scale(random_unit(rng), dist * r));
                let aim = add(c, jitter(rng, 0.3 * r));
                CropShape::Cone { apex, axis: normalize(sub(aim, apex)) }
            }
            _ => {
                let axis = normalize(add(self.up, jitter(rng, 0.1)));
                let mut reference = cross(axis, random_unit(rng));
                while norm(reference) < 1e-6 {
                    reference = cross(axis, random_unit(rng));
                }
                CropShape::Sweep { center: c, axis, reference: normalize(reference) }
            }
        }
    }

    /// Overlap, source kept and target kept fractions of a cut on the steering grid.
    fn grid_eval(&self, gs: &[f64], gt: &[f64], source_max: f64, target_min: f64) -> (f64, f64, f64) {
        let keep_t: Vec<bool> = gt.iter().map(|g| *g >= target_min).collect();
        let (mut kept, mut hit) = (0usize, 0usize);
        for (i, g) in gs.iter().enumerate() {
            if *g <= source_max {
                kept += 1;
                let (a, b) = (self.nb_offsets[i] as usize, self.nb_offsets[i + 1] as usize);
                if self.nb_indices[a..b].iter().any(|j| keep_t[*j as usize]) {
                    hit += 1;
                }
            }
        }
        let kt = keep_t.iter().filter(|k| **k).count();
        let ov = if kept == 0 { 0.0 } else { hit as f64 / kept as f64 };
        (ov, kept as f64 / gs.len() as f64, kt as f64 / gt.len() as f64)
    }

    /// Crop `crop_index` of the pair with index `pair_index` in its manifest.
    ///
    /// # Errors
    /// Propagates voxel and index errors.
    pub fn crop(&self, options: &CropOptions, pair_index: u64, crop_index: u64) -> Result<CropResult> {
        options.validate()?;
        let (lo, hi) = options.overlap;
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed(pair_seed(options.seed, pair_index), crop_index));
        let motion = random_motion(&mut rng, self.motion_translation_m);
        let target_from_source = self.target_from_source * motion.inverse();
        let goal = lo + (hi - lo) * rng.random_range(0.15..0.85);
        let margin = 0.02;
        let mut best_miss: Option<f64> = None;
        for attempt in 1..=options.max_attempts {
            let shape = self.random_cut_shape(&mut rng);
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let mode = match rng.random_range(0..4u32) {
                0 | 1 => CropMode::Both,
                2 => CropMode::SourceOnly,
                _ => CropMode::TargetOnly,
            };
            let gs: Vec<f64> = self.grid_source.iter().map(|p| sign * shape.value(*p)).collect();
            let gt: Vec<f64> = self.grid_target.iter().map(|p| sign * shape.value(*p)).collect();
            let mut thresholds: Vec<(f64, f64)> = Vec::new();
            match mode {
                CropMode::Both => {
                    let mut shared: Vec<f64> = (0..gs.len())
                        .filter(|&i| self.nb_offsets[i + 1] > self.nb_offsets[i])
                        .map(|i| gs[i])
                        .collect();
                    shared.sort_by(f64::total_cmp);
                    let m = quantile(&shared, rng.random_range(0.2..0.8));
                    let spread = (quantile(&shared, 0.9) - quantile(&shared, 0.1)).max(1e-9);
                    for k in -6..=20 {
                        let h = spread * f64::from(k) / 20.0;
                        thresholds.push((m + h, m - h));
                    }
                }
                CropMode::SourceOnly => {
                    let mut s = gs.clone();
                    s.sort_by(f64::total_cmp);
                    for k in 0..=28 {
                        thresholds.push((quantile(&s, 0.3 + 0.025 * f64::from(k)), f64::NEG_INFINITY));
                    }
                }
                CropMode::TargetOnly => {
                    let mut t = gt.clone();
                    t.sort_by(f64::total_cmp);
                    for k in 0..=28 {
                        thresholds.push((f64::INFINITY, quantile(&t, 0.025 * f64::from(k))));
                    }
                }
            }
            let mut best: Option<(f64, (f64, f64))> = None;
            for &(smax, tmin) in &thresholds {
                let (ov, ks, kt) = self.grid_eval(&gs, &gt, smax, tmin);
                if ks < options.min_keep + margin || kt < options.min_keep + margin {
                    continue;
                }
                let miss = (ov - goal).abs();
                if ov >= lo && ov <= hi && best.is_none_or(|(m, _)| miss < m) {
                    best = Some((miss, (smax, tmin)));
                }
            }
            let Some((_, (source_max, target_min))) = best else { continue };
            let cut = Cut { shape, sign, mode, source_max, target_min };
            let mut source_indices = Vec::new();
            let mut source = Vec::new();
            for (i, p) in self.source_t.iter().enumerate() {
                if cut.keeps_source(*p) {
                    source_indices.push(i as u32);
                    source.push(motion.apply(self.source_points[i]));
                }
            }
            let target: Vec<Point> = self
                .target_v
                .iter()
                .zip(&self.target_points)
                .filter(|(v, _)| cut.keeps_target(**v))
                .map(|(_, p)| *p)
                .collect();
            let source_kept = source.len() as f64 / self.source_points.len() as f64;
            let target_kept = target.len() as f64 / self.target_points.len() as f64;
            if source_kept < options.min_keep || target_kept < options.min_keep {
                continue;
            }
            let overlap = stats::overlap_ratio(&source, &target, &target_from_source, self.voxel_m)?;
            if overlap < lo || overlap > hi {
                let miss = if overlap < lo { lo - overlap } else { overlap - hi };
                best_miss = Some(best_miss.map_or(miss, |m: f64| m.min(miss)));
                continue;
            }
            return Ok(CropResult::Made(Box::new(CroppedPair {
                source: PointCloud::new(source),
                target: PointCloud::new(target),
                source_indices,
                target_from_source,
                motion,
                overlap,
                source_kept,
                target_kept,
                cut,
                attempts: attempt,
            })));
        }
        let reason = match best_miss {
            Some(m) => format!(
                "no crop of {} attempts reached overlap {lo}-{hi} with {:.0} % of each cloud kept (closest cut missed by {m:.3}; uncropped overlap {:.3})",
                options.max_attempts,
                100.0 * options.min_keep,
                self.overlap
            ),
            None => format!(
                "no crop of {} attempts reached overlap {lo}-{hi} with {:.0} % of each cloud kept (uncropped overlap {:.3})",
                options.max_attempts,
                100.0 * options.min_keep,
                self.overlap
            ),
        };
        Ok(CropResult::Skipped { reason })
    }
}

/// Parses `LABEL=N[,LABEL=N...]` (for example `object=2,kitti=6`).
///
/// # Errors
/// [`Error::Config`] for a malformed item.
pub fn parse_dataset_crops(text: &str) -> Result<Vec<(String, usize)>> {
    text.split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|item| {
            let (d, n) = item.split_once('=').ok_or_else(|| {
                Error::Config(format!("--dataset-crops wants LABEL=N[,LABEL=N...], got `{item}`"))
            })?;
            let n: usize = n
                .trim()
                .parse()
                .map_err(|_| Error::Config(format!("--dataset-crops: `{}` is not a count", n.trim())))?;
            Ok((d.trim().to_string(), n))
        })
        .collect()
}

/// The dataset label of a crop of a row labelled `dataset`: `3dlomatch-crop` for 3DMatch and
/// 3DLoMatch rows, else `<dataset>-crop` (`kitti-crop`, `object-crop`, ...).
#[must_use]
pub fn crop_dataset_label(dataset: &str) -> String {
    match dataset {
        "3dmatch" | "3dlomatch" => "3dlomatch-crop".into(),
        other => format!("{other}-crop"),
    }
}

/// One written crop, for reports (`crops.tsv`).
#[derive(Debug, Clone)]
pub struct CropRecord {
    /// The new pair's name, `<orig>-crop<k>`.
    pub name: String,
    /// Its dataset label.
    pub dataset: String,
    /// The manifest row it was cut from.
    pub from: String,
    /// The row's uncropped overlap.
    pub original_overlap: f64,
    /// The crop's overlap.
    pub overlap: f64,
    /// The cut's shape name.
    pub shape: &'static str,
    /// Which clouds were cropped.
    pub mode: &'static str,
    /// Fraction of the downsampled source kept.
    pub source_kept: f64,
    /// Fraction of the downsampled target kept.
    pub target_kept: f64,
    /// Points written, source.
    pub source_points: usize,
    /// Points written, target.
    pub target_points: usize,
    /// Attempts used.
    pub attempts: usize,
}

/// A progress event of [`write_from_real`].
#[derive(Debug, Clone)]
pub enum CropEvent<'a> {
    /// A real pair was loaded and prepared.
    Prepared {
        /// Its name.
        name: &'a str,
        /// Its overlap, uncropped.
        overlap: f64,
    },
    /// A crop was written.
    Written(&'a CropRecord),
    /// A crop was skipped.
    Skipped {
        /// The name it would have had.
        name: &'a str,
        /// Why.
        reason: &'a str,
    },
}

/// What [`write_from_real`] wrote.
#[derive(Debug, Clone, Default)]
pub struct CropSummary {
    /// The rows of `OUT/pairs.tsv`.
    pub specs: Vec<PairSpec>,
    /// One record per written pair (also `OUT/crops.tsv`).
    pub records: Vec<CropRecord>,
    /// `(name, reason)` of each skipped crop.
    pub skipped: Vec<(String, String)>,
}

/// Header of `crops.tsv`.
pub const CROPS_HEADER: &str = "name\tdataset\tfrom\toriginal_overlap\toverlap\tshape\tmode\tsource_kept\ttarget_kept\tsource_points\ttarget_points\tattempts";

/// Crops every row of `pairs` [`CropOptions::crops_for`] its dataset times; writes
/// `OUT/clouds/<name>_{source,target}.ply`, `OUT/pairs.tsv` (the rows' thresholds and voxel,
/// the new ground truth) and `OUT/crops.tsv` (overlap, shape and points kept of each crop).
/// Rows are processed in order, the crops of a row in parallel; the files do not depend on the
/// thread count.
///
/// # Errors
/// Bad options, unreadable clouds, unwritable files.
pub fn write_from_real(
    pairs: &[PairSpec],
    out: &Path,
    options: &CropOptions,
    on_event: &(dyn Fn(&CropEvent) + Sync),
) -> Result<CropSummary> {
    options.validate()?;
    let clouds = out.join("clouds");
    std::fs::create_dir_all(&clouds).map_err(|e| Error::io(&clouds, e))?;
    let mut summary = CropSummary::default();
    for (pi, pair) in pairs.iter().enumerate() {
        let crops = options.crops_for(&pair.dataset);
        if crops == 0 {
            continue;
        }
        let source = dfc_core::io::read_cloud(&pair.source)?;
        let target = dfc_core::io::read_cloud(&pair.target)?;
        let prepared = PreparedPair::new(&source, &target, &pair.target_from_source, pair.voxel_m, options)
            .map_err(|e| Error::InvalidInput(format!("pair {}: {e}", pair.name)))?;
        on_event(&CropEvent::Prepared { name: &pair.name, overlap: prepared.overlap });
        let dataset = crop_dataset_label(&pair.dataset);
        let results: Vec<(String, CropResult)> = (0..crops as u64)
            .into_par_iter()
            .map(|k| {
                let name = format!("{}-crop{k}", pair.name);
                let r = prepared.crop(options, pi as u64, k)?;
                match &r {
                    CropResult::Made(c) => {
                        dfc_core::io::write_ply(&clouds.join(format!("{name}_source.ply")), &c.source)?;
                        dfc_core::io::write_ply(&clouds.join(format!("{name}_target.ply")), &c.target)?;
                    }
                    CropResult::Skipped { reason } => on_event(&CropEvent::Skipped { name: &name, reason }),
                }
                Ok((name, r))
            })
            .collect::<Result<_>>()?;
        for (name, r) in results {
            match r {
                CropResult::Made(c) => {
                    let record = CropRecord {
                        name: name.clone(),
                        dataset: dataset.clone(),
                        from: pair.name.clone(),
                        original_overlap: prepared.overlap,
                        overlap: c.overlap,
                        shape: c.cut.shape.name(),
                        mode: c.cut.mode.name(),
                        source_kept: c.source_kept,
                        target_kept: c.target_kept,
                        source_points: c.source.len(),
                        target_points: c.target.len(),
                        attempts: c.attempts,
                    };
                    on_event(&CropEvent::Written(&record));
                    summary.specs.push(PairSpec {
                        source: clouds.join(format!("{name}_source.ply")),
                        target: clouds.join(format!("{name}_target.ply")),
                        name,
                        dataset: dataset.clone(),
                        re_max_deg: pair.re_max_deg,
                        te_max_m: pair.te_max_m,
                        voxel_m: pair.voxel_m,
                        target_from_source: c.target_from_source,
                    });
                    summary.records.push(record);
                }
                CropResult::Skipped { reason } => summary.skipped.push((name, reason)),
            }
        }
    }
    let manifest = out.join("pairs.tsv");
    std::fs::write(&manifest, format_pairs_tsv(&summary.specs, out)).map_err(|e| Error::io(&manifest, e))?;
    let mut text = String::from(CROPS_HEADER);
    text.push('\n');
    for r in &summary.records {
        let _ = writeln!(
            text,
            "{}\t{}\t{}\t{:.4}\t{:.4}\t{}\t{}\t{:.3}\t{:.3}\t{}\t{}\t{}",
            r.name,
            r.dataset,
            r.from,
            r.original_overlap,
            r.overlap,
            r.shape,
            r.mode,
            r.source_kept,
            r.target_kept,
            r.source_points,
            r.target_points,
            r.attempts
        );
    }
    let crops = out.join("crops.tsv");
    std::fs::write(&crops, text).map_err(|e| Error::io(&crops, e))?;
    Ok(summary)
}
