//! # dfc-py
//!
//! The `dfc` Python module (`dfc._dfc`, re-exported by `python/dfc/__init__.py`): registration,
//! I/O and the pipeline's stages on numpy arrays.
//!
//! Every function follows the same shape (tokenizers' pattern): while the GIL is held, the
//! arguments are checked and copied into owned Rust values (`convert.rs`); the work then runs in
//! `pool::run` (`py.detach(|| ...)` inside a rayon pool built per process, so that a forked child
//! works too: `pool.rs`), so other Python threads keep running (and several registrations can run
//! at once); the result is turned into numpy arrays, a `Registration` (`registration.rs`), a
//! `Multiway` (`multiway.rs`), a `Refinement` or an `Evaluation` (`local.rs`), or PNG bytes
//! (`render.rs`). Cloud arguments of `refine`, `evaluate` and `render` may also be paths, read
//! with the GIL released.
//! Errors map to Python exceptions as `error.rs` documents.

#![allow(
    clippy::doc_markdown,
    reason = "the doc comments are the Python docstrings, written for Python readers"
)]
#![allow(clippy::needless_pass_by_value, reason = "pyo3 extracts arguments such as paths as owned values")]

// No `#![allow(unsafe_code)]`: the workspace's `unsafe_code = "deny"` holds here too (the pyo3
// macros' FFI glue carries its own allowances).

mod batch;
mod config;
mod convert;
mod error;
mod formats;
mod local;
mod multiway;
mod pool;
mod registration;
mod render;
mod stages;

use std::path::PathBuf;
use std::sync::Arc;

use dfc_core::{Config, Correspondences, PointCloud, Registrar, Registration};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::config::{PyConfig, apply_model, build_config, with_python_onnxruntime};
use crate::convert::{cloud_arg, cloud_out, points_arg, positive, thread_count};
use crate::error::{Context, DfcError, ModelError, OnnxRuntimeError, to_py};
use crate::multiway::{PyMultiway, register_multiway_clouds};
use crate::registration::PyRegistration;

/// A configured, reusable registration pipeline. Immutable and safe to share between threads:
/// calls release the GIL, so threads sharing one Registrar register in parallel.
#[pyclass(module = "dfc", name = "Registrar", frozen)]
struct PyRegistrar {
    inner: Arc<Registrar>,
}

fn register_clouds(
    py: Python<'_>,
    registrar: &Registrar,
    source: &Bound<'_, PyAny>,
    target: &Bound<'_, PyAny>,
    threads: Option<usize>,
) -> PyResult<PyRegistration> {
    let source = cloud_arg(source, "source")?;
    let target = cloud_arg(target, "target")?;
    let r = pool::run(py, threads, || registrar.register(&source, &target))?
        .map_err(|e| to_py(e, Context::Data))?;
    Ok(PyRegistration { inner: r })
}

fn register_corr(
    py: Python<'_>,
    registrar: &Registrar,
    source_points: &Bound<'_, PyAny>,
    target_points: &Bound<'_, PyAny>,
    inlier_threshold_m: Option<f64>,
) -> PyResult<PyRegistration> {
    let tau = inlier_threshold_m.or(registrar.config().verify.inlier_threshold_m).ok_or_else(|| {
        PyValueError::new_err(
            "`inlier_threshold_m` is needed to register correspondences (no clouds to take a voxel size from); give it, or a preset / config that sets it",
        )
    })?;
    let tau = positive("inlier_threshold_m", tau)?;
    let source = points_arg(source_points, "source_points")?;
    let target = points_arg(target_points, "target_points")?;
    if source.len() != target.len() {
        return Err(PyValueError::new_err(format!(
            "`source_points` and `target_points` must have the same length (row i of each is one correspondence), got {} and {}",
            source.len(),
            target.len()
        )));
    }
    let r = pool::run(py, None, || -> dfc_core::Result<Registration> {
        let corr = Correspondences::from_points(source, target)?;
        registrar.register_correspondences(corr, tau)
    })?;
    Ok(PyRegistration { inner: r.map_err(|e| to_py(e, Context::Data))? })
}

#[pymethods]
impl PyRegistrar {
    /// A registrar for `config` (None: `dfc.Config()`, the defaults).
    #[new]
    #[pyo3(signature = (config=None))]
    fn new(py: Python<'_>, config: Option<PyRef<'_, PyConfig>>) -> PyResult<Self> {
        let config = config.map_or_else(Config::default, |c| c.inner.clone());
        let config = with_python_onnxruntime(py, config)?;
        Ok(Self { inner: Arc::new(Registrar::new(config).map_err(|e| to_py(e, Context::Data))?) })
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> PyConfig {
        PyConfig { inner: self.inner.config().clone() }
    }

    /// Registers `source` onto `target` ((N, 3) float arrays); the GIL is released meanwhile.
    fn register(
        &self,
        py: Python<'_>,
        source: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
    ) -> PyResult<PyRegistration> {
        register_clouds(py, &self.inner, source, target, None)
    }

    /// Runs the solver and verification on given correspondences: row i of `source_points`
    /// matches row i of `target_points`. `inlier_threshold_m` defaults to the config's.
    #[pyo3(signature = (source_points, target_points, *, inlier_threshold_m=None))]
    fn register_correspondences(
        &self,
        py: Python<'_>,
        source_points: &Bound<'_, PyAny>,
        target_points: &Bound<'_, PyAny>,
        inlier_threshold_m: Option<f64>,
    ) -> PyResult<PyRegistration> {
        register_corr(py, &self.inner, source_points, target_points, inlier_threshold_m)
    }

    /// Registers the fragments `clouds` (two or more (N, 3) float arrays) into the frame of the
    /// first (the config's `multiway` section for the stages after the pairs); `names` label
    /// them. Returns a Multiway; the GIL is released meanwhile.
    #[pyo3(signature = (clouds, *, names=None))]
    fn register_multiway(
        &self,
        py: Python<'_>,
        clouds: &Bound<'_, PyAny>,
        names: Option<Vec<String>>,
    ) -> PyResult<PyMultiway> {
        register_multiway_clouds(py, &self.inner, clouds, names)
    }

    /// Registers many (source, target) pairs, each an (N, 3) float array or a path, as
    /// `dfc.register_many` does with this registrar's configuration.
    #[pyo3(signature = (pairs, *, threads=None))]
    fn register_many(
        &self,
        py: Python<'_>,
        pairs: &Bound<'_, PyAny>,
        threads: Option<i64>,
    ) -> PyResult<Vec<PyRegistration>> {
        let threads = threads.map(|n| thread_count("threads", n)).transpose()?;
        batch::register_many_pairs(py, &self.inner, pairs, threads)
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "Registrar(method='{}', voxel_size_m={}, inlier_threshold_m={}, refine={}, seed={})",
            c.solver.method.name(),
            c.preprocess.voxel_size_m.map_or_else(|| "None".to_string(), |v| v.to_string()),
            c.verify.inlier_threshold_m.map_or_else(|| "None".to_string(), |v| v.to_string()),
            if c.refine.enabled { "True" } else { "False" },
            c.seed
        )
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> (Bound<'py, PyAny>, (PyConfig,)) {
        (py.get_type::<Self>().into_any(), (self.config(),))
    }
}

/// Registers `source` onto `target` ((N, 3) float arrays): returns a Registration with
/// `target_from_source`, whether it is verified, and diagnostics. The GIL is released meanwhile.
///
/// `preset`: 'indoor', 'outdoor', 'object' or None (defaults: the voxel is chosen from the
/// clouds); the other options override it. `inlier_threshold_m`: the distance, in metres, under
/// which a correspondence counts as an inlier (default: the preset's, else 2 x the voxel size).
/// `method`: 'sc2' (default), 'geometric', 'ransac' or 'dfc' (the trained network, through the
/// `onnxruntime` package's library). `model`: an ONNX model for method 'dfc' (default: the
/// shipped indoor or outdoor model, chosen by the inlier threshold); giving one implies method
/// 'dfc'. `threads`: how many worker threads the call uses (and ONNX Runtime's intra-op threads
/// for method 'dfc'; default: one per core, or `RAYON_NUM_THREADS`); the result does not depend on it.
#[pyfunction]
#[pyo3(signature = (source, target, *, preset=None, voxel_size_m=None, inlier_threshold_m=None, method=None, refine=true, seed=0, model=None, threads=None))]
fn register(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    target: &Bound<'_, PyAny>,
    preset: Option<&str>,
    voxel_size_m: Option<f64>,
    inlier_threshold_m: Option<f64>,
    method: Option<&str>,
    refine: bool,
    seed: u64,
    model: Option<&Bound<'_, PyAny>>,
    threads: Option<i64>,
) -> PyResult<PyRegistration> {
    let threads = threads.map(|n| thread_count("threads", n)).transpose()?;
    let mut config = build_config(preset, voxel_size_m, inlier_threshold_m, method, refine, seed)?;
    apply_model(&mut config, model, method.is_some())?;
    if let Some(n) = threads {
        config.model.threads = n;
    }
    let config = with_python_onnxruntime(py, config)?;
    let registrar = Registrar::new(config).map_err(|e| to_py(e, Context::Data))?;
    register_clouds(py, &registrar, source, target, threads)
}

/// Registers your own correspondences (from FCGF or any learned descriptor): row i of
/// `source_points` matches row i of `target_points`, most matches may be wrong. Runs the solver
/// and verification (no ICP: there are no clouds). `inlier_threshold_m` defaults to the preset's.
#[pyfunction]
#[pyo3(signature = (source_points, target_points, *, preset=None, inlier_threshold_m=None, method=None, seed=0, model=None))]
fn register_correspondences(
    py: Python<'_>,
    source_points: &Bound<'_, PyAny>,
    target_points: &Bound<'_, PyAny>,
    preset: Option<&str>,
    inlier_threshold_m: Option<f64>,
    method: Option<&str>,
    seed: u64,
    model: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyRegistration> {
    let mut config = build_config(preset, None, inlier_threshold_m, method, true, seed)?;
    apply_model(&mut config, model, method.is_some())?;
    let config = with_python_onnxruntime(py, config)?;
    let registrar = Registrar::new(config).map_err(|e| to_py(e, Context::Data))?;
    register_corr(py, &registrar, source_points, target_points, inlier_threshold_m)
}

/// Registers the fragments `clouds` (a sequence of two or more (N, 3) float arrays, scans of one
/// scene) into the frame of the first: returns a Multiway with `world_from_fragment` per
/// fragment, which fragments registered, and what became of every pair. Every pair is
/// registered, the pairs that verify and agree around triangles become the edges of a robust
/// pose graph. `names` label the fragments (in errors and `to_dict()`); the other options are
/// those of `register`. The GIL is released meanwhile.
#[pyfunction]
#[pyo3(signature = (clouds, *, names=None, preset=None, voxel_size_m=None, method=None, refine=true, seed=0, model=None))]
fn register_multiway(
    py: Python<'_>,
    clouds: &Bound<'_, PyAny>,
    names: Option<Vec<String>>,
    preset: Option<&str>,
    voxel_size_m: Option<f64>,
    method: Option<&str>,
    refine: bool,
    seed: u64,
    model: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyMultiway> {
    let mut config = build_config(preset, voxel_size_m, None, method, refine, seed)?;
    apply_model(&mut config, model, method.is_some())?;
    let config = with_python_onnxruntime(py, config)?;
    let registrar = Registrar::new(config).map_err(|e| to_py(e, Context::Data))?;
    register_multiway_clouds(py, &registrar, clouds, names)
}

/// Reads a PLY file (ascii or binary; float or double x/y/z) as an (N, 3) float32 array (float64
/// for coordinates farther than 1 km from zero, which float32 would round). Raises OSError for a
/// file that cannot be read or is not a valid point cloud.
#[pyfunction]
fn read_ply(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    let cloud = pool::run(py, None, || -> dfc_core::Result<PointCloud> {
        let bytes = std::fs::read(&path).map_err(|e| dfc_core::Error::io(&path, e))?;
        let cloud = dfc_core::io::ply::parse_ply(&bytes, &path)?;
        cloud.validate(&path.display().to_string())?;
        Ok(cloud)
    })?
    .map_err(|e| to_py(e, Context::File))?;
    cloud_out(py, &cloud)
}

/// Reads a point cloud (PLY, PCD (ascii, binary, binary_compressed), XYZ/TXT, NPY, KITTI velodyne
/// .bin, LAS or LAZ, chosen by the extension) as an (N, 3) float32 array (float64 for
/// coordinates farther than 1 km from zero, which float32 would round, as in most LAS files).
/// Raises OSError for a file that cannot be read or is not a valid point cloud.
#[pyfunction]
fn read_cloud(py: Python<'_>, path: PathBuf) -> PyResult<Bound<'_, PyAny>> {
    let cloud =
        pool::run(py, None, || dfc_core::io::read_cloud(&path))?.map_err(|e| to_py(e, Context::File))?;
    cloud_out(py, &cloud)
}

/// Writes points ((N, 3) floats; optionally `normals` of the same shape) as a binary PLY file.
#[pyfunction]
#[pyo3(signature = (path, points, *, normals=None))]
fn write_ply(
    py: Python<'_>,
    path: PathBuf,
    points: &Bound<'_, PyAny>,
    normals: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    let cloud = cloud_arg(points, "points")?;
    let normals = normals.filter(|n| !n.is_none()).map(|n| points_arg(n, "normals")).transpose()?;
    if let Some(n) = &normals
        && n.len() != cloud.points.len()
    {
        return Err(PyValueError::new_err(format!(
            "`normals` must have one row per point: {} normals for {} points",
            n.len(),
            cloud.points.len()
        )));
    }
    let cloud = PointCloud { normals, ..cloud };
    pool::run(py, None, || dfc_core::io::write_ply(&path, &cloud))?.map_err(|e| to_py(e, Context::File))
}

/// The dfc module.
#[pymodule]
fn _dfc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("DfcError", m.py().get_type::<DfcError>())?;
    m.add("ModelError", m.py().get_type::<ModelError>())?;
    m.add("OnnxRuntimeError", m.py().get_type::<OnnxRuntimeError>())?;
    m.add_class::<PyConfig>()?;
    m.add_class::<PyRegistrar>()?;
    m.add_class::<PyRegistration>()?;
    m.add_class::<PyMultiway>()?;
    m.add_function(wrap_pyfunction!(register, m)?)?;
    m.add_function(wrap_pyfunction!(register_correspondences, m)?)?;
    m.add_function(wrap_pyfunction!(register_multiway, m)?)?;
    m.add_function(wrap_pyfunction!(batch::register_many, m)?)?;
    m.add_function(wrap_pyfunction!(read_ply, m)?)?;
    m.add_function(wrap_pyfunction!(read_cloud, m)?)?;
    m.add_function(wrap_pyfunction!(write_ply, m)?)?;
    // Internal, so kept out of `__all__` (which `add_function` extends).
    m.setattr("_after_fork_in_child", wrap_pyfunction!(pool::after_fork_in_child, m)?)?;
    stages::add(m)?;
    formats::add(m)?;
    local::add(m)?;
    render::add(m)?;
    Ok(())
}
