//! Embeds the shipped DFC models (`models/dfc_indoor.onnx`, `models/dfc_outdoor.onnx`, a few
//! hundred KB each) into the library when they are present at build time, so that binaries and
//! the Python wheel need no model files beside them. Sets `cfg(dfc_model_indoor)` /
//! `cfg(dfc_model_outdoor)` and the env vars `DFC_MODEL_INDOOR` / `DFC_MODEL_OUTDOOR` (absolute
//! paths for `include_bytes!`).

use std::path::PathBuf;

fn main() {
    let dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap()).join("../../models");
    for (name, key) in [("dfc_indoor.onnx", "indoor"), ("dfc_outdoor.onnx", "outdoor")] {
        let path = dir.join(name);
        println!("cargo::rustc-check-cfg=cfg(dfc_model_{key})");
        println!("cargo::rerun-if-changed={}", path.display());
        if path.is_file() {
            let abs = path.canonicalize().unwrap();
            println!("cargo::rustc-cfg=dfc_model_{key}");
            println!("cargo::rustc-env=DFC_MODEL_{}={}", key.to_uppercase(), abs.display());
        }
    }
}
