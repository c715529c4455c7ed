//! Feature matching into correspondences: nearest neighbours in descriptor space (a kiddo k-d tree).

pub mod correspondences;
pub mod knn;

pub use correspondences::{MatchOptions, Selection, match_features};
pub use knn::FeatureIndex;
