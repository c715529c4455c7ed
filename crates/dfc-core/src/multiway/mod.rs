//! Multiway registration: many fragments of one scene in, one pose per fragment
//! (`world_from_fragment`, the first fragment's frame as the world) out.
//!
//! The steps, in order ([`register_multiway`]):
//!
//! 1. Every fragment is described once ([`Registrar::describe`]: downsampling, normals, FPFH),
//!    all with one voxel size.
//! 2. Every pair is registered ([`Registrar::register_described`], the solver's pose without
//!    ICP: step 6 refines the edges that are kept), in parallel across pairs.
//! 3. **Which edges to trust.** Only pairs that pass dfc's own verification become edges; there
//!    is no privileged "odometry" edge (a wrong consecutive pair is as likely as a wrong loop
//!    closure, and a trusted wrong edge cannot be pruned later). Then cycle consistency: for every
//!    triangle of edges, the composed transform must bring the third fragment's points back to
//!    within [`crate::config::MultiwayConfig::triangle_tolerance_taus`] inlier thresholds (RMS); the edge that
//!    most triangles contradict, and fewer confirm, is dropped, one at a time, until no edge is
//!    contradicted by more triangles than confirm it.
//! 4. Initial poses from the maximum spanning tree of the remaining edges (weight: inlier
//!    correspondences), rooted at the first fragment.
//! 5. The robust pose graph ([`pose_graph::optimize`], line process on every edge), the edges
//!    whose weight falls below [`crate::config::MultiwayConfig::prune_weight`] removed, and a second optimisation
//!    on the rest.
//!
//! Fragments that no trusted edge connects to the first one are reported unregistered; each is
//! still placed, as a guess, through its best-supported untrusted pair to a placed fragment.

pub mod pose_graph;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cloud::PointCloud;
use crate::config::MultiwayConfig;
use crate::error::{Error, Result};
use crate::geometry::{PointIndex, Transform};
use crate::pipeline::{Described, IcpWhen, Registrar, Search};
use crate::refine::icp;
use pose_graph::{Edge, information_matrix, optimize};

/// What became of a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EdgeStatus {
    /// Pairwise registration did not verify it: not an edge.
    Unverified,
    /// Dropped by the cycle-consistency test.
    Inconsistent,
    /// Pruned by the pose graph's line process.
    Pruned,
    /// An edge of the final pose graph.
    Kept,
}

/// One registered pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeReport {
    /// Index of the target fragment (the lower one).
    pub target: usize,
    /// Index of the source fragment.
    pub source: usize,
    /// The pairwise `target_from_source`.
    pub target_from_source: Transform,
    /// Whether the pairwise registration verified.
    pub verified: bool,
    /// Why it did not.
    pub reason: Option<String>,
    /// Inlier correspondences of the pairwise registration.
    pub num_inliers: usize,
    /// Its fitness.
    pub fitness: f64,
    /// What the multiway stages made of it.
    pub status: EdgeStatus,
    /// Its final line-process weight (`None` if it was not in the pose graph).
    pub weight: Option<f64>,
}

/// Wall time of each multiway stage, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MultiwayTimings {
    /// Describing every fragment.
    pub describe_ms: f64,
    /// Registering every pair.
    pub pairwise_ms: f64,
    /// Edge selection (the triangle test), information matrices and the pose graph.
    pub graph_ms: f64,
    /// Of `graph_ms`, the two Levenberg-Marquardt optimisations alone.
    #[serde(default)]
    pub optimize_ms: f64,
    /// The final refinement (its ICP and its optimisation).
    pub refine_ms: f64,
    /// Everything.
    pub total_ms: f64,
}

/// The result of a multiway registration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Multiway {
    /// Per fragment: `world_from_fragment` (the identity for the first, and for a fragment that
    /// no pair reaches).
    pub world_from_fragment: Vec<Transform>,
    /// Per fragment: whether trusted edges connect it to the first fragment.
    pub registered: Vec<bool>,
    /// Per fragment not registered: whether its pose is a guess, chained from the best-supported
    /// untrusted pair to a placed fragment (better than nothing for a map; not to be trusted).
    pub guessed: Vec<bool>,
    /// Every pair tried.
    pub edges: Vec<EdgeReport>,
    /// The voxel size used, metres.
    pub voxel_size_m: f64,
    /// The inlier threshold tau, metres.
    pub inlier_threshold_m: f64,
    /// Levenberg-Marquardt iterations, both optimisations.
    pub graph_iterations: usize,
    /// Wall times.
    pub timings: MultiwayTimings,
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// RMS displacement of `points` under `t`.
fn rms_motion(points: &[crate::cloud::Point], t: &Transform) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let sse: f64 = points
        .iter()
        .map(|p| {
            let q = t.apply(*p);
            (0..3).map(|k| f64::from(q[k] - p[k]).powi(2)).sum::<f64>()
        })
        .sum();
    (sse / points.len() as f64).sqrt()
}

/// At most `n` points of `points`, evenly strided.
fn sample(points: &[crate::cloud::Point], n: usize) -> Vec<crate::cloud::Point> {
    let step = points.len().div_ceil(n.max(1)).max(1);
    points.iter().step_by(step).copied().collect()
}

/// Indices of the trusted edges after the cycle-consistency test (see the module doc). Every
/// triangle is judged once (a triangle's verdict depends only on its three measurements); dropping
/// an edge then only takes its triangles out of the other two edges' counts.
fn consistent_edges(
    candidates: &[usize],
    reports: &[EdgeReport],
    samples: &[Vec<crate::cloud::Point>],
    tolerance_m: f64,
) -> Vec<usize> {
    let by_pair: BTreeMap<(usize, usize), usize> =
        candidates.iter().map(|&k| ((reports[k].target, reports[k].source), k)).collect();
    // a_from_b for any pair with an edge.
    let rel = |a: usize, b: usize| -> Option<Transform> {
        if a < b {
            by_pair.get(&(a, b)).map(|&k| reports[k].target_from_source)
        } else {
            by_pair.get(&(b, a)).map(|&k| reports[k].target_from_source.inverse())
        }
    };
    let nodes: Vec<usize> = {
        let mut v: Vec<usize> = by_pair.keys().flat_map(|&(a, b)| [a, b]).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let pairs: Vec<((usize, usize), usize)> = by_pair.iter().map(|(&p, &k)| (p, k)).collect();
    // Every triangle a < b < c once, from its edge (a, b): its three edges and whether it closes.
    let triangles: Vec<([usize; 3], bool)> = pairs
        .par_iter()
        .flat_map_iter(|&((a, b), kab)| {
            let (rel, by_pair) = (&rel, &by_pair);
            nodes.iter().filter(move |&&c| c > b).filter_map(move |&c| {
                let (ab, bc, ac) = (rel(a, b)?, rel(b, c)?, rel(a, c)?);
                // c_from_c: the identity when the three agree.
                let loop_t = ac.inverse() * ab * bc;
                let ok = rms_motion(&samples[c], &loop_t) <= tolerance_m;
                Some(([kab, by_pair[&(b, c)], by_pair[&(a, c)]], ok))
            })
        })
        .collect();
    let mut score: BTreeMap<usize, (usize, usize)> = candidates.iter().map(|&k| (k, (0, 0))).collect();
    let mut of_edge: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (t, (edges, ok)) in triangles.iter().enumerate() {
        for k in edges {
            let s = score.get_mut(k).expect("a triangle's edges are candidates");
            if *ok {
                s.0 += 1;
            } else {
                s.1 += 1;
            }
            of_edge.entry(*k).or_default().push(t);
        }
    }
    let mut live_triangle = vec![true; triangles.len()];
    loop {
        // The most contradicted edge (ties: fewer inliers, then the later pair).
        let worst = score
            .iter()
            .filter(|(_, (good, bad))| bad > good)
            .max_by(|x, y| {
                let dx = x.1.1 as i64 - x.1.0 as i64;
                let dy = y.1.1 as i64 - y.1.0 as i64;
                dx.cmp(&dy).then(reports[*y.0].num_inliers.cmp(&reports[*x.0].num_inliers)).then(x.0.cmp(y.0))
            })
            .map(|(&k, _)| k);
        let Some(k) = worst else { break };
        score.remove(&k);
        for &t in of_edge.get(&k).map_or(&[][..], Vec::as_slice) {
            if !std::mem::replace(&mut live_triangle[t], false) {
                continue;
            }
            let (edges, ok) = &triangles[t];
            for other in edges.iter().filter(|&&e| e != k) {
                if let Some(s) = score.get_mut(other) {
                    if *ok {
                        s.0 -= 1;
                    } else {
                        s.1 -= 1;
                    }
                }
            }
        }
    }
    score.into_keys().collect()
}

/// Fragments reachable from fragment 0 over `edges`.
fn reachable(n: usize, edges: &[(usize, usize)]) -> Vec<bool> {
    let mut seen = vec![false; n];
    if n == 0 {
        return seen;
    }
    seen[0] = true;
    let mut stack = vec![0];
    while let Some(u) = stack.pop() {
        for &(a, b) in edges {
            for (x, y) in [(a, b), (b, a)] {
                if x == u && !seen[y] {
                    seen[y] = true;
                    stack.push(y);
                }
            }
        }
    }
    seen
}

/// Initial poses from the maximum spanning tree (by inlier count) over `edges`, from fragment 0.
fn spanning_tree_poses(n: usize, edges: &[usize], reports: &[EdgeReport]) -> Vec<Transform> {
    let mut poses = vec![Transform::IDENTITY; n];
    let mut done = vec![false; n];
    if n == 0 {
        return poses;
    }
    done[0] = true;
    loop {
        // The heaviest edge from the tree to a new fragment (ties: the earlier edge).
        let mut best: Option<(usize, usize)> = None;
        for &k in edges {
            let e = &reports[k];
            if done[e.target] != done[e.source]
                && best.is_none_or(|(b, _)| e.num_inliers > reports[b].num_inliers)
            {
                best = Some((k, 0));
            }
        }
        let Some((k, _)) = best else { break };
        let e = &reports[k];
        if done[e.target] {
            poses[e.source] = poses[e.target] * e.target_from_source;
            done[e.source] = true;
        } else {
            poses[e.target] = poses[e.source] * e.target_from_source.inverse();
            done[e.target] = true;
        }
    }
    poses
}

/// Places the fragments the graph did not register through their best-supported pair (most
/// inlier correspondences, trusted or not) to a fragment already placed, repeatedly; returns which
/// were placed that way. Fragments no pair reaches stay at the identity.
fn place_unregistered(poses: &mut [Transform], registered: &[bool], reports: &[EdgeReport]) -> Vec<bool> {
    let n = poses.len();
    let mut placed = registered.to_vec();
    let mut guessed = vec![false; n];
    for (p, &ok) in poses.iter_mut().zip(registered) {
        if !ok {
            *p = Transform::IDENTITY;
        }
    }
    loop {
        // The best-supported pair from a placed fragment to one that is not (ties: the earlier pair).
        let mut best: Option<&EdgeReport> = None;
        for e in reports {
            if placed[e.target] != placed[e.source]
                && e.num_inliers > 0
                && best.is_none_or(|b| e.num_inliers > b.num_inliers)
            {
                best = Some(e);
            }
        }
        let Some(e) = best else { break };
        let (new, pose) = if placed[e.target] {
            (e.source, poses[e.target] * e.target_from_source)
        } else {
            (e.target, poses[e.source] * e.target_from_source.inverse())
        };
        poses[new] = pose;
        placed[new] = true;
        guessed[new] = true;
    }
    guessed
}

/// Source points the final refinement's ICP moves, at most (a cap for dense scans: with 10000,
/// seq20's ATE went from 0.77 to 0.92 cm).
const REFINE_SOURCE_POINTS: usize = 50_000;

/// The final refinement (step 6 of the module doc): returns the optimiser's iterations.
#[allow(clippy::too_many_arguments)]
fn refine_edges(
    registrar: &Registrar,
    clouds: &[PointCloud],
    fine_voxel_m: f64,
    params: &MultiwayConfig,
    kept: &[usize],
    reports: &[EdgeReport],
    tau: f64,
    poses: &mut [Transform],
) -> Result<usize> {
    let cfg = registrar.config();
    let mut used = vec![false; clouds.len()];
    for &k in kept {
        used[reports[k].target] = true;
        used[reports[k].source] = true;
    }
    let fine: Vec<Option<(PointCloud, PointIndex)>> = clouds
        .par_iter()
        .zip(&used)
        .map(|(c, &u)| {
            if !u {
                return Ok(None);
            }
            let (d, index, _) = registrar.downsample_with_normals(c, fine_voxel_m)?;
            Ok(Some((d, index)))
        })
        .collect::<Result<_>>()?;
    let icp_params = cfg.refine.params(fine_voxel_m);
    let edges: Vec<Edge> = kept
        .par_iter()
        .map(|&k| {
            let (i, j) = (reports[k].target, reports[k].source);
            let (Some((tgt, ti)), Some((src, si))) = (&fine[i], &fine[j]) else {
                unreachable!("both fragments of a kept edge are refined")
            };
            let initial = poses[i].inverse() * poses[j];
            // Point-to-plane ICP needs the target's density, not the source's: an evenly strided
            // subset of the source keeps its cost bounded on dense fragments.
            let moving = sample(&src.points, REFINE_SOURCE_POINTS);
            let r = icp(&moving, &tgt.points, tgt.normals.as_deref(), ti, &initial, &icp_params);
            let information = information_matrix(
                si,
                &tgt.points,
                &r.target_from_source,
                params.information_distance_voxels * fine_voxel_m,
            );
            Edge { target: i, source: j, target_from_source: r.target_from_source, information }
        })
        .collect();
    let mean_points = edges.iter().map(|e| e.information[5][5]).sum::<f64>() / edges.len() as f64;
    let mu = (params.line_process_taus * tau).powi(2) * mean_points;
    Ok(optimize(poses, &edges, 0, mu, params.max_iterations).iterations)
}

/// Registers `clouds` (at least two) into the frame of the first, with the registrar's settings
/// (its `multiway` section for the stages after the pairs); `names` label them in errors.
/// `progress(done, total)` is called as pairs finish. The two halves: [`register_pairs`], then
/// [`build_map`].
///
/// # Errors
/// [`Error::InvalidInput`] for fewer than two clouds or a cloud the pipeline refuses (named);
/// method `dfc`: the model cannot be loaded or run.
pub fn register_multiway(
    registrar: &Registrar,
    clouds: &[PointCloud],
    names: &[String],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Multiway> {
    let t0 = Instant::now();
    // Far from zero, every fragment moves (in f64) to one working frame near zero first.
    let origin = clouds
        .first()
        .map_or([0.0; 3], |first| crate::pipeline::working_origin(first, &clouds.iter().collect::<Vec<_>>()));
    let moved: Vec<PointCloud>;
    let clouds = if origin == [0.0; 3] {
        clouds
    } else {
        // Near zero as far as the stages below know (origin zero): the poses come back here.
        moved = clouds.iter().map(|c| PointCloud { origin_m: [0.0; 3], ..c.relative_to(origin) }).collect();
        &moved
    };
    let pairs = register_pairs(registrar, clouds, names, progress)?;
    let mut m = build_map(registrar, clouds, &pairs)?;
    if origin != [0.0; 3] {
        for w in &mut m.world_from_fragment {
            *w = w.from_relative(origin);
        }
        for e in &mut m.edges {
            e.target_from_source = e.target_from_source.from_relative(origin);
        }
    }
    m.timings.describe_ms = pairs.describe_ms;
    m.timings.pairwise_ms = pairs.pairwise_ms;
    m.timings.total_ms = ms(t0);
    Ok(m)
}

/// Every fragment described once and every pair registered: the input of [`build_map`].
#[derive(Debug)]
pub struct Pairs {
    /// The fragments, described with one voxel size.
    pub described: Vec<Described>,
    /// Every pair `(target, source)` with `target < source`, as registered (status
    /// `Unverified` or, for verified pairs, not yet decided).
    pub edges: Vec<EdgeReport>,
    /// The voxel size, metres.
    pub voxel_size_m: f64,
    /// The inlier threshold, metres.
    pub inlier_threshold_m: f64,
    /// Time describing the fragments, milliseconds.
    pub describe_ms: f64,
    /// Time registering the pairs, milliseconds.
    pub pairwise_ms: f64,
}

/// Steps 1 and 2 of the module doc: every fragment described, every pair registered.
///
/// # Errors
/// As [`register_multiway`].
pub fn register_pairs(
    registrar: &Registrar,
    clouds: &[PointCloud],
    names: &[String],
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Pairs> {
    let t0 = Instant::now();
    let n = clouds.len();
    if n < 2 {
        return Err(Error::InvalidInput(format!("multiway registration needs at least two clouds, got {n}")));
    }
    let label = |k: usize| names.get(k).cloned().unwrap_or_else(|| format!("fragment {k}"));
    let Some(largest) = clouds.iter().max_by_key(|c| c.len()) else {
        return Err(Error::InvalidInput("no clouds".into()));
    };
    let (voxel, _) = registrar.voxel_size(largest, largest)?;
    let described: Vec<Described> = clouds
        .par_iter()
        .enumerate()
        .map(|(k, c)| registrar.describe(c, voxel, &label(k)))
        .collect::<Result<_>>()?;
    let describe_ms = ms(t0);

    let t = Instant::now();
    let search = if registrar.config().multiway.wide_search { Search::Configured } else { Search::FirstOnly };
    let pairs: Vec<(usize, usize)> = (0..n).flat_map(|i| (i + 1..n).map(move |j| (i, j))).collect();
    let done = AtomicUsize::new(0);
    let edges: Vec<EdgeReport> = pairs
        .par_iter()
        .map(|&(i, j)| {
            let r = registrar.register_described(&described[j], &described[i], IcpWhen::Never, search);
            progress(done.fetch_add(1, Ordering::Relaxed) + 1, pairs.len());
            r.map(|r| EdgeReport {
                target: i,
                source: j,
                target_from_source: r.target_from_source,
                verified: r.verified,
                reason: r.reason,
                num_inliers: r.num_inliers,
                fitness: r.fitness,
                status: if r.verified { EdgeStatus::Inconsistent } else { EdgeStatus::Unverified },
                weight: None,
            })
        })
        .collect::<Result<_>>()?;
    Ok(Pairs {
        described,
        edges,
        voxel_size_m: voxel,
        inlier_threshold_m: registrar.inlier_threshold(voxel),
        describe_ms,
        pairwise_ms: ms(t),
    })
}

/// Steps 3 to 6 of the module doc, from registered pairs: the edges to trust, the pose graph and
/// the final refinement. `clouds` are the fragments as [`register_pairs`] received them.
///
/// # Errors
/// [`Error::InvalidInput`] if the refinement cannot downsample a fragment.
pub fn build_map(registrar: &Registrar, clouds: &[PointCloud], pairs: &Pairs) -> Result<Multiway> {
    let t = Instant::now();
    let params = &registrar.config().multiway;
    let n = clouds.len();
    let (described, voxel, tau) = (&pairs.described, pairs.voxel_size_m, pairs.inlier_threshold_m);
    let mut reports = pairs.edges.clone();
    let samples: Vec<_> = described.iter().map(|d| sample(&d.cloud.points, 500)).collect();
    let verified: Vec<usize> = (0..reports.len()).filter(|&k| reports[k].verified).collect();
    let mut trusted = consistent_edges(&verified, &reports, &samples, params.triangle_tolerance_taus * tau);
    trusted.sort_unstable();

    let mut poses = spanning_tree_poses(n, &trusted, &reports);
    let information: BTreeMap<usize, pose_graph::Mat6> = trusted
        .par_iter()
        .map(|&k| {
            let e = &reports[k];
            let m = information_matrix(
                &described[e.source].index,
                &described[e.target].cloud.points,
                &e.target_from_source,
                params.information_distance_voxels * voxel,
            );
            (k, m)
        })
        .collect();
    let mut graph_iterations = 0;
    let mut optimize_ms = 0.0;
    let mut in_graph = trusted.clone();
    for pass in 0..2 {
        let connected = reachable(
            n,
            &in_graph.iter().map(|&k| (reports[k].target, reports[k].source)).collect::<Vec<_>>(),
        );
        in_graph.retain(|&k| connected[reports[k].target] && connected[reports[k].source]);
        let edges: Vec<Edge> = in_graph
            .iter()
            .map(|&k| Edge {
                target: reports[k].target,
                source: reports[k].source,
                target_from_source: reports[k].target_from_source,
                information: information[&k],
            })
            .collect();
        if edges.is_empty() {
            break;
        }
        let mean_points = edges.iter().map(|e| e.information[5][5]).sum::<f64>() / edges.len() as f64;
        let mu = (params.line_process_taus * tau).powi(2) * mean_points;
        let t_opt = Instant::now();
        let out = optimize(&mut poses, &edges, 0, mu, params.max_iterations);
        optimize_ms += ms(t_opt);
        graph_iterations += out.iterations;
        for (&k, &w) in in_graph.iter().zip(&out.weights) {
            reports[k].weight = Some(w);
            reports[k].status = if w < params.prune_weight { EdgeStatus::Pruned } else { EdgeStatus::Kept };
        }
        in_graph.retain(|&k| reports[k].status == EdgeStatus::Kept);
        if pass == 1 || in_graph.len() == edges.len() {
            break;
        }
    }
    for k in &trusted {
        if !in_graph.contains(k) {
            reports[*k].status = EdgeStatus::Pruned;
        }
    }
    let graph_ms = ms(t);
    let t = Instant::now();
    if registrar.config().refine.enabled && params.refine_voxel_ratio > 0.0 && !in_graph.is_empty() {
        let fine = voxel * params.refine_voxel_ratio;
        graph_iterations +=
            refine_edges(registrar, clouds, fine, params, &in_graph, &reports, tau, &mut poses)?;
    }
    let refine_ms = ms(t);
    let registered =
        reachable(n, &in_graph.iter().map(|&k| (reports[k].target, reports[k].source)).collect::<Vec<_>>());
    let guessed = place_unregistered(&mut poses, &registered, &reports);
    Ok(Multiway {
        world_from_fragment: poses,
        registered,
        guessed,
        edges: reports,
        voxel_size_m: voxel,
        inlier_threshold_m: tau,
        graph_iterations,
        timings: MultiwayTimings { graph_ms, optimize_ms, refine_ms, ..MultiwayTimings::default() },
    })
}
