//! Embeds the shipped DFC models (`models/dfc_indoor.onnx`, `models/dfc_outdoor.onnx`, a few
//! hundred KB each) into the library, so that binaries and the Python wheel need no model files
//! beside them. Sets the env vars `DFC_MODEL_INDOOR` / `DFC_MODEL_OUTDOOR` (absolute paths for
//! `include_bytes!`).
//!
//! A missing model is a build error: a build without it would only fail later, at the first
//! `method = "dfc"` call of a user. The models are in the repository's `models/` and in the
//! wheel's sdist (at its root, `crates/dfc-py/pyproject.toml`, `include`).

use std::path::PathBuf;
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(manifest) = std::env::var_os("CARGO_MANIFEST_DIR") else {
        eprintln!("error: CARGO_MANIFEST_DIR is not set (run this build script through cargo)");
        return ExitCode::FAILURE;
    };
    let dir = PathBuf::from(manifest).join("../../models");
    for (name, key) in [("dfc_indoor.onnx", "INDOOR"), ("dfc_outdoor.onnx", "OUTDOOR")] {
        let path = dir.join(name);
        println!("cargo::rerun-if-changed={}", path.display());
        match path.canonicalize() {
            Ok(abs) if abs.is_file() => println!("cargo::rustc-env=DFC_MODEL_{key}={}", abs.display()),
            found => {
                let why = found.map_or_else(|e| e.to_string(), |_| "not a file".to_string());
                eprintln!(
                    "error: the shipped model {} is missing ({why}); dfc-core embeds models/{name} (the \
                     repository's models/ folder, or the root of the wheel's sdist)",
                    path.display()
                );
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}
