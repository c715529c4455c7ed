//! A k-d tree over 3-D points (kiddo), shared by normals, FPFH, ICP and fitness.
//!
//! Queries return neighbours sorted by distance (ties in kiddo's deterministic order), with
//! squared Euclidean distances.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::cloud::Point;
use crate::error::{Error, Result};

/// A k-d tree over 3-D points.
pub struct PointIndex {
    tree: Option<ImmutableKdTree<f32, 3>>,
    len: usize,
}

impl std::fmt::Debug for PointIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PointIndex").field("len", &self.len).finish_non_exhaustive()
    }
}

impl PointIndex {
    /// Builds the index.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if kiddo refuses the points (for example too many identical ones).
    pub fn new(points: &[Point]) -> Result<Self> {
        if points.is_empty() {
            return Ok(Self { tree: None, len: 0 });
        }
        let tree = ImmutableKdTree::new_from_slice(points)
            .map_err(|e| Error::InvalidInput(format!("cannot index points: {e:?}")))?;
        Ok(Self { tree: Some(tree), len: points.len() })
    }

    /// Number of indexed points.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the index is empty.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest point: `(index, squared distance)`, or `None` if the index is empty.
    #[must_use]
    pub fn nearest(&self, q: &Point) -> Option<(u32, f32)> {
        let tree = self.tree.as_ref()?;
        let r = tree.query(q).nearest_one::<SquaredEuclidean<f32>>().execute();
        Some((r.item, r.distance))
    }

    /// Up to `k` nearest points within `radius_m`, sorted by distance, appended to `out` as
    /// `(index, squared distance)` after clearing it.
    pub fn knn_within(&self, q: &Point, k: usize, radius_m: f32, out: &mut Vec<(u32, f32)>) {
        out.clear();
        let (Some(tree), Some(k)) = (self.tree.as_ref(), NonZeroUsize::new(k)) else {
            return;
        };
        let r2 = radius_m * radius_m;
        let res = tree.query(q).nearest_n::<SquaredEuclidean<f32>>(k).within(r2).execute();
        out.extend(res.into_iter().filter(|r| r.distance <= r2).map(|r| (r.item, r.distance)));
    }

    /// The `k` nearest points, sorted by distance.
    pub fn knn(&self, q: &Point, k: usize, out: &mut Vec<(u32, f32)>) {
        out.clear();
        let (Some(tree), Some(k)) = (self.tree.as_ref(), NonZeroUsize::new(k)) else {
            return;
        };
        let res = tree.query(q).nearest_n::<SquaredEuclidean<f32>>(k).execute();
        out.extend(res.into_iter().map(|r| (r.item, r.distance)));
    }
}

/// `k` nearest within `radius_m` of every point of `queries`, through a [`RadiusGrid`] where one
/// can be built for `points` (the same neighbours, faster), else through `index`: one
/// searcher for a parallel loop over queries.
pub(crate) enum RadiusSearch<'a> {
    Grid(crate::geometry::RadiusGrid),
    Tree(&'a PointIndex, f32),
}

impl<'a> RadiusSearch<'a> {
    pub(crate) fn new(points: &[Point], index: &'a PointIndex, radius_m: f32) -> Self {
        match crate::geometry::RadiusGrid::new(points, radius_m) {
            Some(g) => Self::Grid(g),
            None => Self::Tree(index, radius_m),
        }
    }

    /// As [`PointIndex::knn_within`] at the searcher's radius.
    pub(crate) fn knn_within(&self, q: &Point, k: usize, out: &mut Vec<(u32, f32)>) {
        match self {
            Self::Grid(g) => g.knn_within(q, k, out),
            Self::Tree(index, r) => index.knn_within(q, k, *r, out),
        }
    }
}

/// The nearest point of `points` to each query, for queries that only use it within
/// `radius_m`: through a [`RadiusGrid`](crate::geometry::RadiusGrid) where one can be built (27
/// cells instead of a tree descent), else through `index`. What ICP and the overlap measures
/// need.
pub(crate) enum NearestSearch<'a> {
    Grid(crate::geometry::RadiusGrid),
    Tree(&'a PointIndex),
}

impl<'a> NearestSearch<'a> {
    pub(crate) fn new(points: &[Point], index: &'a PointIndex, radius_m: f64) -> Self {
        match crate::geometry::RadiusGrid::new(points, radius_m as f32) {
            Some(g) => Self::Grid(g),
            None => Self::Tree(index),
        }
    }

    /// The nearest point `(index, squared distance)` whenever it lies within the radius (then
    /// kiddo's, up to the choice between points at exactly equal distances: the grid takes the
    /// lowest index); otherwise a farther point or `None`. Callers keep only answers within the
    /// radius.
    pub(crate) fn nearest(&self, q: &Point) -> Option<(u32, f32)> {
        match self {
            Self::Grid(g) => g.nearest_candidate(q),
            Self::Tree(index) => index.nearest(q),
        }
    }
}
