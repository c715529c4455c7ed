//! Pairwise spatial compatibility of correspondences (length consistency, as in spectral
//! matching, Leordeanu & Hebert 2005): a rigid motion preserves distances, so two inliers
//! `(x_i, y_i)`, `(x_j, y_j)` satisfy `||x_i - x_j|| = ||y_i - y_j||` up to noise.
//!
//! `c_ij = max(0, 1 - d_ij^2 / sigma^2)` with `d_ij = | ||x_i - x_j|| - ||y_i - y_j|| |`.
//! Stored as structure-of-arrays so the inner loops vectorise.

use rayon::prelude::*;

use crate::cloud::Correspondences;
use crate::simd::{self, Level, sum_lanes};

/// The compatibility degree of every row `x y z x' y' z'` with sigma = `tau_m` (in f32, as the
/// network's training computes it): the `degree` input of models that take one
/// (`model::OnnxModel::run`), for callers holding rows rather than [`Correspondences`].
#[must_use]
pub fn degrees_of_rows(rows: &[[f32; 6]], tau_m: f32) -> Vec<f32> {
    let soa = SoaCorrespondences {
        sx: rows.iter().map(|r| r[0]).collect(),
        sy: rows.iter().map(|r| r[1]).collect(),
        sz: rows.iter().map(|r| r[2]).collect(),
        tx: rows.iter().map(|r| r[3]).collect(),
        ty: rows.iter().map(|r| r[4]).collect(),
        tz: rows.iter().map(|r| r[5]).collect(),
    };
    soa.degrees(1.0 / (tau_m * tau_m))
}

/// Correspondences as six coordinate arrays, for vectorised pair loops.
#[derive(Debug, Clone)]
pub struct SoaCorrespondences {
    /// Source coordinates.
    pub sx: Vec<f32>,
    /// Source coordinates.
    pub sy: Vec<f32>,
    /// Source coordinates.
    pub sz: Vec<f32>,
    /// Target coordinates.
    pub tx: Vec<f32>,
    /// Target coordinates.
    pub ty: Vec<f32>,
    /// Target coordinates.
    pub tz: Vec<f32>,
}

impl SoaCorrespondences {
    /// Splits the correspondences into coordinate arrays.
    #[must_use]
    pub fn new(c: &Correspondences) -> Self {
        Self {
            sx: c.source.iter().map(|p| p[0]).collect(),
            sy: c.source.iter().map(|p| p[1]).collect(),
            sz: c.source.iter().map(|p| p[2]).collect(),
            tx: c.target.iter().map(|p| p[0]).collect(),
            ty: c.target.iter().map(|p| p[1]).collect(),
            tz: c.target.iter().map(|p| p[2]).collect(),
        }
    }

    /// Number of correspondences.
    #[must_use]
    pub fn len(&self) -> usize {
        self.sx.len()
    }

    /// Whether there are none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.sx.is_empty()
    }

    /// Writes `c_ij` for all `j` into `out` (length `len()`), `inv_sigma2 = 1 / sigma^2`.
    ///
    /// Uses `(a - b)^2 = a^2 + b^2 - 2 sqrt(a^2 b^2)`: one square root per pair instead of two.
    #[inline]
    pub fn row(&self, i: usize, inv_sigma2: f32, out: &mut [f32]) {
        self.row_from(i, 0, inv_sigma2, out);
    }

    /// Inliers of the transform `m` (see [`crate::Transform::to_f32`]): the count of
    /// correspondences with `||m x_i - y_i||^2 < tau2`, and the truncated score
    /// `sum_i max(0, 1 - r_i^2 / tau2)`. Vectorised; summed in a fixed order.
    #[must_use]
    pub fn count_inliers(&self, m: &[[f32; 4]; 3], tau2: f32) -> (usize, f64) {
        self.count_inliers_at(simd::level(), m, tau2)
    }

    /// [`Self::count_inliers`] at `level`.
    fn count_inliers_at(&self, level: Level, m: &[[f32; 4]; 3], tau2: f32) -> (usize, f64) {
        level.vectorised(|| self.count_kernel(m, tau2))
    }

    #[inline(always)]
    fn count_kernel(&self, m: &[[f32; 4]; 3], tau2: f32) -> (usize, f64) {
        const W: usize = 8;
        let inv = 1.0 / tau2;
        let residual2 = |x: f32, y: f32, z: f32, u: f32, v: f32, w: f32| {
            let rx = m[0][0] * x + m[0][1] * y + m[0][2] * z + m[0][3] - u;
            let ry = m[1][0] * x + m[1][1] * y + m[1][2] * z + m[1][3] - v;
            let rz = m[2][0] * x + m[2][1] * y + m[2][2] * z + m[2][3] - w;
            rx * rx + ry * ry + rz * rz
        };
        let mut counts = [0u32; W];
        let mut scores = [0.0f32; W];
        let chunks = self
            .sx
            .chunks_exact(W)
            .zip(self.sy.chunks_exact(W))
            .zip(self.sz.chunks_exact(W))
            .zip(self.tx.chunks_exact(W))
            .zip(self.ty.chunks_exact(W))
            .zip(self.tz.chunks_exact(W));
        for (((((x, y), z), u), v), w) in chunks {
            for k in 0..W {
                let r2 = residual2(x[k], y[k], z[k], u[k], v[k], w[k]);
                counts[k] += u32::from(r2 < tau2);
                scores[k] += (1.0 - r2 * inv).max(0.0);
            }
        }
        let mut count = counts.iter().map(|&c| c as usize).sum::<usize>();
        let mut score = scores.iter().map(|&s| f64::from(s)).sum::<f64>();
        for i in (self.len() / W * W)..self.len() {
            let r2 = residual2(self.sx[i], self.sy[i], self.sz[i], self.tx[i], self.ty[i], self.tz[i]);
            count += usize::from(r2 < tau2);
            score += f64::from((1.0 - r2 * inv).max(0.0));
        }
        (count, score)
    }

    /// `c_ij` for one pair.
    #[inline]
    #[must_use]
    pub fn pair(&self, i: usize, j: usize, inv_sigma2: f32) -> f32 {
        let dx = self.sx[j] - self.sx[i];
        let dy = self.sy[j] - self.sy[i];
        let dz = self.sz[j] - self.sz[i];
        let ex = self.tx[j] - self.tx[i];
        let ey = self.ty[j] - self.ty[i];
        let ez = self.tz[j] - self.tz[i];
        let a = (dx * dx + dy * dy + dz * dz).sqrt();
        let b = (ex * ex + ey * ey + ez * ez).sqrt();
        let d = a - b;
        (1.0 - d * d * inv_sigma2).max(0.0)
    }

    /// The compatibility degree of every correspondence, `s_i = sum_j c_ij` (j != i): one power
    /// iteration of spectral matching from the uniform vector.
    ///
    /// Only the upper triangle is evaluated (`c` is symmetric): blocks of rows run in parallel,
    /// each adding its rows' sums and its column contributions into a private vector, and the
    /// vectors are added in block order, so the result does not depend on the thread count.
    /// Memory: `16 x threads x N` floats at most.
    #[must_use]
    pub fn degrees(&self, inv_sigma2: f32) -> Vec<f32> {
        self.degrees_at(simd::level(), inv_sigma2)
    }

    /// [`Self::degrees`] at `level` (the AVX-512 kernel where [`Level::avx512`]).
    fn degrees_at(&self, level: Level, inv_sigma2: f32) -> Vec<f32> {
        const ROWS: usize = 64;
        let n = self.len();
        let blocks = n.div_ceil(ROWS);
        // Blocks run in parallel a group at a time and are added in block order, so memory is
        // `group x N` floats (not `N / 64 x N`: 62 GB at a million correspondences) and the sums
        // are the same, bit for bit, whatever the group size or thread count.
        let group = (16 * rayon::current_num_threads()).max(1);
        let mut out = vec![0.0f32; n];
        for first in (0..blocks).step_by(group) {
            let partials: Vec<Vec<f32>> = (first..(first + group).min(blocks))
                .into_par_iter()
                .map(|b| {
                    let rows = (b * ROWS)..((b + 1) * ROWS).min(n);
                    level.vectorised(|| self.degree_block(rows, inv_sigma2, level))
                })
                .collect();
            for p in &partials {
                for (o, v) in out.iter_mut().zip(p) {
                    *o += *v;
                }
            }
        }
        out
    }

    /// Estimated degrees from every `stride`-th column: `s_i ~ stride * sum_{j in J, j != i} c_ij`
    /// with `J = {0, stride, 2 stride, ...}` (`stride <= 1`: the exact [`Self::degrees`]).
    /// `N * N / stride` pairs instead of `N * N / 2`; deterministic whatever the thread count.
    #[must_use]
    pub fn degrees_sampled(&self, inv_sigma2: f32, stride: usize) -> Vec<f32> {
        self.degrees_sampled_at(simd::level(), inv_sigma2, stride)
    }

    /// [`Self::degrees_sampled`] at `level`.
    fn degrees_sampled_at(&self, level: Level, inv_sigma2: f32, stride: usize) -> Vec<f32> {
        if stride <= 1 {
            return self.degrees_at(level, inv_sigma2);
        }
        let cols = Self {
            sx: self.sx.iter().step_by(stride).copied().collect(),
            sy: self.sy.iter().step_by(stride).copied().collect(),
            sz: self.sz.iter().step_by(stride).copied().collect(),
            tx: self.tx.iter().step_by(stride).copied().collect(),
            ty: self.ty.iter().step_by(stride).copied().collect(),
            tz: self.tz.iter().step_by(stride).copied().collect(),
        };
        let n = self.len();
        let mut out = vec![0.0f32; n];
        out.par_chunks_mut(64).enumerate().for_each(|(b, chunk)| {
            let mut row = vec![0.0f32; cols.len()];
            for (o, d) in chunk.iter_mut().enumerate() {
                let i = b * 64 + o;
                let p = [self.sx[i], self.sy[i], self.sz[i], self.tx[i], self.ty[i], self.tz[i]];
                level.vectorised(|| cols.cross_kernel(p, 0, inv_sigma2, &mut row));
                // Column i itself (c_ii = 1) when i is sampled.
                let own = if i % stride == 0 { 1.0 } else { 0.0 };
                *d = (sum_lanes(&row) - own) * stride as f32;
            }
        });
        out
    }

    /// Estimated degrees ([`Self::degrees_sampled`] with `stride`), then the exact degree of the
    /// `candidates` largest estimates (ties to the lower index): the ranking at the top, where
    /// seeds are chosen, is exact, for `N * N / stride + candidates * N` pairs instead of
    /// `N * N / 2`. The others keep their estimates. Deterministic whatever the thread count.
    #[must_use]
    pub fn degrees_reranked(&self, inv_sigma2: f32, stride: usize, candidates: usize) -> Vec<f32> {
        self.degrees_reranked_at(simd::level(), inv_sigma2, stride, candidates)
    }

    /// [`Self::degrees_reranked`] at `level`.
    fn degrees_reranked_at(
        &self,
        level: Level,
        inv_sigma2: f32,
        stride: usize,
        candidates: usize,
    ) -> Vec<f32> {
        let n = self.len();
        if stride <= 1 || candidates >= n / 2 {
            return self.degrees_at(level, inv_sigma2);
        }
        let mut out = self.degrees_sampled_at(level, inv_sigma2, stride);
        let mut order: Vec<u32> = (0..n as u32).collect();
        let by_estimate = |a: &u32, b: &u32| out[*b as usize].total_cmp(&out[*a as usize]).then(a.cmp(b));
        if candidates > 0 {
            order.select_nth_unstable_by(candidates - 1, by_estimate);
        }
        order.truncate(candidates);
        let exact: Vec<f32> = order
            .par_iter()
            .map_init(
                || vec![0.0f32; n],
                |row, &i| {
                    self.row_from_at(level, i as usize, 0, inv_sigma2, row);
                    // c_ii = 1 is in the row: take it out.
                    sum_lanes(row) - 1.0
                },
            )
            .collect();
        for (&i, d) in order.iter().zip(exact) {
            out[i as usize] = d;
        }
        out
    }

    /// Row sums of the upper triangle for `rows`, and their column contributions. (Two
    /// vectorised passes per row; a fused single pass measured 4x slower: it did not vectorise.)
    #[inline(always)]
    fn degree_block(&self, rows: std::ops::Range<usize>, inv_sigma2: f32, level: Level) -> Vec<f32> {
        let n = self.len();
        let wide = level.avx512();
        let mut acc = vec![0.0f32; n];
        // The AVX-512 kernel sums its row in place: the row buffer is for the portable pass only.
        let mut row = if wide { Vec::new() } else { vec![0.0f32; n] };
        for i in rows {
            #[cfg(target_arch = "x86_64")]
            if wide {
                let p = [self.sx[i], self.sy[i], self.sz[i], self.tx[i], self.ty[i], self.tz[i]];
                // SAFETY: `level.avx512()` holds only where the CPU supports AVX-512F.
                #[allow(unsafe_code)]
                let sum = unsafe {
                    avx512::cross_accumulate(self, p, i + 1, inv_sigma2, n - i - 1, &mut acc[i + 1..])
                };
                acc[i] += sum;
                continue;
            }
            let tail = &mut row[i + 1..];
            self.row_kernel(i, i + 1, inv_sigma2, tail);
            acc[i] += sum_lanes(tail);
            for (a, v) in acc[i + 1..].iter_mut().zip(tail.iter()) {
                *a += *v;
            }
        }
        acc
    }

    /// Writes `c_ij` for `j` in `start..start + out.len()` into `out`.
    pub fn row_from(&self, i: usize, start: usize, inv_sigma2: f32, out: &mut [f32]) {
        self.row_from_at(simd::level(), i, start, inv_sigma2, out);
    }

    /// [`Self::row_from`] at `level`.
    fn row_from_at(&self, level: Level, i: usize, start: usize, inv_sigma2: f32, out: &mut [f32]) {
        level.vectorised(|| self.row_kernel(i, start, inv_sigma2, out));
    }

    #[inline(always)]
    fn row_kernel(&self, i: usize, start: usize, inv_sigma2: f32, out: &mut [f32]) {
        let p = [self.sx[i], self.sy[i], self.sz[i], self.tx[i], self.ty[i], self.tz[i]];
        self.cross_kernel(p, start, inv_sigma2, out);
    }

    /// `c` between the correspondence `p` (source xyz, target xyz) and `self[start..start +
    /// out.len()]`: the one copy of the pair formula that every vectorised loop uses.
    #[inline(always)]
    fn cross_kernel(&self, p: [f32; 6], start: usize, inv_sigma2: f32, out: &mut [f32]) {
        let [px, py, pz, qx, qy, qz] = p;
        let end = start + out.len();
        let (sx, sy, sz) = (&self.sx[start..end], &self.sy[start..end], &self.sz[start..end]);
        let (tx, ty, tz) = (&self.tx[start..end], &self.ty[start..end], &self.tz[start..end]);
        for j in 0..out.len() {
            let dx = sx[j] - px;
            let dy = sy[j] - py;
            let dz = sz[j] - pz;
            let ex = tx[j] - qx;
            let ey = ty[j] - qy;
            let ez = tz[j] - qz;
            let a2 = dx * dx + dy * dy + dz * dz;
            let b2 = ex * ex + ey * ey + ez * ez;
            let d2 = (a2 + b2 - 2.0 * (a2 * b2).sqrt()).max(0.0);
            out[j] = (1.0 - d2 * inv_sigma2).max(0.0);
        }
    }
}

/// The pair formula of `cross_kernel` in explicit 16-lane AVX-512 (LLVM keeps 256-bit vectors
/// when it vectorises the portable loop), fused with the column accumulation of `degree_block`.
/// Every output lane performs the same IEEE operations in the same order as the portable loop
/// (no FMA), so results are bit-identical to it. Called where [`Level::avx512`] holds.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod avx512 {
    use super::SoaCorrespondences;
    use std::arch::x86_64::{
        __m512, __mmask16, _mm256_add_ps, _mm256_castpd_ps, _mm256_setzero_ps, _mm256_storeu_ps,
        _mm512_add_ps, _mm512_castps_pd, _mm512_castps512_ps256, _mm512_extractf64x4_pd,
        _mm512_mask_storeu_ps, _mm512_maskz_loadu_ps, _mm512_max_ps, _mm512_mul_ps, _mm512_set1_ps,
        _mm512_setzero_ps, _mm512_sqrt_ps, _mm512_storeu_ps, _mm512_sub_ps,
    };

    /// `acc[j] += c(p, self[start + j])` for every `j < len`, and returns
    /// `sum_lanes([c(p, self[start + j]) for j < len])`, bit for bit: the sum runs over eight
    /// interleaved lanes (each 16-lane vector adds its low then its high half), the lanes are
    /// combined as `sum_lanes` does, then the `len % 8` last values are added in order.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn cross_accumulate(
        s: &SoaCorrespondences,
        p: [f32; 6],
        start: usize,
        inv_sigma2: f32,
        len: usize,
        acc: &mut [f32],
    ) -> f32 {
        assert!(acc.len() >= len && start + len <= s.len());
        let mut lanes = _mm256_setzero_ps();
        let full = len / 8 * 8;
        let mut rest = [0.0f32; 16];
        let mut rest_from = full;
        let [px, py, pz, qx, qy, qz] = p.map(|v| _mm512_set1_ps(v));
        let (zero, one, two, inv) =
            (_mm512_setzero_ps(), _mm512_set1_ps(1.0), _mm512_set1_ps(2.0), _mm512_set1_ps(inv_sigma2));
        let cols = [&s.sx, &s.sy, &s.sz, &s.tx, &s.ty, &s.tz].map(|v| v[start..start + len].as_ptr());
        let mut j = 0;
        while j < len {
            let m: __mmask16 = if len - j >= 16 { 0xffff } else { (1u16 << (len - j)) - 1 };
            // SAFETY: the mask covers only lanes j..min(j + 16, len), inside every slice.
            let ld = |ptr: *const f32| -> __m512 { unsafe { _mm512_maskz_loadu_ps(m, ptr.add(j)) } };
            let dx = _mm512_sub_ps(ld(cols[0]), px);
            let dy = _mm512_sub_ps(ld(cols[1]), py);
            let dz = _mm512_sub_ps(ld(cols[2]), pz);
            let ex = _mm512_sub_ps(ld(cols[3]), qx);
            let ey = _mm512_sub_ps(ld(cols[4]), qy);
            let ez = _mm512_sub_ps(ld(cols[5]), qz);
            let a2 = _mm512_add_ps(
                _mm512_add_ps(_mm512_mul_ps(dx, dx), _mm512_mul_ps(dy, dy)),
                _mm512_mul_ps(dz, dz),
            );
            let b2 = _mm512_add_ps(
                _mm512_add_ps(_mm512_mul_ps(ex, ex), _mm512_mul_ps(ey, ey)),
                _mm512_mul_ps(ez, ez),
            );
            let root = _mm512_sqrt_ps(_mm512_mul_ps(a2, b2));
            // max(x, 0) returns 0 for a NaN x, as f32::max does.
            let d2 = _mm512_max_ps(_mm512_sub_ps(_mm512_add_ps(a2, b2), _mm512_mul_ps(two, root)), zero);
            let c = _mm512_max_ps(_mm512_sub_ps(one, _mm512_mul_ps(d2, inv)), zero);
            // SAFETY: as for the loads.
            unsafe {
                let a = _mm512_add_ps(_mm512_maskz_loadu_ps(m, acc.as_ptr().add(j)), c);
                _mm512_mask_storeu_ps(acc.as_mut_ptr().add(j), m, a);
            }
            let lo = _mm512_castps512_ps256(c);
            let hi = _mm256_castpd_ps(_mm512_extractf64x4_pd(_mm512_castps_pd(c), 1));
            if j + 8 <= full {
                lanes = _mm256_add_ps(lanes, lo);
            }
            if j + 16 <= full {
                lanes = _mm256_add_ps(lanes, hi);
            } else if j + 16 > len {
                // The last vector: keep its values past the last full chunk of 8 for the tail.
                // SAFETY: `rest` holds 16 values.
                unsafe { _mm512_storeu_ps(rest.as_mut_ptr(), c) };
                rest_from = j;
            }
            j += 16;
        }
        let mut l = [0.0f32; 8];
        // SAFETY: `l` holds 8 values.
        unsafe { _mm256_storeu_ps(l.as_mut_ptr(), lanes) };
        let mut sum = crate::simd::combine8(&l);
        for v in &rest[full - rest_from..len - rest_from] {
            sum += v;
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::consistency::tests::noisy_problem;

    #[test]
    fn degrees_equal_the_full_matrix_row_sums() {
        let (c, _) = noisy_problem(5, 700, 0.2);
        let soa = SoaCorrespondences::new(&c);
        let d = soa.degrees(100.0);
        let mut row = vec![0.0f32; soa.len()];
        for i in [0usize, 1, 63, 64, 65, 350, 699] {
            soa.row(i, 100.0, &mut row);
            let want: f64 = row.iter().map(|&v| f64::from(v)).sum::<f64>() - 1.0;
            assert!((f64::from(d[i]) - want).abs() < 1e-3 * want.max(1.0), "{i}: {} vs {want}", d[i]);
        }
        let d1 =
            rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| soa.degrees(100.0));
        assert_eq!(d, d1);
    }

    #[test]
    fn every_level_gives_the_dispatched_bits() {
        // 701 rows: a tail of every length below 16 occurs among the rows' upper triangles.
        let (c, truth) = noisy_problem(9, 701, 0.2);
        let soa = SoaCorrespondences::new(&c);
        let m = truth.to_f32();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let degrees = bits(&soa.degrees(100.0));
        let sampled = bits(&soa.degrees_sampled(100.0, 4));
        let reranked = bits(&soa.degrees_reranked(100.0, 8, 100));
        let (count, score) = soa.count_inliers(&m, 0.01);
        let mut row = vec![0.0f32; 690];
        soa.row_from(11, 7, 100.0, &mut row);
        let row = bits(&row);
        crate::simd::for_each_level("compatibility kernels", |level| {
            assert_eq!(bits(&soa.degrees_at(level, 100.0)), degrees, "{level:?}");
            assert_eq!(bits(&soa.degrees_sampled_at(level, 100.0, 4)), sampled, "{level:?}");
            assert_eq!(bits(&soa.degrees_reranked_at(level, 100.0, 8, 100)), reranked, "{level:?}");
            let (k, s) = soa.count_inliers_at(level, &m, 0.01);
            assert_eq!((k, s.to_bits()), (count, score.to_bits()), "{level:?}");
            let mut r = vec![0.0f32; 690];
            soa.row_from_at(level, 11, 7, 100.0, &mut r);
            assert_eq!(bits(&r), row, "{level:?}");
        });
    }

    #[test]
    fn sampled_degrees_estimate_the_exact_ones() {
        let (c, _) = noisy_problem(5, 2000, 0.1);
        let soa = SoaCorrespondences::new(&c);
        let exact = soa.degrees(100.0);
        assert_eq!(soa.degrees_sampled(100.0, 1), exact);
        let est = soa.degrees_sampled(100.0, 4);
        // An estimate, not zeros: within 25 % of the exact degree for the inliers.
        for i in 0..200 {
            assert!((est[i] - exact[i]).abs() < 0.25 * exact[i], "{i}: {} vs {}", est[i], exact[i]);
        }
        // The inliers (the first 10 %) keep the top ranks.
        let mut order: Vec<usize> = (0..est.len()).collect();
        order.sort_by(|&a, &b| est[b].total_cmp(&est[a]));
        let top_inliers = order[..100].iter().filter(|&&i| i < 200).count();
        assert!(top_inliers >= 95, "{top_inliers}");
        let d1 = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| soa.degrees_sampled(100.0, 4));
        assert_eq!(est, d1);
    }
}
