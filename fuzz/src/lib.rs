//! The fuzz targets' shared code: [`readers::run`] feeds bytes to one of dfc's readers.

pub mod readers;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// This process's scratch folder for the readers that take a path: `dfc-fuzz-<pid>` in the
/// system's temporary folder, created on first use (each libFuzzer worker is its own process).
///
/// # Panics
/// If the folder cannot be created.
pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("dfc-fuzz-{}", std::process::id()));
        if let Err(e) = std::fs::create_dir_all(&dir) {
            panic!("cannot create the scratch folder {}: {e}", dir.display());
        }
        dir
    })
}
