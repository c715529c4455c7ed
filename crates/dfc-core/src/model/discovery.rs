//! Where the ONNX Runtime shared library is looked for, in order:
//!
//! 1. an explicit path (the config's `model.onnxruntime_path` or a flag), a file or a folder;
//! 2. the `ORT_DYLIB_PATH` environment variable;
//! 3. next to the running executable, then its `lib/` folder;
//! 4. the repository's `third_party/onnxruntime/` (filled by `scripts/fetch_onnxruntime.sh`, which
//!    takes the library out of the `onnxruntime` wheel on PyPI), the repository being found at run
//!    time (see [`repository_root`]: no build machine path is compiled in);
//! 5. the `capi/` folder of an importable `onnxruntime` Python package (`python3`, or the
//!    interpreter named by `DFC_PYTHON`), found without importing it.
//!
//! If none has it, the error lists every place tried and how to get the library.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Error, Result};

/// Whether `name` is an ONNX Runtime core library file name on this platform (not the providers).
fn is_runtime_name(name: &str) -> bool {
    if cfg!(target_os = "windows") {
        name.eq_ignore_ascii_case("onnxruntime.dll")
    } else if cfg!(target_os = "macos") {
        name.starts_with("libonnxruntime")
            && Path::new(name).extension().is_some_and(|e| e.eq_ignore_ascii_case("dylib"))
            && !name.contains("providers")
    } else {
        name.starts_with("libonnxruntime.so")
    }
}

/// The library inside `dir`, if there is one: the shortest matching name (the plain `.so` before
/// versioned ones), ties broken by name, so the choice is deterministic.
fn find_in_dir(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.is_file() && p.file_name().and_then(|n| n.to_str()).is_some_and(is_runtime_name))
        .collect();
    found.sort_by(|a, b| a.as_os_str().len().cmp(&b.as_os_str().len()).then(a.cmp(b)));
    found.into_iter().next()
}

/// A file that is the library, or a folder that holds it.
fn resolve(p: &Path) -> Option<PathBuf> {
    if p.is_file() {
        Some(p.to_path_buf())
    } else if p.is_dir() {
        find_in_dir(p)
    } else {
        None
    }
}

/// The `capi` folder of the `onnxruntime` package of a Python interpreter, without importing it.
fn python_capi_dir() -> Option<PathBuf> {
    let python = std::env::var_os("DFC_PYTHON").unwrap_or_else(|| "python3".into());
    let out = Command::new(python)
        .args([
            "-c",
            "import importlib.util as u; s = u.find_spec('onnxruntime'); print(list(s.submodule_search_locations)[0] if s and s.submodule_search_locations else '')",
        ])
        .output()
        .ok()?;
    let dir = String::from_utf8_lossy(&out.stdout).trim().to_string();
    (!dir.is_empty()).then(|| PathBuf::from(dir).join("capi"))
}

/// The checkout of this repository the running program belongs to, found at run time: the first
/// folder above the executable that holds `crates/dfc-core/Cargo.toml` (which covers
/// `target/release/dfc` and the test binaries in `target/debug/deps/`), else the folder two up from
/// a `CARGO_MANIFEST_DIR` set in the environment (cargo sets it when it runs tests and binaries).
/// `None` for an installed binary outside a checkout. Nothing is taken from the build machine at
/// compile time, so the binary holds none of its paths.
#[must_use]
pub fn repository_root() -> Option<PathBuf> {
    let is_root = |d: &Path| d.join("crates/dfc-core/Cargo.toml").is_file();
    let exe = std::env::current_exe().ok();
    if let Some(root) = exe.as_deref().and_then(Path::parent).and_then(|d| d.ancestors().find(|a| is_root(a)))
    {
        return Some(root.to_path_buf());
    }
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR")?);
    manifest.ancestors().nth(2).filter(|a| is_root(a)).map(Path::to_path_buf)
}

/// The places searched, in order, with a label each (before checking whether they exist).
#[must_use]
pub fn search_path(explicit: Option<&Path>) -> Vec<(String, PathBuf)> {
    let mut out = fixed_places(explicit);
    out.extend(python_place());
    out
}

/// The last place of [`search_path`]: the `capi` folder of the Python package (starts Python).
fn python_place() -> Option<(String, PathBuf)> {
    python_capi_dir().map(|capi| ("the onnxruntime Python package".to_string(), capi))
}

/// Every place of [`search_path`] but the Python package's (which takes starting Python).
fn fixed_places(explicit: Option<&Path>) -> Vec<(String, PathBuf)> {
    let mut out = Vec::new();
    if let Some(p) = explicit {
        out.push(("the configured path".to_string(), p.to_path_buf()));
    }
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        out.push(("ORT_DYLIB_PATH".to_string(), PathBuf::from(p)));
    }
    if let Some(dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        out.push(("next to the executable".to_string(), dir.clone()));
        out.push(("the executable's lib/ folder".to_string(), dir.join("lib")));
    }
    if let Some(root) = repository_root() {
        out.push((
            "the repository's third_party/onnxruntime".to_string(),
            root.join("third_party/onnxruntime"),
        ));
    }
    out
}

/// Finds the ONNX Runtime shared library (see the module docs for the order). Python is started
/// only if no earlier place has the library.
///
/// # Errors
/// [`Error::Runtime`] listing every place tried and how to get the library.
pub fn find_onnxruntime(explicit: Option<&Path>) -> Result<PathBuf> {
    let mut places = fixed_places(explicit);
    if let Some(found) = places.iter().find_map(|(_, p)| resolve(p)) {
        return Ok(found);
    }
    if let Some(place) = python_place() {
        if let Some(found) = resolve(&place.1) {
            return Ok(found);
        }
        places.push(place);
    }
    let tried: Vec<String> = places.iter().map(|(label, p)| format!("{label} ({})", p.display())).collect();
    Err(Error::Runtime(format!(
        "the library (1.32) was not found; tried: {}. Get it with `scripts/fetch_onnxruntime.sh` (from the onnxruntime wheel on PyPI), or `pip install onnxruntime==1.32.0`, or set ORT_DYLIB_PATH",
        tried.join("; ")
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repository_found_at_run_time() {
        let root = repository_root().expect("the test binary runs inside the checkout");
        assert!(root.join("crates/dfc-core/src/model/discovery.rs").is_file(), "{}", root.display());
    }

    #[test]
    fn explicit_file_and_folder() {
        let dir = tempfile::tempdir().unwrap();
        let name = if cfg!(target_os = "windows") {
            "onnxruntime.dll"
        } else if cfg!(target_os = "macos") {
            "libonnxruntime.1.32.0.dylib"
        } else {
            "libonnxruntime.so.1.32.0"
        };
        std::fs::write(dir.path().join("libonnxruntime_providers_shared.so"), b"x").unwrap();
        let lib = dir.path().join(name);
        std::fs::write(&lib, b"x").unwrap();
        assert_eq!(find_onnxruntime(Some(&lib)).unwrap(), lib);
        assert_eq!(find_onnxruntime(Some(dir.path())).unwrap(), lib);
    }

    #[test]
    fn error_lists_the_places_tried() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nothing-here");
        let places = search_path(Some(&missing));
        assert_eq!(places[0].1, missing);
        // The test binary lives in this checkout's target/, so the repository is found.
        assert!(places.iter().any(|(l, _)| l.contains("third_party")));
        if let Err(e) = find_onnxruntime(Some(&missing)) {
            assert!(matches!(e, Error::Runtime(_)), "{e:?}");
            let msg = e.to_string();
            assert!(msg.contains("nothing-here") && msg.contains("fetch_onnxruntime.sh"), "{msg}");
        }
    }
}
