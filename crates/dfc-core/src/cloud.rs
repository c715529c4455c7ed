//! Point clouds and correspondences, the values that flow between pipeline stages.

use crate::error::{Error, Result};

/// A 3-D point (x, y, z) in metres, stored as f32 like every scanner's output.
pub type Point = [f32; 3];

/// A point cloud: positions and, optionally, unit normals of the same length.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions in metres.
    pub points: Vec<Point>,
    /// Unit normals, one per point, if known.
    pub normals: Option<Vec<Point>>,
}

impl PointCloud {
    /// A cloud from positions only.
    #[must_use]
    pub fn new(points: Vec<Point>) -> Self {
        Self { points, normals: None }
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

    /// Checks that the cloud is non-empty, that every coordinate is finite and, if normals are
    /// present, that there is one per point. `what` names the cloud in the message (a path or
    /// "source").
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming `what` and the first offending point.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.points.is_empty() {
            return Err(Error::InvalidInput(format!("point cloud has no points: {what}")));
        }
        if let Some(i) = self.points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidInput(format!(
                "point {i} has a non-finite coordinate {:?} (NaN or infinite): {what}",
                self.points[i]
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
        Ok(())
    }

    /// Axis-aligned bounding box `(min, max)`; `None` for an empty cloud.
    #[must_use]
    pub fn bounds(&self) -> Option<(Point, Point)> {
        let first = *self.points.first()?;
        let mut lo = first;
        let mut hi = first;
        for p in &self.points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Some((lo, hi))
    }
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
