//! Benchmark manifests: lists of scan pairs with ground truth.
//!
//! Two layouts are read:
//!
//! - **`pairs.tsv`**, tab-separated with one header line and one pair per line; paths are
//!   relative to the manifest's folder:
//!
//!   | column | meaning |
//!   |---|---|
//!   | `name` | unique pair name |
//!   | `dataset` | a label such as `3dmatch`, `3dlomatch`, `kitti`, `object` |
//!   | `source` | the cloud to move |
//!   | `target` | the fixed cloud |
//!   | `re_max_deg` | success threshold on rotation error, degrees |
//!   | `te_max_m` | success threshold on translation error, metres |
//!   | `voxel_m` | the voxel size the benchmark protocol uses for this pair |
//!   | `target_from_source` | ground truth: 16 numbers, row-major, space-separated |
//!
//! - **The official 3DMatch layout**: a `gt.log` (records `i j n` followed by four rows of a
//!   4x4 matrix that maps fragment `j` into fragment `i`'s frame) beside `cloud_bin_<k>.ply`
//!   fragments. Source = `j`, target = `i`; thresholds 15 deg / 0.3 m and voxel 0.05 m, as the
//!   benchmark.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::geometry::Transform;

/// One pair of a benchmark.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSpec {
    /// Unique name.
    pub name: String,
    /// Dataset label.
    pub dataset: String,
    /// The cloud to move.
    pub source: PathBuf,
    /// The fixed cloud.
    pub target: PathBuf,
    /// Success threshold on rotation error, degrees.
    pub re_max_deg: f64,
    /// Success threshold on translation error, metres.
    pub te_max_m: f64,
    /// The protocol's voxel size, metres.
    pub voxel_m: f64,
    /// Ground truth.
    pub target_from_source: Transform,
}

/// The header line of `pairs.tsv`.
pub const PAIRS_HEADER: &str =
    "name\tdataset\tsource\ttarget\tre_max_deg\tte_max_m\tvoxel_m\ttarget_from_source";

fn parse_f64(s: &str, what: &str, line: usize, path: &Path) -> Result<f64> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| Error::format(path, format!("line {line}: `{what}` is not a number: `{}`", s.trim())))
}

fn parse_matrix(text: &str, line: usize, path: &Path) -> Result<Transform> {
    parse_transform(text, "target_from_source", line, path)
}

/// A rigid transform from 16 row-major numbers in column `what` of `line`.
pub(crate) fn parse_transform(text: &str, what: &str, line: usize, path: &Path) -> Result<Transform> {
    let v: Vec<f64> =
        text.split_whitespace().map(|s| parse_f64(s, what, line, path)).collect::<Result<_>>()?;
    let m: [f64; 16] = v.as_slice().try_into().map_err(|_| {
        Error::format(path, format!("line {line}: `{what}` has {} numbers, expected 16", v.len()))
    })?;
    super::transform::check_rigid(&m)
        .map_err(|why| Error::format(path, format!("line {line}: `{what}` is not a rigid transform ({why})")))
}

/// The data rows of a tab-separated file whose first line must be `header`: per row, its line
/// number and its fields (as many as the header's). Blank lines and lines starting with `#` are
/// skipped.
///
/// # Errors
/// [`Error::Io`] if the file cannot be read, [`Error::Format`] for another header or a row with
/// another number of fields (naming its line).
pub(crate) fn read_tsv(path: &Path, header: &str) -> Result<Vec<(usize, Vec<String>)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut lines = text.lines().enumerate();
    let found: Vec<&str> =
        lines.next().map(|(_, l)| l.split('\t').map(str::trim).collect()).unwrap_or_default();
    let want: Vec<&str> = header.split('\t').collect();
    if found != want {
        return Err(Error::format(
            path,
            format!("the header line must be the {} tab-separated columns `{}`", want.len(), want.join(" ")),
        ));
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<String> = line.split('\t').map(str::to_string).collect();
        if f.len() != want.len() {
            return Err(Error::format(
                path,
                format!("line {n}: {} tab-separated fields, expected {}", f.len(), want.len()),
            ));
        }
        rows.push((n, f));
    }
    Ok(rows)
}

/// Reads a `pairs.tsv` manifest.
///
/// # Errors
/// [`Error::Io`] if it cannot be read, [`Error::Format`] naming the line of a malformed row.
pub fn read_pairs_tsv(path: &Path) -> Result<Vec<PairSpec>> {
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut pairs = Vec::new();
    let mut seen = std::collections::HashMap::new();
    for (n, f) in read_tsv(path, PAIRS_HEADER)? {
        let name = f[0].trim().to_string();
        if name.is_empty() {
            return Err(Error::format(path, format!("line {n}: the pair has no name")));
        }
        if let Some(first) = seen.insert(name.clone(), n) {
            return Err(Error::format(path, format!("line {n}: pair `{name}` is already on line {first}")));
        }
        let positive = |what: &str, text: &str| -> Result<f64> {
            let v = parse_f64(text, what, n, path)?;
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(Error::format(path, format!("line {n}: `{what}` must be a positive number, got {v}")))
            }
        };
        pairs.push(PairSpec {
            name,
            dataset: f[1].trim().to_string(),
            source: base.join(f[2].trim()),
            target: base.join(f[3].trim()),
            re_max_deg: positive("re_max_deg", &f[4])?,
            te_max_m: positive("te_max_m", &f[5])?,
            voxel_m: positive("voxel_m", &f[6])?,
            target_from_source: parse_matrix(&f[7], n, path)?,
        });
    }
    Ok(pairs)
}

/// Writes a `pairs.tsv` manifest; paths are written relative to `base` where possible.
#[must_use]
pub fn format_pairs_tsv(pairs: &[PairSpec], base: &Path) -> String {
    let mut out = String::from(PAIRS_HEADER);
    out.push('\n');
    for p in pairs {
        let rel = |q: &Path| q.strip_prefix(base).unwrap_or(q).display().to_string();
        let m = p.target_from_source.to_matrix();
        let nums: Vec<String> = m.iter().flatten().map(|v| format!("{v:.9}")).collect();
        let _ = writeln!(
            out,
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            p.name,
            p.dataset,
            rel(&p.source),
            rel(&p.target),
            p.re_max_deg,
            p.te_max_m,
            p.voxel_m,
            nums.join(" ")
        );
    }
    out
}

/// Reads the official 3DMatch layout: `gt_log` and `cloud_bin_<k>.ply` files in `fragments`.
/// The dataset label is `3dlomatch` when the path mentions 3DLoMatch, else `3dmatch`.
///
/// # Errors
/// [`Error::Io`] / [`Error::Format`] for an unreadable or malformed `gt.log`.
pub fn read_gt_log(gt_log: &Path, fragments: &Path) -> Result<Vec<PairSpec>> {
    let text = std::fs::read_to_string(gt_log).map_err(|e| Error::io(gt_log, e))?;
    let dataset = if gt_log.to_string_lossy().to_ascii_lowercase().contains("3dlomatch") {
        "3dlomatch"
    } else {
        "3dmatch"
    };
    let scene = gt_log
        .parent()
        .and_then(|p| p.file_name())
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let lines: Vec<(usize, &str)> =
        text.lines().enumerate().map(|(i, l)| (i + 1, l)).filter(|(_, l)| !l.trim().is_empty()).collect();
    if !lines.len().is_multiple_of(5) {
        return Err(Error::format(
            gt_log,
            format!("{} non-empty lines; gt.log records are 5 lines each", lines.len()),
        ));
    }
    let mut pairs = Vec::new();
    for rec in lines.chunks_exact(5) {
        let (n, head) = rec[0];
        let ids: Vec<&str> = head.split_whitespace().collect();
        let (Some(i), Some(j)) =
            (ids.first().and_then(|s| s.parse::<u32>().ok()), ids.get(1).and_then(|s| s.parse::<u32>().ok()))
        else {
            return Err(Error::format(
                gt_log,
                format!("line {n}: expected `i j n`, found `{}`", head.trim()),
            ));
        };
        let body: String = rec[1..].iter().map(|(_, l)| *l).collect::<Vec<_>>().join(" ");
        let t = parse_matrix(&body, n + 1, gt_log)?;
        let prefix = if scene.is_empty() { String::new() } else { format!("{scene}_") };
        pairs.push(PairSpec {
            name: format!("{prefix}{i}_{j}"),
            dataset: dataset.to_string(),
            source: fragments.join(format!("cloud_bin_{j}.ply")),
            target: fragments.join(format!("cloud_bin_{i}.ply")),
            re_max_deg: 15.0,
            te_max_m: 0.3,
            voxel_m: 0.05,
            target_from_source: t,
        });
    }
    Ok(pairs)
}

/// Reads a manifest in either layout: a `.tsv` file, a `gt.log` file (fragments beside it, or in
/// `fragments`), or a folder holding a `pairs.tsv` or a `gt.log`.
///
/// # Errors
/// As the readers, or [`Error::Format`] when a folder holds neither file.
pub fn read_manifest(path: &Path, fragments: Option<&Path>) -> Result<Vec<PairSpec>> {
    let (file, dir) = if path.is_dir() {
        if path.join("pairs.tsv").is_file() {
            (path.join("pairs.tsv"), path.to_path_buf())
        } else if path.join("gt.log").is_file() {
            (path.join("gt.log"), path.to_path_buf())
        } else {
            return Err(Error::format(path, "folder holds neither a pairs.tsv nor a gt.log"));
        }
    } else {
        (path.to_path_buf(), path.parent().unwrap_or_else(|| Path::new(".")).to_path_buf())
    };
    if file.extension().is_some_and(|e| e == "log") {
        read_gt_log(&file, fragments.unwrap_or(&dir))
    } else {
        read_pairs_tsv(&file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tsv_round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let t = Transform::from_axis_angle([0.0, 1.0, 0.0], 0.2, [1.0, 2.0, 3.0]);
        let pairs = vec![PairSpec {
            name: "a".into(),
            dataset: "3dmatch".into(),
            source: dir.path().join("s.ply"),
            target: dir.path().join("t.ply"),
            re_max_deg: 15.0,
            te_max_m: 0.3,
            voxel_m: 0.05,
            target_from_source: t,
        }];
        let p = dir.path().join("pairs.tsv");
        std::fs::write(&p, format_pairs_tsv(&pairs, dir.path())).unwrap();
        let back = read_manifest(dir.path(), None).unwrap();
        assert_eq!(back[0].source, pairs[0].source);
        let e = crate::metrics::pose_error(&back[0].target_from_source, &t);
        assert!(e.rotation_deg < 1e-6 && e.translation_m < 1e-8);
        std::fs::write(
            &p,
            format!("{PAIRS_HEADER}\na\tb\tc\td\t15\tx\t0.05\t1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n"),
        )
        .unwrap();
        let err = read_pairs_tsv(&p).unwrap_err().to_string();
        assert!(err.contains("line 2") && err.contains("te_max_m"), "{err}");
        std::fs::write(&p, "bad header\n").unwrap();
        assert!(read_pairs_tsv(&p).is_err());
        // Every row checked when the manifest is read, naming the file and the line.
        let id = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";
        for (rows, want) in [
            (format!("a\tb\tc\td\t15\t0.3\t0\t{id}\n"), "line 2: `voxel_m` must be a positive number"),
            (format!("a\tb\tc\td\t15\t0.3\t-0.05\t{id}\n"), "line 2: `voxel_m` must be a positive number"),
            (
                format!("a\tb\tc\td\t15\t0.3\t0.05\t{id}\na\tb\tc\td\t15\t0.3\t0.05\t{id}\n"),
                "line 3: pair `a` is already on line 2",
            ),
            (
                "a\tb\tc\td\t15\t0.3\t0.05\t2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1\n".to_string(),
                "line 2: `target_from_source` is not a rigid transform",
            ),
            (
                "a\tb\tc\td\t15\t0.3\t0.05\t0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n".to_string(),
                "not a rigid transform",
            ),
            (
                "a\tb\tc\td\t15\t0.3\t0.05\t1 0.5 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n".to_string(),
                "not a rigid transform",
            ),
            (
                "a\tb\tc\td\t15\t0.3\t0.05\t1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1\n".to_string(),
                "not a rigid transform",
            ),
        ] {
            std::fs::write(&p, format!("{PAIRS_HEADER}\n{rows}")).unwrap();
            let err = read_pairs_tsv(&p).unwrap_err().to_string();
            assert!(err.contains(want) && err.contains("pairs.tsv"), "{rows}: {err}");
        }
    }

    #[test]
    fn gt_log() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gt.log");
        std::fs::write(&p, "0\t 1\t 60\n1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
        let pairs = read_manifest(&p, None).unwrap();
        assert_eq!(pairs.len(), 1);
        assert!(pairs[0].source.ends_with("cloud_bin_1.ply"));
        assert!(pairs[0].target.ends_with("cloud_bin_0.ply"));
        assert!((pairs[0].target_from_source.translation[0] - 0.5).abs() < 1e-12);
        std::fs::write(&p, "0 1 60\n1 0 0\n").unwrap();
        assert!(read_manifest(&p, None).is_err());
    }
}
