//! Helpers for the cross-crate tests: where the committed test data lives.

use std::path::PathBuf;

/// `tests/data/<rel>` in this repository.
#[must_use]
pub fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data").join(rel)
}
