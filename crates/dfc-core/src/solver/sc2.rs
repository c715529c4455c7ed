//! The second-order consistency solver, for correspondence sets with 1-5 % inliers (low-overlap
//! pairs). It follows SC2-PCR (Chen et al., CVPR 2022) on the skeleton of the DFC back end:
//!
//! 1. Hard compatibility: `b_ij = 1` when `| ||x_i - x_j|| - ||y_i - y_j|| | < sigma_m` (the
//!    support of the soft compatibility of [`super::compatibility`]), stored as one bit row per
//!    correspondence.
//! 2. Second-order compatibility `sc2_ij = b_ij * |N(i) ∩ N(j)|`: the number of correspondences
//!    compatible with both. Inliers are all compatible with each other, so two inliers share
//!    every other inlier; an outlier shares with an inlier only what chance gives. One AND and
//!    a popcount over the bit rows per pair.
//! 3. Seeds: the `candidates` correspondences of highest first-order degree `|N(i)|`, re-ranked by
//!    their second-order degree `sum_j sc2_ij` (the triangles through `i`), then the
//!    `num_seeds` best with non-maximum suppression.
//! 4. Per seed (rayon-parallel): its `k` neighbours of highest `sc2` with the seed; the local
//!    second-order matrix of that set (common neighbours within the set); its principal vector
//!    as weights; a weighted SVD gives one hypothesis.
//! 5. The hypothesis with the most inliers (residual < `inlier_threshold_m`) wins, ties to the
//!    smaller truncated residual sum; then reweighted refinement as in [`super::consistency`].
//!
//! The bit matrix takes `N * N / 8` bytes (3 MB at the default 5000 correspondences); above
//! [`MAX_CORRESPONDENCES`] the solver refuses (returns `None`; the pipeline then fails with a
//! message naming the limit).

use rayon::prelude::*;

use super::SolverResult;
use super::compatibility::SoaCorrespondences;
use super::consistency::{principal_vector, refine_hypothesis, select_seeds};
use super::svd::{weighted_procrustes, weighted_reflection};
use super::verify::{Hypothesis, consistency_result, mirror_runner_up, runner_up_inliers};
use crate::cloud::Correspondences;
use crate::simd::{self, Level};

/// The most correspondences the solver takes: its bit matrix is `N * N / 8` bytes (128 MB here).
pub const MAX_CORRESPONDENCES: usize = 32_768;

/// Parameters of the second-order solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sc2Params {
    /// Seeds (hypotheses).
    pub num_seeds: usize,
    /// Neighbours per seed in its local set (at most 63: the local matrix uses one word a row).
    pub k: usize,
    /// Compatibility threshold on the length difference, metres.
    pub sigma_m: f64,
    /// Seed non-maximum-suppression radius, metres (0 disables it).
    pub nms_radius_m: f64,
    /// Inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Power iterations for the principal vector.
    pub power_iterations: usize,
    /// Reweighted refinement steps of the best hypothesis.
    pub refine_iterations: usize,
    /// Seed candidates re-ranked by their second-order degree (the rest keep their place behind).
    pub candidates: usize,
}

/// Hard compatibility as bit rows: row `i` has bit `j` set when `b_ij = 1` (never bit `i`).
#[derive(Debug, Clone)]
pub struct BitMatrix {
    n: usize,
    words: usize,
    bits: Vec<u64>,
}

impl BitMatrix {
    /// The hard compatibility of `soa` at threshold `sigma_m` (row by row, in parallel; the
    /// result does not depend on the thread count).
    ///
    /// `| ||d|| - ||e|| | < sigma` is tested without square roots: with `a2 = ||d||^2`,
    /// `b2 = ||e||^2` and `s = a2 + b2 - sigma^2`, it holds iff `s < 0` or `s^2 < 4 a2 b2`
    /// (`(a - b)^2 < sigma^2` iff `a2 + b2 - sigma^2 < 2 a b`, both sides squared when the left is
    /// non-negative).
    #[must_use]
    pub fn new(soa: &SoaCorrespondences, sigma_m: f64) -> Self {
        Self::new_at(simd::level(), soa, sigma_m)
    }

    /// [`Self::new`] at `level`.
    fn new_at(level: Level, soa: &SoaCorrespondences, sigma_m: f64) -> Self {
        let n = soa.len();
        let words = n.div_ceil(64);
        let sigma2 = (sigma_m * sigma_m) as f32;
        let mut bits = vec![0u64; n * words];
        bits.par_chunks_mut(words.max(1)).enumerate().for_each(|(i, out)| {
            compatible_row_at(level, soa, i, sigma2, out);
            out[i / 64] &= !(1u64 << (i % 64));
        });
        Self { n, words, bits }
    }

    /// Number of rows.
    #[must_use]
    pub fn len(&self) -> usize {
        self.n
    }

    /// Whether there are none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Row `i`.
    #[must_use]
    pub fn row(&self, i: usize) -> &[u64] {
        &self.bits[i * self.words..(i + 1) * self.words]
    }

    /// Whether `b_ij = 1`.
    #[must_use]
    pub fn get(&self, i: usize, j: usize) -> bool {
        self.bits[i * self.words + j / 64] >> (j % 64) & 1 == 1
    }

    /// First-order degree `|N(i)|`.
    #[must_use]
    pub fn degree(&self, i: usize) -> u32 {
        popcount(self.row(i))
    }

    /// `|N(i) ∩ N(j)|`.
    #[must_use]
    pub fn common(&self, i: usize, j: usize) -> u32 {
        popcount_and(self.row(i), self.row(j))
    }

    /// The neighbours of `i`, ascending.
    pub fn neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        self.row(i).iter().enumerate().flat_map(|(w, &word)| {
            let mut word = word;
            std::iter::from_fn(move || {
                if word == 0 {
                    return None;
                }
                let b = word.trailing_zeros() as usize;
                word &= word - 1;
                Some(w * 64 + b)
            })
        })
    }

    /// Second-order degree of `i`: `sum_{j in N(i)} |N(i) ∩ N(j)|` (twice the triangles through `i`).
    #[must_use]
    pub fn second_order_degree(&self, i: usize) -> u64 {
        self.neighbours(i).map(|j| u64::from(self.common(i, j))).sum()
    }
}

/// [`compatible_row`] at `level`: eight pairs per AVX2 instruction, one `movemask` per eight
/// bits, where the CPU has AVX2 (the same IEEE operations in the same order, so the same bits).
fn compatible_row_at(level: Level, soa: &SoaCorrespondences, i: usize, sigma2: f32, out: &mut [u64]) {
    #[cfg(target_arch = "x86_64")]
    if level.avx2() {
        // SAFETY: the CPU supports AVX2 (`Level::avx2`).
        #[allow(unsafe_code)]
        return unsafe { compatible_row_avx2(soa, i, sigma2, out) };
    }
    compatible_row(soa, i, sigma2, out, 0);
}

/// [`compatible_row`] with AVX2 intrinsics.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(unsafe_code)]
unsafe fn compatible_row_avx2(soa: &SoaCorrespondences, i: usize, sigma2: f32, out: &mut [u64]) {
    use std::arch::x86_64::{
        _CMP_LT_OQ, _mm256_add_ps, _mm256_cmp_ps, _mm256_loadu_ps, _mm256_movemask_ps, _mm256_mul_ps,
        _mm256_or_ps, _mm256_set1_ps, _mm256_setzero_ps, _mm256_sub_ps,
    };
    let n = soa.len();
    let full = n / 64;
    let (px, py, pz) = (_mm256_set1_ps(soa.sx[i]), _mm256_set1_ps(soa.sy[i]), _mm256_set1_ps(soa.sz[i]));
    let (qx, qy, qz) = (_mm256_set1_ps(soa.tx[i]), _mm256_set1_ps(soa.ty[i]), _mm256_set1_ps(soa.tz[i]));
    let (s2, four, zero) = (_mm256_set1_ps(sigma2), _mm256_set1_ps(4.0), _mm256_setzero_ps());
    let cols = [&soa.sx[..n], &soa.sy[..n], &soa.sz[..n], &soa.tx[..n], &soa.ty[..n], &soa.tz[..n]];
    for (w, word) in out.iter_mut().enumerate().take(full) {
        let mut bits = 0u64;
        for b in 0..8 {
            let j = w * 64 + b * 8;
            // SAFETY: j + 8 <= full * 64 <= n, the length of every column; unaligned loads.
            let [sx, sy, sz, tx, ty, tz] = cols.map(|c| unsafe { _mm256_loadu_ps(c.as_ptr().add(j)) });
            let (dx, dy, dz) = (_mm256_sub_ps(sx, px), _mm256_sub_ps(sy, py), _mm256_sub_ps(sz, pz));
            let (ex, ey, ez) = (_mm256_sub_ps(tx, qx), _mm256_sub_ps(ty, qy), _mm256_sub_ps(tz, qz));
            // a2 = dx * dx + dy * dy + dz * dz, left to right as in the scalar code; b2 alike.
            let a2 = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                _mm256_mul_ps(dz, dz),
            );
            let b2 = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(ex, ex), _mm256_mul_ps(ey, ey)),
                _mm256_mul_ps(ez, ez),
            );
            let s = _mm256_sub_ps(_mm256_add_ps(a2, b2), s2);
            let lhs = _mm256_mul_ps(s, s);
            let rhs = _mm256_mul_ps(_mm256_mul_ps(four, a2), b2);
            let hit =
                _mm256_or_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(s, zero), _mm256_cmp_ps::<_CMP_LT_OQ>(lhs, rhs));
            bits |= u64::from(_mm256_movemask_ps(hit) as u8) << (b * 8);
        }
        *word = bits;
    }
    if full < out.len() {
        compatible_row(soa, i, sigma2, out, full);
    }
}

/// Sets bit `j` of `out` for every correspondence `j` compatible with `i` (see
/// [`BitMatrix::new`]), in the words from `first` on.
#[inline(always)]
fn compatible_row(soa: &SoaCorrespondences, i: usize, sigma2: f32, out: &mut [u64], first: usize) {
    let (px, py, pz) = (soa.sx[i], soa.sy[i], soa.sz[i]);
    let (qx, qy, qz) = (soa.tx[i], soa.ty[i], soa.tz[i]);
    let n = soa.len();
    for (w, word) in out.iter_mut().enumerate().skip(first) {
        let start = w * 64;
        let end = (start + 64).min(n);
        let (sx, sy, sz) = (&soa.sx[start..end], &soa.sy[start..end], &soa.sz[start..end]);
        let (tx, ty, tz) = (&soa.tx[start..end], &soa.ty[start..end], &soa.tz[start..end]);
        let mut flags = [0u8; 64];
        for j in 0..end - start {
            let (dx, dy, dz) = (sx[j] - px, sy[j] - py, sz[j] - pz);
            let (ex, ey, ez) = (tx[j] - qx, ty[j] - qy, tz[j] - qz);
            let a2 = dx * dx + dy * dy + dz * dz;
            let b2 = ex * ex + ey * ey + ez * ez;
            let s = a2 + b2 - sigma2;
            flags[j] = u8::from(s < 0.0 || s * s < 4.0 * a2 * b2);
        }
        let mut bits = 0u64;
        for (b, &f) in flags.iter().enumerate() {
            bits |= u64::from(f) << b;
        }
        *word = bits;
    }
}

/// Set bits of `a` (integer arithmetic: the same on every CPU, with or without `popcnt`).
fn popcount(a: &[u64]) -> u32 {
    simd::vectorised(|| a.iter().map(|w| w.count_ones()).sum())
}

/// Set bits of `a & b` (AVX-512 `VPOPCNTQ` eight words at a time where
/// [`Level::avx512_popcount`]; an integer count, identical on every path).
fn popcount_and(a: &[u64], b: &[u64]) -> u32 {
    popcount_and_at(simd::level(), a, b)
}

/// [`popcount_and`] at `level`.
fn popcount_and_at(level: Level, a: &[u64], b: &[u64]) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if level.avx512_popcount() {
        // SAFETY: `avx512_popcount()` holds only where the CPU supports AVX-512F and VPOPCNTDQ.
        #[allow(unsafe_code)]
        return unsafe { popcount_and_avx512(a, b) };
    }
    #[cfg(target_arch = "x86_64")]
    if level.avx2() {
        // SAFETY: the CPU supports AVX2 (`Level::avx2`).
        #[allow(unsafe_code)]
        return unsafe { popcount_and_avx2(a, b) };
    }
    a.iter().zip(b).map(|(x, y)| (x & y).count_ones()).sum()
}

/// [`popcount_and`] four words at a time: each byte's count by two nibble lookups (`vpshufb`),
/// added up bytewise for up to 31 vectors (at most 8 per byte each, so no byte overflows) before
/// one `vpsadbw` widens them.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
#[allow(unsafe_code)]
unsafe fn popcount_and_avx2(a: &[u64], b: &[u64]) -> u32 {
    use std::arch::x86_64::{
        __m256i, _mm_add_epi64, _mm_cvtsi128_si64, _mm_unpackhi_epi64, _mm256_add_epi8, _mm256_add_epi64,
        _mm256_and_si256, _mm256_extracti128_si256, _mm256_loadu_si256, _mm256_sad_epu8, _mm256_set1_epi8,
        _mm256_setr_epi8, _mm256_setzero_si256, _mm256_shuffle_epi8, _mm256_srli_epi16,
    };
    const FLUSH: usize = 31;
    let n = a.len().min(b.len());
    let vectors = n / 4;
    let low = _mm256_set1_epi8(0x0f);
    #[rustfmt::skip]
    let table = _mm256_setr_epi8(
        0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4,
        0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4,
    );
    let zero = _mm256_setzero_si256();
    let mut total = _mm256_setzero_si256();
    let mut v = 0;
    while v < vectors {
        let end = (v + FLUSH).min(vectors);
        let mut bytes: __m256i = _mm256_setzero_si256();
        while v < end {
            // SAFETY: 4 * v + 4 <= 4 * vectors <= n <= the length of both; unaligned loads.
            let (x, y) = unsafe {
                (
                    _mm256_loadu_si256(a.as_ptr().add(4 * v).cast()),
                    _mm256_loadu_si256(b.as_ptr().add(4 * v).cast()),
                )
            };
            let w = _mm256_and_si256(x, y);
            let lo = _mm256_shuffle_epi8(table, _mm256_and_si256(w, low));
            let hi = _mm256_shuffle_epi8(table, _mm256_and_si256(_mm256_srli_epi16::<4>(w), low));
            bytes = _mm256_add_epi8(bytes, _mm256_add_epi8(lo, hi));
            v += 1;
        }
        total = _mm256_add_epi64(total, _mm256_sad_epu8(bytes, zero));
    }
    let half = _mm_add_epi64(_mm256_extracti128_si256::<0>(total), _mm256_extracti128_si256::<1>(total));
    let mut sum = _mm_cvtsi128_si64(_mm_add_epi64(half, _mm_unpackhi_epi64(half, half))) as u64;
    for j in 4 * vectors..n {
        sum += u64::from((a[j] & b[j]).count_ones());
    }
    sum as u32
}

/// [`popcount_and`] eight words at a time.
///
/// # Safety
/// The CPU must support AVX-512F and AVX-512 VPOPCNTDQ.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vpopcntdq,popcnt")]
#[allow(unsafe_code)]
unsafe fn popcount_and_avx512(a: &[u64], b: &[u64]) -> u32 {
    use std::arch::x86_64::{
        _mm512_add_epi64, _mm512_and_si512, _mm512_loadu_si512, _mm512_popcnt_epi64, _mm512_reduce_add_epi64,
        _mm512_setzero_si512,
    };
    let n = a.len().min(b.len());
    let mut acc = _mm512_setzero_si512();
    let mut k = 0;
    while k + 8 <= n {
        // SAFETY: k + 8 <= n <= len of both slices; unaligned loads.
        let (x, y) = unsafe {
            (_mm512_loadu_si512(a.as_ptr().add(k).cast()), _mm512_loadu_si512(b.as_ptr().add(k).cast()))
        };
        acc = _mm512_add_epi64(acc, _mm512_popcnt_epi64(_mm512_and_si512(x, y)));
        k += 8;
    }
    let mut total = _mm512_reduce_add_epi64(acc) as u64;
    for j in k..n {
        total += u64::from((a[j] & b[j]).count_ones());
    }
    total as u32
}

/// Seed scores: the first-order degree for every correspondence, and for the `candidates` best
/// of those, their second-order degree offset above every first-order score (so they rank first,
/// in second-order order).
fn seed_scores(bits: &BitMatrix, candidates: usize) -> Vec<f32> {
    let n = bits.len();
    let degrees: Vec<u32> = (0..n).into_par_iter().map(|i| bits.degree(i)).collect();
    let mut order: Vec<u32> = (0..n as u32).collect();
    let candidates = candidates.min(n);
    if candidates > 0 && candidates < n {
        order.select_nth_unstable_by(candidates - 1, |&a, &b| {
            degrees[b as usize].cmp(&degrees[a as usize]).then(a.cmp(&b))
        });
    }
    order.truncate(candidates);
    let second = second_order_degrees(bits, &order);
    let offset = n as f32 + 1.0;
    let mut scores: Vec<f32> = degrees.iter().map(|&d| d as f32).collect();
    for (&i, &s) in order.iter().zip(&second) {
        // Ranked by the second-order degree, all above any first-order degree (< n).
        scores[i as usize] = offset + s as f32;
    }
    scores
}

/// [`BitMatrix::second_order_degree`] of every row in `rows`, in that order, with each
/// intersection of two listed rows counted once (the matrix is symmetric, so
/// `|N(i) ∩ N(j)|` is both rows' term): about half the popcounts where the listed rows are
/// neighbours of one another, as the inliers among the seed candidates are. Integer sums, so
/// the same whatever the split between threads.
fn second_order_degrees(bits: &BitMatrix, rows: &[u32]) -> Vec<u64> {
    let m = rows.len();
    let mut pos = vec![u32::MAX; bits.len()];
    for (a, &i) in rows.iter().enumerate() {
        pos[i as usize] = a as u32;
    }
    (0..m)
        .into_par_iter()
        .fold(
            || vec![0u64; m],
            |mut acc, a| {
                let i = rows[a] as usize;
                for j in bits.neighbours(i) {
                    let b = pos[j];
                    // A listed neighbour earlier in the list counted this pair already.
                    if b != u32::MAX && (b as usize) < a {
                        continue;
                    }
                    let c = u64::from(bits.common(i, j));
                    acc[a] += c;
                    if b != u32::MAX {
                        acc[b as usize] += c;
                    }
                }
                acc
            },
        )
        .reduce(
            || vec![0u64; m],
            |mut x, y| {
                for (p, q) in x.iter_mut().zip(&y) {
                    *p += q;
                }
                x
            },
        )
}

/// The `k` neighbours of `seed` with the most common neighbours with it (ties to the lower
/// index), then the seed first: the local set, ascending after the seed.
fn local_set(bits: &BitMatrix, seed: usize, k: usize) -> Vec<u32> {
    let mut cand: Vec<(u32, u32)> = bits.neighbours(seed).map(|j| (bits.common(seed, j), j as u32)).collect();
    let by_rank = |a: &(u32, u32), b: &(u32, u32)| b.0.cmp(&a.0).then(a.1.cmp(&b.1));
    if cand.len() > k {
        cand.select_nth_unstable_by(k - 1, by_rank);
        cand.truncate(k);
    }
    let mut local: Vec<u32> = Vec::with_capacity(cand.len() + 1);
    local.push(seed as u32);
    local.extend(cand.iter().map(|&(_, j)| j));
    local[1..].sort_unstable();
    local
}

/// The local second-order matrix of `local` (at most 64 entries): `m_ab = b_ab * |{c in local:
/// b_ac and b_bc}|`, row-major, zero diagonal.
fn local_matrix(bits: &BitMatrix, local: &[u32]) -> Vec<f32> {
    let m = local.len();
    debug_assert!(m <= 64);
    let masks: Vec<u64> = local
        .iter()
        .map(|&a| {
            local
                .iter()
                .enumerate()
                .fold(0u64, |acc, (c, &x)| acc | (u64::from(bits.get(a as usize, x as usize)) << c))
        })
        .collect();
    let mut mat = vec![0.0f32; m * m];
    for a in 0..m {
        for b in (a + 1)..m {
            if masks[a] >> b & 1 == 1 {
                let v = (masks[a] & masks[b]).count_ones() as f32;
                mat[a * m + b] = v;
                mat[b * m + a] = v;
            }
        }
    }
    mat
}

/// Runs the solver. `None` with fewer than three correspondences, more than
/// [`MAX_CORRESPONDENCES`], or no hypothesis.
#[must_use]
pub fn solve(c: &Correspondences, p: &Sc2Params) -> Option<SolverResult> {
    Prepared::new(c, p.sigma_m)?.solve(p)
}

/// The correspondences with their bit matrix, for solving more than once with one compatibility
/// threshold (the pipeline's wide search after the first): the matrix is built once.
#[derive(Debug)]
pub struct Prepared<'a> {
    c: &'a Correspondences,
    soa: SoaCorrespondences,
    bits: BitMatrix,
    sigma_m: f64,
}

impl<'a> Prepared<'a> {
    /// `None` with fewer than three correspondences or more than [`MAX_CORRESPONDENCES`].
    #[must_use]
    pub fn new(c: &'a Correspondences, sigma_m: f64) -> Option<Self> {
        if !(3..=MAX_CORRESPONDENCES).contains(&c.len()) {
            return None;
        }
        let soa = SoaCorrespondences::new(c);
        let bits = BitMatrix::new(&soa, sigma_m);
        Some(Self { c, soa, bits, sigma_m })
    }

    /// [`solve`] with `p`, whose `sigma_m` must be the one prepared for (`None` otherwise).
    #[must_use]
    pub fn solve(&self, p: &Sc2Params) -> Option<SolverResult> {
        #[allow(clippy::float_cmp)] // the same parameter, not a computed value
        if p.sigma_m != self.sigma_m {
            return None;
        }
        let (c, soa) = (self.c, &self.soa);
        let (hypotheses, mirrors) = scored_hypotheses(c, soa, &self.bits, p);
        let best = Hypothesis::best(&hypotheses)?;
        let (t, count, _) = refine_hypothesis(
            c,
            soa,
            best.target_from_source,
            best.num_inliers,
            best.score,
            p.inlier_threshold_m,
            p.refine_iterations,
        );
        Some(consistency_result(c, (t, count), &hypotheses, &mirrors, p.inlier_threshold_m))
    }
}

/// The solver's hypotheses as a second opinion on another solver's answer: the most
/// correspondences any of them explains outside `winner_mask` (see [`runner_up_inliers`]), and
/// the same for the reflections fitted to its local sets (see [`mirror_runner_up`]); zeros when
/// the solver cannot run (fewer than three or more than [`MAX_CORRESPONDENCES`] correspondences).
#[must_use]
pub fn runner_up_outside(c: &Correspondences, winner_mask: &[bool], p: &Sc2Params) -> (usize, usize) {
    let Some(prepared) = Prepared::new(c, p.sigma_m) else {
        return (0, 0);
    };
    let (hypotheses, mirrors) = scored_hypotheses(c, &prepared.soa, &prepared.bits, p);
    (
        runner_up_inliers(c, winner_mask, &hypotheses, p.inlier_threshold_m),
        mirror_runner_up(c, winner_mask, &mirrors, p.inlier_threshold_m),
    )
}

/// One hypothesis per seed (step 4 of the module docs), each with its inlier count, and the
/// reflection fitted to the same weighted local set (compatibility is pairwise distances, which
/// a reflection keeps, so a mirrored pair's consistent sets are found as a rigid pair's are).
fn scored_hypotheses(
    c: &Correspondences,
    soa: &SoaCorrespondences,
    bits: &BitMatrix,
    p: &Sc2Params,
) -> (Vec<Hypothesis>, Vec<[[f32; 4]; 3]>) {
    let n = c.len();
    let scores = seed_scores(bits, p.candidates.max(p.num_seeds));
    let seeds = select_seeds(c, &scores, p.num_seeds, p.nms_radius_m);
    let k = p.k.clamp(2, 63).min(n - 1);
    let tau2 = (p.inlier_threshold_m * p.inlier_threshold_m) as f32;
    let both: Vec<(Hypothesis, Option<[[f32; 4]; 3]>)> = seeds
        .par_iter()
        .filter_map(|&s| {
            let local = local_set(bits, s as usize, k);
            if local.len() < 3 {
                return None;
            }
            let mat = local_matrix(bits, &local);
            let w = principal_vector(&mat, local.len(), p.power_iterations);
            let t = weighted_procrustes(&c.source, &c.target, &local, &w)?;
            let (count, score) = soa.count_inliers(&t.to_f32(), tau2);
            let mirror = weighted_reflection(&c.source, &c.target, &local, &w);
            Some((Hypothesis { target_from_source: t, num_inliers: count, score }, mirror))
        })
        .collect();
    let mirrors = both.iter().filter_map(|b| b.1).collect();
    (both.into_iter().map(|b| b.0).collect(), mirrors)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Point;
    use crate::geometry::Transform;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn params(tau: f64) -> Sc2Params {
        Sc2Params {
            num_seeds: 100,
            k: 30,
            sigma_m: tau,
            nms_radius_m: tau,
            inlier_threshold_m: tau,
            power_iterations: 20,
            refine_iterations: 20,
            candidates: 400,
        }
    }

    /// `n` correspondences of which `inliers` follow `truth` (with `noise_m` jitter) and the rest
    /// pair random points of a 4 m room-sized box.
    pub(crate) fn synthetic(
        n: usize,
        inliers: usize,
        truth: &Transform,
        noise_m: f32,
        seed: u64,
    ) -> Correspondences {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut c = Correspondences::default();
        let pt = |rng: &mut ChaCha8Rng| -> Point {
            [rng.random::<f32>() * 4.0, rng.random::<f32>() * 4.0, rng.random::<f32>() * 3.0]
        };
        for i in 0..n {
            let x = pt(&mut rng);
            let y = if i < inliers {
                let y = truth.apply(x);
                [
                    y[0] + noise_m * (rng.random::<f32>() - 0.5),
                    y[1] + noise_m * (rng.random::<f32>() - 0.5),
                    y[2] + noise_m * (rng.random::<f32>() - 0.5),
                ]
            } else {
                truth.apply(pt(&mut rng))
            };
            c.source.push(x);
            c.target.push(y);
            c.source_index.push(i as u32);
            c.target_index.push(i as u32);
        }
        c
    }

    #[test]
    fn bit_matrix_matches_the_soft_compatibility() {
        let truth = Transform::from_axis_angle([0.3, 1.0, -0.2], 1.1, [0.5, -1.0, 2.0]);
        let c = synthetic(300, 60, &truth, 0.02, 1);
        let soa = SoaCorrespondences::new(&c);
        let bits = BitMatrix::new(&soa, 0.1);
        let inv = (1.0f64 / 0.01) as f32;
        let mut differ = 0;
        for i in 0..c.len() {
            for j in 0..c.len() {
                let want = i != j && soa.pair(i, j, inv) > 0.0;
                if bits.get(i, j) != want {
                    // Only at the boundary, where the two roundings may disagree.
                    assert!((soa.pair(i, j, inv)).abs() < 1e-4, "({i}, {j})");
                    differ += 1;
                }
                assert_eq!(bits.get(i, j), bits.get(j, i), "symmetric at ({i}, {j})");
            }
            let common_12 = (0..c.len()).filter(|&x| bits.get(i, x) && bits.get(7, x)).count() as u32;
            assert_eq!(bits.common(i, 7), common_12);
            assert_eq!(bits.neighbours(i).count() as u32, bits.degree(i));
        }
        assert!(differ <= 4, "{differ} pairs differ from the soft compatibility's support");
    }

    #[test]
    fn second_order_degrees_count_each_pair_once() {
        let truth = Transform::from_axis_angle([0.3, 1.0, -0.2], 1.1, [0.5, -1.0, 2.0]);
        let c = synthetic(700, 200, &truth, 0.02, 9);
        let bits = BitMatrix::new(&SoaCorrespondences::new(&c), 0.1);
        // Inliers and outliers, unsorted, as the candidates come.
        let rows: Vec<u32> = (0..700u32).rev().step_by(3).chain([1, 4]).collect();
        let want: Vec<u64> = rows.iter().map(|&i| bits.second_order_degree(i as usize)).collect();
        assert_eq!(second_order_degrees(&bits, &rows), want);
        assert!(want.iter().any(|&d| d > 0));
    }

    #[test]
    fn popcount_kernels_agree() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            state
        };
        for (len, ones) in
            [0usize, 1, 7, 8, 9, 63, 64, 79, 200, 1000].into_iter().map(|l| (l, false)).chain([(1000, true)])
        {
            // All ones: every byte at its most, across many flushes of the AVX2 byte counts.
            let a: Vec<u64> = (0..len).map(|_| if ones { u64::MAX } else { next() }).collect();
            let b: Vec<u64> = (0..len).map(|_| if ones { u64::MAX } else { next() }).collect();
            let want: u32 = a.iter().zip(&b).map(|(x, y)| (x & y).count_ones()).sum();
            assert_eq!(popcount_and(&a, &b), want, "len {len}");
            simd::for_each_level("popcount_and", |level| {
                assert_eq!(popcount_and_at(level, &a, &b), want, "len {len} {level:?}");
            });
        }
        if !Level::Avx512.avx512_popcount() {
            eprintln!(
                "skipped: no AVX-512 VPOPCNTDQ on this CPU (or DFC_NO_AVX512 is set): the portable popcount only"
            );
        }
    }

    #[test]
    fn bit_matrix_is_the_same_at_every_level() {
        let truth = Transform::from_axis_angle([0.3, 1.0, -0.2], 1.1, [0.5, -1.0, 2.0]);
        let c = synthetic(700, 60, &truth, 0.02, 5);
        let soa = SoaCorrespondences::new(&c);
        let want = BitMatrix::new(&soa, 0.1);
        simd::for_each_level("BitMatrix::new", |level| {
            assert_eq!(BitMatrix::new_at(level, &soa, 0.1).bits, want.bits, "{level:?}");
        });
    }

    #[test]
    fn recovers_clean_correspondences_exactly() {
        let truth = Transform::from_axis_angle([1.0, -0.4, 0.7], 2.2, [3.0, 0.5, -1.5]);
        let c = synthetic(500, 500, &truth, 0.0, 2);
        let r = solve(&c, &params(0.1)).unwrap();
        let err = crate::metrics::pose_error(&r.target_from_source, &truth);
        assert!(err.rotation_deg < 1e-3 && err.translation_m < 1e-4, "{err:?}");
        assert_eq!(r.num_inliers, 500);
    }

    #[test]
    fn finds_two_percent_inliers() {
        // 98 % outliers: 100 inliers among 5000.
        let truth = Transform::from_axis_angle([0.2, 0.9, 0.4], 0.8, [1.0, 2.0, 0.3]);
        let c = synthetic(5000, 100, &truth, 0.04, 3);
        let r = solve(&c, &params(0.1)).unwrap();
        let err = crate::metrics::pose_error(&r.target_from_source, &truth);
        assert!(err.rotation_deg < 2.0 && err.translation_m < 0.05, "{err:?}");
        let found = r.inlier_mask[..100].iter().filter(|&&m| m).count();
        assert!(found >= 95, "{found} of 100 inliers recovered");
        assert!(r.num_inliers < 130, "{} inliers claimed", r.num_inliers);
        // No other hypothesis explains nearly as much.
        assert!(r.runner_up_inliers * 2 < r.num_inliers, "runner-up {}", r.runner_up_inliers);
    }

    #[test]
    fn independent_of_thread_count() {
        let truth = Transform::from_axis_angle([0.2, 0.9, 0.4], 0.8, [1.0, 2.0, 0.3]);
        let c = synthetic(2000, 80, &truth, 0.04, 4);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| solve(&c, &params(0.1)));
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap()
            .install(|| solve(&c, &params(0.1)));
        assert_eq!(one, two);
    }
}
