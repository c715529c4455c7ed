//! Feature matching into correspondences: nearest neighbours in descriptor space (a blocked
//! brute-force kernel, or a kiddo k-d tree for many descriptors).

pub mod brute;
pub mod correspondences;
pub mod knn;

pub use brute::DescriptorBlocks;
pub use correspondences::{MatchOptions, Selection, match_features};
pub use knn::FeatureIndex;
