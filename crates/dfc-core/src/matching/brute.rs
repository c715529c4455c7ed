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
/// Blocks per tile: 1024 descriptors, 135 KB, which stay in a core's L2 cache while a task's
/// queries pass over them.
const TILE_BLOCKS: usize = 64;

type Block = [[f32; LANES]; FPFH_DIM];

/// One search's answer: `(index, d1, d2)`, the nearest and the squared distances of the nearest
/// and the second nearest, or `None` where there is nothing to find.
pub type NearestTwo = Option<(u32, f32, f32)>;

/// One call of the kernel: [`QUERIES`] queries (a short group repeats its last one), their
/// numbers `ids` (ascending), how many of them are real, and the number of the first block
/// scanned.
#[derive(Clone, Copy)]
struct Group<'q> {
    queries: [&'q Fpfh; QUERIES],
    ids: [u32; QUERIES],
    real: usize,
    first_block: u32,
}

/// Descriptors laid out for the brute-force kernel.
#[derive(Debug, Clone)]
pub struct DescriptorBlocks {
    blocks: Vec<Block>,
    len: usize,
}

/// A running best two in every lane: for a query, over the blocks scanned (`index`: the block
/// of `first`); for a block's descriptors, over the queries scanned, when the kernel also
/// answers the other direction (`index`: the query of `first`). `u32::MAX` for none yet.
#[derive(Clone, Copy)]
struct BestTwo {
    first: [f32; LANES],
    index: [u32; LANES],
    second: [f32; LANES],
}

/// A query's best two over the blocks.
type LaneBest = BestTwo;
/// A block's descriptors' best two over the queries.
type ColumnBest = BestTwo;

impl BestTwo {
    const EMPTY: Self =
        Self { first: [f32::INFINITY; LANES], index: [u32::MAX; LANES], second: [f32::INFINITY; LANES] };

    /// A query's nearest `(index, squared distance)` over all lanes (ties to the lowest index)
    /// and the second squared distance.
    fn reduce(&self) -> NearestTwo {
        let mut best: Option<(u32, f32, usize)> = None;
        for l in 0..LANES {
            if self.index[l] == u32::MAX {
                continue;
            }
            let index = self.index[l] * LANES as u32 + l as u32;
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

    /// Every lane's best two after distance `d[l]` of index `index[l]`: strictly closer takes
    /// first place (so ties keep the earlier index), a `NaN` changes nothing.
    #[inline(always)]
    fn update(&mut self, d: &[f32; LANES], index: [u32; LANES]) {
        for l in 0..LANES {
            let first = self.first[l];
            let closer = d[l] < first;
            self.second[l] = if closer { first } else { d[l].min(self.second[l]) };
            self.first[l] = if closer { d[l] } else { first };
            self.index[l] = if closer { index[l] } else { self.index[l] };
        }
    }

    /// A block's best two over the union of two disjoint sets of queries: the smaller first distance
    /// (ties to the lower query index) and the smallest of the other three numbers that are not
    /// it. Associative and commutative, so the split between threads does not matter.
    fn merge(&mut self, other: &Self) {
        for l in 0..LANES {
            let other_wins = other.first[l] < self.first[l]
                || (other.first[l] == self.first[l] && other.index[l] < self.index[l]);
            let (w, lose) = if other_wins { (other, &*self) } else { (&*self, other) };
            let (first, index, second) = (w.first[l], w.index[l], w.second[l].min(lose.first[l]));
            self.first[l] = first;
            self.index[l] = index;
            self.second[l] = second;
        }
    }

    /// Lane `l`'s `(query, d1, d2)`, `None` if no query came nearer than infinity.
    fn answer(&self, l: usize) -> NearestTwo {
        (self.index[l] != u32::MAX).then(|| (self.index[l], self.first[l], self.second[l]))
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
    pub fn nearest_two_many(&self, queries: &[Fpfh]) -> Vec<NearestTwo> {
        let level = crate::simd::level();
        queries
            .par_chunks(TASK_QUERIES)
            .map(|task| self.scan_task_at::<false>(level, task, 0, &mut []))
            .collect::<Vec<_>>()
            .into_iter()
            .flatten()
            .collect()
    }

    /// [`Self::nearest_two_many`] of `queries`, and the same the other way round: for every
    /// descriptor, its nearest query and the two squared distances, as
    /// `DescriptorBlocks::new(queries).nearest_two_many(descriptors)` gives them, bit for bit
    /// (`(a - b)^2 = (b - a)^2` in IEEE arithmetic, added in the same bin order), from one pass
    /// over the distances instead of two.
    #[must_use]
    pub fn nearest_two_both_ways(&self, queries: &[Fpfh]) -> (Vec<NearestTwo>, Vec<NearestTwo>) {
        self.both_ways_at(crate::simd::level(), queries)
    }

    /// [`Self::nearest_two_both_ways`] with the kernel at `level`.
    fn both_ways_at(
        &self,
        level: crate::simd::Level,
        queries: &[Fpfh],
    ) -> (Vec<NearestTwo>, Vec<NearestTwo>) {
        let columns = || vec![ColumnBest::EMPTY; self.blocks.len()];
        let (mut rows, cols) = queries
            .par_chunks(TASK_QUERIES)
            .enumerate()
            .fold(
                || (Vec::new(), columns()),
                |(mut rows, mut cols), (t, task)| {
                    rows.push((t, self.scan_task_at::<true>(level, task, t * TASK_QUERIES, &mut cols)));
                    (rows, cols)
                },
            )
            .reduce(
                || (Vec::new(), columns()),
                |(mut rows, mut cols), (more, other)| {
                    rows.extend(more);
                    for (c, o) in cols.iter_mut().zip(&other) {
                        c.merge(o);
                    }
                    (rows, cols)
                },
            );
        rows.sort_unstable_by_key(|r| r.0);
        let rows = rows.into_iter().flat_map(|r| r.1).collect();
        let cols = (0..self.len).map(|j| cols[j / LANES].answer(j % LANES)).collect();
        (rows, cols)
    }

    /// [`Self::scan_task`] compiled for AVX2 and FMA where `level` and the CPU allow (the kernel
    /// is too large for the closure of [`crate::simd::Level::vectorised`] to be inlined into its
    /// AVX2 copy, so it gets a copy of its own), else for the baseline. With `COLS`, also
    /// updates `cols` (one per block) with the task's queries, numbered from `first_query`.
    fn scan_task_at<const COLS: bool>(
        &self,
        level: crate::simd::Level,
        task: &[Fpfh],
        first_query: usize,
        cols: &mut [ColumnBest],
    ) -> Vec<NearestTwo> {
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2,fma")]
            fn avx2<const COLS: bool>(
                blocks: &DescriptorBlocks,
                task: &[Fpfh],
                first_query: usize,
                cols: &mut [ColumnBest],
            ) -> Vec<NearestTwo> {
                // SAFETY: this function is compiled for AVX2 and FMA and only called where the
                // CPU has both.
                #[allow(unsafe_code)]
                blocks.scan_task_with(task, first_query, cols, |b, group, best, c| unsafe {
                    scan_avx2::<COLS>(b, group, best, c);
                })
            }
            if level.avx2() {
                // SAFETY: the CPU has AVX2 and FMA: `simd::level()` is at least `Avx2` only when
                // both were detected.
                #[allow(unsafe_code)]
                return unsafe { avx2::<COLS>(self, task, first_query, cols) };
            }
        }
        self.scan_task_with(task, first_query, cols, scan::<COLS>)
    }

    /// The queries of `task` in groups of [`QUERIES`], each scanned by `kernel` (with the
    /// group's query numbers and how many of its queries are real).
    #[inline(always)]
    fn scan_task_with(
        &self,
        task: &[Fpfh],
        first_query: usize,
        cols: &mut [ColumnBest],
        kernel: impl Fn(&[Block], &Group<'_>, &mut [LaneBest; QUERIES], &mut [ColumnBest]),
    ) -> Vec<NearestTwo> {
        let groups: Vec<&[Fpfh]> = task.chunks(QUERIES).collect();
        let mut best = vec![[LaneBest::EMPTY; QUERIES]; groups.len()];
        // Tile by tile, every group of the task: a tile's descriptors stay in the core's cache
        // while the task's queries pass over them, instead of streaming all of them per group.
        // Each query still meets the blocks in ascending order, so the answers are the same.
        for (t, tile) in self.blocks.chunks(TILE_BLOCKS).enumerate() {
            let first_block = t * TILE_BLOCKS;
            let tile_cols = cols.get_mut(first_block..first_block + tile.len()).unwrap_or_default();
            for (g, group) in groups.iter().enumerate() {
                // A short last group repeats its last query (and drops the repeats' answers).
                let call = Group {
                    queries: std::array::from_fn(|i| &group[i.min(group.len() - 1)]),
                    ids: std::array::from_fn(|i| (first_query + g * QUERIES + i) as u32),
                    real: group.len(),
                    first_block: first_block as u32,
                };
                kernel(tile, &call, &mut best[g], tile_cols);
            }
        }
        let mut out = Vec::with_capacity(task.len());
        for (best, group) in best.iter().zip(&groups) {
            out.extend(best[..group.len()].iter().map(LaneBest::reduce));
        }
        out
    }
}

/// The kernel: `group`'s queries against every block; with `COLS`, its real queries also
/// update each block's [`ColumnBest`] in `cols`, in query order, so that ties go to the lower
/// query number.
#[inline(always)]
fn scan<const COLS: bool>(
    blocks: &[Block],
    group: &Group<'_>,
    best: &mut [LaneBest; QUERIES],
    cols: &mut [ColumnBest],
) {
    let Group { queries: q, ids, real: m, first_block } = *group;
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
        let b32 = first_block + b as u32;
        for (best, a) in best.iter_mut().zip(&acc) {
            best.update(a, [b32; LANES]);
        }
        if COLS && let Some(col) = cols.get_mut(b) {
            for (a, &id) in acc.iter().zip(&ids).take(m) {
                col.update(a, [id; LANES]);
            }
        }
    }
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
unsafe fn scan_avx2<const COLS: bool>(
    blocks: &[Block],
    group: &Group<'_>,
    best: &mut [LaneBest; QUERIES],
    cols: &mut [ColumnBest],
) {
    use std::arch::x86_64::{
        __m256, __m256i, _CMP_LT_OQ, _mm256_blendv_ps, _mm256_castps_si256, _mm256_castsi256_ps,
        _mm256_cmp_ps, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_loadu_si256, _mm256_max_ps, _mm256_min_ps,
        _mm256_set1_epi32, _mm256_set1_ps, _mm256_setzero_ps, _mm256_storeu_ps, _mm256_storeu_si256,
        _mm256_sub_ps,
    };
    const HALF: usize = LANES / 2;
    let Group { queries: q, ids, real: m, first_block } = *group;
    let inf = _mm256_set1_ps(f32::INFINITY);
    // SAFETY (every load and store of `best` below): each lane array holds LANES = 2 * HALF
    // values; unaligned accesses.
    let load = |v: &[f32; LANES], h: usize| unsafe { _mm256_loadu_ps(v.as_ptr().add(h * HALF)) };
    let mut first: [[__m256; 2]; QUERIES] =
        std::array::from_fn(|qi| [0, 1].map(|h| load(&best[qi].first, h)));
    let mut second: [[__m256; 2]; QUERIES] =
        std::array::from_fn(|qi| [0, 1].map(|h| load(&best[qi].second, h)));
    let mut block: [[__m256i; 2]; QUERIES] = std::array::from_fn(|qi| {
        [0, 1].map(|h| unsafe { _mm256_loadu_si256(best[qi].index.as_ptr().add(h * HALF).cast()) })
    });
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
        let index = _mm256_castsi256_ps(_mm256_set1_epi32((first_block + b as u32) as i32));
        for qi in 0..QUERIES {
            for h in 0..2 {
                // min(NaN, inf) is inf: the second operand where either is NaN.
                let d = _mm256_min_ps(acc[qi][h], inf);
                acc[qi][h] = d;
                let f = first[qi][h];
                let closer = _mm256_cmp_ps::<_CMP_LT_OQ>(d, f);
                second[qi][h] = _mm256_min_ps(_mm256_max_ps(d, f), second[qi][h]);
                first[qi][h] = _mm256_min_ps(d, f);
                block[qi][h] =
                    _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(block[qi][h]), index, closer));
            }
        }
        // The other direction: the same update on the block's column state, query by query.
        if COLS && let Some(col) = cols.get_mut(b) {
            for h in 0..2 {
                // SAFETY: each lane array holds LANES = 2 * HALF values; unaligned loads.
                let (mut f, mut s, mut id) = unsafe {
                    (
                        _mm256_loadu_ps(col.first.as_ptr().add(h * HALF)),
                        _mm256_loadu_ps(col.second.as_ptr().add(h * HALF)),
                        _mm256_castsi256_ps(_mm256_loadu_si256(col.index.as_ptr().add(h * HALF).cast())),
                    )
                };
                for (a, &qid) in acc.iter().zip(&ids).take(m) {
                    let d = a[h];
                    let closer = _mm256_cmp_ps::<_CMP_LT_OQ>(d, f);
                    s = _mm256_min_ps(_mm256_max_ps(d, f), s);
                    f = _mm256_min_ps(d, f);
                    id = _mm256_blendv_ps(id, _mm256_castsi256_ps(_mm256_set1_epi32(qid as i32)), closer);
                }
                // SAFETY: as for the loads.
                unsafe {
                    _mm256_storeu_ps(col.first.as_mut_ptr().add(h * HALF), f);
                    _mm256_storeu_ps(col.second.as_mut_ptr().add(h * HALF), s);
                    _mm256_storeu_si256(col.index.as_mut_ptr().add(h * HALF).cast(), _mm256_castps_si256(id));
                }
            }
        }
    }
    for (o, qi) in best.iter_mut().zip(0..QUERIES) {
        for h in 0..2 {
            // SAFETY: each lane array holds LANES = 2 * HALF values; unaligned stores.
            unsafe {
                _mm256_storeu_ps(o.first.as_mut_ptr().add(h * HALF), first[qi][h]);
                _mm256_storeu_ps(o.second.as_mut_ptr().add(h * HALF), second[qi][h]);
                _mm256_storeu_si256(o.index.as_mut_ptr().add(h * HALF).cast(), block[qi][h]);
            }
        }
    }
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
        fn both_ways_are_the_two_directions(
            flat in prop::collection::vec(0u8..4, 0..(70 * FPFH_DIM)),
            qflat in prop::collection::vec(0u8..4, FPFH_DIM..(140 * FPFH_DIM)),
        ) {
            // Few distinct values: exact ties, both ways.
            let features = descriptors(&flat.iter().map(|&v| f32::from(v) * 0.7).collect::<Vec<_>>());
            let queries = descriptors(&qflat.iter().map(|&v| f32::from(v) * 0.7).collect::<Vec<_>>());
            let (rows, cols) = DescriptorBlocks::new(&features).nearest_two_both_ways(&queries);
            prop_assert_eq!(rows, DescriptorBlocks::new(&features).nearest_two_many(&queries));
            prop_assert_eq!(cols, DescriptorBlocks::new(&queries).nearest_two_many(&features));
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
            let got: Vec<_> = features[250..]
                .chunks(TASK_QUERIES)
                .flat_map(|t| blocks.scan_task_at::<false>(level, t, 0, &mut []))
                .collect();
            assert_eq!(got, want, "{level:?}");
            // Both ways at once: the same rows, and the columns of the reverse search.
            let (rows, cols) = blocks.both_ways_at(level, &features[250..]);
            assert_eq!(rows, want, "{level:?}");
            assert_eq!(
                cols,
                DescriptorBlocks::new(&features[250..]).nearest_two_many(&features[..250]),
                "{level:?}"
            );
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
