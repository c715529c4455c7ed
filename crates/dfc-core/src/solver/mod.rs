//! Robust estimators of a rigid transform from putative correspondences, most of them wrong.
//!
//! - [`consistency`]: the learning-free solver with the shape of the DFC back end: seeds scored by
//!   spatial compatibility, non-maximum suppression, one local consistency matrix per seed, its
//!   principal vector as weights, a weighted SVD per seed, verification, refinement.
//! - [`sc2`]: the second-order variant for low-overlap pairs: hard compatibility as bit rows,
//!   seeds and local sets ranked by shared compatible correspondences (SC2-PCR's measure).
//! - [`ransac`]: RANSAC on correspondences, the classic baseline.
//! - [`svd`]: weighted Procrustes, shared by both.
//! - [`verify`]: inlier counting and degeneracy checks.

pub mod compatibility;
pub mod consistency;
pub mod dfm;
pub mod ransac;
pub mod sc2;
pub mod svd;
pub mod verify;

use crate::geometry::Transform;

/// What a solver returns: its best transform and how well it is supported.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverResult {
    /// The best hypothesis, `target_from_source`.
    pub target_from_source: Transform,
    /// Correspondences with residual below the inlier threshold under that transform.
    pub num_inliers: usize,
    /// Per correspondence: whether it is an inlier.
    pub inlier_mask: Vec<bool>,
    /// Hypotheses that were scored.
    pub num_hypotheses: usize,
    /// The most correspondences another hypothesis explains among those the winner does not
    /// (see `solver::verify::runner_up_inliers`; 0 from RANSAC, which keeps no hypotheses, until
    /// the pipeline's second opinion, `verify.second_opinion`, adds sc2's).
    pub runner_up_inliers: usize,
    /// The most correspondences a reflection (an improper isometry fitted to one of the solver's
    /// local sets, see `solver::svd::weighted_reflection`) explains among those the winner does
    /// not: large when the source is a mirror image of the target (`solver::verify::mirror_check`);
    /// 0 from solvers that keep no local sets (RANSAC) until the pipeline's second opinion.
    pub mirror_inliers: usize,
}
