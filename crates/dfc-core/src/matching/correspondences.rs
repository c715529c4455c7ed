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

/// Which correspondences are kept when there are more than `max_correspondences`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// A seeded uniform subsample.
    #[default]
    Random,
    /// Those with the lowest descriptor distance ratio `d1 / d2` (nearest over second-nearest,
    /// Lowe's ratio): distinctive matches first.
    Ratio,
}

/// Options of [`match_features`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchOptions {
    /// Keep only pairs that are each other's nearest neighbour.
    pub mutual: bool,
    /// At most this many correspondences.
    pub max_correspondences: usize,
    /// Seed of the subsample.
    pub seed: u64,
    /// Also match every target descriptor to its nearest source descriptor, and keep the union
    /// of both directions (no effect with `mutual`, which needs both anyway).
    pub both_directions: bool,
    /// How the cap on the count chooses.
    pub selection: Selection,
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
    let pairs = if options.selection == Selection::Ratio || (options.both_directions && !options.mutual) {
        ranked_pairs(source_features, target_features, options)?
    } else {
        random_pairs(source_features, target_features, options)?
    };
    Ok(Correspondences {
        source: pairs.iter().map(|&(i, _)| source_points[i as usize]).collect(),
        target: pairs.iter().map(|&(_, j)| target_points[j as usize]).collect(),
        source_index: pairs.iter().map(|&(i, _)| i).collect(),
        target_index: pairs.iter().map(|&(_, j)| j).collect(),
    })
}

/// Nearest neighbours with a uniform seeded subsample as the cap.
fn random_pairs(
    source_features: &[Fpfh],
    target_features: &[Fpfh],
    options: &MatchOptions,
) -> Result<Vec<(u32, u32)>> {
    let target_index = FeatureIndex::new(target_features)?;
    Ok(if options.mutual {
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
    })
}

/// Nearest neighbours of every source descriptor (and, with `both_directions` or `mutual`, of
/// every target descriptor), each scored by its distance ratio; the union (or, with `mutual`,
/// the intersection) of the directions, capped by the selection rule; sorted by (source, target).
fn ranked_pairs(
    source_features: &[Fpfh],
    target_features: &[Fpfh],
    options: &MatchOptions,
) -> Result<Vec<(u32, u32)>> {
    let ratio = |d1: f32, d2: f32| if d2 > 0.0 { (d1 / d2).sqrt() } else { 1.0 };
    let target_index = FeatureIndex::new(target_features)?;
    let forward: Vec<(u32, u32, f32)> = source_features
        .par_iter()
        .enumerate()
        .filter_map(|(i, f)| target_index.nearest_two(f).map(|(j, d1, d2)| (i as u32, j, ratio(d1, d2))))
        .collect();
    let mut pairs: Vec<(u32, u32, f32)> = if options.both_directions || options.mutual {
        let source_index = FeatureIndex::new(source_features)?;
        let backward: Vec<(u32, u32, f32)> = target_features
            .par_iter()
            .enumerate()
            .filter_map(|(j, f)| source_index.nearest_two(f).map(|(i, d1, d2)| (i, j as u32, ratio(d1, d2))))
            .collect();
        let mut all: Vec<(u32, u32, f32)> = forward.into_iter().chain(backward).collect();
        all.sort_by(|a, b| (a.0, a.1).cmp(&(b.0, b.1)).then(a.2.total_cmp(&b.2)));
        if options.mutual {
            // A pair found from both sides appears twice, adjacent: keep those, once.
            all.windows(2).filter(|w| (w[0].0, w[0].1) == (w[1].0, w[1].1)).map(|w| w[0]).collect()
        } else {
            // The union: the first (best-ratio) entry of each pair.
            all.dedup_by(|b, a| (a.0, a.1) == (b.0, b.1));
            all
        }
    } else {
        forward
    };
    if pairs.len() > options.max_correspondences {
        match options.selection {
            Selection::Ratio => {
                let by_ratio = |a: &(u32, u32, f32), b: &(u32, u32, f32)| {
                    a.2.total_cmp(&b.2).then((a.0, a.1).cmp(&(b.0, b.1)))
                };
                pairs.select_nth_unstable_by(options.max_correspondences - 1, by_ratio);
                pairs.truncate(options.max_correspondences);
                pairs.sort_by_key(|a| (a.0, a.1));
            }
            Selection::Random => {
                let keep = subsample_indices(pairs.len(), options.max_correspondences, options.seed);
                pairs = keep.into_iter().map(|k| pairs[k as usize]).collect();
            }
        }
    }
    Ok(pairs.into_iter().map(|(i, j, _)| (i, j)).collect())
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
        let opts = MatchOptions {
            mutual: true,
            max_correspondences: 5000,
            seed: 0,
            both_directions: false,
            selection: Selection::Random,
        };
        let c = match_features(&pts, &feats, &pts, &feats, &opts).unwrap();
        assert_eq!(c.len(), 100);
        assert!(c.source_index.iter().zip(&c.target_index).all(|(a, b)| a == b));
        let capped_opts = MatchOptions { mutual: false, max_correspondences: 10, seed: 3, ..opts };
        let capped = match_features(&pts, &feats, &pts, &feats, &capped_opts).unwrap();
        assert_eq!(capped.len(), 10);
        let again = match_features(&pts, &feats, &pts, &feats, &capped_opts).unwrap();
        assert_eq!(capped, again);
    }
}
