//! Point clouds and correspondences, the values that flow between pipeline stages.

use crate::error::{Error, Result};

/// A 3-D point (x, y, z) in metres, stored as f32 like every scanner's output.
pub type Point = [f32; 3];

/// An 8-bit colour (red, green, blue), what PLY's `uchar red green blue` and PCD's packed `rgb`
/// hold.
pub type Rgb = [u8; 3];

/// The largest extent a cloud may have along an axis, metres (1000 km): far more than any scan
/// or map that is registered as one piece, and where an f32 coordinate relative to the cloud's
/// origin still resolves 6 cm. A larger extent is a corrupt file (values of 1e38) or coordinates
/// in another unit; [`PointCloud::validate`] refuses it, so no stage sees an infinite extent.
pub const MAX_EXTENT_M: f64 = 1e6;

/// A point cloud: positions and, optionally, unit normals and colours of the same length.
///
/// Positions are f32 relative to `origin_m` (f64): the point's coordinates in the cloud's own
/// frame are `origin_m + points[i]`. The origin is zero unless the cloud was read from f64
/// coordinates far from zero (survey or map coordinates, see [`PointCloud::from_f64`]), where f32
/// alone would lose the centimetres (0.5 m steps at a northing of 5,000,000 m).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions in metres, relative to `origin_m`.
    pub points: Vec<Point>,
    /// Unit normals, one per point, if known.
    pub normals: Option<Vec<Point>>,
    /// Colours, one per point, if the file had them. Registration does not use them; they are
    /// read so that what is written back (`dfc register --output`) keeps them.
    pub colors: Option<Vec<Rgb>>,
    /// Where the positions are measured from, metres, in the cloud's frame.
    pub origin_m: [f64; 3],
}

/// Coordinates beyond this many metres from zero are stored relative to an origin (f32 spacing
/// there: 61 micrometres, and growing with the distance).
pub const FAR_FROM_ZERO_M: f64 = 1000.0;

impl PointCloud {
    /// A cloud from positions only (origin zero).
    #[must_use]
    pub fn new(points: Vec<Point>) -> Self {
        Self { points, normals: None, colors: None, origin_m: [0.0; 3] }
    }

    /// A cloud from f64 positions: when the first point lies farther than [`FAR_FROM_ZERO_M`]
    /// from zero on some axis, the positions are stored relative to that point rounded to whole
    /// metres (so a cloud spanning 10 km keeps millimetres), else as they are.
    #[must_use]
    pub fn from_f64(points: &[[f64; 3]], normals: Option<Vec<Point>>) -> Self {
        let origin_m = points
            .first()
            .filter(|p| p.iter().any(|c| c.abs() > FAR_FROM_ZERO_M && c.is_finite()))
            .map_or([0.0; 3], |p| p.map(f64::round));
        let points = points
            .iter()
            .map(|p| [(p[0] - origin_m[0]) as f32, (p[1] - origin_m[1]) as f32, (p[2] - origin_m[2]) as f32])
            .collect();
        Self { points, normals, colors: None, origin_m }
    }

    /// The same cloud with `colors` (one per point; see [`PointCloud::validate`]).
    #[must_use]
    pub fn with_colors(self, colors: Option<Vec<Rgb>>) -> Self {
        Self { colors, ..self }
    }

    /// The positions in the cloud's own coordinates, f64 (`origin_m + points[i]`).
    pub fn coordinates_m(&self) -> impl Iterator<Item = [f64; 3]> + '_ {
        let o = self.origin_m;
        self.points
            .iter()
            .map(move |p| [f64::from(p[0]) + o[0], f64::from(p[1]) + o[1], f64::from(p[2]) + o[2]])
    }

    /// The same cloud with its positions relative to `origin_m` instead (f64 arithmetic, then
    /// f32): what registration uses to bring two far-away clouds near zero together.
    #[must_use]
    pub fn relative_to(&self, origin_m: [f64; 3]) -> Self {
        let d =
            [self.origin_m[0] - origin_m[0], self.origin_m[1] - origin_m[1], self.origin_m[2] - origin_m[2]];
        let points = self
            .points
            .iter()
            .map(|p| {
                [
                    (f64::from(p[0]) + d[0]) as f32,
                    (f64::from(p[1]) + d[1]) as f32,
                    (f64::from(p[2]) + d[2]) as f32,
                ]
            })
            .collect();
        Self { points, normals: self.normals.clone(), colors: self.colors.clone(), origin_m }
    }

    /// Number of points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Checks that the cloud is non-empty, that every coordinate is finite, that it spans at most
    /// [`MAX_EXTENT_M`] along each axis and, if normals or colours are present, that there is one
    /// per point. `what` names the cloud in the message (a path or
    /// "source").
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `what` and the first offending point.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.points.is_empty() {
            return Err(Error::InvalidInput(format!("point cloud has no points: {what}")));
        }
        let ((lo, hi), finite) = bounds_of(&self.points);
        if !finite {
            let i = self.points.iter().position(|p| !p.iter().all(|c| c.is_finite())).unwrap_or(0);
            return Err(Error::InvalidInput(format!(
                "point {i} has a non-finite coordinate {:?} (NaN or infinite): {what}",
                self.points[i]
            )));
        }
        let extent = [0, 1, 2].map(|k| f64::from(hi[k]) - f64::from(lo[k]));
        if extent.iter().any(|&e| e > MAX_EXTENT_M) {
            return Err(Error::InvalidInput(format!(
                "the cloud's extent is too large: it spans {:.3e} x {:.3e} x {:.3e} m, more than {MAX_EXTENT_M:.0e} m along an axis (a corrupt file, or coordinates not in metres): {what}",
                extent[0], extent[1], extent[2]
            )));
        }
        if let Some(n) = &self.normals
            && n.len() != self.points.len()
        {
            return Err(Error::InvalidInput(format!(
                "{} normals for {} points: {what}",
                n.len(),
                self.points.len()
            )));
        }
        if let Some(c) = &self.colors
            && c.len() != self.points.len()
        {
            return Err(Error::InvalidInput(format!(
                "{} colours for {} points: {what}",
                c.len(),
                self.points.len()
            )));
        }
        Ok(())
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for an empty cloud.
    #[must_use]
    pub fn bounds(&self) -> Option<(Point, Point)> {
        (!self.points.is_empty()).then(|| bounds_of(&self.points).0)
    }
}

/// The bounding box `(min, max)` of `points` (NaN coordinates ignored; infinite and inverted for
/// none) and whether every coordinate is finite, in one pass.
///
/// Four points (twelve lanes) at a time, so that the compiler keeps the box in vector registers;
/// a lane's minimum and maximum are those of [`f32::min`] and [`f32::max`] (a NaN never wins).
#[must_use]
pub(crate) fn bounds_of(points: &[Point]) -> ((Point, Point), bool) {
    let flat = points.as_flattened();
    let mut lo = [f32::INFINITY; 12];
    let mut hi = [f32::NEG_INFINITY; 12];
    let mut finite = [true; 12];
    let mut chunks = flat.chunks_exact(12);
    for c in &mut chunks {
        for j in 0..12 {
            let x = c[j];
            lo[j] = if x < lo[j] { x } else { lo[j] };
            hi[j] = if x > hi[j] { x } else { hi[j] };
            finite[j] &= x.is_finite();
        }
    }
    for (j, &x) in chunks.remainder().iter().enumerate() {
        lo[j] = if x < lo[j] { x } else { lo[j] };
        hi[j] = if x > hi[j] { x } else { hi[j] };
        finite[j] &= x.is_finite();
    }
    let mut b = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for j in 0..12 {
        b.0[j % 3] = b.0[j % 3].min(lo[j]);
        b.1[j % 3] = b.1[j % 3].max(hi[j]);
    }
    (b, finite.iter().all(|&f| f))
}

/// Putative correspondences: `source[i]` is believed to match `target[i]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Correspondences {
    /// Source points (in the source frame), metres.
    pub source: Vec<Point>,
    /// Target points (in the target frame), metres.
    pub target: Vec<Point>,
    /// Index of each source point in the source cloud it came from, if known.
    pub source_index: Vec<u32>,
    /// Index of each target point in the target cloud it came from, if known.
    pub target_index: Vec<u32>,
}

impl Correspondences {
    /// Correspondences from two equally long lists of points (indices are the positions).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if the lengths differ or a coordinate is not finite.
    pub fn from_points(source: Vec<Point>, target: Vec<Point>) -> Result<Self> {
        if source.len() != target.len() {
            return Err(Error::InvalidInput(format!(
                "{} source points but {} target points in the correspondences",
                source.len(),
                target.len()
            )));
        }
        if source.iter().chain(&target).any(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidInput(
                "correspondences contain a non-finite coordinate (NaN or infinite)".into(),
            ));
        }
        let n = source.len() as u32;
        Ok(Self { source, target, source_index: (0..n).collect(), target_index: (0..n).collect() })
    }

    /// Number of correspondences.
    #[must_use]
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// Whether there are none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 14, item 8: a cloud spanning +-3e38 m is refused for its extent, naming it.
    #[test]
    fn validate_refuses_an_extent_beyond_a_thousand_kilometres() {
        let huge = PointCloud::new(vec![[0.0; 3], [3e38, 0.0, 0.0], [-3e38, 1.0, 0.0]]);
        let m = huge.validate("huge.ply").unwrap_err().to_string();
        assert!(m.contains("the cloud's extent is too large") && m.contains("6.000e38 x 1.000e0"), "{m}");
        assert!(m.ends_with(": huge.ply"), "{m}");
        let survey =
            PointCloud::from_f64(&[[455_000.0, 5_430_000.0, 100.0], [456_000.0, 5_431_000.0, 90.0]], None);
        survey.validate("survey.las").unwrap();
        let wide = PointCloud::new(vec![[0.0; 3], [1.5e6, 0.0, 0.0]]);
        assert!(wide.validate("wide").is_err());
    }
}
