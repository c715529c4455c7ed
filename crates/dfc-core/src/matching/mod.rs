//! Nearest-neighbour search (kiddo k-d trees) and feature matching into correspondences.

pub mod correspondences;
pub mod knn;

pub use correspondences::{MatchOptions, Selection, match_features};
pub use knn::{FeatureIndex, PointIndex};
