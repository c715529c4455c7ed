//! Pictures of registrations (`dfc register --render`, `dfc eval --render-dir`): the drawing is
//! dfc-core's `render` module; here the files, titles and names.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use dfc_core::render::{RenderOptions, check_png_path, render_registration};
use dfc_core::{PointCloud, Registration};

/// Checks a picture's path before any work is done (a PNG file name).
///
/// # Errors
/// If the name does not end in `.png`.
pub fn check_path(path: &Path) -> Result<()> {
    Ok(check_png_path(path)?)
}

/// Draws `r` (with the clouds it registered, as read) and writes it to `path` as a PNG.
///
/// # Errors
/// If the file cannot be written (the message names it).
pub fn write(
    path: &Path,
    source: &PointCloud,
    target: &PointCloud,
    r: &Registration,
    title: String,
) -> Result<()> {
    let options = RenderOptions { title, ..RenderOptions::default() };
    let picture = render_registration(source, target, r, &options)
        .with_context(|| format!("cannot draw the picture {}", path.display()))?;
    picture.write_png(path)?;
    Ok(())
}

/// The result in words for a title: the method, whether it is verified, the inliers (dfc-core's
/// `registration_summary`, which `dfc.render` uses too).
pub fn summary(r: &Registration) -> String {
    dfc_core::render::registration_summary(r)
}

/// A file's name alone, for a title (the whole path as given when it has none).
pub fn file_label(path: &Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// The picture of pair `name` with `method` in `dir`: `NAME_METHOD.png`, every character of the
/// name other than a letter, digit, `-` or `.` written `_` (a name is not a path).
pub fn pair_path(dir: &Path, name: &str, method: &str) -> PathBuf {
    let safe: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '.' { c } else { '_' })
        .collect();
    dir.join(format!("{safe}_{method}.png"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pair_names_become_file_names() {
        let p = pair_path(Path::new("out"), "scene/7 a:b", "sc2");
        assert_eq!(p, Path::new("out").join("scene_7_a_b_sc2.png"));
        assert_eq!(pair_path(Path::new("d"), "..", "ransac"), Path::new("d").join(".._ransac.png"));
    }
}
