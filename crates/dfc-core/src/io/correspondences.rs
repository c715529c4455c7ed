//! Reading correspondences that users bring (from FCGF, another learned descriptor, or another
//! tool): one row per correspondence, `source x y z, target x y z`, metres.
//!
//! Formats: `.npy` with an `(N, 6)` float32/float64 array, or text (`.txt`, `.csv`, any other
//! extension): six numbers per line separated by spaces, tabs or commas; empty lines and lines
//! starting with `#` are skipped.

use std::path::Path;

use crate::cloud::{Correspondences, Point};
use crate::error::{Error, Result};

/// Reads correspondences from `path` (see the module docs for the formats).
///
/// # Errors
/// [`Error::Io`] if unreadable, [`Error::Format`] naming the line (text) or the shape (NPY),
/// [`Error::InvalidInput`] for non-finite values or an empty file.
pub fn read_correspondences(path: &Path) -> Result<Correspondences> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let is_npy = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let (source, target): (Vec<Point>, Vec<Point>) = if is_npy {
        let (_, v) = super::npy::parse_npy_matrix(&bytes, path, 6)?;
        v.chunks_exact(6).map(|r| ([r[0], r[1], r[2]], [r[3], r[4], r[5]])).unzip()
    } else {
        super::check_line_endings(&bytes, path)?;
        let text = String::from_utf8_lossy(&bytes);
        let mut pairs = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let nums: Vec<f32> = line
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|t| !t.is_empty())
                .map(str::parse::<f32>)
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| Error::format(path, format!("line {}: not a list of numbers", i + 1)))?;
            let [a, b, c, d, e, f] = nums[..] else {
                return Err(Error::format(
                    path,
                    format!("line {}: {} numbers, expected 6 (source xyz, target xyz)", i + 1, nums.len()),
                ));
            };
            pairs.push(([a, b, c], [d, e, f]));
        }
        pairs.into_iter().unzip()
    };
    if source.is_empty() {
        return Err(Error::InvalidInput(format!("no correspondences in the file: {}", path.display())));
    }
    Correspondences::from_points(source, target)
        .map_err(|e| Error::InvalidInput(format!("{e}: {}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.txt");
        std::fs::write(&p, "# header\n0 0 0 1 1 1\n1,2,3,4,5,6\n").unwrap();
        let c = read_correspondences(&p).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c.target[1], [4.0, 5.0, 6.0]);
        std::fs::write(&p, "0 0 0 1 1\n").unwrap();
        assert!(read_correspondences(&p).unwrap_err().to_string().contains("expected 6"));
        std::fs::write(&p, "0 0 0 1 1 nan\n").unwrap();
        assert!(read_correspondences(&p).is_err());
        std::fs::write(&p, "").unwrap();
        assert!(read_correspondences(&p).is_err());
    }
}
