//! The learning-free consistency solver: the DFC back end with spatial compatibility in place of
//! learned features, so that the network can later replace only the features.
//!
//! 1. Score every correspondence by its compatibility degree (see [`super::compatibility`]).
//! 2. Seeds: the `num_seeds` best-scored correspondences, with non-maximum suppression: a
//!    candidate is skipped when an accepted seed lies within `nms_radius_m` of it (mean of the
//!    source-side and target-side distances, so the rule is symmetric in source and target).
//! 3. For each seed (rayon-parallel): its `k` most compatible correspondences; their local
//!    consistency matrix `M_ij = c_ij`; its principal vector by power iteration, used as weights;
//!    a weighted SVD gives one hypothesis.
//! 4. Verification: the hypothesis with the most inliers (residual < `inlier_threshold_m`) wins;
//!    ties go to the smaller truncated residual sum, then to the better-scored seed.
//! 5. Refinement: a few iteratively reweighted Procrustes steps on the winner's inliers, weights
//!    `1 / (1 + (r / tau)^2)`, kept only while the inlier count does not drop.

use rayon::prelude::*;

use super::SolverResult;
use super::compatibility::SoaCorrespondences;
use super::svd::{weighted_procrustes, weighted_reflection};
use super::verify::{Hypothesis, consistency_result};
use crate::cloud::Correspondences;
use crate::geometry::Transform;
use crate::simd::{self, Level, dot_lanes};

/// Parameters of the consistency solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConsistencyParams {
    /// Seeds (hypotheses), `N_S`.
    pub num_seeds: usize,
    /// Neighbours per seed in its local consistency matrix.
    pub k: usize,
    /// Length-consistency scale sigma, metres.
    pub sigma_m: f64,
    /// Seed non-maximum-suppression radius, metres (0 disables it).
    pub nms_radius_m: f64,
    /// Inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Power iterations for the principal vector.
    pub power_iterations: usize,
    /// Reweighted refinement steps of the best hypothesis.
    pub refine_iterations: usize,
    /// Seed scores from every `degree_stride`-th column only (1: the exact degrees), then the
    /// exact degree of the `RERANKED_PER_SEED * num_seeds` best estimates.
    pub degree_stride: usize,
}

/// Principal eigenvector of a symmetric non-negative `n x n` matrix (row-major) by power
/// iteration from the uniform vector, in f32 (the weights need no more); unit length,
/// non-negative. Stops early once the vector moves by less than 1e-6 (L1).
#[must_use]
pub fn principal_vector(m: &[f32], n: usize, iterations: usize) -> Vec<f64> {
    let mut v = vec![1.0 / (n as f32).sqrt(); n];
    let mut next = vec![0.0f32; n];
    for _ in 0..iterations {
        for (i, out) in next.iter_mut().enumerate() {
            *out = dot_lanes(&m[i * n..(i + 1) * n], &v);
        }
        let norm = dot_lanes(&next, &next).sqrt();
        if norm == 0.0 {
            break;
        }
        let mut delta = 0.0f32;
        for (a, b) in v.iter_mut().zip(&next) {
            let nb = b / norm;
            delta += (*a - nb).abs();
            *a = nb;
        }
        if delta < 1e-6 {
            break;
        }
    }
    v.into_iter().map(f64::from).collect()
}

/// With `degree_stride > 1`, this many candidates per seed get their exact degree.
pub const RERANKED_PER_SEED: usize = 3;

/// Runs the solver. Returns `None` when there are fewer than three correspondences.
#[must_use]
pub fn solve(c: &Correspondences, p: &ConsistencyParams) -> Option<SolverResult> {
    let n = c.len();
    if n < 3 {
        return None;
    }
    let soa = SoaCorrespondences::new(c);
    let inv_sigma2 = (1.0 / (p.sigma_m * p.sigma_m)) as f32;
    let scores = if p.degree_stride > 1 {
        soa.degrees_reranked(inv_sigma2, p.degree_stride, RERANKED_PER_SEED * p.num_seeds)
    } else {
        soa.degrees(inv_sigma2)
    };
    solve_with_scores(c, &soa, &scores, p)
}

/// The solver with the seeds ranked by `scores` (one per correspondence; the compatibility
/// degree in [`solve`], the network's confidence in the hybrid ablation of method `dfc`).
#[must_use]
pub fn solve_with_scores(
    c: &Correspondences,
    soa: &SoaCorrespondences,
    scores: &[f32],
    p: &ConsistencyParams,
) -> Option<SolverResult> {
    let n = c.len();
    if n < 3 || scores.len() != n {
        return None;
    }
    let inv_sigma2 = (1.0 / (p.sigma_m * p.sigma_m)) as f32;
    let seeds = select_seeds(c, scores, p.num_seeds, p.nms_radius_m);
    let k = p.k.min(n - 1).max(2);
    let tau2 = (p.inlier_threshold_m * p.inlier_threshold_m) as f32;

    // One hypothesis per seed, in seed order, and the reflection fitted to the same local set.
    let both: Vec<(Hypothesis, Option<[[f32; 4]; 3]>)> = seeds
        .par_iter()
        .map_init(
            || (vec![0.0f32; n], Vec::<(f32, u32)>::with_capacity(k + 1)),
            |(row, top), &s| {
                soa.row(s as usize, inv_sigma2, row);
                row[s as usize] = 0.0;
                top_k(row, k, top);
                if top.len() < 2 {
                    return None;
                }
                let local = local_set(s, top);
                let m = local.len();
                let mat = symmetric_matrix(&local, |a, b| soa.pair(a as usize, b as usize, inv_sigma2));
                let w = principal_vector(&mat, m, p.power_iterations);
                let t = weighted_procrustes(&c.source, &c.target, &local, &w)?;
                let (count, score) = soa.count_inliers(&t.to_f32(), tau2);
                let mirror = weighted_reflection(&c.source, &c.target, &local, &w);
                Some((Hypothesis { target_from_source: t, num_inliers: count, score }, mirror))
            },
        )
        .flatten()
        .collect();
    let mirrors: Vec<[[f32; 4]; 3]> = both.iter().filter_map(|b| b.1).collect();
    let hypotheses: Vec<Hypothesis> = both.into_iter().map(|b| b.0).collect();

    let best = Hypothesis::best(&hypotheses)?;
    let (t, count, _) = refine(c, soa, best.target_from_source, best.num_inliers, best.score, p);
    Some(consistency_result(c, (t, count), &hypotheses, &mirrors, p.inlier_threshold_m))
}

/// A seed's local set: the seed, then its neighbours in ascending index.
#[must_use]
pub(crate) fn local_set(seed: u32, neighbours: &[(f32, u32)]) -> Vec<u32> {
    let mut local: Vec<u32> = Vec::with_capacity(neighbours.len() + 1);
    local.push(seed);
    local.extend(neighbours.iter().map(|&(_, j)| j));
    local[1..].sort_unstable();
    local
}

/// The symmetric `m x m` matrix (row-major, zero diagonal) with entries `f(local[a], local[b])`.
#[must_use]
pub(crate) fn symmetric_matrix(local: &[u32], f: impl Fn(u32, u32) -> f32) -> Vec<f32> {
    let m = local.len();
    let mut mat = vec![0.0f32; m * m];
    for a in 0..m {
        for b in (a + 1)..m {
            let v = f(local[a], local[b]);
            mat[a * m + b] = v;
            mat[b * m + a] = v;
        }
    }
    mat
}

/// The `k` largest positive entries of `row` as `(value, index)`, unordered; among equal values
/// the lower index wins. One pass with a small buffer: far cheaper than sorting the row.
pub fn top_k(row: &[f32], k: usize, top: &mut Vec<(f32, u32)>) {
    const W: usize = 8;
    top.clear();
    if k == 0 {
        return;
    }
    if row.len() / W >= 4 * k {
        top_k_by_threshold(simd::level(), row, k, top);
        return;
    }
    // `top` is a binary min-heap under `weaker` (the entry to evict first at the root), so a
    // replacement costs O(log k). `floor` is the value a candidate must exceed: 0 until the heap
    // is full, then its minimum (an equal value cannot replace it: indices only grow, and ties go
    // to the lower index; seeds' rows hold many exact 1.0s, so this matters).
    let mut floor = 0.0f32;
    // Chunks of 8 are first tested as a whole (a branch-free max), so most are skipped without a
    // mispredicted branch per entry.
    let chunks = row.chunks_exact(W);
    let tail = chunks.remainder();
    for (c, chunk) in chunks.enumerate() {
        let m = chunk.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        if m <= floor {
            continue;
        }
        for (o, &v) in chunk.iter().enumerate() {
            if v > floor {
                floor = offer(top, k, (v, (c * W + o) as u32));
            }
        }
    }
    let base = row.len() - tail.len();
    for (o, &v) in tail.iter().enumerate() {
        if v > floor {
            floor = offer(top, k, (v, (base + o) as u32));
        }
    }
}

/// [`top_k`] for long rows: the k-th largest of the chunk maxima (chunks of 8) is a threshold
/// that at least k entries reach (k distinct chunks hold one each), so the k largest are among
/// the entries at or above it; those few are collected and the k best selected exactly (larger
/// value first, then lower index). Two vectorisable passes instead of a heap update per entry
/// that beats the running floor (seed rows hold hundreds of near-1 values).
fn top_k_by_threshold(level: Level, row: &[f32], k: usize, top: &mut Vec<(f32, u32)>) {
    level.vectorised(|| threshold_kernel(row, k, top));
}

#[inline(always)]
fn threshold_kernel(row: &[f32], k: usize, top: &mut Vec<(f32, u32)>) {
    const W: usize = 8;
    // Rows are finite (compatibilities, similarities): a plain comparison max vectorises.
    let chunk_max = |c: &[f32]| c.iter().fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
    let maxima: Vec<f32> = row.chunks_exact(W).map(chunk_max).collect();
    let mut order = maxima.clone();
    let (_, t, _) = order.select_nth_unstable_by(k - 1, |a, b| b.total_cmp(a));
    let t = *t;
    // Only positive entries count; with t <= 0 fewer than k chunks hold one (at most 8 k).
    // Only chunks whose maximum reaches t can hold a candidate: scan those few only.
    let keep = |v: f32| v > 0.0 && v >= t;
    for (c, (chunk, &m)) in row.chunks_exact(W).zip(&maxima).enumerate() {
        if keep(m) {
            for (o, &v) in chunk.iter().enumerate() {
                if keep(v) {
                    top.push((v, (c * W + o) as u32));
                }
            }
        }
    }
    for (j, &v) in row.iter().enumerate().skip(row.len() / W * W) {
        if keep(v) {
            top.push((v, j as u32));
        }
    }
    if top.len() > k {
        top.select_nth_unstable_by(k - 1, |a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        top.truncate(k);
    }
}

/// Adds `e` to the heap (replacing the root when full); returns the new floor.
#[inline]
fn offer(top: &mut Vec<(f32, u32)>, k: usize, e: (f32, u32)) -> f32 {
    if top.len() < k {
        top.push(e);
        let last = top.len() - 1;
        sift_up(top, last);
        if top.len() < k { 0.0 } else { top[0].0 }
    } else {
        top[0] = e;
        sift_down(top, 0);
        top[0].0
    }
}

/// Whether `a` is evicted before `b`: a smaller value, or an equal value at a higher index.
#[inline]
fn weaker(a: (f32, u32), b: (f32, u32)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 > b.1)
}

fn sift_up(h: &mut [(f32, u32)], mut i: usize) {
    while i > 0 {
        let parent = (i - 1) / 2;
        if weaker(h[i], h[parent]) {
            h.swap(i, parent);
            i = parent;
        } else {
            break;
        }
    }
}

fn sift_down(h: &mut [(f32, u32)], mut i: usize) {
    loop {
        let (l, r) = (2 * i + 1, 2 * i + 2);
        let mut m = i;
        if l < h.len() && weaker(h[l], h[m]) {
            m = l;
        }
        if r < h.len() && weaker(h[r], h[m]) {
            m = r;
        }
        if m == i {
            break;
        }
        h.swap(i, m);
        i = m;
    }
}

/// Iteratively reweighted least squares on the inliers of `t` ([`refine_hypothesis`] with the
/// solver's parameters).
pub(crate) fn refine(
    c: &Correspondences,
    soa: &SoaCorrespondences,
    t: Transform,
    count: usize,
    score: f64,
    p: &ConsistencyParams,
) -> (Transform, usize, f64) {
    refine_hypothesis(c, soa, t, count, score, p.inlier_threshold_m, p.refine_iterations)
}

/// Iteratively reweighted least squares on the inliers of `t` (threshold `tau` metres), weights
/// `1 / (1 + (r / tau)^2)`, at most `iterations` steps, kept only while the inlier count (then
/// the truncated score) grows.
pub(crate) fn refine_hypothesis(
    c: &Correspondences,
    soa: &SoaCorrespondences,
    mut t: Transform,
    mut count: usize,
    mut score: f64,
    tau: f64,
    iterations: usize,
) -> (Transform, usize, f64) {
    let tau2 = tau * tau;
    for _ in 0..iterations {
        let m = t.to_f32();
        let mut idx = Vec::with_capacity(count);
        let mut w = Vec::with_capacity(count);
        for (i, (x, y)) in c.source.iter().zip(&c.target).enumerate() {
            let r2 = f64::from(crate::geometry::transform::dist2(
                crate::geometry::transform::apply_f32(&m, *x),
                *y,
            ));
            if r2 < tau2 {
                idx.push(i as u32);
                w.push(1.0 / (1.0 + r2 / tau2));
            }
        }
        let Some(next) = weighted_procrustes(&c.source, &c.target, &idx, &w) else {
            break;
        };
        let (nc, ns) = soa.count_inliers(&next.to_f32(), tau2 as f32);
        if nc < count || (nc == count && ns <= score) {
            break;
        }
        (t, count, score) = (next, nc, ns);
    }
    (t, count, score)
}

/// Seeds by score with non-maximum suppression, best first. Ties in score go to the lower index.
pub(crate) fn select_seeds(
    c: &Correspondences,
    scores: &[f32],
    num_seeds: usize,
    nms_radius_m: f64,
) -> Vec<u32> {
    let mut order: Vec<u32> = (0..scores.len() as u32).collect();
    order.sort_by(|&a, &b| scores[b as usize].total_cmp(&scores[a as usize]).then(a.cmp(&b)));
    if nms_radius_m <= 0.0 {
        order.truncate(num_seeds);
        return order;
    }
    let r = nms_radius_m as f32;
    let mut seeds: Vec<u32> = Vec::with_capacity(num_seeds);
    for &i in &order {
        if seeds.len() >= num_seeds {
            break;
        }
        let (xi, yi) = (c.source[i as usize], c.target[i as usize]);
        let suppressed = seeds.iter().any(|&s| {
            let ds = crate::geometry::transform::dist2(xi, c.source[s as usize]).sqrt();
            let dt = crate::geometry::transform::dist2(yi, c.target[s as usize]).sqrt();
            0.5 * (ds + dt) < r
        });
        if !suppressed {
            seeds.push(i);
        }
    }
    seeds
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::cloud::Point;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(crate) fn params(tau: f64) -> ConsistencyParams {
        ConsistencyParams {
            num_seeds: 100,
            k: 40,
            sigma_m: tau,
            nms_radius_m: tau,
            inlier_threshold_m: tau,
            power_iterations: 20,
            refine_iterations: 20,
            degree_stride: 1,
        }
    }

    /// A rotation whose matrix entries are multiples of 2^-10, from an integer quaternion with
    /// squared norm 1024: applied to points on a 2^-6 grid it is exact in f32, so the recovered
    /// transform can be compared with the truth to 1e-9.
    fn exact_rotation(q: [i32; 4]) -> Option<[[f64; 3]; 3]> {
        let [a, b, c, d] = q.map(f64::from);
        let n2 = a * a + b * b + c * c + d * d;
        if n2 != 1024.0 {
            return None;
        }
        Some([
            [(a * a + b * b - c * c - d * d) / n2, 2.0 * (b * c - a * d) / n2, 2.0 * (b * d + a * c) / n2],
            [2.0 * (b * c + a * d) / n2, (a * a - b * b + c * c - d * d) / n2, 2.0 * (c * d - a * b) / n2],
            [2.0 * (b * d - a * c) / n2, 2.0 * (c * d + a * b) / n2, (a * a - b * b - c * c + d * d) / n2],
        ])
    }

    fn quaternions_1024() -> Vec<[i32; 4]> {
        let mut out = Vec::new();
        for a in -32..=32 {
            for b in -32..=32 {
                for c in -32..=32 {
                    let r = 1024 - a * a - b * b - c * c;
                    if r < 0 {
                        continue;
                    }
                    let d = f64::from(r).sqrt() as i32;
                    if d * d == r {
                        out.push([a, b, c, d]);
                    }
                }
            }
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn clean_correspondences_recovered_exactly(seed in 0u64..10_000, n in 10usize..300) {
            let qs = quaternions_1024();
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let q = qs[rng.random_range(0..qs.len())];
            let rotation = exact_rotation(q).unwrap();
            let translation = [0, 1, 2].map(|_| f64::from(rng.random_range(-640..640)) / 64.0);
            let truth = Transform { rotation, translation };
            let source: Vec<Point> = (0..n).map(|_| [0, 1, 2].map(|_| rng.random_range(-256..256) as f32 / 64.0)).collect();
            let target: Vec<Point> = source.iter().map(|p| {
                let q = truth.apply_f64(p.map(f64::from));
                q.map(|x| x as f32)
            }).collect();
            // Exactness of the construction.
            for (p, q) in source.iter().zip(&target) {
                let e = truth.apply_f64(p.map(f64::from));
                for k in 0..3 { prop_assert_eq!(f64::from(q[k]), e[k]); }
            }
            let c = Correspondences::from_points(source, target).unwrap();
            let r = solve(&c, &params(0.1)).unwrap();
            prop_assert_eq!(r.num_inliers, n);
            for i in 0..3 {
                for j in 0..3 {
                    prop_assert!((r.target_from_source.rotation[i][j] - truth.rotation[i][j]).abs() < 1e-9);
                }
                prop_assert!((r.target_from_source.translation[i] - truth.translation[i]).abs() < 1e-9);
            }
        }

        #[test]
        fn swapping_source_and_target_inverts(seed in 0u64..10_000) {
            let (c, _) = noisy_problem(seed, 400, 0.15);
            let swapped = Correspondences::from_points(c.target.clone(), c.source.clone()).unwrap();
            let a = solve(&c, &params(0.1)).unwrap();
            let b = solve(&swapped, &params(0.1)).unwrap();
            let id = a.target_from_source * b.target_from_source;
            prop_assert!(id.angle_rad().to_degrees() < 0.05);
            prop_assert!(id.translation.iter().map(|x| x * x).sum::<f64>().sqrt() < 1e-3);
        }
    }

    /// `n` correspondences, a fraction `inlier_ratio` of them inliers with 1 cm noise.
    pub(crate) fn noisy_problem(seed: u64, n: usize, inlier_ratio: f64) -> (Correspondences, Transform) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let axis = [0, 1, 2].map(|_| rng.random_range(-1.0..1.0));
        let truth = Transform::from_axis_angle(axis, rng.random_range(0.0..3.1), [1.0, -2.0, 0.5]);
        let mut s = Vec::new();
        let mut t = Vec::new();
        for i in 0..n {
            let x: Point = [0, 1, 2].map(|_| rng.random_range(-3.0f32..3.0));
            if (i as f64) < inlier_ratio * n as f64 {
                let y = truth.apply(x).map(|v| v + rng.random_range(-0.01f32..0.01));
                s.push(x);
                t.push(y);
            } else {
                s.push(x);
                t.push([0, 1, 2].map(|_| rng.random_range(-3.0f32..3.0)));
            }
        }
        (Correspondences::from_points(s, t).unwrap(), truth)
    }

    #[test]
    fn top_k_matches_sorting() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        // 300: the heap path; 5000: the chunk-threshold path (ties galore: 20 distinct values); 800
        // with few positives: the sample falls short and the heap path runs.
        for (len, frac_positive) in [(300usize, 0.75f32), (5000, 0.75), (5000, 0.02), (800, 0.06)] {
            for _ in 0..20 {
                let row: Vec<f32> = (0..len)
                    .map(|_| {
                        if rng.random::<f32>() < frac_positive {
                            f32::from(rng.random_range(1u8..21)) / 20.0
                        } else {
                            -f32::from(rng.random_range(0u8..3))
                        }
                    })
                    .collect();
                let mut top = Vec::new();
                top_k(&row, 40, &mut top);
                let mut got: Vec<u32> = top.iter().map(|t| t.1).collect();
                got.sort_unstable();
                let mut want: Vec<u32> = (0..len as u32).filter(|&j| row[j as usize] > 0.0).collect();
                want.sort_by(|&a, &b| row[b as usize].total_cmp(&row[a as usize]).then(a.cmp(&b)));
                want.truncate(40);
                want.sort_unstable();
                assert_eq!(got, want, "len {len}, positive {frac_positive}");
            }
        }
    }

    #[test]
    fn top_k_by_threshold_is_the_same_at_every_level() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let row: Vec<f32> = (0..5003).map(|_| f32::from(rng.random_range(0u8..40)) / 20.0 - 0.5).collect();
        let mut want = Vec::new();
        top_k(&row, 40, &mut want);
        crate::simd::for_each_level("top_k_by_threshold", |level| {
            let mut got = Vec::new();
            top_k_by_threshold(level, &row, 40, &mut got);
            assert_eq!(got, want, "{level:?}");
        });
    }

    #[test]
    fn top_k_small_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let row: Vec<f32> = (0..300).map(|_| f32::from(rng.random_range(0u8..20)) / 10.0 - 0.5).collect();
            let mut top = Vec::new();
            top_k(&row, 40, &mut top);
            let mut got: Vec<u32> = top.iter().map(|t| t.1).collect();
            got.sort_unstable();
            let mut want: Vec<u32> = (0..300u32).filter(|&j| row[j as usize] > 0.0).collect();
            want.sort_by(|&a, &b| row[b as usize].total_cmp(&row[a as usize]).then(a.cmp(&b)));
            want.truncate(40);
            want.sort_unstable();
            assert_eq!(got, want);
        }
    }

    #[test]
    fn finds_pose_among_95_percent_outliers() {
        let (c, truth) = noisy_problem(7, 3000, 0.05);
        let r = solve(&c, &params(0.1)).unwrap();
        let e = r.target_from_source * truth.inverse();
        assert!(e.angle_rad().to_degrees() < 1.0, "{}", e.angle_rad().to_degrees());
        assert!(r.num_inliers >= 140);
    }
}
