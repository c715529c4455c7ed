//! Deep feature matching (the DFC back end): the consistency solver with the network's feature
//! space in place of spatial compatibility. The reference it must match bit for bit in its
//! discrete choices is `models/train/dfc_train/dfm.py`.
//!
//! 1. Seeds: the `num_seeds` most confident correspondences, one shot (no spatial NMS), ties to
//!    the lower index.
//! 2. Per seed (rayon): its `k` nearest other correspondences in feature space,
//!    `d^2 = 2 - 2 f_s . f_j` on unit features (ties to the lower index); the local set is the seed
//!    followed by its neighbours in ascending index.
//! 3. The feature consistency matrix `e_ab = max(0, 1 - d_ab^2 / sigma^2)`, zero diagonal; its
//!    principal vector (power iteration, or the exact eigenvector) weighs a weighted SVD.
//! 4. Verification as the learning-free solver: most inliers within tau, then the truncated score,
//!    then the seed order; then the same reweighted refinement.

use rayon::prelude::*;

use super::SolverResult;
use super::compatibility::{SoaCorrespondences, dot_lanes};
use super::consistency::{local_set, principal_vector, symmetric_matrix, top_k};
use super::svd::weighted_procrustes;
use super::verify::inlier_mask;
use crate::cloud::Correspondences;
use crate::geometry::Transform;

/// How the weights of a local consistency matrix are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Power iteration from the uniform vector (f32, early stop at 1e-6): the default.
    #[default]
    Power,
    /// The exact eigenvector of the largest eigenvalue (f64 symmetric eigen-solver): the
    /// ablation variant.
    Eigenvector,
}

/// Parameters of deep feature matching.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DfmParams {
    /// Seeds, N_S (200 in the paper).
    pub num_seeds: usize,
    /// Feature-space neighbours per seed (40).
    pub k: usize,
    /// Feature-consistency scale sigma on unit features (1.0: cosine >= 0.5 is consistent).
    pub sigma: f32,
    /// Inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Power iterations.
    pub power_iterations: usize,
    /// Weighting variant.
    pub weighting: Weighting,
    /// Reweighted refinement steps of the winner (0 to return the raw winner).
    pub refine_iterations: usize,
    /// Spatial non-maximum suppression of the seeds, metres (0: none, the paper's one-shot
    /// selection).
    pub nms_radius_m: f64,
}

/// Everything DFM decided, for parity tests and diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct DfmTrace {
    /// Seeds, best first.
    pub seeds: Vec<u32>,
    /// Per seed: the local set (seed first, then neighbours in ascending index).
    pub local: Vec<Vec<u32>>,
    /// Per seed: the weights.
    pub weights: Vec<Vec<f64>>,
    /// Per seed: the hypothesis (`None` if its weights were degenerate).
    pub hypotheses: Vec<Option<Transform>>,
    /// Per seed: inlier count.
    pub counts: Vec<usize>,
    /// Index (into `seeds`) of the winner.
    pub best: usize,
    /// The winner before refinement.
    pub winner: Transform,
}

/// The largest-eigenvalue eigenvector of a symmetric `n x n` matrix, signed to sum >= 0.
fn top_eigenvector(m: &[f32], n: usize) -> Vec<f64> {
    let a = faer::Mat::<f64>::from_fn(n, n, |r, c| f64::from(m[r * n + c]));
    match a.self_adjoint_eigen(faer::Side::Lower) {
        Ok(e) => {
            let u = e.U();
            let mut v: Vec<f64> = (0..n).map(|r| u[(r, n - 1)]).collect();
            if v.iter().sum::<f64>() < 0.0 {
                for x in &mut v {
                    *x = -*x;
                }
            }
            v
        }
        Err(_) => vec![1.0 / (n as f64).sqrt(); n],
    }
}

/// Runs DFM on `c` with unit features (`features`: row-major `N x dim`) and confidences.
/// `None` with fewer than three correspondences or mismatched lengths.
#[must_use]
pub fn solve_traced(
    c: &Correspondences,
    features: &[f32],
    dim: usize,
    confidence: &[f32],
    p: &DfmParams,
) -> Option<(SolverResult, DfmTrace)> {
    let n = c.len();
    if n < 3 || confidence.len() != n || features.len() != n * dim || dim == 0 {
        return None;
    }
    let seeds = super::consistency::select_seeds(c, confidence, p.num_seeds, p.nms_radius_m);
    let k = p.k.min(n - 1);
    let inv_sigma2 = 1.0 / (p.sigma * p.sigma);
    let row = |i: usize| &features[i * dim..(i + 1) * dim];
    let soa = SoaCorrespondences::new(c);
    let tau2 = (p.inlier_threshold_m * p.inlier_threshold_m) as f32;

    // Seeds x all similarities, blocked (see `seed_similarities`): row r holds f_{seeds[r]} . f_j.
    let sims = seed_similarities(features, dim, &seeds);

    type PerSeed = (Vec<u32>, Vec<f64>, Option<Transform>, usize, f64);
    let per_seed: Vec<PerSeed> = seeds
        .par_iter()
        .enumerate()
        .map_init(
            || (vec![0.0f32; n], Vec::with_capacity(k + 1)),
            |(sim, top), (r, &s)| {
                for (out, &v) in sim.iter_mut().zip(&sims[r * n..(r + 1) * n]) {
                    // dot + 2 > 0 keeps top_k's "positive values only" rule out of the way.
                    *out = v + 2.0;
                }
                sim[s as usize] = 0.0;
                top_k(sim, k, top);
                let local = local_set(s, top);
                let m = local.len();
                let mat = symmetric_matrix(&local, |a, b| {
                    let d2 = 2.0 - 2.0 * dot_lanes(row(a as usize), row(b as usize));
                    (1.0 - d2 * inv_sigma2).max(0.0)
                });
                let w = match p.weighting {
                    Weighting::Power => principal_vector(&mat, m, p.power_iterations),
                    Weighting::Eigenvector => top_eigenvector(&mat, m),
                };
                let t = weighted_procrustes(&c.source, &c.target, &local, &w);
                let (count, score) = t.map_or((0, 0.0), |t| soa.count_inliers(&t.to_f32(), tau2));
                (local, w, t, count, score)
            },
        )
        .collect();

    let mut best: Option<usize> = None;
    for (i, h) in per_seed.iter().enumerate() {
        if h.2.is_none() {
            continue;
        }
        let better = best.is_none_or(|b| {
            let bh = &per_seed[b];
            h.3 > bh.3 || (h.3 == bh.3 && h.4 > bh.4)
        });
        if better {
            best = Some(i);
        }
    }
    let best = best?;
    let winner = per_seed[best].2?;
    let params = super::consistency::ConsistencyParams {
        num_seeds: p.num_seeds,
        k: p.k,
        sigma_m: p.inlier_threshold_m,
        nms_radius_m: 0.0,
        inlier_threshold_m: p.inlier_threshold_m,
        power_iterations: p.power_iterations,
        refine_iterations: p.refine_iterations,
        degree_stride: 1,
    };
    let (t, count, _) =
        super::consistency::refine(c, &soa, winner, per_seed[best].3, per_seed[best].4, &params);
    let result = SolverResult {
        target_from_source: t,
        num_inliers: count,
        inlier_mask: inlier_mask(c, &t, p.inlier_threshold_m),
        num_hypotheses: per_seed.iter().filter(|h| h.2.is_some()).count(),
    };
    let trace = DfmTrace {
        counts: per_seed.iter().map(|h| h.3).collect(),
        hypotheses: per_seed.iter().map(|h| h.2).collect(),
        weights: per_seed.iter().map(|h| h.1.clone()).collect(),
        local: per_seed.into_iter().map(|h| h.0).collect(),
        seeds,
        best,
        winner,
    };
    Some((result, trace))
}

/// `f_{seeds[r]} . f_j` for every seed r and correspondence j (row-major `seeds.len() x N`).
///
/// Tiles of 64 feature rows (64 KB at 256 dimensions: they stay in L2 while every seed passes
/// over them) run in parallel; within a tile, four seeds share each loaded row. Every product is
/// summed over interleaved lanes (16 with AVX-512, else 8) in a fixed order, so the result does
/// not depend on the thread count. (faer's GEMM was 4 ms in isolation but 30 ms inside a process that had run ONNX
/// Runtime, for a reason not found; this kernel measures the same in both.)
#[must_use]
pub fn seed_similarities(features: &[f32], dim: usize, seeds: &[u32]) -> Vec<f32> {
    const TILE: usize = 64;
    let n = features.len() / dim.max(1);
    let s = seeds.len();
    if dim == 0 || s == 0 {
        return vec![0.0; s * n];
    }
    let tiles: Vec<Vec<f32>> = (0..n.div_ceil(TILE))
        .into_par_iter()
        .map(|t| {
            let rows = t * TILE..((t + 1) * TILE).min(n);
            let mut tile = vec![0.0f32; s * rows.len()];
            similarity_tile(features, dim, seeds, rows, &mut tile);
            tile
        })
        .collect();
    let mut out = vec![0.0f32; s * n];
    for (t, tile) in tiles.iter().enumerate() {
        let start = t * TILE;
        let w = tile.len() / s;
        for r in 0..s {
            out[r * n + start..r * n + start + w].copy_from_slice(&tile[r * w..(r + 1) * w]);
        }
    }
    out
}

/// `tile[r * rows.len() + (j - rows.start)] = f_{seeds[r]} . f_j` for `j` in `rows`.
fn similarity_tile(
    features: &[f32],
    dim: usize,
    seeds: &[u32],
    rows: std::ops::Range<usize>,
    tile: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked on the line above.
            #[allow(unsafe_code)]
            unsafe {
                avx512_similarity_tile(features, dim, seeds, rows, tile);
            }
            return;
        }
    }
    super::compatibility::avx2_or_baseline(|| similarity_tile_kernel(features, dim, seeds, rows, tile));
}

/// [`similarity_tile`] in explicit 16-lane AVX-512: four seeds share each loaded feature row;
/// lanes reduced by `_mm512_reduce_add_ps` (a fixed order), then the `dim % 16` tail.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_similarity_tile(
    features: &[f32],
    dim: usize,
    seeds: &[u32],
    rows: std::ops::Range<usize>,
    tile: &mut [f32],
) {
    use std::arch::x86_64::{
        _mm512_add_ps, _mm512_loadu_ps, _mm512_mul_ps, _mm512_reduce_add_ps, _mm512_setzero_ps,
    };
    const L: usize = 16;
    let w = rows.len();
    let body = dim / L * L;
    assert!(
        rows.end * dim <= features.len() && seeds.iter().all(|&s| (s as usize + 1) * dim <= features.len())
    );
    let base = features.as_ptr();
    for (g, group) in seeds.chunks(4).enumerate() {
        let a: [*const f32; 4] =
            std::array::from_fn(|q| base.wrapping_add(group[q.min(group.len() - 1)] as usize * dim));
        for (o, j) in rows.clone().enumerate() {
            let b = base.wrapping_add(j * dim);
            let mut acc = [_mm512_setzero_ps(); 4];
            let mut c = 0;
            while c < body {
                // SAFETY: rows j and every seed row lie inside `features` (asserted), c + 16 <= dim.
                unsafe {
                    let bv = _mm512_loadu_ps(b.add(c));
                    for q in 0..4 {
                        acc[q] = _mm512_add_ps(acc[q], _mm512_mul_ps(_mm512_loadu_ps(a[q].add(c)), bv));
                    }
                }
                c += L;
            }
            for q in 0..group.len() {
                let mut v = _mm512_reduce_add_ps(acc[q]);
                for c in body..dim {
                    // SAFETY: as above, c < dim.
                    v += unsafe { *a[q].add(c) * *b.add(c) };
                }
                tile[(g * 4 + q) * w + o] = v;
            }
        }
    }
}

#[inline(always)]
fn similarity_tile_kernel(
    features: &[f32],
    dim: usize,
    seeds: &[u32],
    rows: std::ops::Range<usize>,
    tile: &mut [f32],
) {
    const L: usize = 8;
    let w = rows.len();
    let row = |i: usize| &features[i * dim..(i + 1) * dim];
    let body = dim / L * L;
    let combine = |l: &[f32; L]| ((l[0] + l[4]) + (l[1] + l[5])) + ((l[2] + l[6]) + (l[3] + l[7]));
    for (g, group) in seeds.chunks(4).enumerate() {
        let a: [&[f32]; 4] = std::array::from_fn(|q| row(group[q.min(group.len() - 1)] as usize));
        for (o, j) in rows.clone().enumerate() {
            let b = row(j);
            let mut acc = [[0.0f32; L]; 4];
            for c in (0..body).step_by(L) {
                let bb = &b[c..c + L];
                for (q, aq) in a.iter().enumerate() {
                    let aa = &aq[c..c + L];
                    for l in 0..L {
                        acc[q][l] += aa[l] * bb[l];
                    }
                }
            }
            for (q, aq) in a.iter().enumerate().take(group.len()) {
                let mut v = combine(&acc[q]);
                for c in body..dim {
                    v += aq[c] * b[c];
                }
                tile[(g * 4 + q) * w + o] = v;
            }
        }
    }
}

/// Runs DFM (see [`solve_traced`]) and returns the result only.
#[must_use]
pub fn solve(
    c: &Correspondences,
    features: &[f32],
    dim: usize,
    confidence: &[f32],
    p: &DfmParams,
) -> Option<SolverResult> {
    solve_traced(c, features, dim, confidence, p).map(|r| r.0)
}

#[cfg(test)]
mod tests {

    #[test]
    fn seed_similarities_equal_dot_products() {
        let mut st = 3u64;
        let mut r = || {
            st = st.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((st >> 40) as f32) / (1u64 << 24) as f32 - 0.5
        };
        for (n, dim) in [(150usize, 256usize), (70, 13)] {
            let f: Vec<f32> = (0..n * dim).map(|_| r()).collect();
            let seeds: Vec<u32> = vec![5, 0, 149 % n as u32, 17, 3, 3, 64];
            let sims = seed_similarities(&f, dim, &seeds);
            for (q, &s) in seeds.iter().enumerate() {
                for j in 0..n {
                    let want =
                        dot_lanes(&f[s as usize * dim..(s as usize + 1) * dim], &f[j * dim..(j + 1) * dim]);
                    // Summed in another lane order than dot_lanes where AVX-512 is used.
                    assert!((sims[q * n + j] - want).abs() <= 1e-5, "n {n} dim {dim} seed {s} j {j}");
                }
            }
        }
    }

    use super::*;
    use crate::solver::consistency::tests::noisy_problem;

    #[test]
    fn oracle_features_find_the_pose() {
        // Features: one direction for inliers, scattered directions for outliers.
        let (c, truth) = noisy_problem(11, 1000, 0.1);
        let dim = 8;
        let mut f = vec![0.0f32; c.len() * dim];
        for i in 0..c.len() {
            let k = if i < 100 { 0 } else { 1 + i % (dim - 1) };
            f[i * dim + k] = 1.0;
        }
        let conf: Vec<f32> = (0..c.len()).map(|i| ((i * 7919) % 1000) as f32 / 1000.0).collect();
        for weighting in [Weighting::Power, Weighting::Eigenvector] {
            let p = DfmParams {
                num_seeds: 200,
                k: 40,
                sigma: 1.0,
                inlier_threshold_m: 0.1,
                power_iterations: 20,
                weighting,
                refine_iterations: 20,
                nms_radius_m: 0.0,
            };
            let (r, trace) = solve_traced(&c, &f, dim, &conf, &p).unwrap();
            let e = r.target_from_source * truth.inverse();
            assert!(e.angle_rad().to_degrees() < 1.0, "{weighting:?}");
            assert_eq!(trace.seeds.len(), 200);
            assert!(trace.local.iter().all(|l| l.len() == 41 && l[1..].windows(2).all(|w| w[0] < w[1])));
        }
    }
}
