//! `dfc.register_multiway` and `dfc.Multiway`: many fragments in, one `world_from_fragment` per
//! fragment out (dfc-core's `multiway` module), a value whether or not every fragment registered.

use dfc_core::geometry::Transform;
use dfc_core::multiway::{EdgeReport, EdgeStatus, Multiway, MultiwayTimings, register_multiway};
use dfc_core::report::MultiwayReport;
use dfc_core::{PointCloud, Registrar};
use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple, PyType};

use crate::config::value_to_py;
use crate::convert::{points_arg, transform_list, transform_out};
use crate::error::{Context, DfcError, to_py};

/// The result of a multiway registration: `world_from_fragment` per fragment (the first
/// fragment's frame is the world) and what became of every pair.
///
/// A fragment that no trusted pair connects to the first one has `registered` False; its pose is
/// then a guess through its best-supported untrusted pair (`guessed` True), or the identity if no
/// pair reaches it. Picklable; `to_dict()` gives it as plain Python values.
#[pyclass(module = "dfc", name = "Multiway", frozen)]
#[derive(Debug, Clone)]
pub struct PyMultiway {
    /// The Rust result.
    pub inner: Multiway,
    /// One label per fragment (the caller's `names`, or "fragment 0", "fragment 1", ...).
    pub names: Vec<String>,
}

/// The labels of `n` fragments when the caller gives none.
fn default_names(n: usize) -> Vec<String> {
    (0..n).map(|k| format!("fragment {k}")).collect()
}

/// Copies `clouds` (a sequence of (N, 3) float arrays) and `names` (None or one string per
/// cloud) while the GIL is held.
///
/// # Errors
/// `ValueError` for something that is not a sequence, a malformed array (named `clouds[i]`), or
/// a `names` of another length.
fn clouds_arg(
    clouds: &Bound<'_, PyAny>,
    names: Option<Vec<String>>,
) -> PyResult<(Vec<PointCloud>, Vec<String>)> {
    let not_a_sequence = || {
        let what = clouds.get_type().name().map_or_else(|_| "?".to_string(), |n| n.to_string());
        PyValueError::new_err(format!("`clouds` must be a sequence of (N, 3) arrays of floats, got a {what}"))
    };
    if clouds.is_none() || clouds.is_instance_of::<PyString>() {
        return Err(not_a_sequence());
    }
    let items = clouds.try_iter().map_err(|_| not_a_sequence())?;
    let mut out = Vec::new();
    for (k, item) in items.enumerate() {
        out.push(PointCloud::new(points_arg(&item?, &format!("clouds[{k}]"))?));
    }
    let names = match names {
        Some(n) if n.len() != out.len() => {
            return Err(PyValueError::new_err(format!(
                "`names` must have one label per cloud: {} names for {} clouds",
                n.len(),
                out.len()
            )));
        }
        Some(n) => n,
        None => default_names(out.len()),
    };
    Ok((out, names))
}

/// Registers the clouds of `clouds` with `registrar`: arguments copied, then the GIL released.
pub fn register_multiway_clouds(
    py: Python<'_>,
    registrar: &Registrar,
    clouds: &Bound<'_, PyAny>,
    names: Option<Vec<String>>,
) -> PyResult<PyMultiway> {
    let (clouds, names) = clouds_arg(clouds, names)?;
    let m = crate::pool::run(py, None, || register_multiway(registrar, &clouds, &names, &|_, _| {}))?
        .map_err(|e| to_py(e, Context::Data))?;
    Ok(PyMultiway { inner: m, names })
}

fn status_name(s: EdgeStatus) -> &'static str {
    match s {
        EdgeStatus::Unverified => "unverified",
        EdgeStatus::Inconsistent => "inconsistent",
        EdgeStatus::Pruned => "pruned",
        EdgeStatus::Kept => "kept",
    }
}

fn status_of(name: &str) -> PyResult<EdgeStatus> {
    match name {
        "unverified" => Ok(EdgeStatus::Unverified),
        "inconsistent" => Ok(EdgeStatus::Inconsistent),
        "pruned" => Ok(EdgeStatus::Pruned),
        "kept" => Ok(EdgeStatus::Kept),
        other => Err(PyValueError::new_err(format!("Multiway state: unknown edge status `{other}`"))),
    }
}

fn timings_dict<'py>(py: Python<'py>, t: &MultiwayTimings) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in [
        ("describe", t.describe_ms),
        ("pairwise", t.pairwise_ms),
        ("graph", t.graph_ms),
        ("optimize", t.optimize_ms),
        ("refine", t.refine_ms),
        ("total", t.total_ms),
    ] {
        d.set_item(k, v)?;
    }
    Ok(d)
}

/// One edge as a dict; `endpoint` gives its `target` and `source` (indices or names) and
/// `matrix` its `target_from_source` (an array or nested lists).
fn edge_dict<'py>(
    py: Python<'py>,
    e: &EdgeReport,
    endpoint: impl Fn(usize) -> PyResult<Bound<'py, PyAny>>,
    matrix: impl Fn(&Transform) -> PyResult<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("target", endpoint(e.target)?)?;
    d.set_item("source", endpoint(e.source)?)?;
    d.set_item("verified", e.verified)?;
    d.set_item("reason", e.reason.as_deref())?;
    d.set_item("num_inliers", e.num_inliers)?;
    d.set_item("fitness", e.fitness)?;
    d.set_item("status", status_name(e.status))?;
    d.set_item("weight", e.weight)?;
    d.set_item("target_from_source", matrix(&e.target_from_source)?)?;
    Ok(d)
}

fn get<'py, T: for<'a> FromPyObject<'a, 'py>>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<T> {
    d.get_item(key)?
        .ok_or_else(|| PyValueError::new_err(format!("Multiway state lacks `{key}`")))?
        .extract::<T>()
        .map_err(|e| {
            PyValueError::new_err(format!("Multiway state: bad `{key}`: {}", Into::<PyErr>::into(e)))
        })
}

impl PyMultiway {
    fn count(&self, s: EdgeStatus) -> usize {
        self.inner.edges.iter().filter(|e| e.status == s).count()
    }

    /// The exact state for pickling: indices for edge ends, nested lists for matrices.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = &self.inner;
        let d = PyDict::new(py);
        d.set_item("names", &self.names)?;
        let poses =
            m.world_from_fragment.iter().map(|t| transform_list(py, t)).collect::<PyResult<Vec<_>>>()?;
        d.set_item("world_from_fragment", poses)?;
        d.set_item("registered", &m.registered)?;
        d.set_item("guessed", &m.guessed)?;
        let edges = m
            .edges
            .iter()
            .map(|e| {
                edge_dict(
                    py,
                    e,
                    |k| Ok(k.into_pyobject(py)?.into_any()),
                    |t| Ok(transform_list(py, t)?.into_any()),
                )
            })
            .collect::<PyResult<Vec<_>>>()?;
        d.set_item("edges", edges)?;
        d.set_item("voxel_size_m", m.voxel_size_m)?;
        d.set_item("inlier_threshold_m", m.inlier_threshold_m)?;
        d.set_item("graph_iterations", m.graph_iterations)?;
        d.set_item("timings_ms", timings_dict(py, &m.timings)?)?;
        Ok(d)
    }

    fn from_state_dict(d: &Bound<'_, PyDict>) -> PyResult<Self> {
        let poses: Vec<[[f64; 4]; 4]> = get(d, "world_from_fragment")?;
        let edges: Vec<Bound<'_, PyDict>> = get(d, "edges")?;
        let edges = edges
            .iter()
            .map(|e| {
                let status: String = get(e, "status")?;
                Ok(EdgeReport {
                    target: get(e, "target")?,
                    source: get(e, "source")?,
                    target_from_source: Transform::from_matrix(&get(e, "target_from_source")?),
                    verified: get(e, "verified")?,
                    reason: get(e, "reason")?,
                    num_inliers: get(e, "num_inliers")?,
                    fitness: get(e, "fitness")?,
                    status: status_of(&status)?,
                    weight: get(e, "weight")?,
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let t: Bound<'_, PyDict> = get(d, "timings_ms")?;
        let inner = Multiway {
            world_from_fragment: poses.iter().map(Transform::from_matrix).collect(),
            registered: get(d, "registered")?,
            guessed: get(d, "guessed")?,
            edges,
            voxel_size_m: get(d, "voxel_size_m")?,
            inlier_threshold_m: get(d, "inlier_threshold_m")?,
            graph_iterations: get(d, "graph_iterations")?,
            timings: MultiwayTimings {
                describe_ms: get(&t, "describe")?,
                pairwise_ms: get(&t, "pairwise")?,
                graph_ms: get(&t, "graph")?,
                optimize_ms: get(&t, "optimize")?,
                refine_ms: get(&t, "refine")?,
                total_ms: get(&t, "total")?,
            },
        };
        Ok(Self { inner, names: get(d, "names")? })
    }
}

#[pymethods]
impl PyMultiway {
    /// Per fragment, the 4x4 transform with p_world = T @ p_fragment (metres): float64,
    /// shape (K, 4, 4). The first fragment's is the identity; an unregistered one's is a guess
    /// (see `guessed`) or the identity.
    #[getter]
    fn world_from_fragment<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let poses = &self.inner.world_from_fragment;
        let flat: Vec<f64> = poses.iter().flat_map(|t| t.to_matrix().into_iter().flatten()).collect();
        PyArray1::from_vec(py, flat).reshape([poses.len(), 4, 4])
    }

    /// Per fragment: whether trusted pairs connect it to the first fragment.
    #[getter]
    fn registered(&self) -> Vec<bool> {
        self.inner.registered.clone()
    }

    /// Per fragment not registered: whether its pose is a guess, chained from the best-supported
    /// untrusted pair to a placed fragment (better than nothing for a map; not to be trusted).
    #[getter]
    fn guessed(&self) -> Vec<bool> {
        self.inner.guessed.clone()
    }

    /// The fragments' labels (`names`, or "fragment 0", "fragment 1", ...).
    #[getter]
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// Every pair tried, as dicts: target and source (fragment indices, target < source),
    /// verified, reason, num_inliers, fitness (of the pairwise registration), status
    /// ('unverified', 'inconsistent', 'pruned' or 'kept'), weight (the final line-process
    /// weight, None outside the pose graph), target_from_source (the pairwise 4x4 float64).
    #[getter]
    fn edges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let edges = self
            .inner
            .edges
            .iter()
            .map(|e| {
                edge_dict(
                    py,
                    e,
                    |k| Ok(k.into_pyobject(py)?.into_any()),
                    |t| Ok(transform_out(py, t)?.into_any()),
                )
            })
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, edges)
    }

    /// The voxel size used for every fragment, metres.
    #[getter]
    fn voxel_size_m(&self) -> f64 {
        self.inner.voxel_size_m
    }

    /// The inlier threshold tau, metres.
    #[getter]
    fn inlier_threshold_m(&self) -> f64 {
        self.inner.inlier_threshold_m
    }

    /// Levenberg-Marquardt iterations of the pose-graph optimisations, all together.
    #[getter]
    fn graph_iterations(&self) -> usize {
        self.inner.graph_iterations
    }

    /// Wall time of each stage, milliseconds: describe, pairwise, graph, refine, total.
    #[getter]
    fn timings_ms<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        timings_dict(py, &self.inner.timings)
    }

    /// The result in the output schema of `dfc multiway --json` (dfc-core's `MultiwayReport`) as
    /// plain, JSON-ready Python values: schema_version, fragments (name, registered, guessed,
    /// world_from_fragment as 4 rows of 4), edges (target and source by name,
    /// target_from_source, verified, reason, num_inliers, fitness, status, weight), the counts
    /// pairs, verified, inconsistent, pruned and kept, unregistered (names), voxel_size_m,
    /// inlier_threshold_m, graph_iterations, timings_ms (describe, pairwise, graph, optimize,
    /// refine, total).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let report = MultiwayReport::new(&self.inner, &self.names, None, None);
        let v = serde_json::to_value(report).map_err(|e| DfcError::new_err(e.to_string()))?;
        value_to_py(py, &v)
    }

    /// Rebuilds a Multiway from its pickled state.
    #[classmethod]
    fn _from_state(_cls: &Bound<'_, PyType>, state: &Bound<'_, PyDict>) -> PyResult<Self> {
        Self::from_state_dict(state)
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let ctor = py.get_type::<Self>().getattr("_from_state")?;
        Ok((ctor, PyTuple::new(py, [self.state(py)?])?))
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<Self>().is_ok_and(|o| o.get().inner == self.inner && o.get().names == self.names)
    }

    fn __repr__(&self) -> String {
        let m = &self.inner;
        let registered = m.registered.iter().filter(|&&ok| ok).count();
        format!(
            "Multiway(fragments={}, registered={registered}, pairs={}, verified={}, kept={}, voxel_size_m={}, total_ms={:.1})",
            m.world_from_fragment.len(),
            m.edges.len(),
            m.edges.iter().filter(|e| e.verified).count(),
            self.count(EdgeStatus::Kept),
            m.voxel_size_m,
            m.timings.total_ms
        )
    }
}
