//! A k-d tree index over FPFH features, wrapping kiddo (the 3-D point index is
//! [`crate::geometry::PointIndex`]).
//!
//! Queries return neighbours sorted by distance (ties in kiddo's deterministic order), with
//! squared Euclidean distances.

use std::num::NonZeroUsize;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

#[cfg(test)]
use crate::cloud::Point;
use crate::error::{Error, Result};
use crate::features::FPFH_DIM;
#[cfg(test)]
use crate::geometry::PointIndex;

/// A k-d tree over 33-bin FPFH descriptors, built in the descriptors' principal axes.
///
/// FPFH bins are strongly correlated (each 11-bin block sums to a constant), which defeats a k-d
/// tree's axis-aligned splits in the raw coordinates. An orthogonal change of basis preserves
/// Euclidean distances, so rotating the descriptors (and each query) into their principal axes
/// gives the same nearest neighbours (up to float rounding) while the splits follow the variance.
pub struct FeatureIndex {
    tree: Option<ImmutableKdTree<f32, FPFH_DIM>>,
    /// Rows: principal axes, by decreasing variance.
    basis: Vec<[f32; FPFH_DIM]>,
    mean: [f32; FPFH_DIM],
}

impl std::fmt::Debug for FeatureIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureIndex").finish_non_exhaustive()
    }
}

/// Mean and principal axes of (an evenly strided sample of at most 2048 of) the features. Any
/// orthogonal basis keeps distances exact; the sample only has to find the main directions.
fn principal_basis(all: &[[f32; FPFH_DIM]]) -> ([f32; FPFH_DIM], Vec<[f32; FPFH_DIM]>) {
    let stride = all.len().div_ceil(2048).max(1);
    let features: Vec<[f32; FPFH_DIM]> = all.iter().step_by(stride).copied().collect();
    let features = &features[..];
    let n = features.len().max(1) as f64;
    let mut mean = [0.0f64; FPFH_DIM];
    for f in features {
        for k in 0..FPFH_DIM {
            mean[k] += f64::from(f[k]);
        }
    }
    mean = mean.map(|m| m / n);
    let mut cov = faer::Mat::<f64>::zeros(FPFH_DIM, FPFH_DIM);
    for f in features {
        let d: Vec<f64> = (0..FPFH_DIM).map(|k| f64::from(f[k]) - mean[k]).collect();
        for r in 0..FPFH_DIM {
            for c in r..FPFH_DIM {
                cov[(r, c)] += d[r] * d[c];
            }
        }
    }
    for r in 0..FPFH_DIM {
        for c in 0..r {
            cov[(r, c)] = cov[(c, r)];
        }
    }
    let identity = || {
        (0..FPFH_DIM)
            .map(|r| {
                let mut row = [0.0f32; FPFH_DIM];
                row[r] = 1.0;
                row
            })
            .collect::<Vec<_>>()
    };
    let basis = match cov.self_adjoint_eigen(faer::Side::Upper) {
        Ok(e) => {
            let u = e.U();
            // Eigenvalues ascend: take the axes from the largest down.
            (0..FPFH_DIM)
                .rev()
                .map(|c| {
                    let mut row = [0.0f32; FPFH_DIM];
                    for (r, v) in row.iter_mut().enumerate() {
                        *v = u[(r, c)] as f32;
                    }
                    row
                })
                .collect()
        }
        Err(_) => identity(),
    };
    (mean.map(|m| m as f32), basis)
}

impl FeatureIndex {
    /// Builds the index.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if kiddo refuses the features.
    pub fn new(features: &[[f32; FPFH_DIM]]) -> Result<Self> {
        let (mean, basis) = principal_basis(features);
        let mut index = Self { tree: None, basis, mean };
        if features.is_empty() {
            return Ok(index);
        }
        let rotated: Vec<[f32; FPFH_DIM]> = features.iter().map(|f| index.rotate(f)).collect();
        index.tree = Some(
            ImmutableKdTree::new_from_slice(&rotated)
                .map_err(|e| Error::InvalidInput(format!("cannot index features: {e:?}")))?,
        );
        Ok(index)
    }

    fn rotate(&self, f: &[f32; FPFH_DIM]) -> [f32; FPFH_DIM] {
        let mut d = [0.0f32; FPFH_DIM];
        for k in 0..FPFH_DIM {
            d[k] = f[k] - self.mean[k];
        }
        let mut out = [0.0f32; FPFH_DIM];
        for (o, axis) in out.iter_mut().zip(&self.basis) {
            *o = axis.iter().zip(&d).map(|(a, b)| a * b).sum();
        }
        out
    }

    /// The nearest descriptor: `(index, squared distance)`.
    #[must_use]
    pub fn nearest(&self, q: &[f32; FPFH_DIM]) -> Option<(u32, f32)> {
        let tree = self.tree.as_ref()?;
        let r = tree.query(&self.rotate(q)).nearest_one::<SquaredEuclidean<f32>>().execute();
        Some((r.item, r.distance))
    }

    /// The nearest descriptor and the squared distance of the second nearest (`f32::INFINITY`
    /// with one descriptor): `(index, squared distance, second squared distance)`.
    #[must_use]
    pub fn nearest_two(&self, q: &[f32; FPFH_DIM]) -> Option<(u32, f32, f32)> {
        let tree = self.tree.as_ref()?;
        let two =
            tree.query(&self.rotate(q)).nearest_n::<SquaredEuclidean<f32>>(NonZeroUsize::new(2)?).execute();
        let first = two.first()?;
        let second = two.get(1).map_or(f32::INFINITY, |r| r.distance);
        Some((first.item, first.distance, second))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[Point], q: &Point, k: usize, r: f32) -> Vec<(u32, f32)> {
        let mut all: Vec<(u32, f32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (i as u32, crate::geometry::transform::dist2(*p, *q)))
            .filter(|(_, d)| *d <= r * r)
            .collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        all.truncate(k);
        all
    }

    proptest! {
        #[test]
        fn knn_matches_brute_force(
            pts in prop::collection::vec(prop::array::uniform3(-10.0f32..10.0), 1..400),
            q in prop::array::uniform3(-10.0f32..10.0),
            k in 1usize..40,
            r in 0.1f32..30.0,
        ) {
            let index = PointIndex::new(&pts).unwrap();
            let mut got = Vec::new();
            index.knn_within(&q, k, r, &mut got);
            let want = brute(&pts, &q, k, r);
            prop_assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                // Same distances in order (indices may differ only between exact ties).
                prop_assert!((g.1 - w.1).abs() <= 1e-5 * w.1.max(1.0));
            }
            let (i, d) = index.nearest(&q).unwrap();
            let best = brute(&pts, &q, 1, f32::INFINITY)[0];
            prop_assert!((d - best.1).abs() <= 1e-5 * best.1.max(1.0));
            prop_assert!((crate::geometry::transform::dist2(pts[i as usize], q) - best.1).abs() <= 1e-5 * best.1.max(1.0));
        }

        #[test]
        fn feature_nearest_matches_brute_force(
            flat in prop::collection::vec(0.0f32..100.0, 33..(200 * 33)),
            qv in prop::collection::vec(0.0f32..100.0, 33),
        ) {
            let feats: Vec<[f32; 33]> = flat.chunks_exact(33).map(|c| c.try_into().unwrap()).collect();
            let q: [f32; 33] = qv[..].try_into().unwrap();
            let index = FeatureIndex::new(&feats).unwrap();
            let (_, d) = index.nearest(&q).unwrap();
            let best = feats.iter().map(|f| f.iter().zip(&q).map(|(a, b)| (a - b) * (a - b)).sum::<f32>()).fold(f32::INFINITY, f32::min);
            prop_assert!((d - best).abs() <= 1e-3 * best.max(1.0));
        }
    }
}
