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
    let text = super::read_text(path, "a tab-separated text file")?;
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
    let text = super::read_text(gt_log, "a 3DMatch gt.log")?;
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

/// One pair of a batch manifest ([`read_batch_manifest`]): the cloud to move, the fixed cloud,
/// and what the manifest says about them beyond that (each column but `name`, `source` and
/// `target` is optional).
#[derive(Debug, Clone, PartialEq)]
pub struct BatchPairSpec {
    /// Unique name (the key that a resumed batch run looks its results up by).
    pub name: String,
    /// Dataset label (`dataset` column).
    pub dataset: Option<String>,
    /// The cloud to move.
    pub source: PathBuf,
    /// The fixed cloud.
    pub target: PathBuf,
    /// The voxel size for this pair, metres (`voxel_m` column).
    pub voxel_m: Option<f64>,
    /// Success threshold on rotation error, degrees (`re_max_deg` column).
    pub re_max_deg: Option<f64>,
    /// Success threshold on translation error, metres (`te_max_m` column).
    pub te_max_m: Option<f64>,
    /// Ground truth (`target_from_source` column).
    pub target_from_source: Option<Transform>,
}

impl From<PairSpec> for BatchPairSpec {
    fn from(p: PairSpec) -> Self {
        Self {
            name: p.name,
            dataset: Some(p.dataset),
            source: p.source,
            target: p.target,
            voxel_m: Some(p.voxel_m),
            re_max_deg: Some(p.re_max_deg),
            te_max_m: Some(p.te_max_m),
            target_from_source: Some(p.target_from_source),
        }
    }
}

/// The columns of a batch manifest: the three it must have, then the optional ones.
pub const BATCH_REQUIRED_COLUMNS: [&str; 3] = ["name", "source", "target"];
/// The optional columns of a batch manifest (those of [`PAIRS_HEADER`] beyond the required ones).
pub const BATCH_OPTIONAL_COLUMNS: [&str; 5] =
    ["dataset", "re_max_deg", "te_max_m", "voxel_m", "target_from_source"];

/// Reads a `pairs.tsv` whose header names its columns in any order: `name`, `source` and
/// `target` are required, `dataset`, `re_max_deg`, `te_max_m`, `voxel_m` and
/// `target_from_source` optional (a full [`PAIRS_HEADER`] manifest is one). Paths are relative to
/// the manifest's folder; rows are checked as [`read_pairs_tsv`] checks them.
///
/// # Errors
/// [`Error::Io`] if it cannot be read, [`Error::Format`] for a header without a required column
/// or with an unknown or repeated one, and naming the line of a malformed row.
pub fn read_pairs_tsv_columns(path: &Path) -> Result<Vec<BatchPairSpec>> {
    let text = super::read_text(path, "a tab-separated manifest")?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> =
        lines.next().map(|(_, l)| l.split('\t').map(str::trim).collect()).unwrap_or_default();
    let known = || BATCH_REQUIRED_COLUMNS.iter().chain(&BATCH_OPTIONAL_COLUMNS);
    let mut column = std::collections::HashMap::new();
    for (k, &name) in header.iter().enumerate() {
        if !known().any(|c| *c == name) {
            let list = known().copied().collect::<Vec<_>>().join(" ");
            return Err(Error::format(
                path,
                format!(
                    "line 1: unknown column `{name}` (the header names tab-separated columns among `{list}`)"
                ),
            ));
        }
        if column.insert(name, k).is_some() {
            return Err(Error::format(path, format!("line 1: column `{name}` appears twice")));
        }
    }
    if let Some(missing) = BATCH_REQUIRED_COLUMNS.iter().find(|c| !column.contains_key(*c)) {
        return Err(Error::format(
            path,
            format!(
                "line 1: the header has no `{missing}` column (needed: `name`, `source` and `target`, tab-separated)"
            ),
        ));
    }
    let mut pairs = Vec::new();
    let mut seen = std::collections::HashMap::new();
    for (i, line) in lines {
        let n = i + 1;
        if line.trim().is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split('\t').map(str::trim).collect();
        if f.len() != header.len() {
            return Err(Error::format(
                path,
                format!("line {n}: {} tab-separated fields, expected {}", f.len(), header.len()),
            ));
        }
        let get = |c: &str| column.get(c).map(|&k| f[k]);
        let name = get("name").unwrap_or_default().to_string();
        if name.is_empty() {
            return Err(Error::format(path, format!("line {n}: the pair has no name")));
        }
        if let Some(first) = seen.insert(name.clone(), n) {
            return Err(Error::format(path, format!("line {n}: pair `{name}` is already on line {first}")));
        }
        let file = |c: &str| -> Result<PathBuf> {
            match get(c) {
                Some(v) if !v.is_empty() => Ok(base.join(v)),
                _ => Err(Error::format(path, format!("line {n}: pair `{name}` has no `{c}` cloud"))),
            }
        };
        let positive = |c: &str| -> Result<Option<f64>> {
            get(c)
                .map(|text| {
                    let v = parse_f64(text, c, n, path)?;
                    if v > 0.0 {
                        Ok(v)
                    } else {
                        Err(Error::format(
                            path,
                            format!("line {n}: `{c}` must be a positive number, got {v}"),
                        ))
                    }
                })
                .transpose()
        };
        pairs.push(BatchPairSpec {
            source: file("source")?,
            target: file("target")?,
            dataset: get("dataset").map(str::to_string),
            voxel_m: positive("voxel_m")?,
            re_max_deg: positive("re_max_deg")?,
            te_max_m: positive("te_max_m")?,
            target_from_source: get("target_from_source").map(|t| parse_matrix(t, n, path)).transpose()?,
            name,
        });
    }
    Ok(pairs)
}

/// Reads the manifest of a batch run: a `pairs.tsv` with the columns of
/// [`read_pairs_tsv_columns`] (ground truth optional), a 3DMatch `gt.log` (fragments beside it,
/// or in `fragments`), or a folder holding either.
///
/// # Errors
/// As the readers, or [`Error::Format`] when a folder holds neither file.
pub fn read_batch_manifest(path: &Path, fragments: Option<&Path>) -> Result<Vec<BatchPairSpec>> {
    let file = if path.is_dir() && path.join("pairs.tsv").is_file() {
        path.join("pairs.tsv")
    } else {
        path.to_path_buf()
    };
    if file.is_dir() || file.extension().is_some_and(|e| e == "log") {
        Ok(read_manifest(&file, fragments)?.into_iter().map(BatchPairSpec::from).collect())
    } else {
        read_pairs_tsv_columns(&file)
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
    fn batch_manifests_name_their_columns() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pairs.tsv");
        let id = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";
        // Columns in any order, only name, source and target required.
        std::fs::write(&p, "target\tname\tsource\nt.ply\ta\ts.ply\n# a comment\n\nu.ply\tb\ts.ply\n")
            .unwrap();
        let pairs = read_batch_manifest(&p, None).unwrap();
        assert_eq!(pairs.len(), 2);
        assert_eq!((pairs[0].name.as_str(), pairs[1].name.as_str()), ("a", "b"));
        assert_eq!(pairs[0].source, dir.path().join("s.ply"));
        assert_eq!(pairs[1].target, dir.path().join("u.ply"));
        assert!(
            pairs[0].target_from_source.is_none() && pairs[0].voxel_m.is_none() && pairs[0].dataset.is_none()
        );
        // A full pairs.tsv reads as read_pairs_tsv reads it.
        std::fs::write(&p, format!("{PAIRS_HEADER}\na\t3dmatch\ts.ply\tt.ply\t15\t0.3\t0.05\t{id}\n"))
            .unwrap();
        let full = read_pairs_tsv(&p).unwrap().into_iter().map(BatchPairSpec::from).collect::<Vec<_>>();
        assert_eq!(read_batch_manifest(dir.path(), None).unwrap(), full);
        for (text, want) in [
            ("name\tsource\na\ts.ply\n".to_string(), "line 1: the header has no `target` column"),
            ("name\tsource\ttarget\tvoxel\na\ts\tt\t1\n".to_string(), "line 1: unknown column `voxel`"),
            ("name\tsource\ttarget\tname\na\ts\tt\ta\n".to_string(), "line 1: column `name` appears twice"),
            ("name\tsource\ttarget\na\ts\n".to_string(), "line 2: 2 tab-separated fields, expected 3"),
            ("name\tsource\ttarget\na\ts\t\n".to_string(), "line 2: pair `a` has no `target` cloud"),
            ("name\tsource\ttarget\na\ts\tt\na\ts\tt\n".to_string(), "line 3: pair `a` is already on line 2"),
            (
                "name\tsource\ttarget\tvoxel_m\na\ts\tt\t-1\n".to_string(),
                "line 2: `voxel_m` must be a positive",
            ),
            (
                format!(
                    "name\tsource\ttarget\ttarget_from_source\na\ts\tt\t{}\n",
                    "2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1"
                ),
                "line 2: `target_from_source` is not a rigid transform",
            ),
        ] {
            std::fs::write(&p, &text).unwrap();
            let err = read_batch_manifest(&p, None).unwrap_err().to_string();
            assert!(err.contains(want) && err.contains("pairs.tsv"), "{text}: {err}");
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
