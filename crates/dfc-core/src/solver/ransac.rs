//! RANSAC on correspondences, the classic baseline (as `Open3D`'s
//! `registration_ransac_based_on_feature_matching`): sample three correspondences, reject the
//! sample unless its edge lengths agree within a ratio, fit by Procrustes, count inliers; stop at
//! `max_iterations` or when `confidence` says another all-inlier sample is unlikely to be missed.
//!
//! Deterministic whatever the thread count: iterations are drawn in fixed chunks, chunk `c`
//! from a `ChaCha8` stream `c` of the seed, and chunks are evaluated in batches of fixed size; the
//! best hypothesis wins by (inliers, score, lowest iteration number).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::SolverResult;
use super::svd::weighted_procrustes;
use super::verify::{count_inliers, inlier_mask};
use crate::cloud::Correspondences;
use crate::geometry::Transform;
use crate::geometry::transform::dist2;

/// Parameters of RANSAC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Upper bound on samples drawn.
    pub max_iterations: usize,
    /// Stop early once the probability of having drawn an all-inlier sample reaches this.
    pub confidence: f64,
    /// Edge-length similarity a sample needs (ratio of shorter to longer, 0.9 in `Open3D`).
    pub edge_ratio: f64,
    /// Inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Seed of the sampler.
    pub seed: u64,
}

/// The best hypothesis so far: (inlier count, score, iteration, transform).
type Best = Option<(usize, f64, usize, Transform)>;

const CHUNK: usize = 1024;
const CHUNKS_PER_BATCH: usize = 16;

/// Runs RANSAC. `None` for fewer than three correspondences.
#[must_use]
pub fn solve(c: &Correspondences, p: &RansacParams) -> Option<SolverResult> {
    let n = c.len();
    if n < 3 {
        return None;
    }
    let ratio2 = (p.edge_ratio * p.edge_ratio) as f32;
    let mut best: Best = None;
    let mut needed = p.max_iterations;
    let mut scored = 0usize;
    let mut chunk = 0usize;
    while chunk * CHUNK < needed.min(p.max_iterations) {
        let batch: Vec<usize> =
            (chunk..chunk + CHUNKS_PER_BATCH).filter(|&b| b * CHUNK < p.max_iterations).collect();
        chunk += CHUNKS_PER_BATCH;
        let results: Vec<(Best, usize)> = batch
            .par_iter()
            .map(|&b| {
                let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
                rng.set_stream(b as u64);
                let mut local: Best = None;
                let mut evaluated = 0usize;
                let end = ((b + 1) * CHUNK).min(p.max_iterations);
                for it in (b * CHUNK)..end {
                    let i = rng.random_range(0..n);
                    let j = rng.random_range(0..n);
                    let k = rng.random_range(0..n);
                    if i == j || j == k || i == k {
                        continue;
                    }
                    let ok = [(i, j), (j, k), (i, k)].iter().all(|&(a, b)| {
                        let ds = dist2(c.source[a], c.source[b]);
                        let dt = dist2(c.target[a], c.target[b]);
                        let (lo, hi) = if ds < dt { (ds, dt) } else { (dt, ds) };
                        hi > 0.0 && lo >= ratio2 * hi
                    });
                    if !ok {
                        continue;
                    }
                    let Some(t) =
                        weighted_procrustes(&c.source, &c.target, &[i as u32, j as u32, k as u32], &[1.0; 3])
                    else {
                        continue;
                    };
                    evaluated += 1;
                    let (count, score) = count_inliers(c, &t, p.inlier_threshold_m);
                    let better = local.as_ref().is_none_or(|l| count > l.0 || (count == l.0 && score > l.1));
                    if better {
                        local = Some((count, score, it, t));
                    }
                }
                (local, evaluated)
            })
            .collect();
        for (r, e) in results {
            scored += e;
            if let Some(r) = r {
                let better = best
                    .as_ref()
                    .is_none_or(|b| r.0 > b.0 || (r.0 == b.0 && (r.1 > b.1 || (r.1 == b.1 && r.2 < b.2))));
                if better {
                    best = Some(r);
                }
            }
        }
        if let Some(b) = &best {
            let w = b.0 as f64 / n as f64;
            let all_inlier = w * w * w;
            if all_inlier >= 1.0 {
                break;
            }
            if all_inlier > 0.0 {
                let k = ((1.0 - p.confidence).ln() / (1.0 - all_inlier).ln()).ceil();
                if k.is_finite() && k >= 0.0 {
                    needed = (k as usize).max(1);
                }
            }
        }
    }
    let (count, _, _, t) = best?;
    Some(SolverResult {
        target_from_source: t,
        num_inliers: count,
        inlier_mask: inlier_mask(c, &t, p.inlier_threshold_m),
        num_hypotheses: scored,
        runner_up_inliers: 0,
        mirror_inliers: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::consistency::tests::noisy_problem;

    #[test]
    fn finds_pose_and_is_deterministic() {
        let (c, truth) = noisy_problem(3, 1000, 0.3);
        let p = RansacParams {
            max_iterations: 20_000,
            confidence: 0.999,
            edge_ratio: 0.9,
            inlier_threshold_m: 0.1,
            seed: 1,
        };
        let a = solve(&c, &p).unwrap();
        let e = a.target_from_source * truth.inverse();
        assert!(e.angle_rad().to_degrees() < 2.0);
        let b = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| solve(&c, &p).unwrap());
        assert_eq!(a, b);
    }
}
