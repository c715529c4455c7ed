//! Analytic scene primitives and a bounding-volume hierarchy for ray casting.
//!
//! Every primitive is exact (no meshes): a rectangle with rectangular holes (walls with doors
//! and windows, floors, facades), an oriented box, a capped cylinder and an ellipsoid. A
//! binary BVH (median split on the longest axis of the centroids) answers closest-hit and
//! any-hit queries; with a few hundred primitives a query costs about a microsecond.

use crate::math::{V3, add, cross, dot, mat_t_vec, mat_vec, normalize, scale, sub};

/// How a surface returns a ray.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// A solid surface: the sensor's ordinary noise model.
    Solid,
    /// Foliage (tree crowns, bushes): rays return from a random depth inside the crown and many
    /// do not return at all, so the surface is a noisy blob.
    Foliage,
}

/// One analytic shape.
#[derive(Debug, Clone)]
pub enum Shape {
    /// The rectangle `origin + a * u + b * v`, `0 <= a <= width_m`, `0 <= b <= height_m`
    /// (`u`, `v` orthonormal), minus the rectangular `holes` `[a0, b0, a1, b1]`.
    Quad {
        /// A corner, metres.
        origin: V3,
        /// First edge direction (unit).
        u: V3,
        /// Second edge direction (unit, orthogonal to `u`).
        v: V3,
        /// Extent along `u`, metres.
        width_m: f64,
        /// Extent along `v`, metres.
        height_m: f64,
        /// Openings `[a0, b0, a1, b1]` in the rectangle's coordinates, metres.
        holes: Vec<[f64; 4]>,
    },
    /// A box of half sizes `half_m` along the columns of `rotation` (world from local), centred
    /// on `center`.
    Box {
        /// Centre, metres.
        center: V3,
        /// World-from-local rotation.
        rotation: [[f64; 3]; 3],
        /// Half extents, metres.
        half_m: V3,
    },
    /// A capped cylinder around the local z axis (third column of `rotation`), centred on
    /// `center`.
    Cylinder {
        /// Centre, metres.
        center: V3,
        /// World-from-local rotation.
        rotation: [[f64; 3]; 3],
        /// Radius, metres.
        radius_m: f64,
        /// Half length, metres.
        half_length_m: f64,
    },
    /// An ellipsoid with semi-axes `radii_m` along the columns of `rotation`.
    Ellipsoid {
        /// Centre, metres.
        center: V3,
        /// World-from-local rotation.
        rotation: [[f64; 3]; 3],
        /// Semi-axes, metres.
        radii_m: V3,
    },
}

/// A shape with its material.
#[derive(Debug, Clone)]
pub struct Primitive {
    /// Geometry.
    pub shape: Shape,
    /// How it returns rays.
    pub material: Material,
}

/// A ray hit: distance along the (unit) direction, unit normal, material.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Distance from the origin, metres.
    pub t: f64,
    /// Unit surface normal (either side).
    pub normal: V3,
    /// Material of the surface hit.
    pub material: Material,
}

const EPS: f64 = 1e-9;

impl Shape {
    pub(crate) fn aabb(&self) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut grow = |p: V3| {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        };
        match self {
            Shape::Quad { origin, u, v, width_m, height_m, .. } => {
                for (a, b) in [(0.0, 0.0), (*width_m, 0.0), (0.0, *height_m), (*width_m, *height_m)] {
                    grow(add(*origin, add(scale(*u, a), scale(*v, b))));
                }
            }
            Shape::Box { center, rotation, half_m } => {
                for k in 0..3 {
                    let e: f64 = (0..3).map(|c| (rotation[k][c] * half_m[c]).abs()).sum();
                    lo[k] = center[k] - e;
                    hi[k] = center[k] + e;
                }
            }
            Shape::Cylinder { center, rotation, radius_m, half_length_m } => {
                let half = [*radius_m, *radius_m, *half_length_m];
                for k in 0..3 {
                    let e: f64 = (0..3).map(|c| (rotation[k][c] * half[c]).abs()).sum();
                    lo[k] = center[k] - e;
                    hi[k] = center[k] + e;
                }
            }
            Shape::Ellipsoid { center, rotation, radii_m } => {
                for k in 0..3 {
                    let e: f64 = (0..3).map(|c| (rotation[k][c] * radii_m[c]).powi(2)).sum::<f64>().sqrt();
                    lo[k] = center[k] - e;
                    hi[k] = center[k] + e;
                }
            }
        }
        (lo, hi)
    }

    /// Closest intersection with `t` in `(t_min, t_max)`: `(t, normal)`.
    fn intersect(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> Option<(f64, V3)> {
        match self {
            Shape::Quad { origin, u, v, width_m, height_m, holes } => {
                let n = cross(*u, *v);
                let den = dot(d, n);
                if den.abs() < EPS {
                    return None;
                }
                let t = dot(sub(*origin, o), n) / den;
                if t <= t_min || t >= t_max {
                    return None;
                }
                let p = sub(add(o, scale(d, t)), *origin);
                let (a, b) = (dot(p, *u), dot(p, *v));
                if a < 0.0 || b < 0.0 || a > *width_m || b > *height_m {
                    return None;
                }
                if holes.iter().any(|h| a > h[0] && a < h[2] && b > h[1] && b < h[3]) {
                    return None;
                }
                Some((t, n))
            }
            Shape::Box { center, rotation, half_m } => {
                let lo = mat_t_vec(rotation, sub(o, *center));
                let ld = mat_t_vec(rotation, d);
                let (mut t0, mut t1) = (t_min, t_max);
                let mut axis = usize::MAX;
                let mut sign = 0.0;
                for k in 0..3 {
                    if ld[k].abs() < EPS {
                        if lo[k].abs() > half_m[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ld[k];
                    let mut ta = (-half_m[k] - lo[k]) * inv;
                    let mut tb = (half_m[k] - lo[k]) * inv;
                    let mut s = -1.0;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                        s = 1.0;
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis = k;
                        sign = s;
                    }
                    t1 = t1.min(tb);
                    if t0 > t1 {
                        return None;
                    }
                }
                if axis == usize::MAX {
                    return None; // origin inside the box
                }
                let mut ln = [0.0; 3];
                ln[axis] = sign;
                Some((t0, mat_vec(rotation, ln)))
            }
            Shape::Cylinder { center, rotation, radius_m, half_length_m } => {
                let lo = mat_t_vec(rotation, sub(o, *center));
                let ld = mat_t_vec(rotation, d);
                let mut best: Option<(f64, V3)> = None;
                let mut take = |t: f64, n: V3| {
                    if t > t_min && t < t_max && best.is_none_or(|b| t < b.0) {
                        best = Some((t, n));
                    }
                };
                let a = ld[0] * ld[0] + ld[1] * ld[1];
                if a > EPS {
                    let b = lo[0] * ld[0] + lo[1] * ld[1];
                    let c = lo[0] * lo[0] + lo[1] * lo[1] - radius_m * radius_m;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let sq = disc.sqrt();
                        for t in [(-b - sq) / a, (-b + sq) / a] {
                            let z = lo[2] + t * ld[2];
                            if z.abs() <= *half_length_m {
                                take(t, [lo[0] + t * ld[0], lo[1] + t * ld[1], 0.0]);
                            }
                        }
                    }
                }
                if ld[2].abs() > EPS {
                    for (zc, nz) in [(*half_length_m, 1.0), (-*half_length_m, -1.0)] {
                        let t = (zc - lo[2]) / ld[2];
                        let (x, y) = (lo[0] + t * ld[0], lo[1] + t * ld[1]);
                        if x * x + y * y <= radius_m * radius_m {
                            take(t, [0.0, 0.0, nz]);
                        }
                    }
                }
                best.map(|(t, n)| (t, normalize(mat_vec(rotation, n))))
            }
            Shape::Ellipsoid { center, rotation, radii_m } => {
                let lo = mat_t_vec(rotation, sub(o, *center));
                let ld = mat_t_vec(rotation, d);
                let so = [lo[0] / radii_m[0], lo[1] / radii_m[1], lo[2] / radii_m[2]];
                let sd = [ld[0] / radii_m[0], ld[1] / radii_m[1], ld[2] / radii_m[2]];
                let a = dot(sd, sd);
                let b = dot(so, sd);
                let c = dot(so, so) - 1.0;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let t = [(-b - sq) / a, (-b + sq) / a].into_iter().find(|&t| t > t_min && t < t_max)?;
                let p = add(lo, scale(ld, t));
                let ln = [
                    p[0] / (radii_m[0] * radii_m[0]),
                    p[1] / (radii_m[1] * radii_m[1]),
                    p[2] / (radii_m[2] * radii_m[2]),
                ];
                Some((t, normalize(mat_vec(rotation, ln))))
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: first primitive; inner: index of the left child (the right one is `left + 1`).
    start: u32,
    /// Number of primitives of a leaf; 0 for an inner node.
    count: u32,
}

/// A set of primitives with a BVH, ready for ray casting. Immutable once built.
#[derive(Debug, Clone)]
pub struct Scene {
    prims: Vec<Primitive>,
    nodes: Vec<Node>,
}

impl Scene {
    /// Builds the BVH over `prims` (deterministic: ties in the median split keep input order).
    #[must_use]
    pub fn new(prims: Vec<Primitive>) -> Self {
        let boxes: Vec<([f64; 3], [f64; 3])> = prims.iter().map(|p| p.shape.aabb()).collect();
        let mut order: Vec<u32> = (0..prims.len() as u32).collect();
        let mut nodes = vec![Node { lo: [0.0; 3], hi: [0.0; 3], start: 0, count: 0 }];
        if !prims.is_empty() {
            build(&boxes, &mut order, 0, prims.len(), 0, &mut nodes);
        }
        let mut slots: Vec<Option<Primitive>> = prims.into_iter().map(Some).collect();
        let prims = order.iter().filter_map(|&i| slots[i as usize].take()).collect();
        Self { prims, nodes }
    }

    /// Number of primitives.
    #[must_use]
    pub fn len(&self) -> usize {
        self.prims.len()
    }

    /// Whether the scene is empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.prims.is_empty()
    }

    /// The closest hit along the unit direction `d` from `o` with distance in `(t_min, t_max)`.
    #[must_use]
    pub fn cast(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> Option<Hit> {
        self.traverse(o, d, t_min, t_max, false)
    }

    /// Whether anything lies along `d` from `o` with distance in `(t_min, t_max)`.
    #[must_use]
    pub fn occluded(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> bool {
        self.traverse(o, d, t_min, t_max, true).is_some()
    }

    fn traverse(&self, o: V3, d: V3, t_min: f64, mut t_max: f64, any: bool) -> Option<Hit> {
        if self.prims.is_empty() {
            return None;
        }
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let mut stack = [0u32; 64];
        let mut sp = 1;
        let mut best: Option<Hit> = None;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if !slab(node, o, inv, t_min, t_max) {
                continue;
            }
            if node.count > 0 {
                for p in &self.prims[node.start as usize..(node.start + node.count) as usize] {
                    if let Some((t, normal)) = p.shape.intersect(o, d, t_min, t_max) {
                        t_max = t;
                        best = Some(Hit { t, normal, material: p.material });
                        if any {
                            return best;
                        }
                    }
                }
            } else if sp + 2 <= stack.len() {
                stack[sp] = node.start;
                stack[sp + 1] = node.start + 1;
                sp += 2;
            }
        }
        best
    }
}

#[inline]
fn slab(n: &Node, o: V3, inv: V3, t_min: f64, t_max: f64) -> bool {
    let (mut t0, mut t1) = (t_min, t_max);
    for k in 0..3 {
        let mut a = (n.lo[k] - o[k]) * inv[k];
        let mut b = (n.hi[k] - o[k]) * inv[k];
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        // NaN (0 * inf) leaves the interval unchanged.
        if a > t0 {
            t0 = a;
        }
        if b < t1 {
            t1 = b;
        }
        if t0 > t1 {
            return false;
        }
    }
    true
}

fn build(
    boxes: &[([f64; 3], [f64; 3])],
    order: &mut [u32],
    start: usize,
    end: usize,
    node: usize,
    nodes: &mut Vec<Node>,
) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut clo = [f64::INFINITY; 3];
    let mut chi = [f64::NEG_INFINITY; 3];
    for &i in &order[start..end] {
        let (a, b) = boxes[i as usize];
        for k in 0..3 {
            lo[k] = lo[k].min(a[k]);
            hi[k] = hi[k].max(b[k]);
            let c = 0.5 * (a[k] + b[k]);
            clo[k] = clo[k].min(c);
            chi[k] = chi[k].max(c);
        }
    }
    // Slightly padded so that flat boxes (an axis-aligned quad) are never empty.
    for k in 0..3 {
        lo[k] -= 1e-6;
        hi[k] += 1e-6;
    }
    let count = end - start;
    if count <= 2 {
        nodes[node] = Node { lo, hi, start: start as u32, count: count as u32 };
        return;
    }
    let axis = (0..3).max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b]))).unwrap_or(0);
    let key = |i: &u32| {
        let (a, b) = boxes[*i as usize];
        a[axis] + b[axis]
    };
    order[start..end].sort_by(|a, b| key(a).total_cmp(&key(b)));
    let mid = start + count / 2;
    let left = nodes.len();
    nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], start: 0, count: 0 });
    nodes.push(Node { lo: [0.0; 3], hi: [0.0; 3], start: 0, count: 0 });
    nodes[node] = Node { lo, hi, start: left as u32, count: 0 };
    build(boxes, order, start, mid, left, nodes);
    build(boxes, order, mid, end, left + 1, nodes);
}

/// Helpers that append primitives in world coordinates.
#[derive(Debug, Default, Clone)]
pub struct SceneBuilder {
    /// The primitives so far.
    pub prims: Vec<Primitive>,
}

impl SceneBuilder {
    /// A rectangle with holes (see [`Shape::Quad`]).
    pub fn quad(&mut self, origin: V3, u: V3, v: V3, width_m: f64, height_m: f64, holes: Vec<[f64; 4]>) {
        if width_m > 0.0 && height_m > 0.0 {
            self.prims.push(Primitive {
                shape: Shape::Quad { origin, u: normalize(u), v: normalize(v), width_m, height_m, holes },
                material: Material::Solid,
            });
        }
    }

    /// A box with centre `center`, rotated by `yaw` about z, half sizes `half_m`.
    pub fn box_yaw(&mut self, center: V3, yaw: f64, half_m: V3) {
        self.box_rot(center, crate::math::rot_z(yaw), half_m);
    }

    /// A box with an arbitrary world-from-local rotation.
    pub fn box_rot(&mut self, center: V3, rotation: [[f64; 3]; 3], half_m: V3) {
        if half_m.iter().all(|&h| h > 0.0) {
            self.prims.push(Primitive {
                shape: Shape::Box { center, rotation, half_m },
                material: Material::Solid,
            });
        }
    }

    /// A cylinder with the given rotation (axis = third column), centre, radius and length.
    pub fn cylinder(&mut self, center: V3, rotation: [[f64; 3]; 3], radius_m: f64, length_m: f64) {
        self.prims.push(Primitive {
            shape: Shape::Cylinder { center, rotation, radius_m, half_length_m: 0.5 * length_m },
            material: Material::Solid,
        });
    }

    /// A vertical cylinder standing on `base` (the centre of its bottom disc).
    pub fn vertical_cylinder(&mut self, base: V3, radius_m: f64, height_m: f64) {
        let c = [base[0], base[1], base[2] + 0.5 * height_m];
        self.cylinder(c, crate::math::rot_z(0.0), radius_m, height_m);
    }

    /// An ellipsoid rotated by `yaw` about z.
    pub fn ellipsoid(&mut self, center: V3, yaw: f64, radii_m: V3, material: Material) {
        self.prims.push(Primitive {
            shape: Shape::Ellipsoid { center, rotation: crate::math::rot_z(yaw), radii_m },
            material,
        });
    }

    /// The finished scene.
    #[must_use]
    pub fn build(self) -> Scene {
        Scene::new(self.prims)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bvh_matches_brute_force() {
        let mut b = SceneBuilder::default();
        for i in 0..40 {
            let x = f64::from(i) * 0.37 - 7.0;
            b.box_yaw([x, (x * 1.3).sin(), 0.2 * x], x, [0.2, 0.3, 0.1]);
            b.vertical_cylinder([x, 2.0, 0.0], 0.1, 1.0 + 0.01 * x);
            b.ellipsoid([x, -2.0, 0.5], x, [0.3, 0.2, 0.1], Material::Solid);
        }
        b.quad(
            [-10.0, -10.0, -1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            20.0,
            20.0,
            vec![[1.0, 1.0, 3.0, 3.0]],
        );
        let prims = b.prims.clone();
        let scene = b.build();
        for k in 0..500 {
            let a = f64::from(k) * 0.131;
            let o = [a.sin() * 9.0, a.cos() * 9.0, 3.0];
            let d = normalize([-o[0] + (a * 3.1).sin(), -o[1], -2.5 + (a * 1.7).cos()]);
            let brute = prims
                .iter()
                .filter_map(|p| p.shape.intersect(o, d, 0.0, 100.0).map(|h| h.0))
                .min_by(f64::total_cmp);
            let bvh = scene.cast(o, d, 0.0, 100.0).map(|h| h.t);
            assert_eq!(brute, bvh, "ray {k}");
            assert_eq!(brute.is_some(), scene.occluded(o, d, 0.0, 100.0));
        }
    }

    #[test]
    fn shapes_hit_where_expected() {
        let mut b = SceneBuilder::default();
        b.box_yaw([5.0, 0.0, 0.0], 0.0, [1.0, 1.0, 1.0]);
        b.vertical_cylinder([0.0, 5.0, -1.0], 0.5, 2.0);
        b.ellipsoid([0.0, -5.0, 0.0], 0.3, [2.0, 2.0, 0.5], Material::Solid);
        let s = b.build();
        let h = s.cast([0.0; 3], [1.0, 0.0, 0.0], 0.0, 100.0).unwrap();
        assert!((h.t - 4.0).abs() < 1e-12 && (h.normal[0] + 1.0).abs() < 1e-12);
        let h = s.cast([0.0; 3], [0.0, 1.0, 0.0], 0.0, 100.0).unwrap();
        assert!((h.t - 4.5).abs() < 1e-12);
        let h = s.cast([0.0; 3], [0.0, -1.0, 0.0], 0.0, 100.0).unwrap();
        assert!((h.t - 3.0).abs() < 1e-9);
        assert!(s.cast([0.0; 3], [0.0, 0.0, 1.0], 0.0, 100.0).is_none());
    }
}
