//! A robust pose graph: fragment poses `world_from_fragment`, pairwise measurements with
//! information matrices, and Levenberg-Marquardt on SE(3) under the line process of Choi, Zhou
//! and Koltun (CVPR 2015), which `Open3D`'s `global_optimization` also uses.
//!
//! An edge measures `T = target_from_source` between fragments `i` (target) and `j` (source). With
//! `Z = X_i^-1 X_j` the relative pose the graph predicts, its residual is the twist
//! `r = log(Z T^-1)`: the motion, in fragment `i`'s frame, between where the measurement and the
//! graph put fragment `j`. `r^T Lambda r` is then (to first order) the sum of squared displacements
//! of the overlapping points the information matrix `Lambda` was built from
//! ([`information_matrix`]), so it is in square metres times points.
//!
//! Every edge carries a line-process weight `l in [0, 1]`; the objective is
//! `sum_e l_e r_e^T Lambda_e r_e + mu sum_e (sqrt(l_e) - 1)^2`, minimised alternately in the poses
//! (Gauss-Newton steps with Levenberg-Marquardt damping, perturbations `X <- X exp(delta)`) and in
//! the weights (closed form `l = (mu / (mu + r^T Lambda r))^2`). An edge whose weight ends below a
//! threshold disagrees with the rest of the graph and is pruned by the caller.

use crate::cloud::Point;
use crate::geometry::lie::{adjoint, exp, log};
use crate::geometry::{PointIndex, Transform};

/// A 6x6 matrix, row-major.
pub type Mat6 = [[f64; 6]; 6];

/// One pairwise measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// The fragment the measurement maps into.
    pub target: usize,
    /// The fragment it maps from.
    pub source: usize,
    /// The measurement `target_from_source`.
    pub target_from_source: Transform,
    /// Its information matrix, in the target's frame (see [`information_matrix`]).
    pub information: Mat6,
}

/// What [`optimize`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimized {
    /// Per edge: its final line-process weight, in `[0, 1]`.
    pub weights: Vec<f64>,
    /// Per edge: its final cost `r^T Lambda r` (square metres times points).
    pub costs: Vec<f64>,
    /// Levenberg-Marquardt iterations run.
    pub iterations: usize,
}

/// The information matrix of an alignment: `sum_k G_k^T G_k` with `G_k = [-[q_k]x | I]` over the
/// target points `q_k` that have a point of the moved source within `max_distance_m`
/// (`Open3D`'s `get_information_matrix_from_point_clouds`); `source_index` indexes the source's
/// points. Its `[5][5]` entry is the number of
/// such points.
#[must_use]
pub fn information_matrix(
    source_index: &PointIndex,
    target: &[Point],
    target_from_source: &Transform,
    max_distance_m: f64,
) -> Mat6 {
    use rayon::prelude::*;
    let source_from_target = target_from_source.inverse();
    let max2 = (max_distance_m * max_distance_m) as f32;
    let parts: Vec<Mat6> = target
        .par_chunks(4096)
        .map(|chunk| {
            let mut m = [[0.0f64; 6]; 6];
            for q in chunk {
                let p = source_from_target.apply(*q);
                let near = source_index.nearest(&p).is_some_and(|(_, d2)| d2 < max2);
                if !near {
                    continue;
                }
                let (x, y, z) = (f64::from(q[0]), f64::from(q[1]), f64::from(q[2]));
                // Rows of G: displacement of q under the twist [w; v] is w x q + v.
                let g =
                    [[0.0, z, -y, 1.0, 0.0, 0.0], [-z, 0.0, x, 0.0, 1.0, 0.0], [y, -x, 0.0, 0.0, 0.0, 1.0]];
                for row in &g {
                    for a in 0..6 {
                        for b in 0..6 {
                            m[a][b] += row[a] * row[b];
                        }
                    }
                }
            }
            m
        })
        .collect();
    let mut m = [[0.0f64; 6]; 6];
    for p in &parts {
        for a in 0..6 {
            for b in 0..6 {
                m[a][b] += p[a][b];
            }
        }
    }
    m
}

fn quad(v: &[f64; 6], m: &Mat6) -> f64 {
    let mut s = 0.0;
    for a in 0..6 {
        for b in 0..6 {
            s += v[a] * m[a][b] * v[b];
        }
    }
    s
}

fn residual(poses: &[Transform], e: &Edge) -> ([f64; 6], Transform) {
    let z = poses[e.target].inverse() * poses[e.source];
    (log(&(z * e.target_from_source.inverse())), z)
}

fn total_cost(poses: &[Transform], edges: &[Edge], weights: &[f64]) -> f64 {
    edges.iter().zip(weights).map(|(e, w)| w * quad(&residual(poses, e).0, &e.information)).sum()
}

/// In-place Cholesky solve of `a x = b` (`a` symmetric positive definite, `n x n`, row-major);
/// `None` if `a` is not positive definite.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return None;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    Some(())
}

/// Minimises the line-process objective over `poses` (all but `poses[anchor]`, which stays
/// fixed) and the edge weights; `mu` is the line-process weight (an edge whose cost reaches
/// `mu` has weight 1/4). Every node other than the anchor must be connected to it by edges.
#[must_use]
pub fn optimize(
    poses: &mut [Transform],
    edges: &[Edge],
    anchor: usize,
    mu: f64,
    max_iterations: usize,
) -> Optimized {
    let nodes = poses.len();
    // Block of each free node.
    let mut block = vec![usize::MAX; nodes];
    let mut free = 0;
    for (k, b) in block.iter_mut().enumerate() {
        if k != anchor {
            *b = free;
            free += 1;
        }
    }
    let n = 6 * free;
    let update_weights = |poses: &[Transform]| -> Vec<f64> {
        edges
            .iter()
            .map(|e| {
                let c = quad(&residual(poses, e).0, &e.information);
                (mu / (mu + c)).powi(2)
            })
            .collect()
    };
    let mut weights = update_weights(poses);
    let mut cost = total_cost(poses, edges, &weights);
    let mut lambda = 1e-4;
    let mut iterations = 0;
    for _ in 0..max_iterations {
        if n == 0 {
            break;
        }
        iterations += 1;
        let mut h = vec![0.0f64; n * n];
        let mut g = vec![0.0f64; n];
        for (e, &w) in edges.iter().zip(&weights) {
            let (r, z) = residual(poses, e);
            let a = adjoint(&z);
            let lam = &e.information;
            // Jacobians: d r / d delta_target = -I, d r / d delta_source = Ad(Z).
            let mut la = [[0.0f64; 6]; 6]; // Lambda A
            for p in 0..6 {
                for q in 0..6 {
                    la[p][q] = (0..6).map(|k| lam[p][k] * a[k][q]).sum();
                }
            }
            let mut lr = [0.0f64; 6]; // Lambda r
            for p in 0..6 {
                lr[p] = (0..6).map(|k| lam[p][k] * r[k]).sum();
            }
            let (bi, bj) = (block[e.target], block[e.source]);
            if bi != usize::MAX {
                for p in 0..6 {
                    for q in 0..6 {
                        h[(6 * bi + p) * n + 6 * bi + q] += w * lam[p][q];
                    }
                    g[6 * bi + p] -= w * lr[p];
                }
            }
            if bj != usize::MAX {
                for p in 0..6 {
                    for q in 0..6 {
                        let ata: f64 = (0..6).map(|k| a[k][p] * la[k][q]).sum();
                        h[(6 * bj + p) * n + 6 * bj + q] += w * ata;
                    }
                    g[6 * bj + p] += w * (0..6).map(|k| a[k][p] * lr[k]).sum::<f64>();
                }
            }
            if bi != usize::MAX && bj != usize::MAX {
                for p in 0..6 {
                    for q in 0..6 {
                        // J_i^T Lambda J_j = -Lambda A, and its transpose.
                        h[(6 * bi + p) * n + 6 * bj + q] -= w * la[p][q];
                        h[(6 * bj + q) * n + 6 * bi + p] -= w * la[p][q];
                    }
                }
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = h.clone();
            for k in 0..n {
                a[k * n + k] += lambda * h[k * n + k].max(1e-9);
            }
            let mut step: Vec<f64> = g.iter().map(|x| -x).collect();
            if cholesky_solve(&mut a, &mut step, n).is_none() {
                lambda *= 10.0;
                continue;
            }
            let mut trial = poses.to_vec();
            for (k, b) in block.iter().enumerate() {
                if *b != usize::MAX {
                    let d: [f64; 6] = std::array::from_fn(|q| step[6 * b + q]);
                    trial[k] = trial[k] * exp(&d);
                }
            }
            let trial_cost = total_cost(&trial, edges, &weights);
            if trial_cost <= cost {
                poses.copy_from_slice(&trial);
                lambda = (lambda * 0.1).max(1e-12);
                improved = cost - trial_cost > 1e-12 * cost.max(1e-300);
                break;
            }
            lambda *= 10.0;
        }
        let next = update_weights(poses);
        let changed = next.iter().zip(&weights).any(|(a, b)| (a - b).abs() > 1e-9);
        weights = next;
        cost = total_cost(poses, edges, &weights);
        if !improved && !changed {
            break;
        }
    }
    let costs = edges.iter().map(|e| quad(&residual(poses, e).0, &e.information)).collect();
    Optimized { weights, costs, iterations }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(k: usize) -> Transform {
        let a = k as f64 * 0.6;
        Transform::from_axis_angle(
            [0.1, 1.0, 0.05 * k as f64],
            0.2 * k as f64,
            [a.cos() * 2.0, a.sin() * 2.0, 0.1 * k as f64],
        )
    }

    fn info(points: f64) -> Mat6 {
        let mut m = [[0.0; 6]; 6];
        for (k, row) in m.iter_mut().enumerate() {
            row[k] = points;
        }
        m
    }

    /// Every pair's exact measurement, each worth 1000 points.
    fn exact_edges(truth: &[Transform]) -> Vec<Edge> {
        let n = truth.len();
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| Edge {
                target: i,
                source: j,
                target_from_source: truth[i].inverse() * truth[j],
                information: info(1000.0),
            })
            .collect()
    }

    #[test]
    fn recovers_poses_from_consistent_edges() {
        let truth: Vec<Transform> = (0..6).map(pose).collect();
        let edges = exact_edges(&truth);
        // Start from a perturbation of the truth.
        let mut poses: Vec<Transform> = truth
            .iter()
            .enumerate()
            .map(|(k, t)| if k == 0 { *t } else { *t * exp(&[0.05, -0.03, 0.02, 0.1, -0.05, 0.08]) })
            .collect();
        let out = optimize(&mut poses, &edges, 0, 1000.0 * 0.01, 50);
        for (p, t) in poses.iter().zip(&truth) {
            let e = crate::metrics::pose_error(p, t);
            assert!(e.rotation_deg < 1e-4 && e.translation_m < 1e-6, "{e:?}");
        }
        assert!(out.weights.iter().all(|&w| w > 0.99));
    }

    #[test]
    fn a_wrong_edge_gets_a_low_weight() {
        let truth: Vec<Transform> = (0..5).map(pose).collect();
        let mut edges = exact_edges(&truth);
        let wrong =
            Transform::from_axis_angle([0.0, 0.0, 1.0], 1.5, [1.0, 0.0, 0.0]) * truth[0].inverse() * truth[3];
        edges.push(Edge { target: 0, source: 3, target_from_source: wrong, information: info(3000.0) });
        let mut poses = truth.clone();
        let out = optimize(&mut poses, &edges, 0, 1000.0 * 0.01, 100);
        assert!(out.weights[edges.len() - 1] < 0.01, "{:?}", out.weights);
        for (p, t) in poses.iter().zip(&truth) {
            let e = crate::metrics::pose_error(p, t);
            assert!(e.translation_m < 0.01, "{e:?}");
        }
    }
}
