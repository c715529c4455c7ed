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

    // Seeds x all similarities as one matrix product (faer, blocked: compute-bound, where a dot
    // product per pair streams the whole feature matrix once per seed).
    let all = faer::MatRef::from_row_major_slice(features, n, dim);
    let fs = faer::Mat::<f32>::from_fn(seeds.len(), dim, |r, c| features[seeds[r] as usize * dim + c]);
    let mut sims = faer::Mat::<f32>::zeros(seeds.len(), n);
    faer::linalg::matmul::matmul(
        sims.as_mut(),
        faer::Accum::Replace,
        fs.as_ref(),
        all.transpose(),
        1.0f32,
        faer::Par::Seq,
    );

    type PerSeed = (Vec<u32>, Vec<f64>, Option<Transform>, usize, f64);
    let per_seed: Vec<PerSeed> = seeds
        .par_iter()
        .enumerate()
        .map_init(
            || (vec![0.0f32; n], Vec::with_capacity(k + 1)),
            |(sim, top), (r, &s)| {
                for (j, out) in sim.iter_mut().enumerate() {
                    // dot + 2 > 0 keeps top_k's "positive values only" rule out of the way.
                    *out = sims[(r, j)] + 2.0;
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
