//! No tracked text file names an absolute path of the development machine (the top-level folders
//! in [`patterns`]):
//! scripts, docs and examples must use relative paths or placeholders (`OUT_DIR`,
//! `.venv-train/bin/python`, `../shared/data/real`). Binary files (models, checkpoints, clouds,
//! archives) are skipped, and so is this file, which names the patterns.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Extensions of tracked binary files that are not searched.
const BINARY_EXTENSIONS: [&str; 8] = ["onnx", "npz", "pt", "ply", "png", "pcd", "bin", "gz"];

/// The patterns, built from parts so that this file does not hold them whole.
fn patterns() -> [String; 2] {
    [format!("/{}/", "work"), format!("/{}/", "root")]
}

fn repository_root() -> PathBuf {
    // Two up from crates/dfc-cli (cargo sets CARGO_MANIFEST_DIR when it runs the tests).
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn tracked_text_files_hold_no_development_paths() {
    let root = repository_root();
    let out = match Command::new("git").arg("-C").arg(&root).args(["ls-files", "-z"]).output() {
        Ok(out) if out.status.success() => out,
        Ok(out) => {
            println!("skipped: not a git checkout ({})", String::from_utf8_lossy(&out.stderr).trim());
            return;
        }
        Err(e) => {
            println!("skipped: git is not available ({e})");
            return;
        }
    };
    let this_file = Path::new("crates/dfc-cli/tests/no_dev_paths.rs");
    let patterns = patterns();
    let mut checked = 0usize;
    let mut offences = Vec::new();
    for rel in out.stdout.split(|&b| b == 0).filter(|s| !s.is_empty()) {
        let rel = Path::new(std::str::from_utf8(rel).expect("tracked paths are UTF-8"));
        if rel == this_file {
            continue;
        }
        let ext = rel.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
        if BINARY_EXTENSIONS.contains(&ext.as_str()) {
            continue;
        }
        let Ok(bytes) = std::fs::read(root.join(rel)) else {
            continue; // deleted in the working tree, not yet committed
        };
        if bytes.contains(&0) {
            continue; // binary content
        }
        checked += 1;
        let text = String::from_utf8_lossy(&bytes);
        for (n, line) in text.lines().enumerate() {
            if patterns.iter().any(|p| line.contains(p.as_str())) {
                offences.push(format!("{}:{}: {}", rel.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(checked > 0, "no tracked text file was read");
    assert!(
        offences.is_empty(),
        "paths of the development machine in tracked files (use relative paths or placeholders):\n{}",
        offences.join("\n")
    );
}

#[test]
fn the_models_hold_no_exporter_stack_traces_or_paths() {
    let root = repository_root();
    let mut checked = 0usize;
    for dir in ["models", "models/golden"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir)) else { continue };
        for e in entries.flatten() {
            let path = e.path();
            if path.extension().and_then(|x| x.to_str()) != Some("onnx") {
                continue;
            }
            let bytes = std::fs::read(&path).unwrap();
            checked += 1;
            let has = |needle: &[u8]| bytes.windows(needle.len()).any(|w| w == needle);
            assert!(!has(b"stack_trace"), "{}: exporter stack traces (run dfc_train.strip)", path.display());
            for p in patterns() {
                assert!(!has(p.as_bytes()), "{}: holds {p}", path.display());
            }
        }
    }
    assert!(checked >= 2, "no model found under models/");
}
