//! Exact nearest neighbours in descriptor space by brute force: every query against every
//! descriptor, in one blocked kernel.
//!
//! A k-d tree in 33 dimensions visits most of its leaves anyway (FPFH descriptors do not
//! cluster into few cells), so for the few thousand descriptors of a registration a kernel that
//! streams all of them through SIMD lanes wins: the descriptors are stored in blocks of
//! [`LANES`] (bin-major inside a block, so one load brings one bin of sixteen descriptors), and
//! [`QUERIES`] queries share every load.
//!
//! # Exactness and ties
//! Each squared distance is accumulated bin by bin in the order 0..33 with a fused
//! multiply-add (`f32::mul_add`: one correctly rounded instruction where the CPU has FMA, the C
//! library's `fmaf` elsewhere), so it is the same number whichever lane, block or instruction
//! set computes it. The nearest is the smallest distance, ties going to the lowest index; the
//! second distance is the smallest among all other descriptors. Results do not depend on the
//! thread count.

use rayon::prelude::*;

use crate::features::{FPFH_DIM, Fpfh};

/// Descriptors per block (one AVX-512 vector, two AVX2 vectors).
pub const LANES: usize = 16;
/// Queries scanned together (each block's loads serve all of them).
pub const QUERIES: usize = 4;
/// Queries per parallel task.
const TASK_QUERIES: usize = 64;

type Block = [[f32; LANES]; FPFH_DIM];

/// Descriptors laid out for the brute-force kernel.
#[derive(Debug, Clone)]
pub struct DescriptorBlocks {
    blocks: Vec<Block>,
    len: usize,
}

/// The running best two of one query in every lane.
#[derive(Clone, Copy)]
struct LaneBest {
    first: [f32; LANES],
    /// Block index of `first`, per lane.
    block: [u32; LANES],
    second: [f32; LANES],
}

impl LaneBest {
    const EMPTY: Self =
        Self { first: [f32::INFINITY; LANES], block: [u32::MAX; LANES], second: [f32::INFINITY; LANES] };

    /// The nearest `(index, squared distance)` over all lanes (ties to the lowest index) and the
    /// second squared distance.
    fn reduce(&self) -> Option<(u32, f32, f32)> {
        let mut best: Option<(u32, f32, usize)> = None;
        for l in 0..LANES {
            if self.block[l] == u32::MAX {
                continue;
            }
            let index = self.block[l] * LANES as u32 + l as u32;
            let d = self.first[l];
            if best.is_none_or(|(bi, bd, _)| d < bd || (d == bd && index < bi)) {
                best = Some((index, d, l));
            }
        }
        let (index, d, lane) = best?;
        let mut second = f32::INFINITY;
        for l in 0..LANES {
            second = second.min(self.second[l]);
            if l != lane {
                second = second.min(self.first[l]);
            }
        }
        Some((index, d, second))
    }
}

impl DescriptorBlocks {
    /// Lays `features` out in blocks; the last block is padded with infinite descriptors, which
    /// are never nearest.
    #[must_use]
    pub fn new(features: &[Fpfh]) -> Self {
        let blocks = features
            .chunks(LANES)
            .map(|chunk| {
                let mut block = [[f32::INFINITY; LANES]; FPFH_DIM];
                for (l, f) in chunk.iter().enumerate() {
                    for k in 0..FPFH_DIM {
                        block[k][l] = f[k];
                    }
                }
                block
            })
            .collect();
        Self { blocks, len: features.len() }
    }

    /// How many descriptors.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// For every query, the nearest descriptor and the squared distances of the nearest and the
    /// second nearest (`f32::INFINITY` with one descriptor): `(index, d1, d2)`, in query order;
    /// `None` for every query when there are no descriptors. Rayon-parallel over queries.
    #[must_use]
    pub fn nearest_two_many(&self, queries: &[Fpfh]) -> Vec<Option<(u32, f32, f32)>> {
        let level = crate::simd::level();
        queries
            .par_chunks(TASK_QUERIES)
            .map(|task| self.scan_task_at(level, task))
            .collect::<Vec<_>>()
            .into_iter()
            .flatten()
            .collect()
    }

    /// [`Self::scan_task`] compiled for AVX2 and FMA where `level` and the CPU allow (the kernel
    /// is too large for the closure of [`crate::simd::Level::vectorised`] to be inlined into its
    /// AVX2 copy, so it gets a copy of its own), else for the baseline.
    fn scan_task_at(&self, level: crate::simd::Level, task: &[Fpfh]) -> Vec<Option<(u32, f32, f32)>> {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2,fma")]
            fn avx2(blocks: &DescriptorBlocks, task: &[Fpfh]) -> Vec<Option<(u32, f32, f32)>> {
                // SAFETY: this function is compiled for AVX2 and FMA and only called where the
                // CPU has both.
                #[allow(unsafe_code)]
                blocks.scan_task_with(task, |b, q| unsafe { scan_avx2(b, q) })
            }
            if level.avx2() {
                // SAFETY: the CPU has AVX2 and FMA: `simd::level()` is at least `Avx2` only when
                // both were detected.
                #[allow(unsafe_code)]
                return unsafe { avx2(self, task) };
            }
        }
        self.scan_task_with(task, scan)
    }

    /// The queries of `task` in groups of [`QUERIES`], each scanned by `kernel`.
    #[inline(always)]
    fn scan_task_with(
        &self,
        task: &[Fpfh],
        kernel: impl Fn(&[Block], [&Fpfh; QUERIES]) -> [LaneBest; QUERIES],
    ) -> Vec<Option<(u32, f32, f32)>> {
        let mut out = Vec::with_capacity(task.len());
        for group in task.chunks(QUERIES) {
            // A short last group repeats its last query (and drops the repeats' answers).
            let q: [&Fpfh; QUERIES] = std::array::from_fn(|i| &group[i.min(group.len() - 1)]);
            let best = kernel(&self.blocks, q);
            out.extend(best[..group.len()].iter().map(LaneBest::reduce));
        }
        out
    }
}

/// The kernel: [`QUERIES`] queries against every block.
#[inline(always)]
fn scan(blocks: &[Block], q: [&Fpfh; QUERIES]) -> [LaneBest; QUERIES] {
    let mut best = [LaneBest::EMPTY; QUERIES];
    for (b, block) in blocks.iter().enumerate() {
        let mut acc = [[0.0f32; LANES]; QUERIES];
        for k in 0..FPFH_DIM {
            let bin = &block[k];
            for (a, query) in acc.iter_mut().zip(&q) {
                let qk = query[k];
                for l in 0..LANES {
                    let d = bin[l] - qk;
                    a[l] = d.mul_add(d, a[l]);
                }
            }
        }
        let b = b as u32;
        for (best, a) in best.iter_mut().zip(&acc) {
            for l in 0..LANES {
                let d = a[l];
                let first = best.first[l];
                let closer = d < first;
                best.second[l] = if closer { first } else { d.min(best.second[l]) };
                best.first[l] = if closer { d } else { first };
                best.block[l] = if closer { b } else { best.block[l] };
            }
        }
    }
    best
}

/// [`scan`] with AVX2 and FMA intrinsics: the same fused multiply-adds in the same order, so the
/// same distances. The running best is kept with `min`/`max` instead of compares and blends
/// (`second = min(max(d, first), second)`, `first = min(d, first)`, one blend for the block
/// index), which is [`scan`]'s update because `second >= first` always holds; a NaN distance is
/// first replaced by infinity, which [`scan`]'s update ignores as it ignores the NaN.
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(unsafe_code)]
unsafe fn scan_avx2(blocks: &[Block], q: [&Fpfh; QUERIES]) -> [LaneBest; QUERIES] {
    use std::arch::x86_64::{
        __m256, __m256i, _CMP_LT_OQ, _mm256_blendv_ps, _mm256_castps_si256, _mm256_castsi256_ps,
        _mm256_cmp_ps, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_max_ps, _mm256_min_ps, _mm256_set1_epi32,
        _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps, _mm256_storeu_si256, _mm256_sub_ps,
    };
    const HALF: usize = LANES / 2;
    let inf = _mm256_set1_ps(f32::INFINITY);
    let mut first: [[__m256; 2]; QUERIES] = [[inf; 2]; QUERIES];
    let mut second: [[__m256; 2]; QUERIES] = [[inf; 2]; QUERIES];
    let mut block: [[__m256i; 2]; QUERIES] = [[_mm256_set1_epi32(-1); 2]; QUERIES];
    for (b, blk) in blocks.iter().enumerate() {
        let mut acc = [[_mm256_setzero_ps(); 2]; QUERIES];
        for (k, bin) in blk.iter().enumerate() {
            // SAFETY: a bin holds LANES = 2 * HALF floats; unaligned loads.
            let (lo, hi) =
                unsafe { (_mm256_loadu_ps(bin.as_ptr()), _mm256_loadu_ps(bin.as_ptr().add(HALF))) };
            for (a, query) in acc.iter_mut().zip(&q) {
                let qk = _mm256_set1_ps(query[k]);
                let d0 = _mm256_sub_ps(lo, qk);
                a[0] = _mm256_fmadd_ps(d0, d0, a[0]);
                let d1 = _mm256_sub_ps(hi, qk);
                a[1] = _mm256_fmadd_ps(d1, d1, a[1]);
            }
        }
        let index = _mm256_castsi256_ps(_mm256_set1_epi32(b as i32));
        for qi in 0..QUERIES {
            for h in 0..2 {
                // min(NaN, inf) is inf: the second operand where either is NaN.
                let d = _mm256_min_ps(acc[qi][h], inf);
                let f = first[qi][h];
                let closer = _mm256_cmp_ps::<_CMP_LT_OQ>(d, f);
                second[qi][h] = _mm256_min_ps(_mm256_max_ps(d, f), second[qi][h]);
                first[qi][h] = _mm256_min_ps(d, f);
                block[qi][h] =
                    _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(block[qi][h]), index, closer));
            }
        }
    }
    let mut out = [LaneBest::EMPTY; QUERIES];
    for (o, qi) in out.iter_mut().zip(0..QUERIES) {
        for h in 0..2 {
            // SAFETY: each lane array holds LANES = 2 * HALF values; unaligned stores.
            unsafe {
                _mm256_storeu_ps(o.first.as_mut_ptr().add(h * HALF), first[qi][h]);
                _mm256_storeu_ps(o.second.as_mut_ptr().add(h * HALF), second[qi][h]);
                _mm256_storeu_si256(o.block.as_mut_ptr().add(h * HALF).cast(), block[qi][h]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn dist2(a: &Fpfh, b: &Fpfh) -> f32 {
        let mut s = 0.0f32;
        for k in 0..FPFH_DIM {
            let d = b[k] - a[k];
            s = d.mul_add(d, s);
        }
        s
    }

    /// The definition: every distance, the lowest index among the smallest, the smallest of
    /// the rest.
    fn reference(features: &[Fpfh], q: &Fpfh) -> Option<(u32, f32, f32)> {
        let d: Vec<f32> = features.iter().map(|f| dist2(q, f)).collect();
        let (i, &d1) = d.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1).then(a.0.cmp(&b.0)))?;
        let d2 = d.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, &x)| x).fold(f32::INFINITY, f32::min);
        Some((i as u32, d1, d2))
    }

    fn descriptors(flat: &[f32]) -> Vec<Fpfh> {
        flat.chunks_exact(FPFH_DIM).map(|c| c.try_into().unwrap()).collect()
    }

    proptest! {
        #[test]
        fn nearest_two_is_the_definition(
            flat in prop::collection::vec(0.0f32..100.0, 0..(70 * FPFH_DIM)),
            qflat in prop::collection::vec(0.0f32..100.0, FPFH_DIM..(11 * FPFH_DIM)),
        ) {
            let features = descriptors(&flat);
            let queries = descriptors(&qflat);
            let got = DescriptorBlocks::new(&features).nearest_two_many(&queries);
            prop_assert_eq!(got.len(), queries.len());
            for (g, q) in got.iter().zip(&queries) {
                prop_assert_eq!(*g, reference(&features, q));
            }
        }

        #[test]
        fn duplicates_tie_to_the_lowest_index(
            flat in prop::collection::vec(0u8..3, FPFH_DIM..(40 * FPFH_DIM)),
        ) {
            // Few distinct values: many exact ties among distances.
            let features: Vec<Fpfh> = descriptors(&flat.iter().map(|&v| f32::from(v)).collect::<Vec<_>>());
            let got = DescriptorBlocks::new(&features).nearest_two_many(&features);
            for (g, q) in got.iter().zip(&features) {
                prop_assert_eq!(*g, reference(&features, q));
            }
        }
    }

    #[test]
    fn every_level_gives_the_same_bits() {
        let mut features: Vec<Fpfh> =
            (0..300).map(|i| std::array::from_fn(|k| ((i * 31 + k * 17) % 97) as f32 * 0.37)).collect();
        // A NaN descriptor and a NaN query: every level ignores the NaN distances alike.
        features[17][5] = f32::NAN;
        features[270][3] = f32::NAN;
        let blocks = DescriptorBlocks::new(&features[..250]);
        let want = blocks.nearest_two_many(&features[250..]);
        crate::simd::for_each_level("brute-force matching", |level| {
            let got: Vec<_> =
                features[250..].chunks(TASK_QUERIES).flat_map(|t| blocks.scan_task_at(level, t)).collect();
            assert_eq!(got, want, "{level:?}");
        });
    }

    #[test]
    fn no_descriptors_no_answers() {
        let q = [[1.0f32; FPFH_DIM]; 3];
        assert_eq!(DescriptorBlocks::new(&[]).nearest_two_many(&q), vec![None; 3]);
        let one = DescriptorBlocks::new(&q[..1]);
        assert_eq!(one.nearest_two_many(&q[..1]), vec![Some((0, 0.0, f32::INFINITY))]);
    }
}
