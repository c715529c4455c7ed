//! Indoor pairs like 3DMatch fragments: procedural rooms, furniture, a handheld RGB-D camera.
//!
//! **Scene.** Two or three rooms side by side (3-5.5 m by 3.5-6 m, 2.4-3 m high) joined by
//! doors in the shared walls; windows (openings) in the outer walls; per room 5-9 pieces of
//! furniture built from boxes, cylinders and ellipsoids (tables, chairs, shelves with books,
//! beds with pillows, sofas with cushions, cabinets, kitchen counters with wall cabinets, lamps,
//! plants, bins), with clutter (boxes, cups, bottles, balls, monitors) on the surfaces.
//!
//! **Camera.** A handheld trajectory at 30 frames/s in one room: position a sum of slow
//! sinusoids 0.9 m clear of the walls at 1.35-1.65 m height, a steady turn of 11-23 deg/s plus a
//! sway, looking 11-29 deg down, a little roll. Kinect v1 intrinsics (640x480, f = 525 px,
//! centre 319.5, 239.5), depths 0.3-4 m. Every frame casts one ray per `pixel_stride` pixels
//! in each direction from a random sub-grid offset (so successive frames fill in between).
//!
//! **Sensor model** (noise on): a return is missing where the projector (7.5 cm to the right of
//! the camera) does not see the point (the Kinect's shadow beside every foreground edge), where
//! the surface is seen at a grazing angle (always below cos = 0.05, with a probability falling
//! linearly to 0 at cos = 0.25), and with probability 0.35 next to a depth discontinuity (a grid
//! neighbour more than 5 % of the depth nearer or farther, or missing). Depth gets Gaussian
//! noise with sigma = 1.2 mm + 1.9 mm * (z - 0.4 m)^2 (Nguyen et al. 2012) and is quantised like
//! Kinect disparity (steps of 2.85e-3 * z^2 m). With noise off only the projector shadow and the
//! cos < 0.05 cut remain, and every point lies exactly on a surface.
//!
//! **Fragments.** `frames_per_fragment` consecutive frames fused into the world frame,
//! voxelised at `fusion_voxel_m` (centroids; 3DMatch fuses a TSDF at about 1 cm), and expressed
//! in the frame of the fragment's first camera (x right, y down, z forward), as 3DMatch's are.
//! The target is the fragment starting at frame 0; the source starts `s` frames later, with
//! `s` a multiple of `search_step_frames` chosen so that the overlap falls in the asked range.

use dfc_core::geometry::PointIndex;
use dfc_core::geometry::voxel_down;
use dfc_core::{Error, Point, PointCloud, Result, Transform};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::math::{V3, add, cross, dot, from_columns, mat_vec, normalize, scale, sub};
use crate::scene::{Scene, SceneBuilder};
use crate::stats::{OVERLAP_RADIUS_VOXELS, overlap_of_downsampled};
use crate::{RawPair, gauss, pair_seed};

/// Settings of the indoor generator; each field gives its default.
#[derive(Debug, Clone, PartialEq)]
pub struct IndoorParams {
    /// Depth frames fused per fragment (default 50).
    pub frames_per_fragment: usize,
    /// One ray every this many pixels in each direction (default 8): 80x60 rays per frame.
    pub pixel_stride: usize,
    /// Image width and height, pixels (default [640, 480]).
    pub image_px: [usize; 2],
    /// Focal length, pixels (default 525).
    pub focal_px: f64,
    /// Valid depth range, metres (default [0.3, 4.0]).
    pub depth_range_m: [f64; 2],
    /// Voxel of the fused fragment, metres (default 0.02).
    pub fusion_voxel_m: f64,
    /// Frame rate of the trajectory, frames per second (default 30).
    pub fps: f64,
    /// Offsets between the two fragments are tried in steps of this many frames (default 10).
    pub search_step_frames: usize,
    /// Largest offset tried, frames (default 450).
    pub max_offset_frames: usize,
    /// Fewest points a fragment may have after the 5 cm voxel (default 2500); real 3DMatch fragments
    /// have about 5000 (fragments that mostly see a window or a close wall are skipped).
    pub min_points: usize,
    /// Radius of the TSDF-like smoothing of noisy fragments, metres (default 0.03); 0 turns it off.
    pub smoothing_radius_m: f64,
}

impl Default for IndoorParams {
    fn default() -> Self {
        Self {
            frames_per_fragment: 50,
            pixel_stride: 8,
            image_px: [640, 480],
            focal_px: 525.0,
            depth_range_m: [0.3, 4.0],
            fusion_voxel_m: 0.02,
            fps: 30.0,
            search_step_frames: 10,
            max_offset_frames: 450,
            min_points: 2500,
            smoothing_radius_m: 0.03,
        }
    }
}

impl IndoorParams {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(Error::Config(format!("indoor: {what}")));
        if self.frames_per_fragment == 0 {
            return bad("frames_per_fragment must be at least 1");
        }
        if self.pixel_stride == 0 || self.image_px[0] < 2 || self.image_px[1] < 2 {
            return bad("pixel_stride and image_px must be positive");
        }
        if !(self.depth_range_m[0] >= 0.0 && self.depth_range_m[0] < self.depth_range_m[1]) {
            return bad("depth_range_m must be increasing and non-negative");
        }
        if !(self.fusion_voxel_m > 0.0 && self.focal_px > 0.0 && self.fps > 0.0) {
            return bad("fusion_voxel_m, focal_px and fps must be positive");
        }
        if self.search_step_frames == 0 || self.max_offset_frames < self.search_step_frames {
            return bad("search_step_frames must be positive and at most max_offset_frames");
        }
        Ok(())
    }
}

/// An axis-aligned rectangle on the floor `[x0, y0, x1, y1]`, metres.
pub(crate) type Rect = [f64; 4];

fn overlaps(a: &Rect, b: &Rect) -> bool {
    a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3]
}

/// A furniture frame: centre on the floor and yaw; local x = width, y = depth (back at +y), z up.
#[derive(Clone, Copy)]
struct Frame {
    c: [f64; 2],
    yaw: f64,
    z: f64,
}

impl Frame {
    fn at(&self, l: V3) -> V3 {
        let (s, c) = self.yaw.sin_cos();
        [self.c[0] + c * l[0] - s * l[1], self.c[1] + s * l[0] + c * l[1], self.z + l[2]]
    }

    fn put_box(&self, b: &mut SceneBuilder, l: V3, half: V3) {
        b.box_yaw(self.at(l), self.yaw, half);
    }

    fn lifted(&self, dz: f64) -> Frame {
        Frame { z: self.z + dz, ..*self }
    }
}

/// Small objects on a surface of half size `hw` x `hd` at the frame's height.
fn clutter(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, f: &Frame, hw: f64, hd: f64, count: usize) {
    for _ in 0..count {
        let x = rng.random_range(-0.85..0.85) * hw;
        let y = rng.random_range(-0.85..0.85) * hd;
        let yaw = f.yaw + rng.random_range(-0.6..0.6);
        let p = f.at([x, y, 0.0]);
        match rng.random_range(0..6u32) {
            0 => {
                let h = [
                    rng.random_range(0.04..0.15),
                    rng.random_range(0.04..0.12),
                    rng.random_range(0.02..0.12),
                ];
                b.box_yaw([p[0], p[1], p[2] + h[2]], yaw, h);
            }
            1 => b.vertical_cylinder(p, rng.random_range(0.03..0.05), rng.random_range(0.08..0.12)),
            2 => b.vertical_cylinder(p, rng.random_range(0.03..0.045), rng.random_range(0.2..0.3)),
            3 => {
                let r = rng.random_range(0.04..0.1);
                b.ellipsoid([p[0], p[1], p[2] + r], yaw, [r, r, r], crate::scene::Material::Solid);
            }
            4 => {
                // A monitor on a stand.
                let g = Frame { c: [p[0], p[1]], yaw, z: p[2] };
                g.put_box(b, [0.0, 0.0, 0.01], [0.1, 0.08, 0.01]);
                g.put_box(b, [0.0, 0.02, 0.12], [0.02, 0.015, 0.11]);
                let w = rng.random_range(0.22..0.32);
                g.put_box(b, [0.0, 0.0, 0.22 + 0.6 * w], [w, 0.02, 0.6 * w]);
            }
            _ => {
                // A stack of books.
                let mut z = 0.0;
                for _ in 0..rng.random_range(1..4u32) {
                    let h = rng.random_range(0.01..0.03);
                    let g = Frame { c: [p[0], p[1]], yaw: yaw + rng.random_range(-0.2..0.2), z: p[2] };
                    g.put_box(
                        b,
                        [0.0, 0.0, z + h],
                        [rng.random_range(0.08..0.15), rng.random_range(0.06..0.11), h],
                    );
                    z += 2.0 * h;
                }
            }
        }
    }
}

/// Builds one piece of furniture of kind `k` in frame `f`.
fn furniture(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, k: u32, f: &Frame) {
    match k {
        // Table with legs and clutter.
        0 => {
            let (hw, hd, h) =
                (rng.random_range(0.4..0.9), rng.random_range(0.3..0.5), rng.random_range(0.7..0.78));
            f.put_box(b, [0.0, 0.0, h - 0.02], [hw, hd, 0.02]);
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    f.put_box(
                        b,
                        [sx * (hw - 0.06), sy * (hd - 0.06), 0.5 * (h - 0.04)],
                        [0.025, 0.025, 0.5 * (h - 0.04)],
                    );
                }
            }
            let n = rng.random_range(1..6);
            clutter(b, rng, &f.lifted(h), hw, hd, n);
        }
        // Chair.
        1 => {
            let (hw, sh) = (rng.random_range(0.2..0.25), rng.random_range(0.42..0.48));
            f.put_box(b, [0.0, 0.0, sh], [hw, hw, 0.025]);
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    f.put_box(b, [sx * (hw - 0.03), sy * (hw - 0.03), 0.5 * sh], [0.018, 0.018, 0.5 * sh]);
                }
            }
            let bh = rng.random_range(0.35..0.5);
            f.put_box(b, [0.0, hw - 0.02, sh + 0.5 * bh], [hw, 0.02, 0.5 * bh]);
        }
        // Shelf with books.
        2 => {
            let (hw, hd, h) =
                (rng.random_range(0.4..0.6), rng.random_range(0.15..0.2), rng.random_range(1.4..2.0));
            for sx in [-1.0, 1.0] {
                f.put_box(b, [sx * (hw - 0.01), 0.0, 0.5 * h], [0.01, hd, 0.5 * h]);
            }
            f.put_box(b, [0.0, hd - 0.005, 0.5 * h], [hw, 0.005, 0.5 * h]);
            let levels = rng.random_range(3..6u32);
            for l in 0..=levels {
                let z = f64::from(l) / f64::from(levels) * (h - 0.02) + 0.01;
                f.put_box(b, [0.0, 0.0, z], [hw, hd, 0.01]);
                if l < levels {
                    let mut x = -hw + 0.03;
                    while x < hw - 0.05 {
                        let w = rng.random_range(0.01..0.03);
                        if rng.random_bool(0.75) {
                            let bh = rng.random_range(0.08..0.16f64).min(0.9 * (h / f64::from(levels)));
                            let bd = rng.random_range(0.6..0.95) * hd;
                            f.put_box(b, [x + w, hd - bd, z + 0.01 + 0.5 * bh], [w, bd, 0.5 * bh]);
                        }
                        x += 2.0 * w + 0.002;
                    }
                }
            }
        }
        // Bed with pillows (head at the back).
        3 => {
            let (hw, hd) = (rng.random_range(0.45..0.9), rng.random_range(0.95..1.05));
            f.put_box(b, [0.0, 0.0, 0.15], [hw, hd, 0.15]);
            f.put_box(b, [0.0, -0.02, 0.4], [hw - 0.03, hd - 0.05, 0.1]);
            f.put_box(b, [0.0, hd - 0.03, 0.5], [hw, 0.03, 0.5]);
            let n = if hw > 0.7 { 2 } else { 1 };
            for i in 0..n {
                let x = if n == 1 { 0.0 } else { (f64::from(i) - 0.5) * hw };
                let p = f.at([x, hd - 0.3, 0.56]);
                b.ellipsoid(
                    p,
                    f.yaw,
                    [0.3 * hw.min(0.8) / 0.8 + 0.05, 0.18, 0.07],
                    crate::scene::Material::Solid,
                );
            }
        }
        // Sofa with cushions.
        4 => {
            let (hw, hd) = (rng.random_range(0.8..1.1), rng.random_range(0.4..0.47));
            f.put_box(b, [0.0, 0.0, 0.2], [hw, hd, 0.2]);
            f.put_box(b, [0.0, hd - 0.1, 0.6], [hw, 0.1, 0.2]);
            for sx in [-1.0, 1.0] {
                f.put_box(b, [sx * (hw - 0.1), -0.05, 0.5], [0.1, hd - 0.05, 0.1]);
            }
            let n = rng.random_range(2..4u32);
            let cw = (hw - 0.2) / f64::from(n);
            for i in 0..n {
                let x = -hw + 0.2 + cw * (2.0 * f64::from(i) + 1.0);
                f.put_box(b, [x, -0.06, 0.45], [cw - 0.01, hd - 0.16, 0.05]);
            }
            if rng.random_bool(0.6) {
                let p = f.at([rng.random_range(-0.6..0.6) * hw, hd - 0.25, 0.62]);
                b.ellipsoid(p, f.yaw + 0.3, [0.2, 0.08, 0.18], crate::scene::Material::Solid);
            }
        }
        // Cabinet (low with clutter, or tall), with door gaps and handles.
        5 => {
            let (hw, hd) = (rng.random_range(0.25..0.6), rng.random_range(0.2..0.3));
            let h =
                if rng.random_bool(0.5) { rng.random_range(0.6..1.1) } else { rng.random_range(1.7..2.1) };
            f.put_box(b, [0.0, 0.0, 0.5 * h], [hw, hd, 0.5 * h]);
            let doors = if hw > 0.4 { 2 } else { 1 };
            for i in 0..doors {
                let x = if doors == 1 { 0.0 } else { (f64::from(i) - 0.5) * hw };
                f.put_box(
                    b,
                    [x, -hd - 0.008, 0.5 * h],
                    [hw / f64::from(doors) - 0.01, 0.008, 0.5 * h - 0.03],
                );
                f.put_box(b, [x + 0.3 * hw / f64::from(doors), -hd - 0.03, 0.5 * h], [0.008, 0.015, 0.06]);
            }
            if h < 1.2 {
                let n = rng.random_range(0..4);
                clutter(b, rng, &f.lifted(h), hw, hd, n);
            }
        }
        // Kitchen counter with wall cabinets.
        6 => {
            let (hw, hd, h) = (rng.random_range(0.8..1.5), 0.3, 0.9);
            f.put_box(b, [0.0, 0.0, 0.45], [hw, hd - 0.02, 0.45]);
            f.put_box(b, [0.0, -0.02, h + 0.02], [hw + 0.01, hd + 0.01, 0.02]);
            let n = (hw / 0.3).round() as u32;
            for i in 0..n {
                let x = -hw + (2.0 * f64::from(i) + 1.0) * hw / f64::from(n);
                f.put_box(b, [x, -hd - 0.005, 0.45], [hw / f64::from(n) - 0.008, 0.008, 0.4]);
            }
            let k = rng.random_range(1..5);
            clutter(b, rng, &f.lifted(h + 0.04), hw, hd, k);
            if rng.random_bool(0.7) {
                f.put_box(b, [0.0, 0.12, 1.85], [hw, 0.17, 0.35]);
            }
        }
        // Floor lamp.
        7 => {
            let p = f.at([0.0, 0.0, 0.0]);
            b.vertical_cylinder(p, 0.15, 0.03);
            let h = rng.random_range(1.2..1.7);
            b.vertical_cylinder(p, 0.015, h);
            b.vertical_cylinder([p[0], p[1], p[2] + h], 0.18, 0.25);
        }
        // Plant in a pot.
        8 => {
            let p = f.at([0.0, 0.0, 0.0]);
            let r = rng.random_range(0.12..0.2);
            let h = rng.random_range(0.25..0.45);
            b.vertical_cylinder(p, r, h);
            let cr = rng.random_range(0.25..0.4);
            b.ellipsoid(
                [p[0], p[1], p[2] + h + cr * 0.8],
                f.yaw,
                [cr, cr * 0.9, cr * 1.2],
                crate::scene::Material::Solid,
            );
        }
        // Boxes and bins on the floor.
        _ => {
            let n = rng.random_range(1..4);
            for _ in 0..n {
                let x = rng.random_range(-0.2..0.2);
                let y = rng.random_range(-0.2..0.2);
                if rng.random_bool(0.5) {
                    let h = [
                        rng.random_range(0.1..0.25),
                        rng.random_range(0.1..0.2),
                        rng.random_range(0.1..0.25),
                    ];
                    let g = Frame { yaw: f.yaw + rng.random_range(-0.5..0.5), ..*f };
                    g.put_box(b, [x, y, h[2]], h);
                } else {
                    b.vertical_cylinder(
                        f.at([x, y, 0.0]),
                        rng.random_range(0.1..0.17),
                        rng.random_range(0.25..0.45),
                    );
                }
            }
        }
    }
}

/// Footprint half sizes (width, depth) and whether the piece stands against a wall.
fn footprint(k: u32) -> (f64, f64, bool) {
    match k {
        0 => (0.9, 0.5, false),
        1 => (0.25, 0.25, false),
        2 => (0.6, 0.2, true),
        3 => (0.9, 1.05, true),
        4 => (1.1, 0.47, true),
        5 => (0.6, 0.32, true),
        6 => (1.5, 0.32, true),
        7 => (0.2, 0.2, false),
        _ => (0.4, 0.4, false),
    }
}

/// The world: the rooms' scene and the room the camera walks in `[x0, y0, x1, y1]`.
pub(crate) struct World {
    pub(crate) scene: Scene,
    pub(crate) room: Rect,
}

pub(crate) fn build_world(rng: &mut ChaCha8Rng) -> World {
    let mut b = SceneBuilder::default();
    let n_rooms = rng.random_range(2..=3usize);
    let depth = rng.random_range(3.5..6.0);
    let height = rng.random_range(2.4..3.0);
    let mut xs = vec![0.0];
    for _ in 0..n_rooms {
        let w: f64 = rng.random_range(3.0..5.5);
        xs.push(xs.last().copied().unwrap_or(0.0) + w);
    }
    let total = xs[n_rooms];
    let (ex, ey, ez) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    b.quad([0.0, 0.0, 0.0], ex, ey, total, depth, vec![]);
    b.quad([0.0, 0.0, height], ex, ey, total, depth, vec![]);
    // Outer walls with windows (and sometimes a door).
    let windows = |len: f64, rng: &mut ChaCha8Rng, doors: bool| {
        let mut holes = Vec::new();
        let mut a = rng.random_range(0.4..1.5);
        while a < len - 1.2 {
            let w = rng.random_range(0.8..1.6);
            if a + w > len - 0.3 {
                break;
            }
            if doors && rng.random_bool(0.15) {
                holes.push([a, 0.0, a + 0.9, 2.05]);
                a += 0.9 + rng.random_range(0.8..2.5);
            } else if rng.random_bool(0.5) {
                let sill = rng.random_range(0.7..1.0);
                holes.push([a, sill, a + w, (sill + rng.random_range(1.0..1.4)).min(height - 0.2)]);
                a += w + rng.random_range(0.6..2.0);
            } else {
                a += rng.random_range(0.8..2.0);
            }
        }
        holes
    };
    let h_front = windows(total, rng, true);
    let h_back = windows(total, rng, false);
    let h_left = windows(depth, rng, false);
    let h_right = windows(depth, rng, true);
    b.quad([0.0, 0.0, 0.0], ex, ez, total, height, h_front);
    b.quad([0.0, depth, 0.0], ex, ez, total, height, h_back);
    b.quad([0.0, 0.0, 0.0], ey, ez, depth, height, h_left);
    b.quad([total, 0.0, 0.0], ey, ez, depth, height, h_right);
    // Inner walls with a door each; door zones are kept free of furniture.
    let mut keep_out: Vec<Rect> = Vec::new();
    for &x in &xs[1..n_rooms] {
        let dw = rng.random_range(0.8..1.0);
        let dy = rng.random_range(0.3..depth - dw - 0.3);
        b.quad([x, 0.0, 0.0], ey, ez, depth, height, vec![[dy, 0.0, dy + dw, rng.random_range(2.0..2.2)]]);
        keep_out.push([x - 0.9, dy - 0.1, x + 0.9, dy + dw + 0.1]);
        // A skirting board along the inner wall, both sides.
        for side in [-1.0, 1.0] {
            b.box_yaw([x + side * 0.006, 0.5 * dy, 0.04], 0.0, [0.005, 0.5 * dy, 0.04]);
        }
    }
    // Furniture.
    for r in 0..n_rooms {
        let room: Rect = [xs[r], 0.0, xs[r + 1], depth];
        let mut used = keep_out.clone();
        // The middle of the room stays free for the camera walking through it.
        let cx = 0.5 * (room[0] + room[2]);
        let cy = 0.5 * (room[1] + room[3]);
        used.push([cx - 0.45, cy - 0.45, cx + 0.45, cy + 0.45]);
        let n = rng.random_range(5..10);
        for _ in 0..n {
            let k = rng.random_range(0..10u32);
            let (hw, hd, wall) = footprint(k);
            for _try in 0..25 {
                let (c, yaw) = if wall {
                    let side = rng.random_range(0..4u32);
                    let gap = 0.01;
                    match side {
                        0 => (
                            [
                                rng.random_range(room[0] + hw..(room[2] - hw).max(room[0] + hw + 1e-3)),
                                room[1] + hd + gap,
                            ],
                            std::f64::consts::PI,
                        ),
                        1 => (
                            [
                                rng.random_range(room[0] + hw..(room[2] - hw).max(room[0] + hw + 1e-3)),
                                room[3] - hd - gap,
                            ],
                            0.0,
                        ),
                        2 => (
                            [
                                room[0] + hd + gap,
                                rng.random_range(room[1] + hw..(room[3] - hw).max(room[1] + hw + 1e-3)),
                            ],
                            std::f64::consts::FRAC_PI_2,
                        ),
                        _ => (
                            [
                                room[2] - hd - gap,
                                rng.random_range(room[1] + hw..(room[3] - hw).max(room[1] + hw + 1e-3)),
                            ],
                            -std::f64::consts::FRAC_PI_2,
                        ),
                    }
                } else {
                    let yaw = f64::from(rng.random_range(0..4u32)) * std::f64::consts::FRAC_PI_2
                        + rng.random_range(-0.35..0.35);
                    (
                        [
                            rng.random_range(room[0] + 0.3..room[2] - 0.3),
                            rng.random_range(room[1] + 0.3..room[3] - 0.3),
                        ],
                        yaw,
                    )
                };
                let (s, co) = (yaw.sin().abs(), yaw.cos().abs());
                let (ex2, ey2) = (co * hw + s * hd, s * hw + co * hd);
                let fp = [c[0] - ex2, c[1] - ey2, c[0] + ex2, c[1] + ey2];
                if fp[0] < room[0] - 1e-9
                    || fp[1] < room[1] - 1e-9
                    || fp[2] > room[2] + 1e-9
                    || fp[3] > room[3] + 1e-9
                {
                    continue;
                }
                if used.iter().any(|u| overlaps(u, &fp)) {
                    continue;
                }
                used.push([fp[0] - 0.05, fp[1] - 0.05, fp[2] + 0.05, fp[3] + 0.05]);
                furniture(&mut b, rng, k, &Frame { c, yaw, z: 0.0 });
                break;
            }
        }
    }
    let r = rng.random_range(0..n_rooms);
    World { scene: b.build(), room: [xs[r], 0.0, xs[r + 1], depth] }
}

/// The handheld trajectory: smooth functions of time.
struct Trajectory {
    c: [f64; 2],
    amp: [f64; 2],
    w: [f64; 8],
    phase: [f64; 8],
    height_m: f64,
    yaw0: f64,
    yaw_rate: f64,
    pitch0: f64,
}

impl Trajectory {
    fn new(rng: &mut ChaCha8Rng, room: &Rect) -> Self {
        let margin = 0.9;
        let amp =
            [(0.5 * (room[2] - room[0]) - margin).max(0.05), (0.5 * (room[3] - room[1]) - margin).max(0.05)];
        let mut w = [0.0; 8];
        let mut phase = [0.0; 8];
        let ranges = [
            (0.15, 0.35),
            (0.4, 0.8),
            (0.15, 0.35),
            (0.4, 0.8),
            (0.3, 0.7),
            (0.3, 0.7),
            (0.3, 0.6),
            (0.5, 0.9),
        ];
        for i in 0..8 {
            w[i] = rng.random_range(ranges[i].0..ranges[i].1);
            phase[i] = rng.random_range(0.0..std::f64::consts::TAU);
        }
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        Self {
            c: [0.5 * (room[0] + room[2]), 0.5 * (room[1] + room[3])],
            amp,
            w,
            phase,
            height_m: rng.random_range(1.35..1.65),
            yaw0: rng.random_range(0.0..std::f64::consts::TAU),
            yaw_rate: sign * rng.random_range(0.2..0.4),
            pitch0: rng.random_range(-0.5..-0.2),
        }
    }

    /// `world_from_camera` at time `t` seconds (camera: x right, y down, z forward).
    fn pose(&self, t: f64) -> Transform {
        let s = |i: usize| (self.w[i] * t + self.phase[i]).sin();
        let pos = [
            self.c[0] + self.amp[0] * (0.6 * s(0) + 0.4 * s(1)),
            self.c[1] + self.amp[1] * (0.6 * s(2) + 0.4 * s(3)),
            self.height_m + 0.07 * s(4),
        ];
        let yaw = self.yaw0 + self.yaw_rate * t + 0.3 * s(5);
        let pitch = self.pitch0 + 0.15 * s(6);
        let roll = 0.05 * s(7);
        let f = [pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin()];
        let r0 = normalize(cross(f, [0.0, 0.0, 1.0]));
        let d0 = cross(f, r0);
        let r = add(scale(r0, roll.cos()), scale(d0, roll.sin()));
        let d = cross(f, r);
        Transform { rotation: from_columns(r, d, f), translation: pos }
    }
}

/// Depth noise sigma (Nguyen et al. 2012), metres, at depth `z` metres.
fn depth_sigma_m(z: f64) -> f64 {
    0.0012 + 0.0019 * (z - 0.4) * (z - 0.4)
}

/// Kinect disparity quantisation: depth steps of 2.85e-3 * z^2 metres.
fn quantise_depth(z: f64) -> f64 {
    const K: f64 = 1.0 / 2.85e-3;
    let n = (K / z).round().max(1.0);
    K / n
}

/// Casts one frame; returns world points (f32).
pub(crate) fn render_frame(
    scene: &Scene,
    p: &IndoorParams,
    pose: &Transform,
    noise: bool,
    seed: u64,
) -> Vec<Point> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let stride = p.pixel_stride;
    let ju = rng.random_range(0..stride);
    let jv = rng.random_range(0..stride);
    let cols = (p.image_px[0] - ju).div_ceil(stride);
    let rows = (p.image_px[1] - jv).div_ceil(stride);
    let (cx, cy) = (0.5 * (p.image_px[0] as f64 - 1.0), 0.5 * (p.image_px[1] as f64 - 1.0));
    let o = pose.translation;
    let projector = add(o, mat_vec(&pose.rotation, [0.075, 0.0, 0.0]));
    let [zmin, zmax] = p.depth_range_m;
    // Depth per grid cell (NaN: no return), with the ray in camera coordinates.
    let mut depth = vec![f64::NAN; rows * cols];
    let mut grazing = vec![1.0f64; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            let u = (ju + c * stride) as f64;
            let v = (jv + r * stride) as f64;
            let dc = [(u - cx) / p.focal_px, (v - cy) / p.focal_px, 1.0];
            let len = (dc[0] * dc[0] + dc[1] * dc[1] + 1.0).sqrt();
            let dw = scale(mat_vec(&pose.rotation, dc), 1.0 / len);
            let Some(hit) = scene.cast(o, dw, 1e-6, zmax * len + 0.01) else { continue };
            let z = hit.t / len;
            if z < zmin || z > zmax {
                continue;
            }
            let cosi = dot(hit.normal, dw).abs();
            if cosi < 0.05 {
                continue;
            }
            let x = add(o, scale(dw, hit.t));
            let to = sub(x, projector);
            let dist = dot(to, to).sqrt();
            if scene.occluded(projector, scale(to, 1.0 / dist), 1e-6, dist * (1.0 - 1e-5) - 1e-4) {
                continue;
            }
            depth[r * cols + c] = z;
            grazing[r * cols + c] = cosi;
        }
    }
    let mut out = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            let z = depth[r * cols + c];
            if z.is_nan() {
                continue;
            }
            let mut z = z;
            if noise {
                let cosi = grazing[r * cols + c];
                let p_drop = ((0.25 - cosi) / 0.2).clamp(0.0, 1.0);
                let edge = [(0i64, 1i64), (0, -1), (1, 0), (-1, 0)].iter().any(|&(dr, dc)| {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                        return false;
                    }
                    let zn = depth[rr as usize * cols + cc as usize];
                    zn.is_nan() || (zn - z).abs() > 0.05 * z
                });
                let u_drop: f64 = rng.random();
                let u_edge: f64 = rng.random();
                let g = gauss(&mut rng);
                if u_drop < p_drop || (edge && u_edge < 0.35) {
                    continue;
                }
                z = quantise_depth(z + depth_sigma_m(z) * g);
            }
            let u = (ju + c * stride) as f64;
            let v = (jv + r * stride) as f64;
            let pc = [(u - cx) / p.focal_px * z, (v - cy) / p.focal_px * z, z];
            let pw = pose.apply_f64(pc);
            out.push([pw[0] as f32, pw[1] as f32, pw[2] as f32]);
        }
    }
    out
}

/// Frames rendered so far, by index.
struct FrameCache<'a> {
    world: &'a World,
    traj: &'a Trajectory,
    p: &'a IndoorParams,
    noise: bool,
    seed: u64,
    frames: Vec<Option<Vec<Point>>>,
}

impl FrameCache<'_> {
    fn pose(&self, frame: usize) -> Transform {
        self.traj.pose(frame as f64 / self.p.fps)
    }

    /// World points of frames `start, start + step, ... < start + frames_per_fragment`, fused at
    /// the fusion voxel.
    fn fragment(&mut self, start: usize, step: usize) -> Result<Vec<Point>> {
        let ids: Vec<usize> = (start..start + self.p.frames_per_fragment).step_by(step).collect();
        let need: Vec<usize> =
            ids.iter().copied().filter(|&i| self.frames.get(i).is_none_or(Option::is_none)).collect();
        let rendered: Vec<(usize, Vec<Point>)> = need
            .par_iter()
            .map(|&i| {
                (
                    i,
                    render_frame(
                        &self.world.scene,
                        self.p,
                        &self.pose(i),
                        self.noise,
                        pair_seed(self.seed, i as u64),
                    ),
                )
            })
            .collect();
        for (i, pts) in rendered {
            if self.frames.len() <= i {
                self.frames.resize(i + 1, None);
            }
            self.frames[i] = Some(pts);
        }
        let mut all = Vec::new();
        for &i in &ids {
            if let Some(Some(f)) = self.frames.get(i) {
                all.extend_from_slice(f);
            }
        }
        let fused = voxel_down(&PointCloud::new(all.clone()), self.p.fusion_voxel_m)?.points;
        if self.noise && step == 1 && self.p.smoothing_radius_m > 0.0 {
            return smooth(&fused, &all, self.p.smoothing_radius_m);
        }
        Ok(fused)
    }
}

/// What a TSDF does to noisy depth, cheaply: each fused point is projected onto the plane fitted
/// (PCA) to the raw points of all frames within `radius_m`, which averages the depth noise of
/// the frames that saw the surface (and, like a TSDF, rounds corners a little).
pub(crate) fn smooth(fused: &[Point], raw: &[Point], radius_m: f64) -> Result<Vec<Point>> {
    let index = PointIndex::new(raw)?;
    Ok(fused
        .par_iter()
        .map_init(Vec::new, |nb, p| {
            index.knn_within(p, 64, radius_m as f32, nb);
            if nb.len() < 6 {
                return *p;
            }
            let n = nb.len() as f64;
            let mut mean = [0.0f64; 3];
            for &(j, _) in nb.iter() {
                let q = raw[j as usize];
                for k in 0..3 {
                    mean[k] += f64::from(q[k]) / n;
                }
            }
            let mut cov = [[0.0f64; 3]; 3];
            for &(j, _) in nb.iter() {
                let q = raw[j as usize];
                let d = [f64::from(q[0]) - mean[0], f64::from(q[1]) - mean[1], f64::from(q[2]) - mean[2]];
                for r in 0..3 {
                    for c in r..3 {
                        cov[r][c] += d[r] * d[c];
                    }
                }
            }
            let e = dfc_core::geometry::eigen::sym_eigen3(&cov);
            // Only where the neighbourhood is a surface (not an edge or a corner).
            if e.values[0] > 0.5 * e.values[1] {
                return *p;
            }
            let nrm = e.vectors[0];
            let x = [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
            let off = dot(sub(x, mean), nrm);
            let y = sub(x, scale(nrm, off));
            [y[0] as f32, y[1] as f32, y[2] as f32]
        })
        .collect())
}

/// Generates one raw indoor pair (both fragments in their first cameras' frames).
pub(crate) fn generate(
    p: &IndoorParams,
    noise: bool,
    seed: u64,
    range: (f64, f64),
    motion: &Transform,
) -> Result<RawPair> {
    const VOXEL_M: f64 = 0.05;
    const COARSE_STEP: usize = 5;
    let (lo, hi) = range;
    for attempt in 0..8u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed(seed, 1000 + attempt));
        let world = build_world(&mut rng);
        let traj = Trajectory::new(&mut rng, &world.room);
        let desired = rng.random_range(lo..=hi);
        let mut cache = FrameCache {
            world: &world,
            traj: &traj,
            p,
            noise,
            seed: pair_seed(seed, 2000 + attempt),
            frames: Vec::new(),
        };
        let target_world = cache.fragment(0, 1)?;
        let tdown = voxel_down(&PointCloud::new(target_world.clone()), VOXEL_M)?;
        if tdown.len() < p.min_points {
            continue;
        }
        let tindex = PointIndex::new(&tdown.points)?;
        let step = p.search_step_frames;
        let coarse = COARSE_STEP.min(p.frames_per_fragment).max(1);
        let mut candidates: Vec<(usize, f64)> = Vec::new();
        let mut below = 0;
        for s in (step..=p.max_offset_frames).step_by(step) {
            let pts = cache.fragment(s, coarse)?;
            let down = voxel_down(&PointCloud::new(pts), VOXEL_M)?;
            let ov = overlap_of_downsampled(
                &down.points,
                &tindex,
                &Transform::IDENTITY,
                OVERLAP_RADIUS_VOXELS * VOXEL_M,
            );
            candidates.push((s, ov));
            below = if ov < lo { below + 1 } else { 0 };
            if below >= 3 {
                break;
            }
        }
        let mut ranked: Vec<(usize, f64)> =
            candidates.into_iter().filter(|&(_, ov)| ov >= lo - 0.08 && ov <= hi + 0.08).collect();
        ranked.sort_by(|a, b| (a.1 - desired).abs().total_cmp(&(b.1 - desired).abs()).then(a.0.cmp(&b.0)));
        let world_from_target = cache.pose(0);
        let target_from_world = world_from_target.inverse();
        let target: Vec<Point> = target_world.iter().map(|q| target_from_world.apply(*q)).collect();
        for &(s, _) in ranked.iter().take(4) {
            let world_from_source = cache.pose(s);
            let source_world = cache.fragment(s, 1)?;
            if dfc_core::geometry::voxel::count_voxels(&source_world, VOXEL_M)? < p.min_points {
                continue;
            }
            let source_from_world = world_from_source.inverse();
            let source: Vec<Point> = source_world.iter().map(|q| source_from_world.apply(*q)).collect();
            let pair = RawPair::finish(
                &source,
                target.clone(),
                &(target_from_world * world_from_source),
                motion,
                VOXEL_M,
            )?;
            if pair.overlap >= lo && pair.overlap <= hi {
                return Ok(pair);
            }
        }
    }
    Err(Error::InvalidInput(format!(
        "no indoor pair with an overlap in {lo}-{hi} found after 8 scenes; try a wider --overlap range"
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noiseless_frame_points_lie_on_the_surfaces() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let world = build_world(&mut rng);
        let traj = Trajectory::new(&mut rng, &world.room);
        let p = IndoorParams { pixel_stride: 16, ..IndoorParams::default() };
        let pose = traj.pose(0.5);
        let pts = render_frame(&world.scene, &p, &pose, false, 5);
        assert!(pts.len() > 300, "{} points", pts.len());
        let o = pose.translation;
        for q in &pts {
            let q = [f64::from(q[0]), f64::from(q[1]), f64::from(q[2])];
            let d = sub(q, o);
            let len = dot(d, d).sqrt();
            let hit = world.scene.cast(o, scale(d, 1.0 / len), 1e-6, 10.0).expect("a hit");
            assert!((hit.t - len).abs() < 2e-5, "point {q:?} is {} m off the surface", hit.t - len);
        }
    }

    #[test]
    fn trajectory_is_smooth_and_rigid() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let world = build_world(&mut rng);
        let traj = Trajectory::new(&mut rng, &world.room);
        for f in 0..100 {
            let a = traj.pose(f64::from(f) / 30.0);
            let b = traj.pose(f64::from(f + 1) / 30.0);
            let step = a.inverse() * b;
            assert!(step.angle_rad() < 0.05, "frame {f}: {} rad", step.angle_rad());
            let t = step.translation;
            assert!((t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() < 0.05);
            let r = a.rotation;
            let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
                - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
            assert!((det - 1.0).abs() < 1e-9);
            assert!(a.translation[2] > 1.2 && a.translation[2] < 1.8);
        }
    }

    #[test]
    fn quantisation_steps_grow_with_depth_squared() {
        let step = |z: f64| {
            let a = quantise_depth(z);
            let mut b = a;
            let mut x = z;
            while b == a {
                x += 1e-5;
                b = quantise_depth(x);
            }
            b - a
        };
        assert!((step(1.0) - 2.85e-3).abs() < 3e-4);
        assert!((step(3.0) / step(1.0) - 9.0).abs() < 1.0);
    }
}
