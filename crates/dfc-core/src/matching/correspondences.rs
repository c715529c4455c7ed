//! Feature matching: nearest neighbour in descriptor space, an optional mutual filter, and a
//! deterministic cap on the count.

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::cloud::{Correspondences, Point};
use crate::error::Result;
use crate::features::Fpfh;
use crate::matching::FeatureIndex;

/// Options of [`match_features`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchOptions {
    /// Keep only pairs that are each other's nearest neighbour.
    pub mutual: bool,
    /// At most this many correspondences; more are subsampled uniformly (seeded).
    pub max_correspondences: usize,
    /// Seed of the subsample.
    pub seed: u64,
}

/// A seeded uniform subsample of `0..n` of size `k` (all of them if `k >= n`), sorted.
#[must_use]
pub fn subsample_indices(n: usize, k: usize, seed: u64) -> Vec<u32> {
    if k >= n {
        return (0..n as u32).collect();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut idx: Vec<u32> = sample(&mut rng, n, k).into_iter().map(|i| i as u32).collect();
    idx.sort_unstable();
    idx
}

/// Matches every source descriptor to its nearest target descriptor.
///
/// Without the mutual filter, the source points are subsampled to `max_correspondences` first
/// (the same distribution as matching all of them and subsampling the matches, for a fraction of
/// the cost); with it, all points are matched both ways, filtered, then subsampled.
///
/// # Errors
/// Propagates index construction errors.
pub fn match_features(
    source_points: &[Point],
    source_features: &[Fpfh],
    target_points: &[Point],
    target_features: &[Fpfh],
    options: &MatchOptions,
) -> Result<Correspondences> {
    let target_index = FeatureIndex::new(target_features)?;
    let pairs: Vec<(u32, u32)> = if options.mutual {
        let source_index = FeatureIndex::new(source_features)?;
        let forward: Vec<u32> =
            source_features.par_iter().map(|f| target_index.nearest(f).map_or(u32::MAX, |r| r.0)).collect();
        let backward: Vec<u32> =
            target_features.par_iter().map(|f| source_index.nearest(f).map_or(u32::MAX, |r| r.0)).collect();
        let mutual: Vec<(u32, u32)> = forward
            .iter()
            .enumerate()
            .filter(|&(i, &j)| j != u32::MAX && backward[j as usize] == i as u32)
            .map(|(i, &j)| (i as u32, j))
            .collect();
        subsample_indices(mutual.len(), options.max_correspondences, options.seed)
            .into_iter()
            .map(|k| mutual[k as usize])
            .collect()
    } else {
        let chosen = subsample_indices(source_features.len(), options.max_correspondences, options.seed);
        chosen
            .par_iter()
            .filter_map(|&i| target_index.nearest(&source_features[i as usize]).map(|r| (i, r.0)))
            .collect()
    };
    Ok(Correspondences {
        source: pairs.iter().map(|&(i, _)| source_points[i as usize]).collect(),
        target: pairs.iter().map(|&(_, j)| target_points[j as usize]).collect(),
        source_index: pairs.iter().map(|&(i, _)| i).collect(),
        target_index: pairs.iter().map(|&(_, j)| j).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_identical_features_and_caps() {
        let feats: Vec<Fpfh> = (0..100)
            .map(|i| {
                let mut f = [0.0f32; 33];
                f[i % 33] = 100.0 + i as f32;
                f[(i * 7) % 33] += i as f32;
                f
            })
            .collect();
        let pts: Vec<Point> = (0..100).map(|i| [i as f32, 0.0, 0.0]).collect();
        let opts = MatchOptions { mutual: true, max_correspondences: 5000, seed: 0 };
        let c = match_features(&pts, &feats, &pts, &feats, &opts).unwrap();
        assert_eq!(c.len(), 100);
        assert!(c.source_index.iter().zip(&c.target_index).all(|(a, b)| a == b));
        let capped = match_features(
            &pts,
            &feats,
            &pts,
            &feats,
            &MatchOptions { mutual: false, max_correspondences: 10, seed: 3 },
        )
        .unwrap();
        assert_eq!(capped.len(), 10);
        let again = match_features(
            &pts,
            &feats,
            &pts,
            &feats,
            &MatchOptions { mutual: false, max_correspondences: 10, seed: 3 },
        )
        .unwrap();
        assert_eq!(capped, again);
    }
}
