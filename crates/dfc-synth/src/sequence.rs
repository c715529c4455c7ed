//! Multiway sequences like ICL-NUIM's: one generated indoor scene, a camera walk through it, and
//! many fragments with exact poses, for `dfc multiway` (pairwise registration of every pair,
//! then a pose graph).
//!
//! 1. **Scene**: the indoor generator's rooms ([`crate::indoor`]: two or three rooms joined by
//!    doors, furniture, clutter, windows); the camera walks in one of them.
//! 2. **Walk**: a closed loop around the room's middle (an ellipse 1 m clear of the walls), the
//!    camera looking across the room (towards the far side, turned up to +-0.9 rad away from the
//!    middle), 1.35-1.65 m high, 11-26 deg down. Fragment `i` covers the walk's parameter
//!    `[i, i + 1)`, in which the camera goes 22-32 deg further round the loop, so 20 fragments
//!    make 1.2-1.8 laps: the second lap revisits the first (loop closures). The loop's radius
//!    (80-100 %), the turn away from the middle and the pitch vary slowly at frequencies
//!    unrelated to the lap, so revisits see the same place from elsewhere and their overlaps
//!    spread from high to low (10-30 %).
//! 3. **Fragments**: `frames_per_fragment` depth frames spread evenly over the fragment's part
//!    of the walk, each ray cast with the indoor sensor model (noise, quantisation, projector
//!    shadows, dropouts), fused at the fusion voxel and smoothed as the pair generator does, then
//!    expressed in the frame of the fragment's first camera (x right, y down, z forward).
//! 4. **Ground truth**: `world_from_fragment` (`p_world = T * p_fragment`), re-expressed so that
//!    fragment 0 is exactly the identity.
//! 5. **Checks**: a fragment with fewer than `min_points` points after the 5 cm voxel, or one
//!    that overlaps its predecessor less than [`MIN_ODOMETRY_OVERLAP`], rejects the scene and a
//!    new one is drawn (at most 8).
//! 6. **Overlaps** ([`fragment_overlaps`]): every pair at the true poses, at a 5 cm voxel, as the
//!    fraction of the smaller fragment's points with a point of the other within two voxels.
//!
//! Frame `k` of fragment `i` uses the sub-seed `(seed, i * frames_per_fragment + k)`, so the
//! output does not depend on the number of threads.
//!
//! # Examples
//! ```
//! use dfc_synth::sequence::{SequenceOptions, generate_sequence};
//!
//! let mut options = SequenceOptions::new(3, 7);
//! options.frames_per_fragment = 3; // coarse and fast, for the example
//! options.indoor.pixel_stride = 16;
//! options.indoor.min_points = 500;
//! let sequence = generate_sequence(&options, &|_| {}).unwrap();
//! assert_eq!(sequence.fragments.len(), 3);
//! assert_eq!(sequence.fragments[0].world_from_fragment, dfc_core::Transform::IDENTITY);
//! assert_eq!(sequence.overlaps.len(), 3); // (0, 1), (0, 2), (1, 2)
//! ```

use std::fmt::Write as _;
use std::path::Path;

use dfc_core::geometry::PointIndex;
use dfc_core::geometry::voxel_down;
use dfc_core::{Error, Point, PointCloud, Result, Transform};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::IndoorParams;
use crate::indoor::{Rect, World, build_world, render_frame, smooth};
use crate::math::{cross, from_columns, normalize, scale};
use crate::pair_seed;
use crate::stats::overlap_of_downsampled;

/// The voxel at which fragment sizes and overlaps are measured, metres (3DMatch's 5 cm).
pub const SEQUENCE_VOXEL_M: f64 = 0.05;

/// The overlap radius of [`fragment_overlaps`], in voxels.
pub const SEQUENCE_OVERLAP_RADIUS_VOXELS: f64 = 2.0;

/// The least overlap of consecutive fragments (see [`fragment_overlaps`]); a scene whose walk
/// falls below it is replaced.
pub const MIN_ODOMETRY_OVERLAP: f64 = 0.3;

/// Scenes tried before giving up.
const ATTEMPTS: u64 = 8;

/// Everything that decides a sequence. Two equal `SequenceOptions` give identical sequences.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceOptions {
    /// Master seed.
    pub seed: u64,
    /// Number of fragments, at least 2.
    pub fragments: usize,
    /// Depth frames fused per fragment (default 15), spread evenly over the fragment's part of the walk.
    pub frames_per_fragment: usize,
    /// Sensor noise, quantisation and random dropouts on [true].
    pub noise: bool,
    /// Camera, sensor and fusion settings of the indoor generator (its `frames_per_fragment`,
    /// `search_step_frames`, `max_offset_frames` and `fps` are not used here).
    pub indoor: IndoorParams,
}

impl SequenceOptions {
    /// Defaults for `fragments` fragments with `seed`.
    #[must_use]
    pub fn new(fragments: usize, seed: u64) -> Self {
        Self { seed, fragments, frames_per_fragment: 15, noise: true, indoor: IndoorParams::default() }
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Config`] naming the bad field.
    pub fn validate(&self) -> Result<()> {
        if !(2..=10_000).contains(&self.fragments) {
            return Err(Error::Config(format!(
                "a sequence needs 2 to 10000 fragments, got {}",
                self.fragments
            )));
        }
        if !(1..=1000).contains(&self.frames_per_fragment) {
            return Err(Error::Config(format!(
                "frames per fragment must be 1 to 1000, got {}",
                self.frames_per_fragment
            )));
        }
        self.indoor.validate()
    }
}

/// One fragment of a sequence.
#[derive(Debug, Clone)]
pub struct Fragment {
    /// `frag_000`, `frag_001`, ... (at least three digits).
    pub name: String,
    /// The points, metres, in the frame of the fragment's first camera.
    pub cloud: PointCloud,
    /// Ground truth, `p_world = world_from_fragment * p_fragment`; the world is fragment 0's frame.
    pub world_from_fragment: Transform,
    /// Points after the [`SEQUENCE_VOXEL_M`] voxel.
    pub points_at_voxel: usize,
}

/// The overlap of fragments `i < j` at the true poses (see [`fragment_overlaps`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairOverlap {
    /// The first fragment's index.
    pub i: usize,
    /// The second fragment's index (`j > i`).
    pub j: usize,
    /// Fraction of the smaller fragment's points near the other.
    pub overlap: f64,
}

/// A generated sequence, in memory.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// The fragments in walk order.
    pub fragments: Vec<Fragment>,
    /// Every pair `i < j`, ordered by `i` then `j`.
    pub overlaps: Vec<PairOverlap>,
    /// Scenes rejected before this one (see the module docs, step 5).
    pub rejected_scenes: u64,
}

/// A progress event of [`generate_sequence`].
#[derive(Debug, Clone, Copy)]
pub enum SequenceEvent<'a> {
    /// Fragment `index` was fused.
    Fragment {
        /// Its index.
        index: usize,
        /// Its points after the 5 cm voxel.
        points_at_voxel: usize,
    },
    /// The scene was rejected; the next one starts at fragment 0.
    Rejected {
        /// The rejected scene's attempt number (0 first).
        attempt: u64,
        /// Why.
        reason: &'a str,
    },
    /// All fragments are made; the pair overlaps are being measured.
    Overlaps,
}

/// The camera walk, a smooth function of the walk parameter `u` (fragment `i` covers `[i, i+1)`).
struct Walk {
    c: [f64; 2],
    a: [f64; 2],
    theta0: f64,
    /// Signed angle round the loop per fragment, radians.
    step_rad: f64,
    w: [f64; 5],
    phase: [f64; 5],
    yaw_off: f64,
    height_m: f64,
    pitch0: f64,
}

impl Walk {
    fn new(rng: &mut ChaCha8Rng, room: &Rect) -> Self {
        let margin = 1.0;
        let a =
            [(0.5 * (room[2] - room[0]) - margin).max(0.35), (0.5 * (room[3] - room[1]) - margin).max(0.35)];
        let ranges = [(0.12, 0.25), (0.15, 0.3), (0.2, 0.4), (0.3, 0.6), (0.5, 0.9)];
        let mut w = [0.0; 5];
        let mut phase = [0.0; 5];
        for k in 0..5 {
            w[k] = rng.random_range(ranges[k].0..ranges[k].1);
            phase[k] = rng.random_range(0.0..std::f64::consts::TAU);
        }
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        Self {
            c: [0.5 * (room[0] + room[2]), 0.5 * (room[1] + room[3])],
            a,
            theta0: rng.random_range(0.0..std::f64::consts::TAU),
            step_rad: sign * rng.random_range(22.0f64..32.0).to_radians(),
            w,
            phase,
            yaw_off: rng.random_range(-0.4..0.4),
            height_m: rng.random_range(1.35..1.65),
            pitch0: rng.random_range(-0.4..-0.25),
        }
    }

    /// `world_from_camera` at walk parameter `u` (camera: x right, y down, z forward).
    fn pose(&self, u: f64) -> Transform {
        let s = |k: usize| (self.w[k] * u + self.phase[k]).sin();
        let theta = self.theta0 + self.step_rad * u;
        let rho = 0.9 + 0.1 * s(0);
        let pos = [
            self.c[0] + rho * self.a[0] * theta.cos(),
            self.c[1] + rho * self.a[1] * theta.sin(),
            self.height_m + 0.08 * s(2),
        ];
        // Looking across the room (towards the middle at yaw = theta + pi), turned aside.
        let yaw = theta + std::f64::consts::PI + self.yaw_off + 0.5 * s(1);
        let pitch = self.pitch0 + 0.06 * s(3);
        let roll = 0.04 * s(4);
        let f = [pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin()];
        let r0 = normalize(cross(f, [0.0, 0.0, 1.0]));
        let d0 = cross(f, r0);
        let r = crate::math::add(scale(r0, roll.cos()), scale(d0, roll.sin()));
        let d = cross(f, r);
        Transform { rotation: from_columns(r, d, f), translation: pos }
    }
}

/// The fragment's name for index `i` of `count`.
fn fragment_name(i: usize, count: usize) -> String {
    let width = (count.saturating_sub(1).max(1).ilog10() as usize + 1).max(3);
    format!("frag_{i:0width$}")
}

/// Fuses fragment `index`: its frames in world coordinates, then in its first camera's frame.
/// Returns the points and `world_from_camera` of that first camera.
fn fuse_fragment(
    world: &World,
    walk: &Walk,
    options: &SequenceOptions,
    frame_seed: u64,
    index: usize,
) -> Result<(Vec<Point>, Transform)> {
    let k = options.frames_per_fragment;
    let p = &options.indoor;
    let frames: Vec<Vec<Point>> = (0..k)
        .into_par_iter()
        .map(|f| {
            let u = index as f64 + f as f64 / k as f64;
            let seed = pair_seed(frame_seed, (index * k + f) as u64);
            render_frame(&world.scene, p, &walk.pose(u), options.noise, seed)
        })
        .collect();
    let all: Vec<Point> = frames.concat();
    let mut fused = voxel_down(&PointCloud::new(all.clone()), p.fusion_voxel_m)?.points;
    if options.noise && p.smoothing_radius_m > 0.0 && !fused.is_empty() {
        fused = smooth(&fused, &all, p.smoothing_radius_m)?;
    }
    let world_from_camera = walk.pose(index as f64);
    let camera_from_world = world_from_camera.inverse();
    Ok((fused.iter().map(|q| camera_from_world.apply(*q)).collect(), world_from_camera))
}

/// A fragment voxelised at `voxel_m` and moved into the world frame, with its index.
struct Prepared {
    points: Vec<Point>,
    index: Option<PointIndex>,
}

fn prepare(cloud: &PointCloud, world_from_fragment: &Transform, voxel_m: f64) -> Result<Prepared> {
    let down = voxel_down(cloud, voxel_m)?;
    let points: Vec<Point> = down.points.iter().map(|q| world_from_fragment.apply(*q)).collect();
    let index = if points.is_empty() { None } else { Some(PointIndex::new(&points)?) };
    Ok(Prepared { points, index })
}

fn overlap_of(a: &Prepared, b: &Prepared, radius_m: f64) -> f64 {
    // The smaller fragment is the query (ties: the first).
    let (query, other) = if b.points.len() < a.points.len() { (b, a) } else { (a, b) };
    match &other.index {
        Some(index) => overlap_of_downsampled(&query.points, index, &Transform::IDENTITY, radius_m),
        None => 0.0,
    }
}

/// The overlap of every pair `i < j` of `fragments` at their `world_from_fragment` poses: both
/// voxelised at `voxel_m`, the fraction of the smaller one's points with a point of the other
/// within [`SEQUENCE_OVERLAP_RADIUS_VOXELS`] voxels. Ordered by `i`, then `j`.
///
/// # Errors
/// Propagates voxel-grid errors (a non-positive voxel).
pub fn fragment_overlaps(fragments: &[Fragment], voxel_m: f64) -> Result<Vec<PairOverlap>> {
    let prepared: Vec<Prepared> = fragments
        .par_iter()
        .map(|f| prepare(&f.cloud, &f.world_from_fragment, voxel_m))
        .collect::<Result<_>>()?;
    let radius_m = SEQUENCE_OVERLAP_RADIUS_VOXELS * voxel_m;
    let pairs: Vec<(usize, usize)> =
        (0..fragments.len()).flat_map(|i| (i + 1..fragments.len()).map(move |j| (i, j))).collect();
    Ok(pairs
        .par_iter()
        .map(|&(i, j)| PairOverlap { i, j, overlap: overlap_of(&prepared[i], &prepared[j], radius_m) })
        .collect())
}

/// Generates the sequence described by `options`; `on_event` reports progress.
///
/// # Errors
/// [`Error::Config`] for invalid options; [`Error::InvalidInput`] if 8 scenes in a row were
/// rejected (see the module docs, step 5: settings too coarse for `min_points`, for example).
pub fn generate_sequence(
    options: &SequenceOptions,
    on_event: &(dyn Fn(SequenceEvent<'_>) + Sync),
) -> Result<Sequence> {
    options.validate()?;
    let n = options.fragments;
    let radius_m = SEQUENCE_OVERLAP_RADIUS_VOXELS * SEQUENCE_VOXEL_M;
    let mut last_reason = String::new();
    'attempts: for attempt in 0..ATTEMPTS {
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed(options.seed, 1000 + attempt));
        let world = build_world(&mut rng);
        let walk = Walk::new(&mut rng, &world.room);
        let frame_seed = pair_seed(options.seed, 2000 + attempt);
        let mut world_from_first = Transform::IDENTITY;
        let mut fragments: Vec<Fragment> = Vec::with_capacity(n);
        let mut previous: Option<Prepared> = None;
        for i in 0..n {
            let (points, world_from_camera) = fuse_fragment(&world, &walk, options, frame_seed, i)?;
            let world_from_fragment = if i == 0 {
                world_from_first = world_from_camera;
                Transform::IDENTITY
            } else {
                world_from_first.inverse() * world_from_camera
            };
            let cloud = PointCloud::new(points);
            let here = prepare(&cloud, &world_from_fragment, SEQUENCE_VOXEL_M)?;
            let points_at_voxel = here.points.len();
            let mut reject = None;
            if points_at_voxel < options.indoor.min_points {
                reject = Some(format!(
                    "fragment {i} has {points_at_voxel} points after the 5 cm voxel (fewer than {})",
                    options.indoor.min_points
                ));
            } else if let Some(prev) = &previous {
                let ov = overlap_of(prev, &here, radius_m);
                if ov < MIN_ODOMETRY_OVERLAP {
                    reject = Some(format!(
                        "fragments {} and {i} overlap {ov:.3} (less than {MIN_ODOMETRY_OVERLAP})",
                        i - 1
                    ));
                }
            }
            if let Some(reason) = reject {
                on_event(SequenceEvent::Rejected { attempt, reason: &reason });
                last_reason = reason;
                continue 'attempts;
            }
            on_event(SequenceEvent::Fragment { index: i, points_at_voxel });
            fragments.push(Fragment {
                name: fragment_name(i, n),
                cloud,
                world_from_fragment,
                points_at_voxel,
            });
            previous = Some(here);
        }
        on_event(SequenceEvent::Overlaps);
        let overlaps = fragment_overlaps(&fragments, SEQUENCE_VOXEL_M)?;
        return Ok(Sequence { fragments, overlaps, rejected_scenes: attempt });
    }
    Err(Error::InvalidInput(format!(
        "no usable indoor scene for the sequence after {ATTEMPTS} tries (last: {last_reason}); \
         try more --frames-per-fragment or another --seed"
    )))
}

/// A number as the manifests write it: 9 decimals, no negative zero.
fn fmt9(v: f64) -> String {
    let s = format!("{v:.9}");
    if s.starts_with('-') && s.bytes().all(|b| matches!(b, b'-' | b'0' | b'.')) {
        s[1..].to_string()
    } else {
        s
    }
}

/// `sequence.tsv`: a header line `name<TAB>cloud<TAB>world_from_fragment`, then one row per
/// fragment: its name, its cloud `clouds/<name>.ply` (relative to the file) and
/// `world_from_fragment` as 16 numbers (row-major, 9 decimals, single spaces).
#[must_use]
pub fn format_sequence_tsv(fragments: &[Fragment]) -> String {
    let mut out = String::from("name\tcloud\tworld_from_fragment\n");
    for f in fragments {
        let nums: Vec<String> =
            f.world_from_fragment.to_matrix().iter().flatten().map(|v| fmt9(*v)).collect();
        let _ = writeln!(out, "{}\tclouds/{}.ply\t{}", f.name, f.name, nums.join(" "));
    }
    out
}

/// `overlaps.tsv`: a header line `i<TAB>j<TAB>overlap`, then one row per pair (4 decimals).
#[must_use]
pub fn format_overlaps_tsv(overlaps: &[PairOverlap]) -> String {
    let mut out = String::from("i\tj\toverlap\n");
    for o in overlaps {
        let _ = writeln!(out, "{}\t{}\t{:.4}", o.i, o.j, o.overlap);
    }
    out
}

/// Generates the sequence and writes `OUT/sequence.tsv`, `OUT/overlaps.tsv` and
/// `OUT/clouds/<name>.ply` (binary little-endian float xyz). The files are byte-identical for
/// equal options whatever the thread count.
///
/// # Errors
/// As [`generate_sequence`]; [`Error::Io`] if a file cannot be written.
pub fn write_sequence(
    options: &SequenceOptions,
    out: &Path,
    on_event: &(dyn Fn(SequenceEvent<'_>) + Sync),
) -> Result<Sequence> {
    options.validate()?;
    let clouds = out.join("clouds");
    std::fs::create_dir_all(&clouds).map_err(|e| Error::io(&clouds, e))?;
    let sequence = generate_sequence(options, on_event)?;
    for f in &sequence.fragments {
        dfc_core::io::write_ply(&clouds.join(format!("{}.ply", f.name)), &f.cloud)?;
    }
    let manifest = out.join("sequence.tsv");
    std::fs::write(&manifest, format_sequence_tsv(&sequence.fragments))
        .map_err(|e| Error::io(&manifest, e))?;
    let overlaps = out.join("overlaps.tsv");
    std::fs::write(&overlaps, format_overlaps_tsv(&sequence.overlaps))
        .map_err(|e| Error::io(&overlaps, e))?;
    Ok(sequence)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_padded() {
        assert_eq!(fragment_name(0, 20), "frag_000");
        assert_eq!(fragment_name(12, 1000), "frag_012");
        assert_eq!(fragment_name(12, 1001), "frag_0012");
    }

    #[test]
    fn negative_zero_is_written_as_zero() {
        assert_eq!(fmt9(-1e-12), "0.000000000");
        assert_eq!(fmt9(-0.5), "-0.500000000");
        assert_eq!(fmt9(1.0), "1.000000000");
    }

    #[test]
    fn the_walk_is_smooth_and_rigid() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let world = build_world(&mut rng);
        let walk = Walk::new(&mut rng, &world.room);
        for k in 0..200 {
            let (a, b) = (walk.pose(f64::from(k) * 0.1), walk.pose(f64::from(k + 1) * 0.1));
            let step = a.inverse() * b;
            assert!(step.angle_rad() < 0.15, "step {k}: {} rad", step.angle_rad());
            let t = step.translation;
            assert!((t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() < 0.15);
            let p = a.translation;
            let r = world.room;
            assert!(p[0] > r[0] + 0.5 && p[0] < r[2] - 0.5 && p[1] > r[1] + 0.5 && p[1] < r[3] - 0.5);
        }
    }
}
