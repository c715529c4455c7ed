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

/// The `dfc` binary that cargo built for these tests names neither the checkout's folder nor the
/// cargo home (where the dependencies' sources live): `scripts/rustc-remap.sh`, the rustc wrapper
/// of `.cargo/config.toml`, remaps both (ARCHITECTURE.md, "Paths in the binary").
#[test]
fn the_binary_names_no_folder_of_the_build_machine() {
    if let Some(wrapper) = option_env!("RUSTC_WRAPPER").filter(|w| !w.is_empty()) {
        println!("skipped: built with RUSTC_WRAPPER={wrapper}, not the repository's remapping wrapper");
        return;
    }
    let bytes = std::fs::read(env!("CARGO_BIN_EXE_dfc")).expect("the dfc binary cargo built");
    let root = repository_root().canonicalize().expect("the checkout's folder");
    let mut folders = vec![format!("{}/", root.display())];
    let cargo_home = std::env::var_os("CARGO_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cargo")));
    if let Some(home) = cargo_home.and_then(|h| h.canonicalize().ok()) {
        folders.push(format!("{}/", home.display()));
    }
    for folder in folders {
        let needle = folder.as_bytes();
        let found = bytes.windows(needle.len()).filter(|w| *w == needle).count();
        assert_eq!(found, 0, "{}: names {folder} {found} times", env!("CARGO_BIN_EXE_dfc"));
    }
}
