//! Hypothesis verification: inlier counting under a transform, and degeneracy checks that keep a
//! solver from being confidently wrong on geometry that does not determine the pose.

use super::SolverResult;
use crate::cloud::{Correspondences, Point};
use crate::geometry::Transform;
use crate::geometry::eigen::sym_eigen3;
use crate::geometry::normals::centroid;
use crate::geometry::transform::{apply_f32, dist2};

/// Number of correspondences whose residual `||T x_i - y_i||` is below `tau_m`, and a truncated
/// score `sum_i max(0, 1 - r_i^2 / tau^2)` that breaks ties between equal counts in favour of the
/// tighter fit.
#[must_use]
pub fn count_inliers(c: &Correspondences, t: &Transform, tau_m: f64) -> (usize, f64) {
    let m = t.to_f32();
    let tau2 = (tau_m * tau_m) as f32;
    let mut count = 0usize;
    let mut score = 0.0f64;
    for (x, y) in c.source.iter().zip(&c.target) {
        let r2 = dist2(apply_f32(&m, *x), *y);
        if r2 < tau2 {
            count += 1;
            score += f64::from(1.0 - r2 / tau2);
        }
    }
    (count, score)
}

/// A consistency solver's result: its refined winner `t` with `count` inliers, the inlier mask,
/// and the runner-up and mirror counts among its `hypotheses` and `mirrors`.
pub(crate) fn consistency_result(
    c: &Correspondences,
    (t, count): (Transform, usize),
    hypotheses: &[Hypothesis],
    mirrors: &[[[f32; 4]; 3]],
    tau_m: f64,
) -> SolverResult {
    let mask = inlier_mask(c, &t, tau_m);
    let runner_up = runner_up_inliers(c, &mask, hypotheses, tau_m);
    let mirror = mirror_runner_up(c, &mask, mirrors, tau_m);
    SolverResult {
        target_from_source: t,
        num_inliers: count,
        inlier_mask: mask,
        num_hypotheses: hypotheses.len(),
        runner_up_inliers: runner_up,
        mirror_inliers: mirror,
    }
}

/// Per correspondence: residual below `tau_m`.
#[must_use]
pub fn inlier_mask(c: &Correspondences, t: &Transform, tau_m: f64) -> Vec<bool> {
    let m = t.to_f32();
    let tau2 = (tau_m * tau_m) as f32;
    c.source.iter().zip(&c.target).map(|(x, y)| dist2(apply_f32(&m, *x), *y) < tau2).collect()
}

/// One scored hypothesis of a solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypothesis {
    /// `target_from_source`.
    pub target_from_source: Transform,
    /// Correspondences with residual below the inlier threshold.
    pub num_inliers: usize,
    /// Truncated score `sum_i max(0, 1 - r_i^2 / tau^2)` (see [`count_inliers`]).
    pub score: f64,
}

impl Hypothesis {
    /// The winner: most inliers, ties to the higher truncated score, then to the earlier one.
    #[must_use]
    pub fn best(hypotheses: &[Self]) -> Option<Self> {
        let mut best: Option<Self> = None;
        for h in hypotheses {
            if best.is_none_or(|b| {
                h.num_inliers > b.num_inliers || (h.num_inliers == b.num_inliers && h.score > b.score)
            }) {
                best = Some(*h);
            }
        }
        best
    }
}

/// The most correspondences that any hypothesis explains among those the winner does not
/// (residual below `tau_m` under the hypothesis, outside `mask`, the winner's inliers); 0 if
/// none. This is the evidence for a second answer: near the chance level of the correspondence
/// set when the winner is right, and as large as the winner's support when the scene is
/// ambiguous (symmetric rooms, repeated structure) or the winner is itself a chance alignment.
#[must_use]
pub fn runner_up_inliers(c: &Correspondences, mask: &[bool], hypotheses: &[Hypothesis], tau_m: f64) -> usize {
    most_explained(c, mask, hypotheses, |h| h.target_from_source.to_f32(), tau_m)
}

/// The most correspondences outside `mask` that the 3 x 4 matrix `matrix(item)` of any of
/// `items` brings within `tau_m`; 0 if none.
fn most_explained<T: Sync>(
    c: &Correspondences,
    mask: &[bool],
    items: &[T],
    matrix: impl Fn(&T) -> [[f32; 4]; 3] + Sync,
    tau_m: f64,
) -> usize {
    use rayon::prelude::*;
    items.par_iter().map(|item| count_within(c, mask, false, &matrix(item), tau_m)).max().unwrap_or(0)
}

/// Correspondences whose `mask` entry is `in_mask` and whose residual under the 3 x 4 matrix `m`
/// is below `tau_m`.
fn count_within(c: &Correspondences, mask: &[bool], in_mask: bool, m: &[[f32; 4]; 3], tau_m: f64) -> usize {
    let tau2 = (tau_m * tau_m) as f32;
    c.source
        .iter()
        .zip(&c.target)
        .zip(mask)
        .filter(|((x, y), inlier)| **inlier == in_mask && dist2(apply_f32(m, **x), **y) < tau2)
        .count()
}

/// [`runner_up_inliers`] for reflections: the most correspondences that any of the improper
/// isometries `mirrors` (3 x 4 matrices from `solver::svd::weighted_reflection`) explains among
/// those outside `mask`; 0 if none.
#[must_use]
pub fn mirror_runner_up(c: &Correspondences, mask: &[bool], mirrors: &[[[f32; 4]; 3]], tau_m: f64) -> usize {
    most_explained(c, mask, mirrors, |m| *m, tau_m)
}

/// Whether a reflection explains the correspondences better than the rigid answer: the source is
/// then a mirror image of the target (a flipped axis in a file, a mirrored scan), which no rigid
/// motion matches, and the rigid winner only aligns the parts that happen to be symmetric (floors
/// and walls). `Some(reason)` when the reflection's support outside the winner's inliers,
/// [`SolverResult::mirror_inliers`], is larger than the winner's own: the reflection is then the
/// better explanation of the correspondences. Geometric descriptors (FPFH) are blind to
/// handedness, so a mirrored pair gets as many right-looking correspondences as a real one.
/// Not the runner-up ratio of [`verify`]: mirror-symmetric objects (the bunny, left against
/// right) give right answers a reflection that explains up to 0.86 of the winner's count.
#[must_use]
pub fn mirror_check(r: &SolverResult) -> Option<String> {
    (r.mirror_inliers > r.num_inliers).then(|| {
        format!(
            "mirror image: a reflection explains {} other correspondences, more than the best rigid pose's {}; no rigid motion maps a cloud onto its mirror image",
            r.mirror_inliers, r.num_inliers
        )
    })
}

/// Fewest of a cloud's points within the inlier threshold of one plane for [`flat_at_threshold`].
pub const FLAT_FRACTION: f64 = 0.95;

/// Why a cloud is a plane at the resolution of the inlier threshold, if it is: at least
/// [`FLAT_FRACTION`] of `points` within `tau_m` of their least-squares plane. Any pose that lays
/// one such cloud on the other's plane keeps every correspondence within `tau_m` across it, so
/// only the descriptors could fix the rotation about the normal and the translation along the
/// plane, and geometric descriptors of a plane are its noise: the best of many such poses
/// collects a chance count of inliers that no other check can tell from a right answer (a flat
/// floor with 4 cm noise: 25-32 of 5000, runner-up ratio 0.53). [`degeneracy`] catches planes
/// thinner than half a voxel; this one noisy planes.
#[must_use]
pub fn flat_at_threshold(points: &[Point], tau_m: f64) -> Option<String> {
    if points.len() < 3 {
        return None;
    }
    let (c, cov) = scatter(points);
    let normal = sym_eigen3(&cov).vectors[0];
    let near = points
        .iter()
        .filter(|p| {
            let d: f64 = (0..3).map(|k| (f64::from(p[k]) - c[k]) * normal[k]).sum();
            d.abs() < tau_m
        })
        .count();
    let fraction = near as f64 / points.len() as f64;
    (fraction >= FLAT_FRACTION).then(|| {
        format!(
            "{:.0} % of the points lie within the inlier threshold ({tau_m:.3} m) of one plane, so rotations about its normal and translations along it are not determined",
            100.0 * fraction
        )
    })
}

/// When a solver's answer is trusted (`verified`): the policy, in one place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifyPolicy {
    /// Fewest inlier correspondences.
    pub min_inliers: usize,
    /// Largest ratio of the runner-up's inliers (the most correspondences another hypothesis
    /// explains beyond the winner's, see [`runner_up_inliers`]) to the winner's: above it, the
    /// winner stands no clearer of the chance level than a second answer.
    pub max_runner_up_ratio: f64,
    /// Fewest correspondences the solver takes (for the message when there are fewer).
    pub min_correspondences: usize,
}

/// Whether `result` is trusted under `policy`, and if not, why: no result (too few
/// correspondences), too few inliers, a runner-up nearly as well supported (an ambiguous
/// scene), or inliers on a line (the rotation about it is free) or on a plane.
#[must_use]
pub fn verify(
    result: Option<&SolverResult>,
    corr: &Correspondences,
    tau_m: f64,
    policy: &VerifyPolicy,
) -> (bool, Option<String>) {
    let Some(r) = result else {
        return (
            false,
            Some(format!(
                "only {} correspondences; at least {} are needed",
                corr.len(),
                policy.min_correspondences
            )),
        );
    };
    if r.num_inliers < policy.min_inliers {
        return (
            false,
            Some(format!(
                "only {} inlier correspondences (at least {} needed)",
                r.num_inliers, policy.min_inliers
            )),
        );
    }
    let ratio = r.runner_up_inliers as f64 / r.num_inliers as f64;
    if ratio > policy.max_runner_up_ratio {
        return (
            false,
            Some(format!(
                "ambiguous: another pose explains {} other correspondences against the best one's {} (ratio {ratio:.2} > {:.2})",
                r.runner_up_inliers, r.num_inliers, policy.max_runner_up_ratio
            )),
        );
    }
    let support: Vec<Point> =
        corr.source.iter().zip(&r.inlier_mask).filter(|(_, m)| **m).map(|(p, _)| *p).collect();
    let spread = principal_spreads(&support);
    if spread[1] < tau_m {
        return (
            false,
            Some(format!(
                "the inlier correspondences lie on a line (spread {:.3} m), so the rotation about it is not determined",
                spread[1]
            )),
        );
    }
    if spread[0] < PLANAR_INLIERS_TAU * tau_m {
        return (
            false,
            Some(format!(
                "the inlier correspondences lie on a plane (thickness {:.3} m), where FPFH matches are arbitrary, so the pose within it is not determined",
                spread[0]
            )),
        );
    }
    (true, None)
}

/// Thickness (standard deviation across their best-fitting plane) below which the winner's
/// inliers count as lying on one plane, as a fraction of the inlier threshold. Points of one
/// plane all have the same FPFH, so their matches are arbitrary and agree on a pose within the
/// plane only by chance. Right answers on the visible sets have thickness 0.45 tau and more;
/// the one wrong answer this refuses, 0.06 tau.
pub const PLANAR_INLIERS_TAU: f64 = 0.25;

/// Fewest of the solver's inlier correspondences, as a fraction of them, that a refined pose
/// must still explain (residual below the threshold) for a verified answer to stay verified.
pub const REFINED_KEEP_INLIERS: f64 = 0.5;

/// Why the refined pose `refined` does not stand on the evidence that verified `result`, if it
/// does not: it explains fewer than [`REFINED_KEEP_INLIERS`] of the solver's inlier
/// correspondences. A right answer's refinement keeps most of them (0.58 at the least on the
/// visible sets, 0.8 on real pairs); dense ICP that leaves them has found geometry that
/// disagrees with the correspondences (an alias, or a slide along a partial overlap).
#[must_use]
pub fn refinement_leaves_evidence(
    corr: &Correspondences,
    result: &SolverResult,
    refined: &Transform,
    tau_m: f64,
) -> Option<String> {
    let kept = count_within(corr, &result.inlier_mask, true, &refined.to_f32(), tau_m);
    let n = result.num_inliers;
    (n > 0 && (kept as f64) < REFINED_KEEP_INLIERS * n as f64).then(|| {
        format!(
            "refinement left the correspondences: the refined pose explains {kept} of the solver's {n} inliers (fewer than {REFINED_KEEP_INLIERS}); the solver's pose is reported"
        )
    })
}

/// The centroid of `points` and their scatter matrix about it (sums of outer products, upper
/// triangle filled).
fn scatter(points: &[Point]) -> ([f64; 3], [[f64; 3]; 3]) {
    let c = centroid(points);
    let mut cov = [[0.0f64; 3]; 3];
    for p in points {
        let d = [f64::from(p[0]) - c[0], f64::from(p[1]) - c[1], f64::from(p[2]) - c[2]];
        for r in 0..3 {
            for k in r..3 {
                cov[r][k] += d[r] * d[k];
            }
        }
    }
    (c, cov)
}

/// Standard deviations of `points` along their principal axes, ascending, in metres.
#[must_use]
pub fn principal_spreads(points: &[Point]) -> [f64; 3] {
    if points.len() < 2 {
        return [0.0; 3];
    }
    let (_, mut cov) = scatter(points);
    let n = points.len() as f64;
    for row in &mut cov {
        for v in row.iter_mut() {
            *v /= n;
        }
    }
    sym_eigen3(&cov).values.map(|v| v.max(0.0).sqrt())
}

/// Why a cloud's geometry cannot determine a rigid pose, if it cannot: all points within
/// `tolerance_m` of one point, of a line, or of a plane.
#[must_use]
pub fn degeneracy(points: &[Point], tolerance_m: f64) -> Option<String> {
    let s = principal_spreads(points);
    if s[2] < tolerance_m {
        Some(format!("all points lie within {:.3} m of a single point", s[2]))
    } else if s[1] < tolerance_m {
        Some(format!("the points lie on a line (spread {:.3} m across it)", s[1]))
    } else if s[0] < tolerance_m {
        Some(format!(
            "the points lie on a plane (thickness {:.3} m), so rotations and translations within it are not determined",
            s[0]
        ))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A verified answer whose refinement moves off its inlier correspondences is no longer
    /// trusted; one that stays on them (or moves within the threshold) is.
    #[test]
    fn refinement_that_leaves_the_inliers_is_refused() {
        let source: Vec<Point> = (0..100)
            .map(|i| [(i % 10) as f32 * 0.3, (i / 10) as f32 * 0.3, ((i * 7) % 5) as f32 * 0.2])
            .collect();
        let corr = Correspondences::from_points(source.clone(), source).unwrap();
        let mask: Vec<bool> = (0..100).map(|i| i < 60).collect();
        let result = SolverResult {
            target_from_source: Transform::IDENTITY,
            num_inliers: 60,
            inlier_mask: mask,
            num_hypotheses: 1,
            runner_up_inliers: 0,
            mirror_inliers: 0,
        };
        let tau = 0.1;
        assert!(refinement_leaves_evidence(&corr, &result, &Transform::IDENTITY, tau).is_none());
        let nudged = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.0, [0.05, 0.0, 0.0]);
        assert!(refinement_leaves_evidence(&corr, &result, &nudged, tau).is_none());
        let slid = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.3, [0.2, 0.0, 0.0]);
        let why = refinement_leaves_evidence(&corr, &result, &slid, tau).unwrap();
        assert!(why.contains("of the solver's 60 inliers"), "{why}");
    }

    /// Inliers on one plane (2 mm thick at a 10 cm threshold) do not verify; the same number
    /// spread through a volume do.
    #[test]
    fn planar_inliers_are_refused() {
        let policy = VerifyPolicy { min_inliers: 12, max_runner_up_ratio: 0.65, min_correspondences: 16 };
        let grid = |thickness: f32| -> Vec<Point> {
            (0..125)
                .map(|i| {
                    let (a, b, c) = ((i % 5) as f32, ((i / 5) % 5) as f32, (i / 25) as f32);
                    [a * 0.4, b * 0.4, (c - 2.0) * thickness]
                })
                .collect()
        };
        for (thickness, trusted) in [(0.001f32, false), (0.2, true)] {
            let points = grid(thickness);
            let corr = Correspondences::from_points(points.clone(), points).unwrap();
            let result = SolverResult {
                target_from_source: Transform::IDENTITY,
                num_inliers: corr.len(),
                inlier_mask: vec![true; corr.len()],
                num_hypotheses: 1,
                runner_up_inliers: 0,
                mirror_inliers: 0,
            };
            let (verified, reason) = verify(Some(&result), &corr, 0.1, &policy);
            assert_eq!(verified, trusted, "{thickness}: {reason:?}");
            if !trusted {
                assert!(reason.unwrap().contains("on a plane"));
            }
        }
    }

    #[test]
    fn detects_point_line_plane() {
        let point = vec![[1.0f32, 2.0, 3.0]; 10];
        assert!(degeneracy(&point, 0.01).unwrap().contains("single point"));
        let line: Vec<Point> = (0..100).map(|i| [i as f32 * 0.1, 0.0, 0.0]).collect();
        assert!(degeneracy(&line, 0.01).unwrap().contains("line"));
        let plane: Vec<Point> =
            (0..100).map(|i| [(i % 10) as f32 * 0.1, (i / 10) as f32 * 0.1, 0.0]).collect();
        assert!(degeneracy(&plane, 0.01).unwrap().contains("plane"));
        let cube: Vec<Point> = (0..1000)
            .map(|i| [(i % 10) as f32 * 0.1, ((i / 10) % 10) as f32 * 0.1, (i / 100) as f32 * 0.1])
            .collect();
        assert!(degeneracy(&cube, 0.01).is_none());
    }

    /// A 4 x 4 m floor with a height of `noise_m` times a deterministic value in [-1, 1].
    fn floor(noise_m: f32) -> Vec<Point> {
        (0..6400)
            .map(|i| {
                let wobble = ((i * 7919 % 1000) as f32 / 500.0) - 1.0;
                [(i % 80) as f32 * 0.05, (i / 80) as f32 * 0.05, noise_m * wobble]
            })
            .collect()
    }

    #[test]
    fn a_noisy_floor_is_flat_at_the_threshold_and_a_box_is_not() {
        // Half a voxel (degeneracy's tolerance at tau = 0.1 m) misses it; the threshold does not.
        let noisy = floor(0.06);
        assert!(degeneracy(&noisy, 0.025).is_none());
        assert!(flat_at_threshold(&noisy, 0.1).unwrap().contains("within the inlier threshold (0.100 m)"));
        // Thicker than the threshold: not flat.
        assert!(flat_at_threshold(&floor(0.3), 0.1).is_none());
        // A floor with a wall: 20 % of the points 1-2 m off the floor's plane.
        let mut room = floor(0.06);
        room.extend((0..1600).map(|i| [(i % 80) as f32 * 0.05, 0.0, 1.0 + (i / 80) as f32 * 0.05]));
        assert!(flat_at_threshold(&room, 0.1).is_none());
        assert!(flat_at_threshold(&[[0.0; 3]; 2], 0.1).is_none());
    }

    fn result(num_inliers: usize, mirror_inliers: usize) -> SolverResult {
        SolverResult {
            target_from_source: Transform::IDENTITY,
            num_inliers,
            inlier_mask: Vec::new(),
            num_hypotheses: 1,
            runner_up_inliers: 0,
            mirror_inliers,
        }
    }

    #[test]
    fn mirror_check_refuses_a_better_supported_reflection_only() {
        assert!(mirror_check(&result(700, 1900)).unwrap().starts_with("mirror image"));
        assert!(mirror_check(&result(100, 101)).is_some());
        assert!(mirror_check(&result(175, 150)).is_none());
        assert!(mirror_check(&result(100, 100)).is_none());
        assert!(mirror_check(&result(0, 0)).is_none());
    }

    #[test]
    fn mirror_runner_up_counts_outside_the_mask_only() {
        // Correspondences: y = mirror(x); the first half marked as the winner's.
        let src: Vec<Point> = (0..10).map(|i| [i as f32, (i * i) as f32 * 0.1, 1.0]).collect();
        let tgt: Vec<Point> = src.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let c = Correspondences::from_points(src, tgt).unwrap();
        let mask: Vec<bool> = (0..10).map(|i| i < 5).collect();
        let flip = [[-1.0f32, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]];
        let identity = Transform::IDENTITY.to_f32();
        assert_eq!(mirror_runner_up(&c, &mask, &[identity, flip], 0.01), 5);
        assert_eq!(mirror_runner_up(&c, &mask, &[], 0.01), 0);
    }
}
