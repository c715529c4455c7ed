//! Feature matching: nearest neighbour in descriptor space, an optional mutual filter, and a
//! deterministic cap on the count.

use rand::SeedableRng;
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::cloud::{Correspondences, Point};
use crate::error::Result;
use crate::features::Fpfh;
use crate::matching::brute::NearestTwo;
use crate::matching::{DescriptorBlocks, FeatureIndex};

/// Above this many descriptors to search, the k-d tree is used instead of the brute-force kernel
/// (which wins by 4-7x at every size measured, up to 16k: BENCHMARKS.md, "Descriptor matching";
/// the brute force's cost grows linearly, the tree's more slowly, so far above they cross).
pub const BRUTE_FORCE_MAX_DESCRIPTORS: usize = 40_000;

/// Exact nearest neighbours among descriptors: the brute-force kernel for up to
/// [`BRUTE_FORCE_MAX_DESCRIPTORS`] of them, a k-d tree above.
enum NearestDescriptors {
    Brute(DescriptorBlocks),
    Tree(Box<FeatureIndex>),
}

impl NearestDescriptors {
    fn new(features: &[Fpfh]) -> Result<Self> {
        Ok(if features.len() <= BRUTE_FORCE_MAX_DESCRIPTORS {
            Self::Brute(DescriptorBlocks::new(features))
        } else {
            Self::Tree(Box::new(FeatureIndex::new(features)?))
        })
    }

    /// `(index, d1)` of the nearest descriptor of each query, in query order.
    fn nearest_many(&self, queries: &[Fpfh]) -> Vec<Option<(u32, f32)>> {
        match self {
            Self::Brute(b) => {
                b.nearest_two_many(queries).into_iter().map(|r| r.map(|(i, d, _)| (i, d))).collect()
            }
            Self::Tree(t) => queries.par_iter().map(|q| t.nearest(q)).collect(),
        }
    }

    /// Both directions: the nearest two of every `source` descriptor among `target`'s (as
    /// [`Self::nearest_two_many`]), and of every `target` descriptor among `source`'s; from one
    /// pass over the distances where both sides are brute force.
    fn nearest_two_both_ways(source: &[Fpfh], target: &[Fpfh]) -> Result<(Vec<NearestTwo>, Vec<NearestTwo>)> {
        if source.len() <= BRUTE_FORCE_MAX_DESCRIPTORS && target.len() <= BRUTE_FORCE_MAX_DESCRIPTORS {
            return Ok(DescriptorBlocks::new(target).nearest_two_both_ways(source));
        }
        let (target_index, source_index) = (Self::new(target)?, Self::new(source)?);
        Ok((target_index.nearest_two_many(source), source_index.nearest_two_many(target)))
    }

    /// `(index, d1, d2)`: the nearest and the second squared distance, in query order.
    fn nearest_two_many(&self, queries: &[Fpfh]) -> Vec<NearestTwo> {
        match self {
            Self::Brute(b) => b.nearest_two_many(queries),
            Self::Tree(t) => queries.par_iter().map(|q| t.nearest_two(q)).collect(),
        }
    }
}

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
    Ok(if options.mutual {
        let (forward, backward) =
            NearestDescriptors::nearest_two_both_ways(source_features, target_features)?;
        let mutual: Vec<(u32, u32)> = forward
            .iter()
            .enumerate()
            .filter_map(|(i, r)| r.map(|(j, _, _)| (i as u32, j)))
            .filter(|&(i, j)| backward[j as usize].is_some_and(|(b, _, _)| b == i))
            .collect();
        subsample_indices(mutual.len(), options.max_correspondences, options.seed)
            .into_iter()
            .map(|k| mutual[k as usize])
            .collect()
    } else {
        let target_index = NearestDescriptors::new(target_features)?;
        let chosen = subsample_indices(source_features.len(), options.max_correspondences, options.seed);
        let queries: Vec<Fpfh> = chosen.iter().map(|&i| source_features[i as usize]).collect();
        chosen
            .iter()
            .zip(target_index.nearest_many(&queries))
            .filter_map(|(&i, r)| r.map(|(j, _)| (i, j)))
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
    let scored = |found: Vec<NearestTwo>| -> Vec<(u32, u32, f32)> {
        found
            .into_iter()
            .enumerate()
            .filter_map(|(i, r)| r.map(|(j, d1, d2)| (i as u32, j, ratio(d1, d2))))
            .collect()
    };
    let mut pairs: Vec<(u32, u32, f32)> = if options.both_directions || options.mutual {
        let (forward, backward) =
            NearestDescriptors::nearest_two_both_ways(source_features, target_features)?;
        let forward = scored(forward);
        // The target's matches as (source, target) pairs.
        let backward = scored(backward).into_iter().map(|(j, i, r)| (i, j, r));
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
        scored(NearestDescriptors::new(target_features)?.nearest_two_many(source_features))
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
