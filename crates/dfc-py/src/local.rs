//! `dfc.refine` and `dfc.evaluate` (dfc-core's `local` module): local registration from a pose
//! you have, and the measurement of a pose, with their results `dfc.Refinement` and
//! `dfc.Evaluation` (values whether or not it converged; picklable; `to_dict()` is the CLI's
//! `--json`).

use dfc_core::local::{Evaluation, MAX_ITERATIONS, RefineParams, Refinement, evaluate as evaluate_pose};
use dfc_core::report::{EvaluationReport, RefineReport, SCHEMA_VERSION};
use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple, PyType};
use serde_json::Value;

use crate::config::{py_to_value, value_to_py};
use crate::convert::{cloud_or_path, matrix_out, positive, thread_count, transform_arg, transform_out};
use crate::error::{Context, DfcError, to_py};
use crate::pool;

/// A report (dfc-core's output schema, as `serde_json::to_value` gives it) as plain Python values.
fn report_dict<'py>(
    py: Python<'py>,
    report: serde_json::Result<Value>,
    what: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let v = report.map_err(|e| DfcError::new_err(e.to_string()))?;
    value_to_py(py, &v)?
        .cast_into::<PyDict>()
        .map_err(|_| DfcError::new_err(format!("a {what} report that is not an object")))
}

/// A report's value back from its dict (a pickled state), its schema version checked; `parse`
/// makes the report of it.
fn report_of<T>(
    d: &Bound<'_, PyDict>,
    what: &str,
    parse: impl FnOnce(Value) -> serde_json::Result<T>,
) -> PyResult<T> {
    let bad = |e: String| PyValueError::new_err(format!("{what} state: {e}"));
    let version = d.get_item("schema_version")?.and_then(|v| v.extract::<u32>().ok());
    if version != Some(SCHEMA_VERSION) {
        return Err(bad(format!(
            "schema_version {} is not {SCHEMA_VERSION} (pickled by another version of dfc)",
            version.map_or_else(|| "missing".to_string(), |v| v.to_string())
        )));
    }
    parse(py_to_value(d, "")?).map_err(|e| bad(e.to_string()))
}

fn information_out<'py>(
    py: Python<'py>,
    m: &dfc_core::local::Matrix6,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    matrix_out(py, m.as_flattened(), 6, 6)
}

/// A count option taken as a signed integer (so that a negative one is a `ValueError` naming it,
/// not an `OverflowError`), checked against `range`.
fn count_arg(name: &str, v: i64, range: std::ops::RangeInclusive<usize>) -> PyResult<usize> {
    usize::try_from(v).ok().filter(|n| range.contains(n)).ok_or_else(|| {
        PyValueError::new_err(format!("`{name}` must be from {} to {}, got {v}", range.start(), range.end()))
    })
}

/// The result of `dfc.refine`: the refined `target_from_source`, whether it converged, and the
/// refined pose measured as `dfc.evaluate` measures it. A value whether or not it converged;
/// picklable; `to_dict()` gives the fields of `dfc refine --json`.
#[pyclass(module = "dfc", name = "Refinement", frozen)]
#[derive(Debug, Clone)]
pub struct PyRefinement {
    /// The Rust result.
    pub inner: Refinement,
}

#[pymethods]
impl PyRefinement {
    /// The refined 4x4 float64 matrix T with p_target = T @ p_source (metres).
    #[getter]
    fn target_from_source<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        transform_out(py, &self.inner.target_from_source)
    }

    /// The pose it started from (`init`), 4x4 float64.
    #[getter]
    fn init_target_from_source<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        transform_out(py, &self.inner.init_target_from_source)
    }

    /// The metric: 'point_to_point', 'point_to_plane' or 'gicp'.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method.name()
    }

    /// Whether it settled within `max_iterations` (an update below the tolerances, or a return
    /// to one of the last four poses).
    #[getter]
    fn converged(&self) -> bool {
        self.inner.converged
    }

    /// Iterations run.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }

    /// Fraction of the source points with a target point closer than `threshold_m` under the
    /// refined pose.
    #[getter]
    fn fitness(&self) -> f64 {
        self.inner.evaluation.fitness
    }

    /// RMS distance of those pairs, metres (0 without pairs).
    #[getter]
    fn inlier_rmse_m(&self) -> f64 {
        self.inner.evaluation.inlier_rmse_m
    }

    /// Source points paired under the refined pose.
    #[getter]
    fn num_correspondences(&self) -> usize {
        self.inner.evaluation.num_correspondences
    }

    /// The pairing (and evaluation) threshold used, metres.
    #[getter]
    fn threshold_m(&self) -> f64 {
        self.inner.threshold_m
    }

    /// Whether the threshold was chosen from the clouds.
    #[getter]
    fn threshold_auto(&self) -> bool {
        self.inner.threshold_auto
    }

    /// The voxel the clouds were downsampled with, metres (None: as given).
    #[getter]
    fn voxel_size_m(&self) -> Option<f64> {
        self.inner.voxel_size_m
    }

    /// Source points refined on (after downsampling).
    #[getter]
    fn num_source_points(&self) -> usize {
        self.inner.evaluation.num_source_points
    }

    /// Target points refined on (after downsampling).
    #[getter]
    fn num_target_points(&self) -> usize {
        self.inner.evaluation.num_target_points
    }

    /// The working frame's origin (x, y, z), metres: zero unless the clouds lie far from zero;
    /// `target_from_source` is always in the clouds' own coordinates.
    #[getter]
    fn origin_m(&self) -> (f64, f64, f64) {
        let o = self.inner.origin_m;
        (o[0], o[1], o[2])
    }

    /// The 6x6 information matrix of the refined pose (twists [omega; v]), float64.
    #[getter]
    fn information_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        information_out(py, &self.inner.evaluation.information)
    }

    /// Wall time of each stage, milliseconds: downsample_ms, normals_ms, refine_ms, evaluate_ms,
    /// total_ms.
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.inner.timings;
        let d = PyDict::new(py);
        for (k, v) in [
            ("downsample_ms", t.downsample_ms),
            ("normals_ms", t.normals_ms),
            ("refine_ms", t.refine_ms),
            ("evaluate_ms", t.evaluate_ms),
            ("total_ms", t.total_ms),
        ] {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// The refined pose's measurement, as `dfc.evaluate` gives it (on the clouds refined on).
    #[getter]
    fn evaluation(&self) -> PyEvaluation {
        PyEvaluation { inner: self.inner.evaluation }
    }

    /// The fields of `dfc refine --json` (dfc-core's `RefineReport`) as plain Python values:
    /// schema_version, target_from_source and init_target_from_source (4 rows of 4), method,
    /// converged, iterations, fitness, inlier_rmse_m, num_correspondences, threshold_m,
    /// threshold_auto, voxel_size_m, num_source_points, num_target_points, origin_m,
    /// information_matrix (6 rows of 6), timings_ms (downsample, normals, refine, evaluate,
    /// total).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        report_dict(py, serde_json::to_value(RefineReport::new(&self.inner, None)), "refinement")
    }

    /// Rebuilds a Refinement from its pickled state (`to_dict()`).
    #[classmethod]
    fn _from_state(_cls: &Bound<'_, PyType>, state: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(Self {
            inner: report_of(state, "Refinement", serde_json::from_value::<RefineReport>)?.to_refinement(),
        })
    }

    /// Pickles the result as `to_dict()`.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let ctor = py.get_type::<Self>().getattr("_from_state")?;
        Ok((ctor, PyTuple::new(py, [self.to_dict(py)?])?))
    }

    /// Equal results: the same fields, timings aside.
    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<Self>().is_ok_and(|o| {
            let a = Refinement { timings: dfc_core::local::RefineTimings::default(), ..o.get().inner };
            a == Refinement { timings: dfc_core::local::RefineTimings::default(), ..self.inner }
        })
    }

    fn __repr__(&self) -> String {
        let r = &self.inner;
        let e = &r.evaluation;
        format!(
            "Refinement(converged={}, iterations={}, method='{}', fitness={:.4}, inlier_rmse_m={:.4}, correspondences={}/{}, threshold_m={}, total_ms={:.1})",
            if r.converged { "True" } else { "False" },
            r.iterations,
            r.method.name(),
            e.fitness,
            e.inlier_rmse_m,
            e.num_correspondences,
            e.num_source_points,
            r.threshold_m,
            r.timings.total_ms
        )
    }
}

/// The result of `dfc.evaluate`: how well a pose aligns two clouds, with Open3D's definitions
/// (`evaluate_registration`, `get_information_matrix_from_point_clouds`). Picklable; `to_dict()`
/// gives the fields of `dfc evaluate --json`.
#[pyclass(module = "dfc", name = "Evaluation", frozen)]
#[derive(Debug, Clone)]
pub struct PyEvaluation {
    inner: Evaluation,
}

#[pymethods]
impl PyEvaluation {
    /// The pose measured, 4x4 float64, p_target = T @ p_source (metres).
    #[getter]
    fn target_from_source<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        transform_out(py, &self.inner.target_from_source)
    }

    /// Pairs are closer than this, metres.
    #[getter]
    fn threshold_m(&self) -> f64 {
        self.inner.threshold_m
    }

    /// `num_correspondences / num_source_points`.
    #[getter]
    fn fitness(&self) -> f64 {
        self.inner.fitness
    }

    /// RMS distance of the pairs, metres (0 without pairs).
    #[getter]
    fn inlier_rmse_m(&self) -> f64 {
        self.inner.inlier_rmse_m
    }

    /// Source points whose nearest target point lies closer than `threshold_m` once moved.
    #[getter]
    fn num_correspondences(&self) -> usize {
        self.inner.num_correspondences
    }

    /// Points of the source.
    #[getter]
    fn num_source_points(&self) -> usize {
        self.inner.num_source_points
    }

    /// Points of the target.
    #[getter]
    fn num_target_points(&self) -> usize {
        self.inner.num_target_points
    }

    /// The 6x6 information matrix, float64: sum of G^T G over the pairs' target points q,
    /// G = [-[q]x | I] (twists [omega; v]), about the clouds' origin, as Open3D's.
    #[getter]
    fn information_matrix<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        information_out(py, &self.inner.information)
    }

    /// The fields of `dfc evaluate --json` (dfc-core's `EvaluationReport`) as plain Python
    /// values: schema_version, target_from_source (4 rows of 4), threshold_m, fitness,
    /// inlier_rmse_m, num_correspondences, num_source_points, num_target_points,
    /// information_matrix (6 rows of 6).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        report_dict(py, serde_json::to_value(EvaluationReport::new(&self.inner)), "evaluation")
    }

    /// Rebuilds an Evaluation from its pickled state (`to_dict()`).
    #[classmethod]
    fn _from_state(_cls: &Bound<'_, PyType>, state: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(Self {
            inner: report_of(state, "Evaluation", serde_json::from_value::<EvaluationReport>)?
                .to_evaluation(),
        })
    }

    /// Pickles the result as `to_dict()`.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let ctor = py.get_type::<Self>().getattr("_from_state")?;
        Ok((ctor, PyTuple::new(py, [self.to_dict(py)?])?))
    }

    /// Equal evaluations: the same fields.
    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<Self>().is_ok_and(|o| o.get().inner == self.inner)
    }

    fn __repr__(&self) -> String {
        let e = &self.inner;
        format!(
            "Evaluation(fitness={:.6}, inlier_rmse_m={:.6}, correspondences={}/{}, threshold_m={})",
            e.fitness, e.inlier_rmse_m, e.num_correspondences, e.num_source_points, e.threshold_m
        )
    }
}

/// Refines `init` (a 4x4 target_from_source you have: from `dfc.register`, odometry, a guess)
/// by ICP on `source` and `target` ((N, 3) float arrays or paths of cloud files): returns a
/// Refinement. What Open3D's `registration_icp` / `registration_generalized_icp` and
/// small_gicp's `align` do. The GIL is released meanwhile.
///
/// `method`: 'point_to_plane' (the default), 'point_to_point' or 'gicp' (generalized ICP,
/// plane-to-plane); '-' may stand for '_'. `threshold_m`: points farther apart are not paired,
/// metres, also the threshold of the reported fitness (default: 2 x `voxel_size_m` if given,
/// else 2 x the voxel `dfc.register` would choose). `max_iterations`: at most this many (1 to
/// 10000). `voxel_size_m`: downsample both clouds first (default: as given). `num_neighbors`:
/// neighbours of each point for normals and covariances (3 to 10000). `tolerance_rad`,
/// `tolerance_m`: converged when an update rotates and translates by less. `gicp_epsilon`: the
/// plane covariances' smallest eigenvalue (generalized ICP). `threads`: worker threads (default:
/// one per core); the result does not depend on it.
#[pyfunction]
#[pyo3(signature = (source, target, init, *, method="point_to_plane", threshold_m=None, max_iterations=30, voxel_size_m=None, num_neighbors=20, tolerance_rad=1e-6, tolerance_m=1e-6, gicp_epsilon=1e-3, threads=None))]
fn refine(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    target: &Bound<'_, PyAny>,
    init: &Bound<'_, PyAny>,
    method: &str,
    threshold_m: Option<f64>,
    max_iterations: i64,
    voxel_size_m: Option<f64>,
    num_neighbors: i64,
    tolerance_rad: f64,
    tolerance_m: f64,
    gicp_epsilon: f64,
    threads: Option<i64>,
) -> PyResult<PyRefinement> {
    let threads = threads.map(|n| thread_count("threads", n)).transpose()?;
    let params = RefineParams {
        method: method.trim().parse().map_err(|e| to_py(e, Context::Data))?,
        threshold_m: threshold_m.map(|v| positive("threshold_m", v)).transpose()?,
        max_iterations: count_arg("max_iterations", max_iterations, 1..=MAX_ITERATIONS)?,
        tolerance_rad,
        tolerance_m,
        voxel_size_m: voxel_size_m.map(|v| positive("voxel_size_m", v)).transpose()?,
        num_neighbors: count_arg("num_neighbors", num_neighbors, 3..=dfc_core::config::MAX_NEIGHBORS)?,
        gicp_epsilon,
    };
    params.validate().map_err(|e| to_py(e, Context::Data))?;
    let init = transform_arg(init, "init")?;
    let (source, target) = (cloud_or_path(source, "source")?, cloud_or_path(target, "target")?);
    let r = pool::run(py, threads, || {
        let (s, t) = rayon::join(|| source.load(), || target.load());
        let (s, t) = (s.map_err(|e| (e, Context::File))?, t.map_err(|e| (e, Context::File))?);
        dfc_core::local::refine(&s, &t, &init, &params).map_err(|e| (e, Context::Data))
    })?;
    r.map(|inner| PyRefinement { inner }).map_err(|(e, c)| to_py(e, c))
}

/// Measures how well `transform` (a 4x4 target_from_source) aligns `source` with `target` ((N, 3)
/// float arrays or paths): each moved source point is paired with its nearest target point if
/// closer than `threshold_m` metres. Returns an Evaluation with fitness, inlier_rmse_m,
/// num_correspondences and the 6x6 information_matrix, with Open3D's definitions
/// (`evaluate_registration`, `get_information_matrix_from_point_clouds`). The GIL is released
/// meanwhile.
#[pyfunction]
#[pyo3(signature = (source, target, transform, threshold_m, *, threads=None))]
fn evaluate(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    target: &Bound<'_, PyAny>,
    transform: &Bound<'_, PyAny>,
    threshold_m: f64,
    threads: Option<i64>,
) -> PyResult<PyEvaluation> {
    let threads = threads.map(|n| thread_count("threads", n)).transpose()?;
    let threshold_m = positive("threshold_m", threshold_m)?;
    let t = transform_arg(transform, "transform")?;
    let (source, target) = (cloud_or_path(source, "source")?, cloud_or_path(target, "target")?);
    let e = pool::run(py, threads, || {
        let (s, tg) = rayon::join(|| source.load(), || target.load());
        let (s, tg) = (s.map_err(|e| (e, Context::File))?, tg.map_err(|e| (e, Context::File))?);
        evaluate_pose(&s, &tg, &t, threshold_m).map_err(|e| (e, Context::Data))
    })?;
    e.map(|inner| PyEvaluation { inner }).map_err(|(e, c)| to_py(e, c))
}

/// Adds the local-registration functions and classes to the module.
pub fn add(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRefinement>()?;
    m.add_class::<PyEvaluation>()?;
    m.add_function(wrap_pyfunction!(refine, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate, m)?)?;
    Ok(())
}
