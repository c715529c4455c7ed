//! Generalized ICP (Segal, Haehnel & Thrun, *Generalized-ICP*, RSS 2009), the plane-to-plane
//! form, from an initial `target_from_source`.
//!
//! 1. Each point of both clouds gets a covariance from its `k` nearest neighbours (itself
//!    included) ([`neighbourhood_shapes`]); the covariance keeps its eigenvectors and has its
//!    eigenvalues replaced by `(epsilon, 1, 1)` ([`plane_covariances`]): a disc flat along the
//!    surface normal, Segal's regularisation (as `Open3D` and `small_gicp` do). A point with
//!    fewer than three neighbours gets the identity (point-to-point behaviour).
//! 2. Each iteration pairs every moved source point `x_i = T s_i` with its nearest target point
//!    `y_i` within `max_correspondence_distance_m`.
//! 3. The update minimises `sum_i d_i^T M_i^-1 d_i`, `d_i = x_i - y_i`,
//!    `M_i = C_target,i + R C_source,i R^T` (the source covariance rotated by the current pose,
//!    held fixed during the step), linearised with `d_i(w, v) = d_i + w x x_i + v`: one
//!    Gauss-Newton step on the 6x6 normal equations, the update `[w; v]` applied on the left.
//! 4. It stops after `max_iterations`, or when an update moves the pose by less than
//!    `tolerance_rad` and `tolerance_m` (as [`super::icp()`]).
//!
//! Sums are formed per fixed-size chunk and then added in order, so the result does not depend
//! on the thread count.

use rayon::prelude::*;

use super::icp::{IcpResult, solve6};
use crate::cloud::Point;
use crate::geometry::PointIndex;
use crate::geometry::Transform;
use crate::geometry::eigen::{SymEigen3, sym_eigen3};

/// A symmetric 3x3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// Parameters of [`gicp`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GicpParams {
    /// Pairs farther apart than this are ignored, metres.
    pub max_correspondence_distance_m: f64,
    /// Upper bound on iterations.
    pub max_iterations: usize,
    /// Convergence: rotation update below this, radians ...
    pub tolerance_rad: f64,
    /// ... and translation update below this, metres.
    pub tolerance_m: f64,
}

const CHUNK: usize = 2048;

/// Per point, the eigen-decomposition of the covariance of its `k` nearest neighbours (the point
/// itself included, divided by the neighbour count); `None` with fewer than three neighbours.
/// The smallest eigenvalue's vector is the surface normal (up to sign).
#[must_use]
pub fn neighbourhood_shapes(points: &[Point], index: &PointIndex, k: usize) -> Vec<Option<SymEigen3>> {
    points
        .par_iter()
        .map_init(Vec::new, |nb, p| {
            index.knn(p, k, nb);
            if nb.len() < 3 {
                return None;
            }
            let n = nb.len() as f64;
            let mut mean = [0.0f64; 3];
            for &(j, _) in nb.iter() {
                let q = points[j as usize];
                for c in 0..3 {
                    mean[c] += f64::from(q[c]);
                }
            }
            mean = mean.map(|m| m / n);
            let mut cov = [[0.0f64; 3]; 3];
            for &(j, _) in nb.iter() {
                let q = points[j as usize];
                let d = [f64::from(q[0]) - mean[0], f64::from(q[1]) - mean[1], f64::from(q[2]) - mean[2]];
                for r in 0..3 {
                    for c in r..3 {
                        cov[r][c] += d[r] * d[c];
                    }
                }
            }
            for row in &mut cov {
                for v in row.iter_mut() {
                    *v /= n;
                }
            }
            Some(sym_eigen3(&cov))
        })
        .collect()
}

/// Unit normals from [`neighbourhood_shapes`] (the smallest eigenvalue's vector; `(0, 0, 1)`
/// where there were fewer than three neighbours, as `Open3D`). Their sign is PCA's: point-to-plane
/// ICP does not depend on it.
#[must_use]
pub fn shape_normals(shapes: &[Option<SymEigen3>]) -> Vec<Point> {
    shapes.iter().map(|s| s.map_or([0.0, 0.0, 1.0], |e| e.vectors[0].map(|v| v as f32))).collect()
}

/// Segal's plane covariances from [`neighbourhood_shapes`]: the same eigenvectors with the
/// eigenvalues `(epsilon, 1, 1)` (smallest first); the identity where a shape is `None`.
#[must_use]
pub fn plane_covariances(shapes: &[Option<SymEigen3>], epsilon: f64) -> Vec<Mat3> {
    shapes
        .iter()
        .map(|s| {
            let Some(e) = s else { return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] };
            let lambda = [epsilon, 1.0, 1.0];
            let mut c = [[0.0f64; 3]; 3];
            for k in 0..3 {
                let v = e.vectors[k];
                for r in 0..3 {
                    for col in 0..3 {
                        c[r][col] += lambda[k] * v[r] * v[col];
                    }
                }
            }
            c
        })
        .collect()
}

fn mul3(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut c = [[0.0; 3]; 3];
    for r in 0..3 {
        for k in 0..3 {
            c[r][k] = a[r][0] * b[0][k] + a[r][1] * b[1][k] + a[r][2] * b[2][k];
        }
    }
    c
}

fn transpose3(a: &Mat3) -> Mat3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

/// The inverse of a 3x3 matrix (adjugate over determinant); `None` if it is singular.
pub(crate) fn inverse3(m: &Mat3) -> Option<Mat3> {
    let c00 = m[1][1] * m[2][2] - m[1][2] * m[2][1];
    let c01 = m[1][2] * m[2][0] - m[1][0] * m[2][2];
    let c02 = m[1][0] * m[2][1] - m[1][1] * m[2][0];
    let det = m[0][0] * c00 + m[0][1] * c01 + m[0][2] * c02;
    if !(det.is_finite() && det.abs() > 1e-300) {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        [
            c00 * inv,
            (m[0][2] * m[2][1] - m[0][1] * m[2][2]) * inv,
            (m[0][1] * m[1][2] - m[0][2] * m[1][1]) * inv,
        ],
        [
            c01 * inv,
            (m[0][0] * m[2][2] - m[0][2] * m[2][0]) * inv,
            (m[0][2] * m[1][0] - m[0][0] * m[1][2]) * inv,
        ],
        [
            c02 * inv,
            (m[0][1] * m[2][0] - m[0][0] * m[2][1]) * inv,
            (m[0][0] * m[1][1] - m[0][1] * m[1][0]) * inv,
        ],
    ])
}

/// Refines `initial` by generalized ICP. `source_cov` and `target_cov` hold one covariance per
/// point ([`plane_covariances`]), each in its own cloud's frame.
#[must_use]
pub fn gicp(
    source: &[Point],
    source_cov: &[Mat3],
    target: &[Point],
    target_cov: &[Mat3],
    target_index: &PointIndex,
    initial: &Transform,
    p: &GicpParams,
) -> IcpResult {
    let mut t = *initial;
    let max_d2 = (p.max_correspondence_distance_m * p.max_correspondence_distance_m) as f32;
    let mut result =
        IcpResult { target_from_source: t, iterations: 0, converged: false, fitness: 0.0, rmse_m: 0.0 };
    if source.is_empty() || target_index.is_empty() || source_cov.len() != source.len() {
        return result;
    }
    for it in 0..p.max_iterations {
        let moved: Vec<Point> = source.par_iter().map(|x| t.apply(*x)).collect();
        let pairs: Vec<Option<(u32, f32)>> =
            moved.par_iter().map(|q| target_index.nearest(q).filter(|&(_, d2)| d2 <= max_d2)).collect();
        let matched = pairs.iter().flatten().count();
        let sse: f64 = pairs.iter().flatten().map(|&(_, d2)| f64::from(d2)).sum();
        result.fitness = matched as f64 / source.len() as f64;
        result.rmse_m = if matched > 0 { (sse / matched as f64).sqrt() } else { 0.0 };
        result.iterations = it + 1;
        if matched < 6 {
            break;
        }
        let r = t.rotation;
        let rt = transpose3(&r);
        let chunks: Vec<([[f64; 6]; 6], [f64; 6])> = moved
            .par_chunks(CHUNK)
            .zip(pairs.par_chunks(CHUNK))
            .zip(source_cov.par_chunks(CHUNK))
            .map(|((ms, ps), cs)| {
                let mut a = [[0.0f64; 6]; 6];
                let mut b = [0.0f64; 6];
                for ((x, pr), cov_s) in ms.iter().zip(ps).zip(cs) {
                    let Some((j, _)) = pr else { continue };
                    let y = target[*j as usize];
                    let rotated = mul3(&mul3(&r, cov_s), &rt);
                    let ct = &target_cov[*j as usize];
                    let mut m = [[0.0f64; 3]; 3];
                    for u in 0..3 {
                        for v in 0..3 {
                            m[u][v] = ct[u][v] + rotated[u][v];
                        }
                    }
                    let Some(w) = inverse3(&m) else { continue };
                    let xs = x.map(f64::from);
                    let d = [xs[0] - f64::from(y[0]), xs[1] - f64::from(y[1]), xs[2] - f64::from(y[2])];
                    // J = [-[x]x | I]: the motion of x under the twist [w; v] is w x x + v.
                    let jac = [
                        [0.0, xs[2], -xs[1], 1.0, 0.0, 0.0],
                        [-xs[2], 0.0, xs[0], 0.0, 1.0, 0.0],
                        [xs[1], -xs[0], 0.0, 0.0, 0.0, 1.0],
                    ];
                    // W J (3x6) and W d.
                    let mut wj = [[0.0f64; 6]; 3];
                    let mut wd = [0.0f64; 3];
                    for u in 0..3 {
                        for c in 0..6 {
                            wj[u][c] = w[u][0] * jac[0][c] + w[u][1] * jac[1][c] + w[u][2] * jac[2][c];
                        }
                        wd[u] = w[u][0] * d[0] + w[u][1] * d[1] + w[u][2] * d[2];
                    }
                    for u in 0..6 {
                        for v in u..6 {
                            a[u][v] += jac[0][u] * wj[0][v] + jac[1][u] * wj[1][v] + jac[2][u] * wj[2][v];
                        }
                        b[u] -= jac[0][u] * wd[0] + jac[1][u] * wd[1] + jac[2][u] * wd[2];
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
        let update = Transform::from_axis_angle([x[0], x[1], x[2]], angle, [x[3], x[4], x[5]]);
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

    fn covariances(points: &[Point]) -> (PointIndex, Vec<Mat3>) {
        let idx = PointIndex::new(points).unwrap();
        let cov = plane_covariances(&neighbourhood_shapes(points, &idx, 20), 1e-3);
        (idx, cov)
    }

    #[test]
    fn plane_covariance_of_a_plane_is_flat_along_its_normal() {
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push([i as f32 * 0.1, j as f32 * 0.1, 0.0]);
            }
        }
        let (_, cov) = covariances(&pts);
        let c = cov[55];
        assert!((c[2][2] - 1e-3).abs() < 1e-9, "{c:?}");
        assert!((c[0][0] - 1.0).abs() < 1e-9 && (c[1][1] - 1.0).abs() < 1e-9, "{c:?}");
        let w = inverse3(&c).unwrap();
        let i = mul3(&w, &c);
        for r in 0..3 {
            for k in 0..3 {
                assert!((i[r][k] - f64::from(u8::from(r == k))).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn converges_from_a_small_offset_and_inverts_when_swapped() {
        let target = scene();
        let truth = Transform::from_axis_angle([0.3, 1.0, -0.2], 0.08, [0.05, -0.03, 0.04]);
        let source: Vec<Point> = target.iter().map(|p| truth.inverse().apply(*p)).collect();
        let (ti, tc) = covariances(&target);
        let (si, sc) = covariances(&source);
        let p = GicpParams {
            max_correspondence_distance_m: 0.2,
            max_iterations: 60,
            tolerance_rad: 1e-8,
            tolerance_m: 1e-8,
        };
        let r = gicp(&source, &sc, &target, &tc, &ti, &Transform::IDENTITY, &p);
        assert!(r.converged, "{r:?}");
        let e = r.target_from_source * truth.inverse();
        assert!(e.angle_rad().to_degrees() < 0.01, "{}", e.angle_rad().to_degrees());
        assert!(e.translation.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-4);
        assert!(r.fitness > 0.99 && r.rmse_m < 1e-3, "{r:?}");
        // Swapped clouds: the inverse.
        let back = gicp(&target, &tc, &source, &sc, &si, &Transform::IDENTITY, &p);
        let e = back.target_from_source * truth;
        assert!(e.angle_rad().to_degrees() < 0.01, "{}", e.angle_rad().to_degrees());
        assert!(e.translation.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-4);
    }

    #[test]
    fn the_thread_count_does_not_change_the_result() {
        let target = scene();
        let truth = Transform::from_axis_angle([1.0, 0.2, 0.4], 0.05, [0.02, 0.03, -0.01]);
        let source: Vec<Point> = target.iter().map(|p| truth.inverse().apply(*p)).collect();
        let (ti, tc) = covariances(&target);
        let (_, sc) = covariances(&source);
        let p = GicpParams {
            max_correspondence_distance_m: 0.2,
            max_iterations: 10,
            tolerance_rad: 0.0,
            tolerance_m: 0.0,
        };
        let run = |n: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
            pool.install(|| gicp(&source, &sc, &target, &tc, &ti, &Transform::IDENTITY, &p))
        };
        assert_eq!(run(1), run(3));
    }
}
