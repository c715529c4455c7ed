//! What each fuzz target feeds its bytes to: the public readers of `dfc_core`, as the CLI and the
//! Python package call them. A reader that takes bytes gets them directly; one that takes a path
//! gets a file in `scratch` holding them. A reader's error is a fine outcome; a panic, an abort
//! or a hang is a finding.
//!
//! This file is compiled twice: into the fuzz targets (`fuzz/`, nightly, cargo-fuzz) and into
//! the workspace's `fuzz_corpus` test (stable), which replays the seed corpus through [`run`].

use std::path::Path;

/// The fuzz targets, one per reader, by name (`fuzz/fuzz_targets/<name>.rs`,
/// `fuzz/corpus/<name>/`).
pub const TARGETS: [&str; 12] = [
    "ply",
    "pcd",
    "xyz",
    "npy",
    "kitti_bin",
    "las",
    "pairs_tsv",
    "sequence_tsv",
    "gt_log",
    "transform",
    "correspondences",
    "config",
];

/// Feeds `data` to the reader of `target`, using the folder `scratch` for the readers that take
/// a path. `Ok(())` when the reader accepted the input, `Err(message)` when it rejected it.
///
/// # Panics
/// For a name not in [`TARGETS`] (a mistake in the caller, not an input), or if `scratch` cannot
/// be written.
pub fn run(target: &str, data: &[u8], scratch: &Path) -> Result<(), String> {
    use dfc_core::io;
    let path = |name: &str| scratch.join(name);
    let cloud = |name: &str, c: dfc_core::Result<dfc_core::PointCloud>| {
        c.and_then(|c| c.validate(name)).map_err(|e| e.to_string())
    };
    match target {
        "ply" => cloud("fuzz.ply", io::ply::parse_ply(data, &path("fuzz.ply"))),
        "pcd" => cloud("fuzz.pcd", io::pcd::parse_pcd(data, &path("fuzz.pcd"))),
        "xyz" => cloud("fuzz.xyz", io::xyz::parse_xyz(data, &path("fuzz.xyz"))),
        "npy" => cloud("fuzz.npy", io::npy::parse_npy(data, &path("fuzz.npy"))),
        "kitti_bin" => cloud("fuzz.bin", io::kitti::parse_kitti_bin(data, &path("fuzz.bin"))),
        "las" => cloud("fuzz.las", io::las::parse_las(data.to_vec(), &path("fuzz.las"))),
        "pairs_tsv" => {
            // `dfc eval` reads the fixed columns, `dfc batch` the columns in any order: both
            // read the bytes; accepted if either accepts them.
            let file = write(scratch, "pairs.tsv", data);
            let fixed = io::manifest::read_pairs_tsv(&file).map(drop);
            let columns = io::manifest::read_pairs_tsv_columns(&file).map(drop);
            fixed.or(columns).map_err(|e| e.to_string())
        }
        "sequence_tsv" => {
            let file = write(scratch, "sequence.tsv", data);
            io::sequence::read_sequence_tsv(&file).map(drop).map_err(|e| e.to_string())
        }
        "gt_log" => {
            let file = write(scratch, "gt.log", data);
            io::manifest::read_gt_log(&file, scratch).map(drop).map_err(|e| e.to_string())
        }
        "transform" => {
            let file = write(scratch, "transform.txt", data);
            io::transform::read_transform(&file).map(drop).map_err(|e| e.to_string())
        }
        "correspondences" => {
            // The same bytes as text and as NPY (the reader chooses by the extension).
            let text = io::correspondences::read_correspondences(&write(scratch, "corr.txt", data));
            let npy = io::correspondences::read_correspondences(&write(scratch, "corr.npy", data));
            text.map(drop).or(npy.map(drop)).map_err(|e| e.to_string())
        }
        "config" => {
            // A TOML file (`--config`) and a JSON object (what `Config.from_dict` in Python
            // deserialises), each validated.
            let toml = std::str::from_utf8(data)
                .map_err(|e| e.to_string())
                .and_then(|text| dfc_core::Config::from_toml(text).map_err(|e| e.to_string()));
            let json = serde_json::from_slice::<dfc_core::Config>(data)
                .map_err(|e| e.to_string())
                .and_then(|c| c.validate().map_err(|e| e.to_string()));
            toml.map(drop).or(json.map(drop))
        }
        other => panic!("no fuzz target named `{other}`"),
    }
}

/// Writes `data` to `scratch/name` and returns that path.
fn write(scratch: &Path, name: &str, data: &[u8]) -> std::path::PathBuf {
    let file = scratch.join(name);
    if let Err(e) = std::fs::write(&file, data) {
        panic!("cannot write the scratch file {}: {e}", file.display());
    }
    file
}
