//! The shipped models and the lazily loaded sessions of a [`crate::Registrar`].
//!
//! Without an explicit `model.path`, the model is chosen by the inlier threshold tau:
//! [`INDOOR_MODEL`] when tau < [`OUTDOOR_TAU_M`], [`OUTDOOR_MODEL`] otherwise. Model files are
//! looked for, in order, in `DFC_MODEL_DIR`, next to the executable and in its `models/` folder,
//! and in the repository's `models/`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::{OnnxModel, find_onnxruntime};
use crate::config::ModelConfig;
use crate::error::{Error, Result};

/// File name of the shipped indoor model (trained on RGB-D-like fragments, tau 0.10 m).
pub const INDOOR_MODEL: &str = "dfc_indoor.onnx";
/// File name of the shipped outdoor model (trained on LiDAR-like sweeps, tau 0.60 m).
pub const OUTDOOR_MODEL: &str = "dfc_outdoor.onnx";
/// From this inlier threshold up, the outdoor model is the default.
pub const OUTDOOR_TAU_M: f64 = 0.3;

/// The folders searched for shipped model files, in order, with a label each.
#[must_use]
pub fn model_search_path() -> Vec<(String, PathBuf)> {
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("DFC_MODEL_DIR") {
        out.push(("DFC_MODEL_DIR".to_string(), PathBuf::from(p)));
    }
    if let Some(dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        out.push(("next to the executable".to_string(), dir.clone()));
        out.push(("the executable's models/ folder".to_string(), dir.join("models")));
    }
    out.push((
        "the repository's models/".to_string(),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models"),
    ));
    out
}

/// The shipped model file `name`, from [`model_search_path`].
///
/// # Errors
/// [`Error::Config`] listing the folders tried.
pub fn find_model(name: &str) -> Result<PathBuf> {
    let places = model_search_path();
    for (_, dir) in &places {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(p);
        }
    }
    let tried: Vec<String> = places.iter().map(|(l, p)| format!("{l} ({})", p.display())).collect();
    Err(Error::Config(format!(
        "the DFC model `{name}` was not found; tried: {}. Set `model.path` (or `--model FILE.onnx`), or DFC_MODEL_DIR, or use `--method geometric`",
        tried.join("; ")
    )))
}

/// Whether method `dfc` can run with `config`: a model and the runtime library can be found.
#[must_use]
pub fn dfc_available(config: &ModelConfig) -> bool {
    let model = config.path.as_ref().map_or_else(|| find_model(INDOOR_MODEL).is_ok(), |p| p.is_file());
    model && find_onnxruntime(config.onnxruntime_path.as_deref()).is_ok()
}

/// The runtime library and the model sessions a registrar uses, loaded on first use and shared.
#[derive(Debug)]
pub struct Network {
    library: PathBuf,
    explicit: Option<PathBuf>,
    threads: usize,
    loaded: Mutex<HashMap<PathBuf, Arc<OnnxModel>>>,
}

impl Network {
    /// Resolves the library (and checks an explicit model file exists); loads nothing yet.
    ///
    /// # Errors
    /// [`Error::Config`] if the library cannot be found; [`Error::Io`] for a missing explicit model.
    pub fn new(config: &ModelConfig) -> Result<Self> {
        let library = find_onnxruntime(config.onnxruntime_path.as_deref())?;
        if let Some(p) = &config.path {
            if !p.is_file() {
                return Err(Error::io(p, std::io::Error::from(std::io::ErrorKind::NotFound)));
            }
        }
        let threads = if config.threads == 0 { rayon::current_num_threads() } else { config.threads };
        Ok(Self { library, explicit: config.path.clone(), threads, loaded: Mutex::new(HashMap::new()) })
    }

    /// The model file for inlier threshold `tau_m`.
    ///
    /// # Errors
    /// [`Error::Config`] if the shipped model is not found.
    pub fn model_path(&self, tau_m: f64) -> Result<PathBuf> {
        match &self.explicit {
            Some(p) => Ok(p.clone()),
            None => find_model(if tau_m < OUTDOOR_TAU_M { INDOOR_MODEL } else { OUTDOOR_MODEL }),
        }
    }

    /// The loaded model for inlier threshold `tau_m` (loading it the first time).
    ///
    /// # Errors
    /// As [`Self::model_path`] and [`OnnxModel::load`].
    pub fn model(&self, tau_m: f64) -> Result<Arc<OnnxModel>> {
        let path = self.model_path(tau_m)?;
        let mut loaded = self.loaded.lock().map_err(|_| Error::Config("a model load panicked".into()))?;
        if let Some(m) = loaded.get(&path) {
            return Ok(Arc::clone(m));
        }
        let m = Arc::new(OnnxModel::load(&path, &self.library, self.threads)?);
        loaded.insert(path, Arc::clone(&m));
        Ok(m)
    }
}
