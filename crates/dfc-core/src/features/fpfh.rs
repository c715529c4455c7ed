//! Fast Point Feature Histograms (Rusu, Blodow and Beetz, ICRA 2009), 33 bins, with exactly the
//! definition `Open3D` uses (`ComputeFPFHFeature`), so that descriptors agree bin for bin:
//!
//! 1. Neighbours of a point: its `max_neighbors` nearest points within `radius_m`, the point
//!    itself first.
//! 2. SPFH: for each neighbour, the Darboux-frame triple (alpha, phi, theta) of the pair, the
//!    source of the frame being the end whose normal makes the smaller angle with the line joining
//!    them; each of the three values is binned into 11 bins, and every pair adds
//!    `100 / (neighbours - 1)` to its bins.
//! 3. FPFH = own SPFH + the neighbours' SPFH weighted by 1 / squared distance, each of the three
//!    11-bin sub-histograms of the weighted sum normalised to sum to 100.
//!
//! Everything is computed in f64 and stored as f32; rayon-parallel over points. The pair features
//! of a point's neighbours are first computed eight at a time in f32, vectorised (AVX2 where the
//! CPU has it), with the operations of the definition but for `atan2` (a polynomial arctangent);
//! a pair whose f32 values lie so near a bin edge or a decision of the definition that f32
//! rounding could change it, or whose features are undefined, is binned by the f64 definition
//! with `atan2` (about 1 % of pairs; the bounds are on `pair_bins_lanes`). Each SPFH bin counts
//! its pairs and adds the increment that many times, as the definition does. So the descriptors
//! are the definition's, bit for bit, at every SIMD level.

use rayon::prelude::*;

use crate::cloud::Point;
use crate::geometry::PointIndex;

/// One 33-bin FPFH descriptor.
pub type Fpfh = [f32; FPFH_DIM];

/// Dimension of an FPFH descriptor (three 11-bin histograms).
pub const FPFH_DIM: usize = 33;

const BINS: usize = 11;

#[inline]
fn v3(p: Point) -> [f64; 3] {
    [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]
}

/// A scalar of the pair features: f64 for the definition, f32 for the lane kernel.
trait Real:
    Copy + std::ops::Add<Output = Self> + std::ops::Sub<Output = Self> + std::ops::Mul<Output = Self>
{
}
impl Real for f32 {}
impl Real for f64 {}

#[inline(always)]
fn dot<T: Real>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn cross<T: Real>(a: [T; 3], b: [T; 3]) -> [T; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The pair feature `(alpha, phi, theta)` of `Open3D`'s `ComputePairFeatures`, or `None` where it
/// is undefined (coincident points, or a normal parallel to the joining line).
#[inline]
fn pair_features(p1: [f64; 3], n1: [f64; 3], p2: [f64; 3], n2: [f64; 3]) -> Option<[f64; 3]> {
    let mut d = [p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]];
    let len = dot(d, d).sqrt();
    if len == 0.0 {
        return None;
    }
    let angle1 = dot(n1, d) / len;
    let angle2 = dot(n2, d) / len;
    let (a, b, theta);
    // Open3D's test is acos(|angle1|) > acos(|angle2|): acos falls strictly on [0, 1], so it is
    // |angle1| < |angle2| (false, as there, where |angle2| > 1 by rounding makes acos NaN).
    if angle1.abs() < angle2.abs() && angle2.abs() <= 1.0 {
        a = n2;
        b = n1;
        d = d.map(|x| -x);
        theta = -angle2;
    } else {
        a = n1;
        b = n2;
        theta = angle1;
    }
    let v = cross(d, a);
    let vn = dot(v, v).sqrt();
    if vn == 0.0 {
        return None;
    }
    let v = v.map(|x| x / vn);
    let w = cross(a, v);
    let phi = dot(v, b);
    let alpha = dot(w, b).atan2(dot(a, b));
    Some([alpha, phi, theta])
}

/// Bin of a value already scaled to bins (`BINS * (x - lo) / (hi - lo)`): its floor, clamped to
/// `0..BINS`, `NaN` to bin 0 (as `Open3D`'s `floor` and cast). Without `floor`: truncation is the
/// floor on `[0, BINS)`, and the clamps compare the value itself.
#[inline(always)]
fn bin(t: f64) -> usize {
    if t >= 0.0 { if t >= BINS as f64 { BINS - 1 } else { t as usize } } else { 0 }
}

/// The scaled bin coordinates of alpha, phi and theta (alpha in `[-pi, pi]`, the others in
/// `[-1, 1]`), in the operation order of `Open3D`'s `ComputeFPFHFeature`.
#[inline(always)]
fn scaled(alpha: f64, phi: f64, theta: f64) -> [f64; 3] {
    [
        BINS as f64 * (alpha + std::f64::consts::PI) / (2.0 * std::f64::consts::PI),
        BINS as f64 * (phi + 1.0) * 0.5,
        BINS as f64 * (theta + 1.0) * 0.5,
    ]
}

/// The three bins of a pair by the definition (`atan2`; undefined features count as zeros).
#[inline(always)]
fn pair_bins(p1: [f64; 3], n1: [f64; 3], p2: [f64; 3], n2: [f64; 3]) -> [usize; 3] {
    let f = pair_features(p1, n1, p2, n2).unwrap_or([0.0; 3]);
    scaled(f[0], f[1], f[2]).map(bin)
}

/// Pairs per call of the lane kernel: eight f32 lanes fill an AVX2 register.
const LANES: usize = 8;

/// A scaled alpha, phi or theta of the lane kernel within this of an integer (a bin edge) goes to
/// the definition: 1e-3 bins, at least ten times the kernel's error bound (see
/// [`pair_bins_lanes`]).
const EDGE_MARGIN: f32 = 1e-3;

/// The frame's source is chosen by comparing `|angle1|` with `|angle2|` and `|angle2|` with 1;
/// the kernel decides only where each difference exceeds this (its angles err by about 5e-7).
const SWAP_MARGIN: f32 = 1e-4;

/// The kernel's `v` is trusted where `|d x a| > SINE_FLOOR * |d|` (the normal at least 2.9
/// degrees off the joining line), and its alpha where `(a.b, w.b)` is longer than this: below
/// them the normalisations amplify f32 rounding.
const SINE_FLOOR: f32 = 0.05;

/// How far from 1 a normal's squared length may be for the kernel (whose error bounds assume unit
/// normals); others go to the definition.
const UNIT_MARGIN: f32 = 1e-3;

/// `atan(r)` on `[0, 1]` (Abramowitz and Stegun 4.4.49: error 1e-5 rad; 1.2e-5 in f32 with these
/// seven-digit coefficients, `atan2_approx_within_its_bound`).
const ATAN_COEFFS: [f32; 5] = [0.999_866, -0.330_299_5, 0.180_141, -0.085_133, 0.020_835_1];

/// `atan2(y, x)` to 1.3e-5 rad from [`ATAN_COEFFS`] and the octant symmetries; `NaN` where either
/// is `NaN` or both are zero or infinite. Branch-free, so that it vectorises.
#[inline(always)]
fn atan2_approx(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    // Selects, not `min`/`max`, so that a `NaN` in either reaches the ratio.
    let (lo, hi) = if ax < ay { (ax, ay) } else { (ay, ax) };
    let r = lo / hi;
    let r2 = r * r;
    let c = ATAN_COEFFS;
    let mut a = r * (c[0] + r2 * (c[1] + r2 * (c[2] + r2 * (c[3] + r2 * c[4]))));
    a = if ay > ax { FRAC_PI_2 - a } else { a };
    a = if x < 0.0 { PI - a } else { a };
    if y < 0.0 { -a } else { a }
}

/// Whether a scaled value lies more than [`EDGE_MARGIN`] from the nearest integer (false for
/// `NaN`).
#[inline(always)]
fn off_edge(t: f32) -> bool {
    (t - f32::from((t + 0.5) as i16)).abs() > EDGE_MARGIN
}

/// The bins of `LANES` pairs `(p, n1)`-`(q[.][l], n2[.][l])` as [`pair_bins`] gives them, and for
/// each lane whether it must be computed by [`pair_bins`] instead.
///
/// The lanes compute [`pair_features`]'s operations in f32 (eight to an AVX2 register) with a
/// polynomial arctangent, so their values differ from the definition's f64 ones by a bounded
/// error; a lane is kept only where that error cannot change a decision or a bin:
/// - the frame choice: `|angle1|` and `|angle2|` differ, and `|angle2|` differs from 1, by more
///   than [`SWAP_MARGIN`] (the angles err by a few f32 ulps, about 5e-7);
/// - `v`: `|d x a| > SINE_FLOOR |d|`, so normalising it amplifies its error at most 20 times (to
///   about 3e-6); alpha: `|(a.b, w.b)| > SINE_FLOOR`, so the arctangent's argument errs by at most
///   about 6e-5 rad with the polynomial's 1.3e-5;
/// - each scaled value (11 bins over its range) more than [`EDGE_MARGIN`] from a bin edge: the
///   scaled errors are about 1e-4 (alpha), 2e-5 (phi) and 3e-6 (theta) bins, ten times less;
/// - unit normals ([`UNIT_MARGIN`]), which the bounds above assume.
///
/// Everything else (undefined features, `NaN`s, overflow) fails one of the tests and goes to
/// the definition. `lanes_agree_with_the_definition_pair_by_pair` checks every kept lane of the
/// demo pair against it.
#[inline(always)]
fn pair_bins_lanes(
    p: [f32; 3],
    n1: [f32; 3],
    q: &[[f32; LANES]; 3],
    n2: &[[f32; LANES]; 3],
) -> ([[u8; 3]; LANES], [bool; LANES]) {
    let mut bins = [[0u8; 3]; LANES];
    let mut exact = [false; LANES];
    let unit1 = (dot(n1, n1) - 1.0).abs() < UNIT_MARGIN;
    for l in 0..LANES {
        let m = [n2[0][l], n2[1][l], n2[2][l]];
        let d = [q[0][l] - p[0], q[1][l] - p[1], q[2][l] - p[2]];
        let len = dot(d, d).sqrt();
        let angle1 = dot(n1, d) / len;
        let angle2 = dot(m, d) / len;
        let (abs1, abs2) = (angle1.abs(), angle2.abs());
        let swap = abs1 < abs2 && abs2 <= 1.0;
        let sure = (abs1 - abs2).abs() > SWAP_MARGIN && (abs2 - 1.0).abs() > SWAP_MARGIN;
        let a = if swap { m } else { n1 };
        let b = if swap { n1 } else { m };
        let d = if swap { d.map(|x| -x) } else { d };
        let theta = if swap { -angle2 } else { angle1 };
        let v = cross(d, a);
        let vn = dot(v, v).sqrt();
        let v = v.map(|x| x / vn);
        let w = cross(a, v);
        let phi = dot(v, b);
        let (y, x) = (dot(w, b), dot(a, b));
        let alpha = atan2_approx(y, x);
        let half = BINS as f32 * 0.5;
        let t = [
            alpha * (BINS as f32 / (2.0 * std::f32::consts::PI)) + half,
            phi * half + half,
            theta * half + half,
        ];
        let kept = unit1
            && (dot(m, m) - 1.0).abs() < UNIT_MARGIN
            && sure
            && vn > SINE_FLOOR * len
            && x * x + y * y > SINE_FLOOR * SINE_FLOOR
            && off_edge(t[0])
            && off_edge(t[1])
            && off_edge(t[2]);
        exact[l] = !kept;
        bins[l] =
            t.map(|x| if x >= 0.0 { if x >= BINS as f32 { BINS as u8 - 1 } else { x as u8 } } else { 0 });
    }
    (bins, exact)
}

/// SPFH of point `i` over `others` (its neighbours, itself excluded).
#[inline(always)]
fn spfh_point(points: &[Point], normals: &[Point], i: usize, others: &[(u32, f32)]) -> [f64; FPFH_DIM] {
    let mut h = [0.0f64; FPFH_DIM];
    if others.is_empty() {
        return h;
    }
    let (p, n1) = (v3(points[i]), v3(normals[i]));
    let mut counts = [0u32; FPFH_DIM];
    for chunk in others.chunks(LANES) {
        // A short chunk leaves zeros in its last lanes, whose answers are not read.
        let mut q = [[0.0f32; LANES]; 3];
        let mut m = [[0.0f32; LANES]; 3];
        for (l, &(j, _)) in chunk.iter().enumerate() {
            let (a, b) = (points[j as usize], normals[j as usize]);
            for c in 0..3 {
                q[c][l] = a[c];
                m[c][l] = b[c];
            }
        }
        let (bins, exact) = pair_bins_lanes(points[i], normals[i], &q, &m);
        for (l, &(j, _)) in chunk.iter().enumerate() {
            let b = if exact[l] {
                let j = j as usize;
                pair_bins(p, n1, v3(points[j]), v3(normals[j]))
            } else {
                bins[l].map(usize::from)
            };
            counts[b[0]] += 1;
            counts[BINS + b[1]] += 1;
            counts[2 * BINS + b[2]] += 1;
        }
    }
    // The definition adds the increment once per pair: the same additions, in any order.
    let incr = 100.0 / others.len() as f64;
    for (hk, &c) in h.iter_mut().zip(&counts) {
        for _ in 0..c {
            *hk += incr;
        }
    }
    h
}

/// [`spfh_point`] compiled for AVX2 and FMA where `level` and the CPU allow (the same IEEE
/// operations: the compiler never contracts), else for the baseline.
fn spfh_at(
    level: crate::simd::Level,
    points: &[Point],
    normals: &[Point],
    i: usize,
    others: &[(u32, f32)],
) -> [f64; FPFH_DIM] {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn avx2(points: &[Point], normals: &[Point], i: usize, others: &[(u32, f32)]) -> [f64; FPFH_DIM] {
            spfh_point(points, normals, i, others)
        }
        if level.avx2() {
            // SAFETY: the CPU has AVX2 and FMA: `simd::level()` is at least `Avx2` only when
            // both were detected.
            #[allow(unsafe_code)]
            return unsafe { avx2(points, normals, i, others) };
        }
    }
    spfh_point(points, normals, i, others)
}

/// Points per call of the weighted sum.
const GROUP: usize = 4;

/// FPFH of points `first..first + out.len()` (at most [`GROUP`]) from their neighbourhoods (each
/// point itself first) and every point's SPFH, into `out`. Each block's normaliser is the sum of
/// its 11 weighted bins once they are complete (`Open3D` adds every product to it as it goes: the
/// same sum in another order, which moves the f64 normaliser by an ulp or so and an f32 output
/// bin almost never). The points of a group take turns, neighbour by neighbour.
#[inline(always)]
fn fpfh_group(
    points: &[Point],
    spfh: &[[f64; FPFH_DIM]],
    neighborhoods: &[Vec<(u32, f32)>],
    first: usize,
    out: &mut [Fpfh],
) {
    let m = out.len();
    let mut acc = [[0.0f64; FPFH_DIM]; GROUP];
    let nbs: [&[(u32, f32)]; GROUP] =
        std::array::from_fn(|g| if g < m { &neighborhoods[first + g][..] } else { &[] });
    let longest = nbs.iter().map(|nb| nb.len()).max().unwrap_or(0);
    for t in 1..longest {
        for g in 0..m {
            let Some(&(j, d2)) = nbs[g].get(t) else { continue };
            if d2 == 0.0 {
                continue;
            }
            // Open3D weights by the squared distance from its kd-tree; recompute it in f64.
            let (a, b) = (v3(points[first + g]), v3(points[j as usize]));
            let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
            let dist2 = dot(d, d);
            if dist2 == 0.0 {
                continue;
            }
            let s = &spfh[j as usize];
            // One division per neighbour instead of one per bin (Open3D divides each bin: the
            // products differ from its quotients by at most an f64 ulp).
            let w = 1.0 / dist2;
            for k in 0..FPFH_DIM {
                acc[g][k] += s[k] * w;
            }
        }
    }
    for g in 0..m {
        out[g] = [0.0; FPFH_DIM];
        if nbs[g].len() <= 1 {
            continue;
        }
        // Each block's normaliser: the sum of its weighted bins, in bin order.
        let mut sum = [0.0f64; 3];
        for k in 0..FPFH_DIM {
            sum[k / BINS] += acc[g][k];
        }
        let norm = sum.map(|s| if s == 0.0 { s } else { 100.0 / s });
        let own = &spfh[first + g];
        for k in 0..FPFH_DIM {
            out[g][k] = (acc[g][k] * norm[k / BINS] + own[k]) as f32;
        }
    }
}

/// [`fpfh_group`] compiled for AVX2 and FMA where `level` and the CPU allow, else for the
/// baseline.
fn fpfh_group_at(
    level: crate::simd::Level,
    points: &[Point],
    spfh: &[[f64; FPFH_DIM]],
    neighborhoods: &[Vec<(u32, f32)>],
    first: usize,
    out: &mut [Fpfh],
) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2,fma")]
        fn avx2(
            points: &[Point],
            spfh: &[[f64; FPFH_DIM]],
            neighborhoods: &[Vec<(u32, f32)>],
            first: usize,
            out: &mut [Fpfh],
        ) {
            fpfh_group(points, spfh, neighborhoods, first, out);
        }
        if level.avx2() {
            // SAFETY: as in `spfh_at`.
            #[allow(unsafe_code)]
            return unsafe { avx2(points, spfh, neighborhoods, first, out) };
        }
    }
    fpfh_group(points, spfh, neighborhoods, first, out);
}

/// Computes FPFH descriptors for every point.
///
/// `normals` must hold one unit normal per point; `index` must index `points`.
///
/// # Examples
/// ```
/// use dfc_core::features::compute_fpfh;
/// use dfc_core::geometry::PointIndex;
/// let pts: Vec<[f32; 3]> = (0..200).map(|i| [(i % 10) as f32 * 0.1, (i / 10) as f32 * 0.1, ((i % 7) as f32 * 0.3).sin() * 0.05]).collect();
/// let normals = vec![[0.0, 0.0, 1.0]; pts.len()];
/// let index = PointIndex::new(&pts).unwrap();
/// let f = compute_fpfh(&pts, &normals, &index, 0.25, 100);
/// assert_eq!(f.len(), pts.len());
/// ```
#[must_use]
pub fn compute_fpfh(
    points: &[Point],
    normals: &[Point],
    index: &PointIndex,
    radius_m: f64,
    max_neighbors: usize,
) -> Vec<Fpfh> {
    compute_fpfh_at(crate::simd::level(), points, normals, index, radius_m, max_neighbors)
}

/// [`compute_fpfh`] with its kernels at `level` (the same descriptors at every level).
fn compute_fpfh_at(
    level: crate::simd::Level,
    points: &[Point],
    normals: &[Point],
    index: &PointIndex,
    radius_m: f64,
    max_neighbors: usize,
) -> Vec<Fpfh> {
    let n = points.len();
    // Neighbourhoods, kept for the second pass: (index, squared distance).
    let search = crate::geometry::index::RadiusSearch::new(points, index, radius_m as f32);
    let neighborhoods: Vec<Vec<(u32, f32)>> = points
        .par_iter()
        .map_init(Vec::new, |scratch, p| {
            // The search writes every candidate of the 27 cells: a scratch buffer per thread,
            // and one allocation of the neighbourhood's size per point.
            search.knn_within(p, max_neighbors, scratch);
            scratch.clone()
        })
        .collect();
    let spfh: Vec<[f64; FPFH_DIM]> = (0..n)
        .into_par_iter()
        .map(|i| {
            let nb = &neighborhoods[i];
            spfh_at(level, points, normals, i, if nb.len() > 1 { &nb[1..] } else { &[] })
        })
        .collect();
    let mut out = vec![[0.0f32; FPFH_DIM]; n];
    out.par_chunks_mut(GROUP).enumerate().for_each(|(c, group)| {
        fpfh_group_at(level, points, &spfh, &neighborhoods, c * GROUP, group);
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{NormalOrientation, Transform, estimate_normals};

    fn wavy_surface() -> Vec<Point> {
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (i as f32 * 0.05, j as f32 * 0.05);
                pts.push([x, y, 0.2 * (3.0 * x).sin() * (2.0 * y).cos()]);
            }
        }
        pts
    }

    /// The definition as first written (one `atan2` and one increment per pair, `floor` in the
    /// bins): what [`compute_fpfh`] must reproduce bit for bit.
    fn reference(
        points: &[Point],
        normals: &[Point],
        index: &PointIndex,
        radius_m: f64,
        max_neighbors: usize,
    ) -> Vec<Fpfh> {
        use std::f64::consts::PI;
        let floor_bin = |x: f64| {
            let h = x.floor();
            if h < 0.0 {
                0
            } else if h >= BINS as f64 {
                BINS - 1
            } else {
                h as usize
            }
        };
        let search = crate::geometry::index::RadiusSearch::new(points, index, radius_m as f32);
        let neighborhoods: Vec<Vec<(u32, f32)>> = points
            .iter()
            .map(|p| {
                let mut nb = Vec::new();
                search.knn_within(p, max_neighbors, &mut nb);
                nb
            })
            .collect();
        let spfh: Vec<[f64; FPFH_DIM]> = (0..points.len())
            .map(|i| {
                let mut h = [0.0f64; FPFH_DIM];
                let nb = &neighborhoods[i];
                if nb.len() > 1 {
                    let incr = 100.0 / (nb.len() - 1) as f64;
                    let (p, nrm) = (v3(points[i]), v3(normals[i]));
                    for &(j, _) in &nb[1..] {
                        let j = j as usize;
                        let f = pair_features(p, nrm, v3(points[j]), v3(normals[j])).unwrap_or([0.0; 3]);
                        h[floor_bin(BINS as f64 * (f[0] + PI) / (2.0 * PI))] += incr;
                        h[BINS + floor_bin(BINS as f64 * (f[1] + 1.0) * 0.5)] += incr;
                        h[2 * BINS + floor_bin(BINS as f64 * (f[2] + 1.0) * 0.5)] += incr;
                    }
                }
                h
            })
            .collect();
        (0..points.len())
            .map(|i| {
                let mut out = [0.0f32; FPFH_DIM];
                let nb = &neighborhoods[i];
                if nb.len() > 1 {
                    let mut acc = [0.0f64; FPFH_DIM];
                    let mut sum = [0.0f64; 3];
                    for &(j, d2) in &nb[1..] {
                        if d2 == 0.0 {
                            continue;
                        }
                        let (a, b) = (v3(points[i]), v3(points[j as usize]));
                        let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
                        let dist2 = dot(d, d);
                        if dist2 == 0.0 {
                            continue;
                        }
                        let s = &spfh[j as usize];
                        let w = 1.0 / dist2;
                        for k in 0..FPFH_DIM {
                            acc[k] += s[k] * w;
                        }
                    }
                    for k in 0..FPFH_DIM {
                        sum[k / BINS] += acc[k];
                    }
                    for s in &mut sum {
                        if *s != 0.0 {
                            *s = 100.0 / *s;
                        }
                    }
                    for k in 0..FPFH_DIM {
                        out[k] = (acc[k] * sum[k / BINS] + spfh[i][k]) as f32;
                    }
                }
                out
            })
            .collect()
    }

    /// [`compute_fpfh`] at every SIMD level equals [`reference`] bit for bit (`NaN`s included).
    fn assert_reference_bits(points: &[Point], normals: &[Point], radius_m: f64, max_neighbors: usize) {
        let idx = PointIndex::new(points).unwrap();
        let want = reference(points, normals, &idx, radius_m, max_neighbors);
        for level in crate::simd::Level::available() {
            let got = compute_fpfh_at(level, points, normals, &idx, radius_m, max_neighbors);
            assert_eq!(got.len(), want.len());
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    g.map(f32::to_bits),
                    w.map(f32::to_bits),
                    "point {i} at {level:?}: {g:?} against {w:?}"
                );
            }
        }
    }

    #[test]
    fn same_bits_as_the_definition_on_a_surface() {
        let pts = wavy_surface();
        let idx = PointIndex::new(&pts).unwrap();
        let nrm = estimate_normals(&pts, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        assert_reference_bits(&pts, &nrm, 0.25, 100);
        assert_reference_bits(&pts, &nrm, 0.12, 7);
    }

    #[test]
    fn same_bits_as_the_definition_on_the_demo_pair() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/demo");
        for name in ["cloud_bin_0.ply", "cloud_bin_1.ply"] {
            let cloud = crate::io::read_cloud(dir.join(name)).unwrap();
            let down = crate::geometry::voxel_down(&cloud, 0.05).unwrap();
            let idx = PointIndex::new(&down.points).unwrap();
            let nrm = estimate_normals(&down.points, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
            assert_reference_bits(&down.points, &nrm, 0.25, 100);
        }
    }

    #[test]
    fn same_bits_as_the_definition_on_awkward_input() {
        // Duplicated points (a neighbour at distance zero, the point itself not first), points on
        // a line along their normals (undefined features), normals that are not unit, zero or
        // NaN, and coordinates far from the origin.
        let mut pts = wavy_surface();
        pts.truncate(400);
        let mut nrm: Vec<Point> = (0..pts.len())
            .map(|i| {
                let t = i as f32 * 0.37;
                [t.sin(), t.cos(), (t * 1.3).sin()]
            })
            .collect();
        for i in 0..40 {
            pts.push(pts[i * 7]);
            nrm.push(nrm[i * 3]);
        }
        for i in 0..20 {
            pts.push([0.5, 0.5, 0.3 + i as f32 * 0.01]);
            nrm.push([0.0, 0.0, if i % 2 == 0 { 1.0 } else { -2.0 }]);
        }
        nrm[5] = [0.0; 3];
        nrm[17] = [f32::NAN, 0.0, 1.0];
        nrm[23] = [1e-20, 0.0, 0.0];
        assert_reference_bits(&pts, &nrm, 0.2, 50);
        let far: Vec<Point> = pts.iter().map(|p| [p[0] + 4.0e3, p[1] - 6.0e3, p[2] + 120.0]).collect();
        assert_reference_bits(&far, &nrm, 0.2, 50);
        // Two clusters 10 km apart: no grid, the k-d tree's neighbourhoods.
        let split: Vec<Point> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| if i % 2 == 0 { *p } else { [p[0] + 1.0e4, p[1], p[2]] })
            .collect();
        assert!(crate::geometry::RadiusGrid::new(&split, 0.2).is_none());
        assert_reference_bits(&split, &nrm, 0.2, 50);
    }

    #[test]
    fn lanes_agree_with_the_definition_pair_by_pair() {
        // Every neighbour pair of the demo pair's source at the pipeline's settings: the lanes
        // the kernel keeps have the definition's bins; f32 and the polynomial alone would move a
        // few bins, which the lanes sent to the definition cover.
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/demo");
        let cloud = crate::io::read_cloud(dir.join("cloud_bin_1.ply")).unwrap();
        let down = crate::geometry::voxel_down(&cloud, 0.05).unwrap();
        let pts = &down.points;
        let idx = PointIndex::new(pts).unwrap();
        let nrm = estimate_normals(pts, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let search = crate::geometry::index::RadiusSearch::new(pts, &idx, 0.25);
        let (mut pairs, mut sent, mut moved) = (0usize, 0usize, 0usize);
        let mut nb = Vec::new();
        for i in 0..pts.len() {
            search.knn_within(&pts[i], 100, &mut nb);
            let (p, n1) = (v3(pts[i]), v3(nrm[i]));
            for chunk in nb[1..].chunks(LANES) {
                let mut q = [[0.0f32; LANES]; 3];
                let mut m = [[0.0f32; LANES]; 3];
                for (l, &(j, _)) in chunk.iter().enumerate() {
                    for c in 0..3 {
                        q[c][l] = pts[j as usize][c];
                        m[c][l] = nrm[j as usize][c];
                    }
                }
                let (bins, exact) = pair_bins_lanes(pts[i], nrm[i], &q, &m);
                for (l, &(j, _)) in chunk.iter().enumerate() {
                    let want = pair_bins(p, n1, v3(pts[j as usize]), v3(nrm[j as usize]));
                    let got = bins[l].map(usize::from);
                    pairs += 1;
                    if exact[l] {
                        sent += 1;
                        moved += usize::from(got != want);
                    } else {
                        assert_eq!(got, want, "pair {i}-{j}");
                    }
                }
            }
        }
        println!(
            "{pairs} pairs, {sent} sent to the definition, {moved} of them binned differently by the lanes"
        );
        assert!(pairs > 100_000);
        assert!(sent * 100 < 3 * pairs, "{sent} of {pairs} pairs sent to the definition");
    }

    #[test]
    fn atan2_approx_within_its_bound() {
        let mut worst = 0.0f64;
        let steps = 200_000;
        for s in 0..=steps {
            let angle = -std::f64::consts::PI + 2.0 * std::f64::consts::PI * f64::from(s) / f64::from(steps);
            for r in [1e-3, 1.0, 7.5e4] {
                let (y, x) = ((r * angle.sin()) as f32, (r * angle.cos()) as f32);
                let want = f64::from(y).atan2(f64::from(x));
                worst = worst.max((f64::from(atan2_approx(y, x)) - want).abs());
            }
        }
        // The alpha error budget of `pair_bins_lanes`: 1.3e-5 rad.
        assert!(worst < 1.3e-5, "{worst}");
        assert!(atan2_approx(0.0, 0.0).is_nan());
        assert!(atan2_approx(f32::NAN, 1.0).is_nan());
        assert!(atan2_approx(1.0, f32::NAN).is_nan());
    }

    #[test]
    fn invariant_under_rigid_motion() {
        let pts = wavy_surface();
        let idx = PointIndex::new(&pts).unwrap();
        let nrm = estimate_normals(&pts, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let f0 = compute_fpfh(&pts, &nrm, &idx, 0.25, 100);
        let t = Transform::from_axis_angle([0.3, -1.0, 0.4], 2.1, [4.0, -1.0, 0.5]);
        let moved: Vec<Point> = pts.iter().map(|p| t.apply(*p)).collect();
        let midx = PointIndex::new(&moved).unwrap();
        let mnrm = estimate_normals(&moved, &midx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let f1 = compute_fpfh(&moved, &mnrm, &midx, 0.25, 100);
        let mut max_diff = 0.0f32;
        let mut total = 0.0f32;
        for (a, b) in f0.iter().zip(&f1) {
            for k in 0..FPFH_DIM {
                max_diff = max_diff.max((a[k] - b[k]).abs());
                total += (a[k] - b[k]).abs();
            }
        }
        let mean = total / (f0.len() * FPFH_DIM) as f32;
        // f32 rounding of moved points can flip a point across a bin edge or a radius boundary,
        // which moves a few histogram units; on average the descriptors agree closely.
        assert!(mean < 0.05, "mean abs diff {mean}, max {max_diff}");
    }

    #[test]
    fn subhistograms_sum_to_200() {
        let pts = wavy_surface();
        let idx = PointIndex::new(&pts).unwrap();
        let nrm = estimate_normals(&pts, &idx, 0.1, 30, NormalOrientation::TowardsCentroid);
        let f = compute_fpfh(&pts, &nrm, &idx, 0.25, 100);
        for h in &f {
            for s in 0..3 {
                let sum: f32 = h[s * BINS..(s + 1) * BINS].iter().sum();
                // Own SPFH (100) plus normalised neighbour sum (100).
                assert!((sum - 200.0).abs() < 1e-2, "{sum}");
            }
        }
    }
}
