//! Realism statistics of a pair, measured the same way on real and generated data.
//!
//! - **Density**: points per square metre of surface after the protocol voxel: for up to 2000
//!   evenly spaced points, the neighbours within `4 * voxel` divided by the disc's area, the
//!   median over both clouds. A fully seen plane at voxel 5 cm gives about 400 / m^2; holes and
//!   thin structures give less.
//! - **Overlap** ([`overlap_ratio`]): the fraction of the source's voxelised points that have a
//!   target point within one voxel under the ground truth. On the six real 3DMatch pairs this
//!   reproduces the benchmark's `gt_overlap.log` within 0.035 (mean difference 0.02).
//! - **FPFH inlier ratio**: correspondences made exactly as the pipeline makes them (voxel,
//!   normals within 2 voxels (30 neighbours, towards the centroid), FPFH within 5 voxels (100),
//!   nearest neighbour in feature space, no mutual filter, at most 5000, seed 0); the fraction
//!   whose source point lands within `inlier_m` of its target point under the ground truth.

use dfc_core::geometry::PointIndex;
use dfc_core::geometry::voxel_down;
use dfc_core::{Config, Point, PointCloud, Registrar, Result, Transform};

/// The overlap radius, in voxels.
pub const OVERLAP_RADIUS_VOXELS: f64 = 1.0;

/// Statistics of one pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairStats {
    /// Source points after the voxel.
    pub source_points: usize,
    /// Target points after the voxel.
    pub target_points: usize,
    /// Median surface density after the voxel, points per square metre.
    pub density_per_m2: f64,
    /// Overlap, fraction of source points.
    pub overlap: f64,
    /// Number of FPFH correspondences.
    pub correspondences: usize,
    /// Fraction of them within `inlier_m` under the ground truth.
    pub inlier_ratio: f64,
}

/// Fraction of `source` points (already voxelised) within `radius_m` of a point of the indexed
/// target once moved by `target_from_source`.
#[must_use]
pub fn overlap_of_downsampled(
    source: &[Point],
    target: &PointIndex,
    target_from_source: &Transform,
    radius_m: f64,
) -> f64 {
    if source.is_empty() {
        return 0.0;
    }
    let r2 = (radius_m * radius_m) as f32;
    let m = target_from_source.to_f32();
    let hits = source
        .iter()
        .filter(|p| {
            target.nearest(&dfc_core::geometry::transform::apply_f32(&m, **p)).is_some_and(|(_, d2)| d2 <= r2)
        })
        .count();
    hits as f64 / source.len() as f64
}

/// The overlap of a pair: voxelise both clouds at `voxel_m`, then the fraction of source points
/// with a target point within [`OVERLAP_RADIUS_VOXELS`] voxels under `target_from_source`.
///
/// # Errors
/// Propagates voxel-grid errors (a non-positive voxel).
pub fn overlap_ratio(
    source: &[Point],
    target: &[Point],
    target_from_source: &Transform,
    voxel_m: f64,
) -> Result<f64> {
    let s = voxel_down(&PointCloud::new(source.to_vec()), voxel_m)?;
    let t = voxel_down(&PointCloud::new(target.to_vec()), voxel_m)?;
    let index = PointIndex::new(&t.points)?;
    Ok(overlap_of_downsampled(&s.points, &index, target_from_source, OVERLAP_RADIUS_VOXELS * voxel_m))
}

fn density(points: &[Point], index: &PointIndex, voxel_m: f64) -> Vec<f64> {
    let r = 4.0 * voxel_m;
    let step = (points.len() / 2000).max(1);
    let mut nb = Vec::new();
    points
        .iter()
        .step_by(step)
        .map(|p| {
            index.knn_within(p, 512, r as f32, &mut nb);
            nb.len() as f64 / (std::f64::consts::PI * r * r)
        })
        .collect()
}

/// All statistics of a pair (see the module docs).
///
/// # Errors
/// Propagates voxel, index and matching errors.
pub fn pair_stats(
    source: &PointCloud,
    target: &PointCloud,
    target_from_source: &Transform,
    voxel_m: f64,
    inlier_m: f64,
) -> Result<PairStats> {
    // The pipeline's own front half with the default settings at this voxel, so the statistics
    // describe what `dfc register` sees.
    let mut config = Config::default();
    config.preprocess.voxel_size_m = Some(voxel_m);
    config.verify.inlier_threshold_m = Some(inlier_m);
    let prepared = Registrar::new(config)?.correspondences(source, target)?;
    let (s, t, ti, c) =
        (&prepared.source, &prepared.target, &prepared.target_index, &prepared.correspondences);
    let si = PointIndex::new(&s.points)?;
    let mut dens = density(&s.points, &si, voxel_m);
    dens.extend(density(&t.points, ti, voxel_m));
    dens.sort_by(f64::total_cmp);
    let density_per_m2 = dens.get(dens.len() / 2).copied().unwrap_or(0.0);
    let overlap = overlap_of_downsampled(&s.points, ti, target_from_source, OVERLAP_RADIUS_VOXELS * voxel_m);
    let m = target_from_source.to_f32();
    let thr2 = (inlier_m * inlier_m) as f32;
    let inliers = c
        .source
        .iter()
        .zip(&c.target)
        .filter(|(a, b)| {
            dfc_core::geometry::transform::dist2(dfc_core::geometry::transform::apply_f32(&m, **a), **b)
                <= thr2
        })
        .count();
    Ok(PairStats {
        source_points: s.len(),
        target_points: t.len(),
        density_per_m2,
        overlap,
        correspondences: c.len(),
        inlier_ratio: if c.is_empty() { 0.0 } else { inliers as f64 / c.len() as f64 },
    })
}
