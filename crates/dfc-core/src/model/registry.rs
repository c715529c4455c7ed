//! The shipped models and the lazily loaded sessions of a [`crate::Registrar`].
//!
//! Without an explicit `model.path`, the model is chosen by the inlier threshold tau:
//! [`INDOOR_MODEL`] when tau < [`OUTDOOR_TAU_M`], [`OUTDOOR_MODEL`] otherwise. Model files are
//! looked for, in order, in `DFC_MODEL_DIR`, next to the executable and in its `models/` folder,
//! and in the repository's `models/` (the checkout found at run time,
//! [`super::discovery::repository_root`]); if none has it, the copy embedded in the library at build
//! time (see `build.rs`: a build without them fails) is used.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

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
    if let Some(root) = super::discovery::repository_root() {
        out.push(("the repository's models/".to_string(), root.join("models")));
    }
    out
}

/// The copy of the shipped model `name` embedded at build time; `None` for a name that is not a
/// shipped model.
#[must_use]
pub fn embedded_model(name: &str) -> Option<&'static [u8]> {
    match name {
        INDOOR_MODEL => Some(include_bytes!(env!("DFC_MODEL_INDOOR"))),
        OUTDOOR_MODEL => Some(include_bytes!(env!("DFC_MODEL_OUTDOOR"))),
        _ => None,
    }
}

/// Where the shipped model `name` comes from.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ModelSource {
    /// A file.
    File(PathBuf),
    /// The copy embedded in the library (`name` is the shipped file name).
    Embedded(&'static str),
}

/// The shipped model `name`: a file from [`model_search_path`], else the embedded copy.
///
/// # Errors
/// [`Error::Model`] naming the file and listing the folders tried.
pub fn find_model(name: &str) -> Result<ModelSource> {
    let places = model_search_path();
    for (_, dir) in &places {
        let p = dir.join(name);
        if p.is_file() {
            return Ok(ModelSource::File(p));
        }
    }
    for shipped in [INDOOR_MODEL, OUTDOOR_MODEL] {
        if shipped == name && embedded_model(shipped).is_some() {
            return Ok(ModelSource::Embedded(shipped));
        }
    }
    let tried: Vec<String> = places.iter().map(|(l, p)| format!("{l} ({})", p.display())).collect();
    Err(Error::model(
        name,
        format!(
            "the shipped DFC model was not found (tried: {}; set `model.path` (or `--model FILE.onnx`), or DFC_MODEL_DIR, or use `--method geometric`)",
            tried.join("; ")
        ),
    ))
}

/// Whether method `dfc` can run with `config`: a model and the runtime library can be found.
#[must_use]
pub fn dfc_available(config: &ModelConfig) -> bool {
    let model = config.path.as_ref().map_or_else(|| find_model(INDOOR_MODEL).is_ok(), |p| p.is_file());
    model && find_onnxruntime(config.onnxruntime_path.as_deref()).is_ok()
}

/// Loaded sessions, process-wide (the runtime library is process-wide too), keyed by model and
/// thread count: registrars built per pair (as `dfc eval` does) load each model once.
type SessionCache = Mutex<HashMap<(ModelSource, usize), Arc<OnnxModel>>>;
static SESSIONS: OnceLock<SessionCache> = OnceLock::new();

/// The runtime library and the models a registrar uses; sessions load on first use and are
/// shared by every registrar of the process.
#[derive(Debug)]
pub struct Network {
    library: PathBuf,
    explicit: Option<PathBuf>,
    threads: usize,
}

impl Network {
    /// Resolves the library (and checks an explicit model file exists); loads nothing yet.
    ///
    /// # Errors
    /// [`Error::Io`] for a missing explicit model, [`Error::Model`] for a folder given as one;
    /// [`Error::Runtime`] if the library cannot be found.
    pub fn new(config: &ModelConfig) -> Result<Self> {
        if let Some(p) = &config.path {
            if p.is_dir() {
                return Err(Error::model(p, "is a folder; expected an ONNX model file (.onnx)"));
            }
            if !p.is_file() {
                return Err(Error::io(p, std::io::Error::from(std::io::ErrorKind::NotFound)));
            }
        }
        let library = find_onnxruntime(config.onnxruntime_path.as_deref())?;
        let threads = if config.threads == 0 { rayon::current_num_threads() } else { config.threads };
        Ok(Self { library, explicit: config.path.clone(), threads })
    }

    /// The model for inlier threshold `tau_m`.
    ///
    /// # Errors
    /// [`Error::Model`] if the shipped model is not found.
    pub fn model_source(&self, tau_m: f64) -> Result<ModelSource> {
        match &self.explicit {
            Some(p) => Ok(ModelSource::File(p.clone())),
            None => find_model(if tau_m < OUTDOOR_TAU_M { INDOOR_MODEL } else { OUTDOOR_MODEL }),
        }
    }

    /// The loaded model for inlier threshold `tau_m` (loading it the first time).
    ///
    /// # Errors
    /// As [`Self::model_source`] and [`OnnxModel::load`]; [`Error::Runtime`] if an earlier load
    /// panicked.
    pub fn model(&self, tau_m: f64) -> Result<Arc<OnnxModel>> {
        let source = self.model_source(tau_m)?;
        let key = (source.clone(), self.threads);
        let mut loaded = SESSIONS
            .get_or_init(|| Mutex::new(HashMap::new()))
            .lock()
            .map_err(|_| Error::Runtime("an earlier model load panicked".into()))?;
        if let Some(m) = loaded.get(&key) {
            return Ok(Arc::clone(m));
        }
        let m = Arc::new(match &source {
            ModelSource::File(p) => OnnxModel::load(p, &self.library, self.threads)?,
            ModelSource::Embedded(name) => {
                let bytes = embedded_model(name).unwrap_or_default();
                OnnxModel::load_from_memory(bytes, Path::new(name), &self.library, self.threads)?
            }
        });
        loaded.insert(key, Arc::clone(&m));
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_model_found_nowhere_is_a_model_error_naming_it() {
        let err = find_model("no_such_model.onnx").unwrap_err();
        assert!(
            matches!(&err, Error::Model { path, .. } if path == Path::new("no_such_model.onnx")),
            "{err:?}"
        );
        assert!(err.to_string().ends_with("no_such_model.onnx"), "{err}");
    }
}
