//! Iterative closest point, point-to-point (Besl & `McKay` 1992) or point-to-plane (Chen & Medioni
//! 1991), from an initial `target_from_source`.
//!
//! Each iteration pairs every source point with its nearest target point within
//! `max_correspondence_distance_m`, then solves for the update: Procrustes for point-to-point, the
//! linearised 6x6 normal equations (small-angle rotation) for point-to-plane. It stops after
//! `max_iterations`, or when the update moves the pose by less than `tolerance_rad` and
//! `tolerance_m`. Sums are formed per fixed-size chunk and then added in order, so the result
//! does not depend on the thread count.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::Point;
use crate::geometry::PointIndex;
use crate::geometry::Transform;
use crate::geometry::index::NearestSearch;
use crate::solver::svd::weighted_procrustes;

/// The ICP error metric.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum IcpMethod {
    /// Minimise distances between paired points.
    PointToPoint,
    /// Minimise distances from source points to the target's tangent planes (needs normals).
    #[default]
    PointToPlane,
}

/// Parameters of [`icp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpParams {
    /// The error metric.
    pub method: IcpMethod,
    /// Pairs farther apart than this are ignored, metres.
    pub max_correspondence_distance_m: f64,
    /// Upper bound on iterations.
    pub max_iterations: usize,
    /// Convergence: rotation update below this, radians ...
    pub tolerance_rad: f64,
    /// ... and translation update below this, metres.
    pub tolerance_m: f64,
}

/// What [`icp`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// The refined pose.
    pub target_from_source: Transform,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the update fell below the tolerances before `max_iterations`.
    pub converged: bool,
    /// Fraction of source points paired in the last iteration.
    pub fitness: f64,
    /// RMS distance of the paired points in the last iteration, metres.
    pub rmse_m: f64,
}

const CHUNK: usize = 2048;

/// Solves the 6x6 system `a x = b` by Gaussian elimination with partial pivoting; `None` if it is
/// singular.
pub(crate) fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> Option<[f64; 6]> {
    for col in 0..6 {
        let piv = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for r in (col + 1)..6 {
            let f = a[r][col] / a[col][col];
            for c in col..6 {
                a[r][c] -= f * a[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; 6];
    for r in (0..6).rev() {
        let s: f64 = ((r + 1)..6).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

/// Refines `initial` by ICP. `target_normals` is needed for point-to-plane; without it the
/// point-to-point metric is used.
#[must_use]
pub fn icp(
    source: &[Point],
    target: &[Point],
    target_normals: Option<&[Point]>,
    target_index: &PointIndex,
    initial: &Transform,
    p: &IcpParams,
) -> IcpResult {
    let mut t = *initial;
    let max_d2 = (p.max_correspondence_distance_m * p.max_correspondence_distance_m) as f32;
    let plane = p.method == IcpMethod::PointToPlane && target_normals.is_some();
    let mut result =
        IcpResult { target_from_source: t, iterations: 0, converged: false, fitness: 0.0, rmse_m: 0.0 };
    if source.is_empty() || target_index.is_empty() {
        return result;
    }
    let search = NearestSearch::new(target, target_index, p.max_correspondence_distance_m);
    for it in 0..p.max_iterations {
        let moved: Vec<Point> = source.par_iter().map(|x| t.apply(*x)).collect();
        let pairs: Vec<Option<(u32, f32)>> =
            moved.par_iter().map(|q| search.nearest(q).filter(|&(_, d2)| d2 <= max_d2)).collect();
        let matched = pairs.iter().flatten().count();
        let sse: f64 = pairs.iter().flatten().map(|&(_, d2)| f64::from(d2)).sum();
        result.fitness = matched as f64 / source.len() as f64;
        result.rmse_m = if matched > 0 { (sse / matched as f64).sqrt() } else { 0.0 };
        result.iterations = it + 1;
        if matched < 6 {
            break;
        }
        let update = if let (true, Some(normals)) = (plane, target_normals) {
            let chunks: Vec<([[f64; 6]; 6], [f64; 6])> = moved
                .par_chunks(CHUNK)
                .zip(pairs.par_chunks(CHUNK))
                .map(|(ms, ps)| {
                    let mut a = [[0.0f64; 6]; 6];
                    let mut b = [0.0f64; 6];
                    for (x, pr) in ms.iter().zip(ps) {
                        let Some((j, _)) = pr else { continue };
                        let y = target[*j as usize];
                        let nrm = normals[*j as usize].map(f64::from);
                        let xs = x.map(f64::from);
                        let d = [xs[0] - f64::from(y[0]), xs[1] - f64::from(y[1]), xs[2] - f64::from(y[2])];
                        let r = nrm[0] * d[0] + nrm[1] * d[1] + nrm[2] * d[2];
                        let cx = [
                            xs[1] * nrm[2] - xs[2] * nrm[1],
                            xs[2] * nrm[0] - xs[0] * nrm[2],
                            xs[0] * nrm[1] - xs[1] * nrm[0],
                        ];
                        let jrow = [cx[0], cx[1], cx[2], nrm[0], nrm[1], nrm[2]];
                        for u in 0..6 {
                            for v in u..6 {
                                a[u][v] += jrow[u] * jrow[v];
                            }
                            b[u] -= jrow[u] * r;
                        }
                    }
                    (a, b)
                })
                .collect();
            let mut a = [[0.0f64; 6]; 6];
            let mut b = [0.0f64; 6];
            for (ca, cb) in &chunks {
                for u in 0..6 {
                    for v in u..6 {
                        a[u][v] += ca[u][v];
                    }
                    b[u] += cb[u];
                }
            }
            for u in 0..6 {
                for v in 0..u {
                    a[u][v] = a[v][u];
                }
            }
            let Some(x) = solve6(a, b) else { break };
            let angle = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
            Transform::from_axis_angle([x[0], x[1], x[2]], angle, [x[3], x[4], x[5]])
        } else {
            let mut src = Vec::with_capacity(matched);
            let mut tgt = Vec::with_capacity(matched);
            for (x, pr) in moved.iter().zip(&pairs) {
                if let Some((j, _)) = pr {
                    src.push(*x);
                    tgt.push(target[*j as usize]);
                }
            }
            let idx: Vec<u32> = (0..src.len() as u32).collect();
            let w = vec![1.0; src.len()];
            let Some(u) = weighted_procrustes(&src, &tgt, &idx, &w) else { break };
            u
        };
        t = update * t;
        let dt = update.translation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if update.angle_rad() < p.tolerance_rad && dt < p.tolerance_m {
            result.converged = true;
            break;
        }
    }
    result.target_from_source = t;
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{NormalOrientation, estimate_normals};

    fn scene() -> Vec<Point> {
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                let (a, b) = (i as f32 * 0.05, j as f32 * 0.05);
                let w = 0.1 * (4.0 * a).sin() * (3.0 * b).cos();
                pts.push([a, b, w]);
                pts.push([a, w, b]);
                pts.push([w, a, b]);
            }
        }
        pts
    }

    #[test]
    fn converges_from_a_small_offset() {
        let target = scene();
        let idx = PointIndex::new(&target).unwrap();
        let normals = estimate_normals(&target, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let truth = Transform::from_axis_angle([0.3, 1.0, -0.2], 0.05, [0.03, -0.02, 0.04]);
        let source: Vec<Point> = target.iter().map(|p| truth.inverse().apply(*p)).collect();
        for method in [IcpMethod::PointToPlane, IcpMethod::PointToPoint] {
            let p = IcpParams {
                method,
                max_correspondence_distance_m: 0.2,
                max_iterations: 60,
                tolerance_rad: 1e-7,
                tolerance_m: 1e-7,
            };
            let r = icp(&source, &target, Some(&normals), &idx, &Transform::IDENTITY, &p);
            let e = r.target_from_source * truth.inverse();
            assert!(e.angle_rad().to_degrees() < 0.05, "{method:?}: {}", e.angle_rad().to_degrees());
            assert!(e.translation.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-3, "{method:?}");
            assert!(r.fitness > 0.99);
        }
    }
}
