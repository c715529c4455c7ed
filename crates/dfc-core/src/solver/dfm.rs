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
use super::compatibility::SoaCorrespondences;
use super::consistency::{local_set, principal_vector, top_k};
use super::svd::weighted_procrustes;
use super::verify::{Hypothesis, inlier_mask, runner_up_inliers};
use crate::cloud::Correspondences;
use crate::geometry::Transform;
use crate::simd::{self, Level, dot16};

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
    /// Seeds, `N_S` (200 in the paper).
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
    type PerSeed = (Vec<u32>, Vec<f64>, Option<Transform>, usize, f64);
    let n = c.len();
    if n < 3 || confidence.len() != n || features.len() != n * dim || dim == 0 {
        return None;
    }
    let seeds = super::consistency::select_seeds(c, confidence, p.num_seeds, p.nms_radius_m);
    let k = p.k.min(n - 1);
    let inv_sigma2 = 1.0 / (p.sigma * p.sigma);
    let soa = SoaCorrespondences::new(c);
    let tau2 = (p.inlier_threshold_m * p.inlier_threshold_m) as f32;

    // Seeds x all similarities, blocked (see `seed_similarities`): row r holds f_{seeds[r]} . f_j.
    let sims = seed_similarities(features, dim, &seeds);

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
                let mut mat = local_dots(simd::level(), features, dim, &local);
                for (i, e) in mat.iter_mut().enumerate() {
                    // Zero diagonal, as `symmetric_matrix`.
                    *e = if i % (m + 1) == 0 { 0.0 } else { (1.0 - (2.0 - 2.0 * *e) * inv_sigma2).max(0.0) };
                }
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
    let mask = inlier_mask(c, &t, p.inlier_threshold_m);
    let scored: Vec<Hypothesis> = per_seed
        .iter()
        .filter_map(|h| h.2.map(|t| Hypothesis { target_from_source: t, num_inliers: h.3, score: h.4 }))
        .collect();
    let result = SolverResult {
        target_from_source: t,
        num_inliers: count,
        runner_up_inliers: runner_up_inliers(c, &mask, &scored, p.inlier_threshold_m),
        mirror_inliers: 0,
        inlier_mask: mask,
        num_hypotheses: scored.len(),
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
/// Tiles of `TILE` (64) feature rows run in parallel. Each tile is transposed (dimension-major,
/// 64 KB at 256 dimensions), so that one vector holds one dimension of 16 rows: a block of four
/// seeds x 64 rows then keeps its 256 sums in 16 accumulators, and every step is a broadcast
/// of one seed value times one loaded vector of rows (no horizontal sums). Each product is
/// accumulated over the dimensions in order, so the result does not depend on the thread count.
/// (faer's GEMM was 4 ms in isolation but 30 ms inside a process that had run ONNX Runtime, for
/// a reason not found; this kernel measures the same in both.)
#[must_use]
pub fn seed_similarities(features: &[f32], dim: usize, seeds: &[u32]) -> Vec<f32> {
    seed_similarities_at(simd::level(), features, dim, seeds)
}

/// [`seed_similarities`] at `level`.
fn seed_similarities_at(level: Level, features: &[f32], dim: usize, seeds: &[u32]) -> Vec<f32> {
    let n = features.len() / dim.max(1);
    let s = seeds.len();
    if dim == 0 || s == 0 {
        return vec![0.0; s * n];
    }
    let tiles: Vec<Vec<f32>> = (0..n.div_ceil(TILE))
        .into_par_iter()
        .map(|t| {
            let rows = t * TILE..((t + 1) * TILE).min(n);
            let tr = transposed_tile(features, dim, rows);
            let mut tile = vec![0.0f32; s * TILE];
            similarity_tile(level, features, dim, seeds, &tr, &mut tile);
            tile
        })
        .collect();
    let mut out = vec![0.0f32; s * n];
    for (t, tile) in tiles.iter().enumerate() {
        let start = t * TILE;
        let w = TILE.min(n - start);
        for r in 0..s {
            out[r * n + start..r * n + start + w].copy_from_slice(&tile[r * TILE..r * TILE + w]);
        }
    }
    out
}

/// `f_a . f_b` for every pair of the local set (row-major `m x m`, symmetric; the diagonal too).
/// Each product is computed once, for `a <= b`, by [`dots4`]: four rows share each load of row a.
fn local_dots(level: Level, features: &[f32], dim: usize, local: &[u32]) -> Vec<f32> {
    let m = local.len();
    let row = |i: usize| &features[local[i] as usize * dim..(local[i] as usize + 1) * dim];
    let mut mat = vec![0.0f32; m * m];
    for a in 0..m {
        let mut b = a;
        while b < m {
            let rows: [&[f32]; 4] = std::array::from_fn(|q| row((b + q).min(m - 1)));
            let d = dots4(level, row(a), rows);
            for (q, &v) in d.iter().enumerate().take(m - b) {
                mat[a * m + b + q] = v;
                mat[(b + q) * m + a] = v;
            }
            b += 4;
        }
    }
    mat
}

/// `a . b[q]` for four rows of `a.len()` values, each as [`dot16`] sums it (bit for bit): AVX-512
/// where [`Level::avx512`], else `dot16` itself.
fn dots4(level: Level, a: &[f32], b: [&[f32]; 4]) -> [f32; 4] {
    assert!(b.iter().all(|r| r.len() == a.len()));
    #[cfg(target_arch = "x86_64")]
    if level.avx512() {
        // SAFETY: `avx512()` holds only where the CPU supports AVX-512F; lengths asserted.
        #[allow(unsafe_code)]
        return unsafe { avx512_dots4(a, b) };
    }
    level.vectorised(|| b.map(|r| dot16(a, r)))
}

/// [`dots4`] in AVX-512: one vector of 16 lanes per row, a fused multiply-add per step, the lanes
/// added by [`simd::combine16`], then the tail in order, as [`dot16`].
///
/// # Safety
/// The CPU must support AVX-512F; every `b[q]` has `a.len()` values.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_dots4(a: &[f32], b: [&[f32]; 4]) -> [f32; 4] {
    use std::arch::x86_64::{_mm512_fmadd_ps, _mm512_loadu_ps, _mm512_setzero_ps, _mm512_storeu_ps};
    let n = a.len();
    let body = n / 16 * 16;
    let mut acc = [_mm512_setzero_ps(); 4];
    let mut c = 0;
    while c < body {
        // SAFETY: c + 16 <= n, the length of a and of every b[q].
        unsafe {
            let av = _mm512_loadu_ps(a.as_ptr().add(c));
            for q in 0..4 {
                acc[q] = _mm512_fmadd_ps(av, _mm512_loadu_ps(b[q].as_ptr().add(c)), acc[q]);
            }
        }
        c += 16;
    }
    std::array::from_fn(|q| {
        let mut l = [0.0f32; 16];
        // SAFETY: `l` holds 16 values.
        unsafe { _mm512_storeu_ps(l.as_mut_ptr(), acc[q]) };
        let mut v = simd::combine16(&l);
        for c in body..n {
            v += a[c] * b[q][c];
        }
        v
    })
}

/// Feature rows per similarity tile.
const TILE: usize = 64;

/// Rows `rows` (at most [`TILE`]) of the row-major `features`, dimension-major (`dim x TILE`,
/// zero-padded). Filled column by column: contiguous stores, strided loads (row by row it was one
/// scalar store per 256-byte stride, a fifth of DFM's time).
fn transposed_tile(features: &[f32], dim: usize, rows: std::ops::Range<usize>) -> Vec<f32> {
    let mut tr = vec![0.0f32; dim * TILE];
    let block = &features[rows.start * dim..rows.end * dim];
    for (c, col) in tr.chunks_exact_mut(TILE).enumerate() {
        for (o, x) in col.iter_mut().take(rows.len()).enumerate() {
            *x = block[o * dim + c];
        }
    }
    tr
}

/// `tile[r * TILE + o] = f_{seeds[r]} . row o` of the transposed tile `tr` (`dim x TILE`).
fn similarity_tile(level: Level, features: &[f32], dim: usize, seeds: &[u32], tr: &[f32], tile: &mut [f32]) {
    assert!(tr.len() == dim * TILE && tile.len() == seeds.len() * TILE);
    assert!(seeds.iter().all(|&s| (s as usize + 1) * dim <= features.len()));
    #[cfg(target_arch = "x86_64")]
    if level.avx512() {
        // SAFETY: `avx512()` holds only where the CPU supports AVX-512F; lengths asserted.
        #[allow(unsafe_code)]
        unsafe {
            avx512_similarity_tile(features, dim, seeds, tr, tile);
        }
        return;
    }
    level.vectorised(|| similarity_tile_kernel(features, dim, seeds, tr, tile));
}

/// [`similarity_tile`] in explicit AVX-512: four seeds x 64 rows in 16 accumulators, one fused
/// multiply-add per seed and vector of 16 rows per dimension: the operations of
/// [`similarity_tile_kernel`] in its order, so the same bits.
///
/// # Safety
/// The CPU must support AVX-512F; the lengths are asserted by [`similarity_tile`].
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx512f")]
unsafe fn avx512_similarity_tile(features: &[f32], dim: usize, seeds: &[u32], tr: &[f32], tile: &mut [f32]) {
    use std::arch::x86_64::{
        _mm512_fmadd_ps, _mm512_loadu_ps, _mm512_set1_ps, _mm512_setzero_ps, _mm512_storeu_ps,
    };
    const V: usize = TILE / 16;
    for (g, group) in seeds.chunks(4).enumerate() {
        let a: [&[f32]; 4] = std::array::from_fn(|q| {
            let s = group[q.min(group.len() - 1)] as usize;
            &features[s * dim..(s + 1) * dim]
        });
        let mut acc = [[_mm512_setzero_ps(); V]; 4];
        for (c, col) in tr.chunks_exact(TILE).enumerate() {
            // SAFETY: `col` holds TILE = 16 V floats.
            let r: [_; V] = std::array::from_fn(|v| unsafe { _mm512_loadu_ps(col.as_ptr().add(16 * v)) });
            for q in 0..4 {
                let b = _mm512_set1_ps(a[q][c]);
                for v in 0..V {
                    acc[q][v] = _mm512_fmadd_ps(b, r[v], acc[q][v]);
                }
            }
        }
        for (q, acc) in acc.iter().enumerate().take(group.len()) {
            let out = &mut tile[(g * 4 + q) * TILE..(g * 4 + q + 1) * TILE];
            for (v, &x) in acc.iter().enumerate() {
                // SAFETY: `out` holds TILE = 16 V floats.
                unsafe { _mm512_storeu_ps(out.as_mut_ptr().add(16 * v), x) };
            }
        }
    }
}

/// [`similarity_tile`] in portable code (vectorised by the compiler): the same blocking, one
/// fused multiply-add per step (`f32::mul_add`); each output is `fma(a_1, r_1, fma(a_0, r_0, 0))`
/// and so on over the dimensions in order.
#[inline(always)]
fn similarity_tile_kernel(features: &[f32], dim: usize, seeds: &[u32], tr: &[f32], tile: &mut [f32]) {
    for (g, group) in seeds.chunks(4).enumerate() {
        let a: [&[f32]; 4] = std::array::from_fn(|q| {
            let s = group[q.min(group.len() - 1)] as usize;
            &features[s * dim..(s + 1) * dim]
        });
        let mut acc = [[0.0f32; TILE]; 4];
        for (c, col) in tr.chunks_exact(TILE).enumerate() {
            for q in 0..4 {
                let b = a[q][c];
                for (x, &r) in acc[q].iter_mut().zip(col) {
                    *x = b.mul_add(r, *x);
                }
            }
        }
        for (q, acc) in acc.iter().enumerate().take(group.len()) {
            tile[(g * 4 + q) * TILE..(g * 4 + q + 1) * TILE].copy_from_slice(acc);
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
    use super::*;
    use crate::solver::consistency::tests::noisy_problem;

    /// A fixed sequence of values in [-0.5, 0.5).
    fn uniform(seed: u64) -> impl FnMut() -> f32 {
        let mut st = seed;
        move || {
            st = st.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((st >> 40) as f32) / (1u64 << 24) as f32 - 0.5
        }
    }

    /// `a . b` as fused multiply-adds over the dimensions in order, as the similarity tiles sum it.
    fn ordered_dot(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).fold(0.0, |s, (x, y)| x.mul_add(*y, s))
    }

    #[test]
    fn seed_similarities_are_the_ordered_dot_products_at_every_level() {
        let mut r = uniform(3);
        for (n, dim) in [(150usize, 256usize), (70, 13)] {
            let f: Vec<f32> = (0..n * dim).map(|_| r()).collect();
            let seeds: Vec<u32> = vec![5, 0, 149 % n as u32, 17, 3, 3, 64];
            let sims = seed_similarities(&f, dim, &seeds);
            for (q, &s) in seeds.iter().enumerate() {
                for j in 0..n {
                    let (a, b) = (&f[s as usize * dim..(s as usize + 1) * dim], &f[j * dim..(j + 1) * dim]);
                    let want = ordered_dot(a, b);
                    assert_eq!(sims[q * n + j].to_bits(), want.to_bits(), "n {n} dim {dim} seed {s} j {j}");
                }
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            simd::for_each_level("DFM seed similarities", |level| {
                assert_eq!(bits(&seed_similarities_at(level, &f, dim, &seeds)), bits(&sims), "{level:?}");
            });
        }
    }

    #[test]
    fn local_dots_are_dot16_at_every_level() {
        let mut r = uniform(9);
        // 256: full vectors; 21 and 40: a tail of 5 and 8 after one and two vectors; 7: tail only.
        for dim in [256usize, 21, 40, 7] {
            let f: Vec<f32> = (0..90 * dim).map(|_| r()).collect();
            let local: Vec<u32> = vec![7, 0, 3, 12, 40, 41, 89, 55, 56, 13, 2];
            let m = local.len();
            let d = local_dots(simd::level(), &f, dim, &local);
            for a in 0..m {
                for b in 0..m {
                    let (x, y) = (&f[local[a] as usize * dim..][..dim], &f[local[b] as usize * dim..][..dim]);
                    let want = if a <= b { dot16(x, y) } else { dot16(y, x) };
                    assert_eq!(d[a * m + b].to_bits(), want.to_bits(), "dim {dim} a {a} b {b}");
                    assert_eq!(d[a * m + b].to_bits(), d[b * m + a].to_bits());
                }
            }
            simd::for_each_level("DFM local dot products", |level| {
                let got = local_dots(level, &f, dim, &local);
                assert!(got.iter().zip(&d).all(|(g, w)| g.to_bits() == w.to_bits()), "dim {dim} {level:?}");
            });
        }
    }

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
