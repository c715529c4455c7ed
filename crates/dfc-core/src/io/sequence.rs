//! Sequence manifests (`sequence.tsv`): the fragments of a multiway registration with their
//! poses, ground truth or estimated.
//!
//! Tab-separated, one header line, one fragment per line; paths are relative to the file's folder:
//!
//! | column | meaning |
//! |---|---|
//! | `name` | unique fragment name |
//! | `cloud` | the fragment's point cloud |
//! | `world_from_fragment` | 16 numbers, row-major, space-separated: `p_world = T * p_fragment` |
//!
//! `dfc multiway --poses-out` writes this format and `--gt` reads it.

use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::manifest::{parse_transform, read_tsv};
use crate::error::{Error, Result};
use crate::geometry::Transform;

/// One fragment of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct FragmentSpec {
    /// Unique name.
    pub name: String,
    /// The fragment's cloud.
    pub cloud: PathBuf,
    /// Its pose.
    pub world_from_fragment: Transform,
}

/// The header line of `sequence.tsv`.
pub const SEQUENCE_HEADER: &str = "name\tcloud\tworld_from_fragment";

/// Reads a `sequence.tsv`.
///
/// # Errors
/// [`Error::Io`] if it cannot be read, [`Error::Format`] naming the line of a malformed row, a
/// repeated name, or a file without fragments.
pub fn read_sequence_tsv(path: &Path) -> Result<Vec<FragmentSpec>> {
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut out = Vec::new();
    let mut names = HashSet::new();
    for (n, f) in read_tsv(path, SEQUENCE_HEADER)? {
        let name = f[0].trim().to_string();
        if !names.insert(name.clone()) {
            return Err(Error::format(path, format!("line {n}: the name `{name}` appears twice")));
        }
        out.push(FragmentSpec {
            name,
            cloud: base.join(f[1].trim()),
            world_from_fragment: parse_transform(&f[2], "world_from_fragment", n, path)?,
        });
    }
    if out.is_empty() {
        return Err(Error::format(path, "no fragments"));
    }
    Ok(out)
}

/// Writes a `sequence.tsv`; paths are written relative to `base` where possible.
#[must_use]
pub fn format_sequence_tsv(fragments: &[FragmentSpec], base: &Path) -> String {
    let mut out = String::from(SEQUENCE_HEADER);
    out.push('\n');
    for f in fragments {
        let cloud = f.cloud.strip_prefix(base).unwrap_or(&f.cloud).display().to_string();
        let nums: Vec<String> =
            f.world_from_fragment.to_matrix().iter().flatten().map(|v| format!("{v:.9}")).collect();
        let _ = writeln!(out, "{}\t{}\t{}", f.name, cloud, nums.join(" "));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_names_bad_lines() {
        let dir = std::env::temp_dir().join(format!("dfc-seq-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let frags = vec![
            FragmentSpec {
                name: "a".into(),
                cloud: dir.join("a.ply"),
                world_from_fragment: Transform::IDENTITY,
            },
            FragmentSpec {
                name: "b".into(),
                cloud: dir.join("clouds/b.ply"),
                world_from_fragment: Transform::from_axis_angle([0.0, 0.0, 1.0], 0.5, [1.0, 2.0, 3.0]),
            },
        ];
        let path = dir.join("sequence.tsv");
        std::fs::write(&path, format_sequence_tsv(&frags, &dir)).unwrap();
        let back = read_sequence_tsv(&path).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].cloud, dir.join("clouds/b.ply"));
        let e = crate::metrics::pose_error(&back[1].world_from_fragment, &frags[1].world_from_fragment);
        assert!(e.rotation_deg < 1e-6 && e.translation_m < 1e-8);

        std::fs::write(&path, "name\tcloud\tworld_from_fragment\na\ta.ply\t1 0 0\n").unwrap();
        let err = read_sequence_tsv(&path).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("expected 16"), "{err}");
        std::fs::write(
            &path,
            "name\tcloud\tworld_from_fragment\na\ta.ply\t2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n",
        )
        .unwrap();
        let err = read_sequence_tsv(&path).unwrap_err().to_string();
        assert!(err.contains("not a rigid transform"), "{err}");
        std::fs::write(&path, "name\tcloud\tpose\n").unwrap();
        assert!(read_sequence_tsv(&path).unwrap_err().to_string().contains("header"));
        std::fs::remove_dir_all(&dir).ok();
    }
}
