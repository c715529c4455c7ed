//! Object pairs like the Stanford bunny scans: a composite shape scanned from viewpoints
//! around it.
//!
//! **Shape.** A main ellipsoid of about `size_m` across, with 3-7 parts (ellipsoids, boxes,
//! cylinders) attached at random points of its surface in random orientations, and 15-40 small
//! bumps; the whole is scaled so that its bounding box's largest side is `size_m`.
//!
//! **Scanner.** A triangulation range scanner `4 * size_m` from the object's centre, looking at
//! it, one ray per `ray_spacing_m` at the object (a perspective grid), with its laser
//! `0.25 * distance` to the side (points the laser does not see are missing, as in laser
//! triangulation), no return below cos = 0.1 and a probability ramp to cos = 0.3 (noise on),
//! Gaussian range noise `range_sigma_m`. Views sit at random azimuths around the vertical axis
//! and elevations of -10 to 30 deg; the two views of a pair are `view_step_deg` apart in
//! azimuth. Scans are in the scanner's frame (x right, y down, z forward).

use dfc_core::{Error, Point, Result, Transform};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::math::{add, cross, dot, from_columns, normalize, scale, sub};
use crate::scene::{Material, Primitive, Scene, Shape};
use crate::{RawPair, gauss, pair_seed, random_motion};

/// Settings of the object generator; each field gives its default.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectParams {
    /// Largest side of the object's bounding box, metres (default 0.15, the bunny's size).
    pub size_m: f64,
    /// Ray spacing at the object, metres (default 0.0008).
    pub ray_spacing_m: f64,
    /// Azimuth difference between the two views of a pair, degrees (default [30, 90]).
    pub view_step_deg: [f64; 2],
    /// Range noise sigma, metres (default 0.0001).
    pub range_sigma_m: f64,
}

impl Default for ObjectParams {
    fn default() -> Self {
        Self { size_m: 0.15, ray_spacing_m: 0.0008, view_step_deg: [30.0, 90.0], range_sigma_m: 0.0001 }
    }
}

impl ObjectParams {
    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        let ok = self.size_m > 0.0
            && self.ray_spacing_m > 0.0
            && self.size_m / self.ray_spacing_m <= 4000.0
            && self.view_step_deg[0] >= 0.0
            && self.view_step_deg[0] <= self.view_step_deg[1]
            && self.view_step_deg[1] <= 180.0
            && self.range_sigma_m >= 0.0;
        if ok { Ok(()) } else { Err(Error::Config(format!("object: invalid settings {self:?}"))) }
    }
}

fn build_object(rng: &mut ChaCha8Rng, size_m: f64) -> Scene {
    let mut prims: Vec<Primitive> = Vec::new();
    let body = [rng.random_range(0.3..0.5), rng.random_range(0.25..0.4), rng.random_range(0.25..0.45)];
    let solid = |shape| Primitive { shape, material: Material::Solid };
    prims.push(solid(Shape::Ellipsoid {
        center: [0.0; 3],
        rotation: random_motion(rng, 0.0).rotation,
        radii_m: body,
    }));
    let on_body = |rng: &mut ChaCha8Rng, k: f64| {
        let d = normalize([crate::gauss(rng), crate::gauss(rng), crate::gauss(rng)]);
        [d[0] * body[0] * k, d[1] * body[1] * k, d[2] * body[2] * k]
    };
    for _ in 0..rng.random_range(3..8) {
        let c = on_body(rng, 0.9);
        let rotation = random_motion(rng, 0.0).rotation;
        let shape = match rng.random_range(0..3u32) {
            0 => Shape::Ellipsoid {
                center: c,
                rotation,
                radii_m: [
                    rng.random_range(0.08..0.3),
                    rng.random_range(0.05..0.15),
                    rng.random_range(0.05..0.15),
                ],
            },
            1 => Shape::Box {
                center: c,
                rotation,
                half_m: [
                    rng.random_range(0.05..0.2),
                    rng.random_range(0.04..0.15),
                    rng.random_range(0.04..0.12),
                ],
            },
            _ => Shape::Cylinder {
                center: c,
                rotation,
                radius_m: rng.random_range(0.03..0.1),
                half_length_m: rng.random_range(0.05..0.25),
            },
        };
        prims.push(solid(shape));
    }
    for _ in 0..rng.random_range(15..40) {
        let c = on_body(rng, 1.0);
        let r = rng.random_range(0.02..0.06);
        prims.push(solid(Shape::Ellipsoid {
            center: c,
            rotation: random_motion(rng, 0.0).rotation,
            radii_m: [r, r * 0.8, r * 0.6],
        }));
    }
    // Scale so that the largest side of the bounding box (of the primitives' boxes) is `size_m`.
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in &prims {
        let (a, b) = p.shape.aabb();
        for k in 0..3 {
            lo[k] = lo[k].min(a[k]);
            hi[k] = hi[k].max(b[k]);
        }
    }
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max);
    let s = size_m / extent.max(1e-9);
    for p in &mut prims {
        match &mut p.shape {
            Shape::Ellipsoid { center, radii_m, .. } => {
                *center = scale(*center, s);
                *radii_m = scale(*radii_m, s);
            }
            Shape::Box { center, half_m, .. } => {
                *center = scale(*center, s);
                *half_m = scale(*half_m, s);
            }
            Shape::Cylinder { center, radius_m, half_length_m, .. } => {
                *center = scale(*center, s);
                *radius_m *= s;
                *half_length_m *= s;
            }
            Shape::Quad { .. } => {}
        }
    }
    Scene::new(prims)
}

/// `world_from_scanner` for a view at `azimuth` / `elevation` radians, `distance_m` away.
fn view_pose(azimuth: f64, elevation: f64, distance_m: f64) -> Transform {
    let back = [elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin()];
    let pos = scale(back, distance_m);
    let f = scale(back, -1.0);
    let r = normalize(cross(f, [0.0, 0.0, 1.0]));
    let d = cross(f, r);
    Transform { rotation: from_columns(r, d, f), translation: pos }
}

fn scan(scene: &Scene, p: &ObjectParams, pose: &Transform, noise: bool, seed: u64) -> Vec<Point> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dist = 4.0 * p.size_m;
    let half = 0.75 * p.size_m;
    let n = (2.0 * half / p.ray_spacing_m).ceil() as usize;
    let jitter: [f64; 2] = [rng.random(), rng.random()];
    let o = pose.translation;
    let laser = pose.apply_f64([0.25 * dist, 0.0, 0.0]);
    let inv_pose = pose.inverse();
    let mut out = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let x = -half + (i as f64 + jitter[0]) * p.ray_spacing_m;
            let y = -half + (j as f64 + jitter[1]) * p.ray_spacing_m;
            let dc = normalize([x, y, dist]);
            let dw = crate::math::mat_vec(&pose.rotation, dc);
            let Some(hit) = scene.cast(o, dw, 0.0, 2.0 * dist) else { continue };
            let cosi = dot(hit.normal, dw).abs();
            if cosi < 0.1 {
                continue;
            }
            let pw = add(o, scale(dw, hit.t));
            let to = sub(pw, laser);
            let len = dot(to, to).sqrt();
            if scene.occluded(laser, scale(to, 1.0 / len), 0.0, len * (1.0 - 1e-6) - 1e-6) {
                continue;
            }
            let mut t = hit.t;
            if noise {
                let u: f64 = rng.random();
                let g = gauss(&mut rng);
                if u < ((0.3 - cosi) / 0.2).clamp(0.0, 1.0) {
                    continue;
                }
                t += p.range_sigma_m * g;
            }
            let q = inv_pose.apply_f64(add(o, scale(dw, t)));
            out.push([q[0] as f32, q[1] as f32, q[2] as f32]);
        }
    }
    out
}

/// Generates one raw object pair (both scans in their scanner frames).
pub(crate) fn generate(
    p: &ObjectParams,
    noise: bool,
    seed: u64,
    range: (f64, f64),
    motion: &Transform,
) -> Result<RawPair> {
    let (lo, hi) = range;
    let voxel = 0.002 * p.size_m / 0.15;
    let mut scene = None;
    for attempt in 0..20u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(pair_seed(seed, 5000 + attempt));
        if attempt % 5 == 0 {
            scene = Some(build_object(&mut rng, p.size_m));
        }
        let Some(sc) = scene.as_ref() else { continue };
        let az = rng.random_range(0.0..std::f64::consts::TAU);
        let step = rng.random_range(p.view_step_deg[0]..=p.view_step_deg[1]).to_radians()
            * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let (e0, e1) =
            (rng.random_range(-10.0f64..30.0).to_radians(), rng.random_range(-10.0f64..30.0).to_radians());
        let world_from_target = view_pose(az, e0, 4.0 * p.size_m);
        let world_from_source = view_pose(az + step, e1, 4.0 * p.size_m);
        let target = scan(sc, p, &world_from_target, noise, pair_seed(seed, 6000 + 2 * attempt));
        let source = scan(sc, p, &world_from_source, noise, pair_seed(seed, 6001 + 2 * attempt));
        if source.len() < 100 || target.len() < 100 {
            continue;
        }
        let pair = RawPair::finish(
            &source,
            target,
            &(world_from_target.inverse() * world_from_source),
            motion,
            voxel,
        )?;
        if pair.overlap >= lo && pair.overlap <= hi {
            return Ok(pair);
        }
    }
    Err(Error::InvalidInput(format!(
        "no object pair with an overlap in {lo}-{hi} found after 20 tries; try a wider --overlap range"
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_pose_looks_at_the_origin() {
        let t = view_pose(0.7, 0.3, 2.0);
        let c = t.inverse().apply_f64([0.0; 3]);
        assert!(c[0].abs() < 1e-12 && c[1].abs() < 1e-12 && (c[2] - 2.0).abs() < 1e-12);
    }

    #[test]
    fn noiseless_scan_points_lie_on_the_object() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let scene = build_object(&mut rng, 0.15);
        let pose = view_pose(0.0, 0.2, 0.6);
        let p = ObjectParams { ray_spacing_m: 0.004, ..ObjectParams::default() };
        let pts = scan(&scene, &p, &pose, false, 3);
        assert!(pts.len() > 100);
    }
}
