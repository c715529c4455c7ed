//! Outdoor pairs like KITTI: a street scanned by a 64-beam spinning lidar.
//!
//! **Scene.** A 300 m street along x whose height changes slope every 25 m (grades up to 5 %);
//! a road 7-12 m wide, 15 cm kerbs, sidewalks 2-4 m wide and ground beyond; on both sides
//! buildings 8-30 m long and 6-20 m high, set back 0.5-10 m, and open lots (fences, trees), whose facades
//! have rows of window openings in front of a recessed back plane (0.15-0.4 m), side walls and
//! roofs; cars parked along the kerbs (body, cabin, four wheels), poles with lamp arms, trees
//! (trunk and crown) and bushes. Crowns and bushes are [`Material::Foliage`]: noisy blobs.
//!
//! **Sensor.** 64 beams at the HDL-64E's vertical angles (+2 to -8.33 deg in 1/3-deg steps,
//! then to -24.33 deg in 1/2-deg steps), 1.73 m above the road, pitched with the road; one
//! revolution in `azimuth_step_deg` steps from a random start; 2.5-120 m; Gaussian range noise;
//! random dropouts; no return below cos = 0.03; foliage returns from up to 0.5 m inside the
//! crown and drops 40 % of the rays. Sweeps are in the sensor frame (x forward, y left, z up).
//! The two sweeps of a pair are `distance_m` apart along the road.
//!
//! [`Material::Foliage`]: crate::scene::Material::Foliage

use dfc_core::{Error, Point, Result, Transform};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::math::{V3, add, dot, from_columns, mat_mul, mat_vec, normalize, rot_z, scale, sub};
use crate::scene::{Material, Scene, SceneBuilder};
use crate::{RawPair, gauss, pair_seed};

/// Settings of the outdoor generator; each field gives its default.
#[derive(Debug, Clone, PartialEq)]
pub struct OutdoorParams {
    /// Horizontal resolution, degrees (default 0.18).
    pub azimuth_step_deg: f64,
    /// Valid range, metres (default [2.5, 120]).
    pub range_m: [f64; 2],
    /// Sensor height above the road, metres (default 1.73).
    pub sensor_height_m: f64,
    /// Distance between the two sweeps of a pair, metres (default [10, 20]).
    pub distance_m: [f64; 2],
    /// Range noise sigma, metres (default 0.02).
    pub range_sigma_m: f64,
    /// Probability of a random missing return (default 0.02).
    pub dropout: f64,
}

impl Default for OutdoorParams {
    fn default() -> Self {
        Self {
            azimuth_step_deg: 0.18,
            range_m: [2.5, 120.0],
            sensor_height_m: 1.73,
            distance_m: [10.0, 20.0],
            range_sigma_m: 0.02,
            dropout: 0.02,
        }
    }
}

impl OutdoorParams {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let ok = self.azimuth_step_deg > 0.0
            && self.range_m[0] >= 0.0
            && self.range_m[0] < self.range_m[1]
            && self.distance_m[0] >= 0.0
            && self.distance_m[0] <= self.distance_m[1]
            && self.distance_m[1] <= 100.0
            && self.range_sigma_m >= 0.0
            && (0.0..1.0).contains(&self.dropout);
        if ok { Ok(()) } else { Err(Error::Config(format!("outdoor: invalid settings {self:?}"))) }
    }
}

const HALF_LENGTH_M: f64 = 150.0;
const KNOT_M: f64 = 25.0;

struct Street {
    scene: Scene,
    knots: Vec<f64>,
    road_half_m: f64,
}

impl Street {
    /// Road height at `x`, metres.
    fn height(&self, x: f64) -> f64 {
        let u = ((x + HALF_LENGTH_M) / KNOT_M).clamp(0.0, (self.knots.len() - 1) as f64 - 1e-9);
        let i = u.floor() as usize;
        let f = u - i as f64;
        self.knots[i] * (1.0 - f) + self.knots[i + 1] * f
    }

    fn slope(&self, x: f64) -> f64 {
        (self.height(x + 0.5) - self.height(x - 0.5)) / 1.0
    }
}

fn build_street(rng: &mut ChaCha8Rng) -> Street {
    let mut b = SceneBuilder::default();
    let n = (2.0 * HALF_LENGTH_M / KNOT_M) as usize;
    let mut knots = vec![0.0];
    let mut grade: f64 = rng.random_range(-0.04..0.04);
    for _ in 0..n {
        grade = (grade + rng.random_range(-0.02..0.02)).clamp(-0.05, 0.05);
        knots.push(knots.last().copied().unwrap_or(0.0) + grade * KNOT_M);
    }
    let road_half_m = rng.random_range(3.5..6.0);
    let walk_m = rng.random_range(2.0..4.0);
    let kerb_m = 0.15;
    let street = Street { scene: Scene::new(Vec::new()), knots, road_half_m };
    // Ground: road, kerb faces, sidewalks and ground beyond, per knot segment.
    for i in 0..n {
        let x0 = -HALF_LENGTH_M + i as f64 * KNOT_M;
        let (g0, g1) = (street.knots[i], street.knots[i + 1]);
        let u = normalize([KNOT_M, 0.0, g1 - g0]);
        let len = (KNOT_M * KNOT_M + (g1 - g0) * (g1 - g0)).sqrt();
        let ey = [0.0, 1.0, 0.0];
        b.quad([x0, -road_half_m, g0], u, ey, len, 2.0 * road_half_m, vec![]);
        b.quad([x0, road_half_m, g0 + kerb_m], u, ey, len, 60.0, vec![]);
        b.quad([x0, -road_half_m - 60.0, g0 + kerb_m], u, ey, len, 60.0, vec![]);
        let vz = normalize(sub([0.0, 0.0, 1.0], scale(u, u[2])));
        for y in [-road_half_m, road_half_m] {
            b.quad([x0, y, g0], u, vz, len, kerb_m, vec![]);
        }
    }
    let (ex, ey, ez) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    for side in [-1.0f64, 1.0] {
        // Buildings.
        let mut x = -HALF_LENGTH_M;
        while x < HALF_LENGTH_M - 5.0 {
            let len = rng.random_range(8.0..30.0f64).min(HALF_LENGTH_M - x);
            if rng.random_bool(0.3) {
                // An open lot: a fence, and trees or bushes behind it.
                let gap = rng.random_range(5.0..25.0f64).min(HALF_LENGTH_M - x);
                let yl = side * (road_half_m + walk_m + 0.3);
                if rng.random_bool(0.5) {
                    let fh = rng.random_range(0.8..1.6);
                    b.box_yaw(
                        [x + 0.5 * gap, yl, street.height(x) + 0.5 * fh],
                        0.0,
                        [0.5 * gap, 0.03, 0.5 * fh + 0.3],
                    );
                }
                for _ in 0..rng.random_range(0..4) {
                    let tx = x + rng.random_range(0.0..gap);
                    let ty = yl + side * rng.random_range(2.0..15.0);
                    let r = rng.random_range(1.0..3.0);
                    let g = street.height(tx) + kerb_m;
                    b.vertical_cylinder([tx, ty, g], 0.15, 2.5);
                    b.ellipsoid([tx, ty, g + 2.0 + 0.8 * r], 0.0, [r, r, r], Material::Foliage);
                }
                x += gap;
                continue;
            }
            let yf = side * (road_half_m + walk_m + rng.random_range(0.5..10.0));
            let zb = street.height(x).min(street.height(x + len)) - 0.5;
            let top = street.height(x).max(street.height(x + len)) + rng.random_range(6.0..20.0);
            let h = top - zb;
            let floor_h = rng.random_range(2.8..3.5);
            let col = rng.random_range(1.5..3.2);
            let (ww, wh) =
                (rng.random_range(0.6..0.9) * col, rng.random_range(1.0..1.8f64).min(floor_h - 0.6));
            let mut holes = Vec::new();
            let mut zf = 0.5 + floor_h + rng.random_range(0.8..1.0);
            while zf + wh < h - 0.5 {
                let mut a = 0.5 * (col - ww) + rng.random_range(0.0..0.5);
                while a + ww < len - 0.3 {
                    holes.push([a, zf, a + ww, zf + wh]);
                    a += col;
                }
                zf += floor_h;
            }
            // Ground-floor shop windows / doors.
            let mut a = rng.random_range(0.5..2.0);
            while a + 2.0 < len - 0.5 {
                let w = rng.random_range(1.0..3.0f64).min(len - 0.5 - a);
                let gh = street.height(x + a) - zb;
                holes.push([a, gh + 0.3, a + w, gh + 2.8]);
                a += w + rng.random_range(1.0..3.0);
            }
            let recess = rng.random_range(0.15..0.4);
            let depth = rng.random_range(8.0..15.0);
            b.quad([x, yf, zb], ex, ez, len, h, holes);
            b.quad([x, yf + side * recess, zb], ex, ez, len, h, vec![]);
            for xe in [x, x + len] {
                b.quad([xe, yf.min(yf + side * depth), zb], ey, ez, depth, h, vec![]);
            }
            b.quad([x, yf.min(yf + side * depth), top], ex, ey, len, depth, vec![]);
            // A few pilasters or a cornice.
            if rng.random_bool(0.5) {
                b.box_yaw([x + 0.5 * len, yf - side * 0.15, top - 0.3], 0.0, [0.5 * len, 0.15, 0.3]);
            }
            // Bushes in front of some buildings.
            if rng.random_bool(0.4) {
                let bx = x + rng.random_range(0.1..0.9) * len;
                let r = rng.random_range(0.5..1.2);
                b.ellipsoid(
                    [bx, yf - side * (r + 0.2), street.height(bx) + kerb_m + 0.5 * r],
                    0.0,
                    [r * 1.5, r, r * 0.8],
                    Material::Foliage,
                );
            }
            x += len + if rng.random_bool(0.3) { rng.random_range(2.0..8.0) } else { 0.0 };
        }
        // Parked cars along the kerb.
        let mut x = -HALF_LENGTH_M + rng.random_range(0.0..10.0);
        while x < HALF_LENGTH_M - 5.0 {
            if rng.random_bool(0.65) {
                let y = side * (road_half_m - 1.1);
                let g = street.height(x);
                let yaw = if rng.random_bool(0.8) { 0.0 } else { std::f64::consts::PI }
                    + rng.random_range(-0.05..0.05);
                let (l, w) = (rng.random_range(1.9..2.4), rng.random_range(0.85..0.95));
                let rz = rot_z(yaw);
                let at = |lx: f64, ly: f64, lz: f64| add([x, y, g], mat_vec(&rz, [lx, ly, lz]));
                b.box_yaw(at(0.0, 0.0, 0.65), yaw, [l, w, 0.35]);
                b.box_yaw(at(-0.2, 0.0, 1.25), yaw, [0.55 * l, w - 0.08, 0.25]);
                let axle = mat_mul(&rz, &from_columns([1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]));
                for sx in [-1.0, 1.0] {
                    for sy in [-1.0, 1.0] {
                        b.cylinder(at(sx * (l - 0.6), sy * (w - 0.1), 0.32), axle, 0.32, 0.22);
                    }
                }
                x += 2.0 * l + rng.random_range(0.8..3.0);
            } else {
                x += rng.random_range(3.0..12.0);
            }
        }
        // Poles and trees along the sidewalk.
        let mut x = -HALF_LENGTH_M + rng.random_range(0.0..15.0);
        while x < HALF_LENGTH_M {
            let g = street.height(x) + kerb_m;
            if rng.random_bool(0.4) {
                let y = side * (road_half_m + 0.5);
                let h = rng.random_range(5.0..9.0);
                b.vertical_cylinder([x, y, g], rng.random_range(0.08..0.15), h);
                b.box_yaw([x, y - side * 0.8, g + h - 0.1], 0.0, [0.08, 0.8, 0.06]);
            } else {
                let y = side * (road_half_m + walk_m * rng.random_range(0.4..0.7));
                let th = rng.random_range(2.0..3.5);
                b.vertical_cylinder([x, y, g], rng.random_range(0.12..0.22), th + 0.5);
                let r = rng.random_range(1.5..3.0);
                b.ellipsoid(
                    [x, y, g + th + 0.8 * r],
                    rng.random_range(0.0..3.0),
                    [r, r * rng.random_range(0.8..1.0), r * rng.random_range(0.8..1.3)],
                    Material::Foliage,
                );
            }
            x += rng.random_range(8.0..25.0);
        }
    }
    Street { scene: b.build(), ..street }
}

/// The HDL-64E's vertical angles, radians, top to bottom.
fn beam_angles() -> Vec<f64> {
    let mut v: Vec<f64> = (0..32).map(|i| 2.0 - f64::from(i) * (10.33 / 31.0)).collect();
    v.extend((0..32).map(|i| -8.83 - f64::from(i) * (15.5 / 31.0)));
    v.into_iter().map(f64::to_radians).collect()
}

/// `world_from_sensor` at road position `x`.
fn sensor_pose(street: &Street, p: &OutdoorParams, x: f64, lane_y: f64, yaw: f64) -> Transform {
    let pitch = street.slope(x).atan();
    let (s, c) = (-pitch).sin_cos();
    let ry = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]];
    Transform {
        rotation: mat_mul(&rot_z(yaw), &ry),
        translation: [x, lane_y, street.height(x) + p.sensor_height_m],
    }
}

/// One sweep, in the sensor frame.
fn sweep(street: &Street, p: &OutdoorParams, pose: &Transform, noise: bool, seed: u64) -> Vec<Point> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let step = p.azimuth_step_deg.to_radians();
    let cols = (std::f64::consts::TAU / step).floor() as usize;
    let start = rng.random_range(0.0..step);
    let o = pose.translation;
    let mut out = Vec::with_capacity(cols * 64);
    for el in beam_angles() {
        let (se, ce) = el.sin_cos();
        for k in 0..cols {
            let az = start + k as f64 * step;
            let (sa, ca) = az.sin_cos();
            let dl: V3 = [ce * ca, ce * sa, se];
            let dw = mat_vec(&pose.rotation, dl);
            let Some(hit) = street.scene.cast(o, dw, p.range_m[0], p.range_m[1]) else { continue };
            if dot(hit.normal, dw).abs() < 0.03 {
                continue;
            }
            let mut r = hit.t;
            if noise {
                let u: f64 = rng.random();
                let g = gauss(&mut rng);
                if u < p.dropout {
                    continue;
                }
                r += p.range_sigma_m * g;
                if hit.material == Material::Foliage {
                    let v: f64 = rng.random();
                    if v < 0.4 {
                        continue;
                    }
                    r += 0.5 * rng.random::<f64>();
                }
            }
            out.push([(dl[0] * r) as f32, (dl[1] * r) as f32, (dl[2] * r) as f32]);
        }
    }
    out
}

/// Generates one raw outdoor pair (both sweeps in their sensor frames).
pub(crate) fn generate(
    p: &OutdoorParams,
    noise: bool,
    seed: u64,
    range: (f64, f64),
    motion: &Transform,
) -> Result<RawPair> {
    let (lo, hi) = range;
    let mut street = None;
    for attempt in 0..20u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed(seed, 3000 + attempt));
        if attempt % 5 == 0 {
            street = Some(build_street(&mut rng));
        }
        let Some(st) = street.as_ref() else { continue };
        let x_t = rng.random_range(-40.0..40.0);
        let d = rng.random_range(p.distance_m[0]..=p.distance_m[1]);
        let lane = -0.5 * st.road_half_m + rng.random_range(-0.3..0.3);
        let world_from_target = sensor_pose(st, p, x_t, lane, rng.random_range(-0.03..0.03));
        let world_from_source =
            sensor_pose(st, p, x_t + d, lane + rng.random_range(-0.2..0.2), rng.random_range(-0.03..0.03));
        let target = sweep(st, p, &world_from_target, noise, pair_seed(seed, 4000 + 2 * attempt));
        let source = sweep(st, p, &world_from_source, noise, pair_seed(seed, 4001 + 2 * attempt));
        if source.len() < 100 || target.len() < 100 {
            continue;
        }
        let pair = RawPair::finish(
            &source,
            target,
            &(world_from_target.inverse() * world_from_source),
            motion,
            0.3,
        )?;
        if pair.overlap >= lo && pair.overlap <= hi {
            return Ok(pair);
        }
    }
    Err(Error::InvalidInput(format!(
        "no outdoor pair with an overlap in {lo}-{hi} found after 20 tries; try a wider --overlap range"
    )))
}
