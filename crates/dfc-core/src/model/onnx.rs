//! An ONNX model of the DFC network, run through ONNX Runtime (`ort`, `load-dynamic`).
//!
//! Interface (the export contract of `models/train`, see `models/golden/README.md`): inputs
//! `correspondences` `[1, N, 6]` float32 (source xyz, target xyz, raw metres; N dynamic, at least
//! 16) and `tau_m` `[1]` float32 (the inlier threshold, the network's length unit); outputs
//! `features` `[1, N, 256]` (unit rows) and `confidence` `[1, N]` (sigmoid).

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use ort::session::Session;
use ort::value::TensorRef;

use crate::error::{Error, Result};

/// Feature width of the network.
pub const FEATURE_DIM: usize = 256;

/// Fewest correspondences the network takes: its kNN graph needs 16 neighbours per node.
pub const MIN_CORRESPONDENCES: usize = 16;

/// What the network returns for N correspondences.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelOutput {
    /// Per-correspondence features, row-major `N x 256`.
    pub features: Vec<f32>,
    /// Per-correspondence confidence (a logit or probability, as the model defines).
    pub confidence: Vec<f32>,
}

/// The process-wide ONNX Runtime environment, loaded once from the first library path given.
static RUNTIME: OnceLock<std::result::Result<ort::environment::Environment, String>> = OnceLock::new();

fn runtime(library: &Path) -> Result<&'static ort::environment::Environment> {
    let loaded = RUNTIME.get_or_init(|| {
        ort::init_from(library)
            .map_err(|e| format!("cannot load the library ({e}): {}", library.display()))
            .and_then(|b| {
                b.build().map_err(|e| format!("cannot start the library ({e}): {}", library.display()))
            })
    });
    loaded.as_ref().map_err(|e| Error::Runtime(e.clone()))
}

/// A loaded model. `Sync`: runs are serialised by a mutex (ONNX Runtime parallelises inside a run).
pub struct OnnxModel {
    session: Mutex<Session>,
    path: PathBuf,
    /// `k` of the `knn_index [1, N, k]` input, for models that take the graph from outside.
    graph_k: Option<usize>,
    /// Whether the model takes the spatial-compatibility degree `degree [1, N]`.
    takes_degree: bool,
}

impl std::fmt::Debug for OnnxModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnnxModel").field("path", &self.path).finish_non_exhaustive()
    }
}

/// The model at `path` cannot be used (not an ONNX model, or not the network's interface).
fn model_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::model(path, format!("cannot use the ONNX model ({e})"))
}

/// ONNX Runtime failed while working with the model at `path` for a reason that is not the model's.
fn runtime_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Runtime(format!("failed with the model ({e}): {}", path.display()))
}

/// A failed run: the model's fault when ONNX Runtime rejects its graph or the inputs its
/// interface names (the inputs dfc builds are fixed), the runtime's otherwise.
fn run_error(path: &Path, e: &ort::Error) -> Error {
    use ort::error::ErrorCode;
    match e.code() {
        ErrorCode::InvalidArgument
        | ErrorCode::InvalidGraph
        | ErrorCode::InvalidProtobuf
        | ErrorCode::NoModel
        | ErrorCode::NotImplemented => model_error(path, e),
        _ => runtime_error(path, e),
    }
}

impl OnnxModel {
    /// Loads `model` with the ONNX Runtime library at `library` (see
    /// [`super::find_onnxruntime`]), using `threads` intra-op threads.
    ///
    /// # Errors
    /// [`Error::Runtime`] if the runtime library cannot be loaded; [`Error::Io`] if the model file
    /// cannot be read; [`Error::Model`] naming the model file if it is not an ONNX model or not
    /// the network's interface.
    pub fn load(model: &Path, library: &Path, threads: usize) -> Result<Self> {
        if !model.is_file() {
            return Err(Error::io(model, std::io::Error::from(std::io::ErrorKind::NotFound)));
        }
        let bytes = std::fs::read(model).map_err(|e| Error::io(model, e))?;
        Self::load_from_memory(&bytes, model, library, threads)
    }

    /// Loads a model from its bytes; `name` is what errors call it.
    ///
    /// # Errors
    /// As [`Self::load`].
    pub fn load_from_memory(bytes: &[u8], name: &Path, library: &Path, threads: usize) -> Result<Self> {
        let env = runtime(library)?;
        let model = name;
        let mut builder = Session::builder(env)
            .and_then(|b| b.with_intra_threads(threads.max(1)).map_err(Into::into))
            // No busy-waiting after a run: the solver's rayon threads come next on the same cores
            // (network + solver at N = 5000: 68 -> 62 ms, the forward alone unchanged).
            .and_then(|b| b.with_intra_op_spinning(false).map_err(Into::into))
            .map_err(|e| runtime_error(model, e))?;
        let session = builder.commit_from_memory(bytes).map_err(|e| model_error(model, e))?;
        let graph_k = match session.inputs().iter().find(|i| i.name() == "knn_index") {
            None => None,
            Some(input) => {
                let k = match input.dtype() {
                    ort::value::ValueType::Tensor { shape, .. } => shape.get(2).copied(),
                    _ => None,
                };
                Some(k.and_then(|k| usize::try_from(k).ok()).filter(|&k| k > 0).ok_or_else(|| {
                    model_error(model, "input `knn_index` must have a fixed last dimension k")
                })?)
            }
        };
        let takes_degree = session.inputs().iter().any(|i| i.name() == "degree");
        Ok(Self { session: Mutex::new(session), path: model.to_path_buf(), graph_k, takes_degree })
    }

    /// `k` of the model's `knn_index` input (the graph is then built in Rust), `None` if the
    /// model builds its graph itself.
    #[must_use]
    pub fn graph_k(&self) -> Option<usize> {
        self.graph_k
    }

    /// Whether the model takes the spatial-compatibility degree as an input (see [`Self::run`]).
    #[must_use]
    pub fn takes_degree(&self) -> bool {
        self.takes_degree
    }

    /// Runs the network on N correspondences (rows `x y z x' y' z'`) at inlier threshold `tau_m`.
    /// `degree`: for a model that [takes it](Self::takes_degree), the spatial-compatibility degree
    /// of every correspondence with sigma = tau (`compatibility_degree` in
    /// `models/train/dfc_train/network.py`; the pipeline computes it with the solver's kernel).
    ///
    /// # Errors
    /// [`Error::Model`] naming the model if it rejects the inputs or its outputs have unexpected
    /// names or shapes; [`Error::Runtime`] if ONNX Runtime fails otherwise;
    /// [`Error::InvalidInput`] for fewer than [`MIN_CORRESPONDENCES`] rows, or a degree missing or
    /// of the wrong length.
    pub fn run(
        &self,
        correspondences: &[[f32; 6]],
        tau_m: f32,
        degree: Option<&[f32]>,
    ) -> Result<ModelOutput> {
        let n = correspondences.len();
        if n < MIN_CORRESPONDENCES {
            return Err(Error::InvalidInput(format!(
                "the network needs at least {MIN_CORRESPONDENCES} correspondences, got {n}"
            )));
        }
        let flat: Vec<f32> = correspondences.iter().flatten().copied().collect();
        let input = TensorRef::from_array_view(([1usize, n, 6], &flat[..]))
            .map_err(|e| runtime_error(&self.path, e))?;
        let tau = [tau_m];
        let tau =
            TensorRef::from_array_view(([1usize], &tau[..])).map_err(|e| runtime_error(&self.path, e))?;
        let graph = match self.graph_k {
            Some(k) => Some(super::graph::knn_graph(correspondences, k).ok_or_else(|| {
                Error::InvalidInput(format!("the network needs at least {k} correspondences, got {n}"))
            })?),
            None => None,
        };
        let degree = match (self.takes_degree, degree) {
            (false, _) => None,
            (true, Some(d)) if d.len() == n => Some(d),
            (true, d) => {
                return Err(Error::InvalidInput(format!(
                    "the model {} needs the compatibility degree of each of the {n} correspondences, got {}",
                    self.path.display(),
                    d.map_or_else(|| "none".to_string(), |d| d.len().to_string())
                )));
            }
        };
        let mut inputs = ort::inputs!["correspondences" => input, "tau_m" => tau];
        let knn;
        if let (Some(g), Some(k)) = (&graph, self.graph_k) {
            knn = TensorRef::from_array_view(([1usize, n, k], &g[..]))
                .map_err(|e| runtime_error(&self.path, e))?;
            inputs.push(("knn_index".into(), knn.into()));
        }
        let deg;
        if let Some(d) = degree {
            deg = TensorRef::from_array_view(([1usize, n], d)).map_err(|e| runtime_error(&self.path, e))?;
            inputs.push(("degree".into(), deg.into()));
        }
        let mut session =
            self.session.lock().map_err(|_| runtime_error(&self.path, "a previous run panicked"))?;
        let outputs = session.run(inputs).map_err(|e| run_error(&self.path, &e))?;
        let get = |name: &str, want: usize| -> Result<Vec<f32>> {
            let value = outputs
                .get(name)
                .ok_or_else(|| model_error(&self.path, format!("no output named `{name}`")))?;
            let (_, data) = value.try_extract_tensor::<f32>().map_err(|e| model_error(&self.path, e))?;
            if data.len() != want {
                return Err(model_error(
                    &self.path,
                    format!("output `{name}` has {} values, expected {want}", data.len()),
                ));
            }
            Ok(data.to_vec())
        };
        Ok(ModelOutput { features: get("features", n * FEATURE_DIM)?, confidence: get("confidence", n)? })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Needs the runtime library: `scripts/fetch_onnxruntime.sh` (run by `.ci/run`) puts it in
    /// `third_party/onnxruntime/`.
    #[test]
    fn runtime_loads_and_a_bad_model_is_a_clear_error() {
        let lib = crate::model::find_onnxruntime(None).expect("run scripts/fetch_onnxruntime.sh first");
        let dir = tempfile::tempdir().unwrap();
        let bogus = dir.path().join("bogus.onnx");
        std::fs::write(&bogus, b"not a protobuf").unwrap();
        let err = OnnxModel::load(&bogus, &lib, 1).unwrap_err();
        assert!(matches!(&err, Error::Model { path, .. } if *path == bogus), "{err:?}");
        let err = err.to_string();
        assert!(err.contains("bogus.onnx") && err.contains("cannot use the ONNX model"), "{err}");
        let missing = OnnxModel::load(&dir.path().join("missing.onnx"), &lib, 1).unwrap_err();
        assert!(matches!(&missing, Error::Io { .. }), "{missing:?}");
        assert!(missing.to_string().contains("missing.onnx"), "{missing}");
    }
}
