//! `dfc.Registration`: the result of a registration, a value whether or not it is verified.

use dfc_core::pipeline::Timings;
use dfc_core::report::{RegistrationReport, SCHEMA_VERSION};
use dfc_core::{Correspondences, Registration};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple, PyType};

use crate::config::{py_to_value, value_to_py};
use crate::convert::{matrix_out, points_out, transform_out};
use crate::error::DfcError;

/// The result of a registration: `target_from_source` and how far to trust it.
///
/// `verified` is False when no reliable transform was found (the best one is still given, with
/// the `reason`). Picklable; `to_dict()` gives the registration fields of the CLI's `--json` (the
/// output schema of dfc-core's `report` module) as plain Python values.
#[pyclass(module = "dfc", name = "Registration", frozen)]
#[derive(Debug, Clone)]
pub struct PyRegistration {
    /// The Rust result.
    pub inner: Registration,
}

/// Two (M, 3) float32 arrays: source and target points of correspondences.
type PointPair<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<f32>>);

fn timings_dict<'py>(py: Python<'py>, t: &Timings) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in [
        ("downsample_ms", t.downsample_ms),
        ("normals_ms", t.normals_ms),
        ("features_ms", t.features_ms),
        ("matching_ms", t.matching_ms),
        ("network_ms", t.network_ms),
        ("model_load_ms", t.model_load_ms),
        ("solver_ms", t.solver_ms),
        ("refine_ms", t.refine_ms),
        ("total_ms", t.total_ms),
    ] {
        d.set_item(k, v)?;
    }
    Ok(d)
}

fn bytes_of(d: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<u8>> {
    let b =
        d.get_item(key)?.ok_or_else(|| PyValueError::new_err(format!("Registration state lacks `{key}`")))?;
    let b = b
        .cast::<PyBytes>()
        .map_err(|_| PyValueError::new_err(format!("Registration state: `{key}` must be bytes")))?;
    Ok(b.as_bytes().to_vec())
}

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

fn u32s(bytes: &[u8]) -> Vec<u32> {
    bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

fn points_of(v: &[f32]) -> Vec<[f32; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

/// The keys of the pickled state beyond `to_dict()`'s: the per-correspondence arrays, as bytes.
const ARRAY_KEYS: [&str; 5] = [
    "inlier_mask",
    "correspondences_source",
    "correspondences_target",
    "correspondences_source_index",
    "correspondences_target_index",
];

impl PyRegistration {
    /// The report (dfc-core's output schema) as plain Python values.
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let v = serde_json::to_value(RegistrationReport::new(&self.inner, None))
            .map_err(|e| DfcError::new_err(e.to_string()))?;
        value_to_py(py, &v)?
            .cast_into::<PyDict>()
            .map_err(|_| DfcError::new_err("a registration report that is not an object"))
    }

    fn from_state_dict(d: &Bound<'_, PyDict>) -> PyResult<Registration> {
        let bad = |e: String| PyValueError::new_err(format!("Registration state: {e}"));
        let fields = d.copy()?;
        for key in ARRAY_KEYS {
            if fields.contains(key)? {
                fields.del_item(key)?;
            }
        }
        let version = fields.get_item("schema_version")?.and_then(|v| v.extract::<u32>().ok());
        if version != Some(SCHEMA_VERSION) {
            return Err(bad(format!(
                "schema_version {} is not {SCHEMA_VERSION} (pickled by another version of dfc)",
                version.map_or_else(|| "missing".to_string(), |v| v.to_string())
            )));
        }
        let report: RegistrationReport =
            serde_json::from_value(py_to_value(&fields, "")?).map_err(|e| bad(e.to_string()))?;
        let mask = bytes_of(d, "inlier_mask")?;
        let correspondences = Correspondences {
            source: points_of(&f32s(&bytes_of(d, "correspondences_source")?)),
            target: points_of(&f32s(&bytes_of(d, "correspondences_target")?)),
            source_index: u32s(&bytes_of(d, "correspondences_source_index")?),
            target_index: u32s(&bytes_of(d, "correspondences_target_index")?),
        };
        Ok(report.into_registration(mask.iter().map(|&b| b != 0).collect(), correspondences))
    }
}

#[pymethods]
impl PyRegistration {
    /// The 4x4 float64 matrix T with p_target = T @ p_source (metres).
    #[getter]
    fn target_from_source<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        transform_out(py, &self.inner.target_from_source)
    }

    /// The 3x3 rotation of `target_from_source`.
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix_out(py, self.inner.target_from_source.rotation.as_flattened(), 3, 3)
    }

    /// The translation of `target_from_source`, metres, shape (3,).
    #[getter]
    fn translation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.target_from_source.translation)
    }

    /// The solver's transform before ICP, 4x4 float64.
    #[getter]
    fn solver_target_from_source<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        transform_out(py, &self.inner.solver_target_from_source)
    }

    /// Whether the transform passed verification (enough inliers, non-degenerate support).
    #[getter]
    fn verified(&self) -> bool {
        self.inner.verified
    }

    /// Why it did not, when it did not.
    #[getter]
    fn reason(&self) -> Option<String> {
        self.inner.reason.clone()
    }

    /// Fraction of the downsampled source points within the inlier threshold of the target after
    /// alignment (NaN for `register_correspondences`, which has no clouds).
    #[getter]
    fn fitness(&self) -> f64 {
        self.inner.fitness
    }

    /// RMS distance of those points to the target, metres (NaN for `register_correspondences`).
    #[getter]
    fn rmse_m(&self) -> f64 {
        self.inner.rmse_m
    }

    /// Putative correspondences the solver saw.
    #[getter]
    fn num_correspondences(&self) -> usize {
        self.inner.num_correspondences
    }

    /// Correspondences within the inlier threshold under the solver's transform.
    #[getter]
    fn num_inliers(&self) -> usize {
        self.inner.num_inliers
    }

    /// `num_inliers / num_correspondences`.
    #[getter]
    fn inlier_ratio(&self) -> f64 {
        self.inner.inlier_ratio
    }

    /// The voxel size used, metres (NaN for `register_correspondences`).
    #[getter]
    fn voxel_size_m(&self) -> f64 {
        self.inner.voxel_size_m
    }

    /// Whether the voxel size was chosen from the clouds.
    #[getter]
    fn voxel_auto(&self) -> bool {
        self.inner.voxel_auto
    }

    /// The inlier threshold tau used, metres.
    #[getter]
    fn inlier_threshold_m(&self) -> f64 {
        self.inner.inlier_threshold_m
    }

    /// The solver that ran: 'sc2', 'geometric', 'ransac' or 'dfc'.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.method.name()
    }

    /// Source points after downsampling.
    #[getter]
    fn num_source_points(&self) -> usize {
        self.inner.num_source_points
    }

    /// Target points after downsampling.
    #[getter]
    fn num_target_points(&self) -> usize {
        self.inner.num_target_points
    }

    /// ICP iterations run (0 when refinement is off).
    #[getter]
    fn icp_iterations(&self) -> usize {
        self.inner.icp_iterations
    }

    /// Hypotheses the solver scored.
    #[getter]
    fn num_hypotheses(&self) -> usize {
        self.inner.num_hypotheses
    }

    /// The most inliers of a hypothesis that is a distinct answer from the winner (0 if none).
    #[getter]
    fn runner_up_inliers(&self) -> usize {
        self.inner.runner_up_inliers
    }

    /// Whether method `sc2` searched a second time, wider, because its first answer was not
    /// clearly trusted (the answer is the wide search's).
    #[getter]
    fn wide_search(&self) -> bool {
        self.inner.wide_search
    }

    /// The working frame's origin (x, y, z), metres: `correspondences` are relative to it. Zero
    /// unless the clouds lie farther than 1 km from zero; `target_from_source` is always in the
    /// clouds' own coordinates.
    #[getter]
    fn origin_m(&self) -> (f64, f64, f64) {
        let o = self.inner.origin_m;
        (o[0], o[1], o[2])
    }

    /// Per correspondence: whether it is an inlier under the solver's transform, bool (M,).
    #[getter]
    fn inlier_mask<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.inner.inlier_mask)
    }

    /// The correspondences the solver saw: (source points (M, 3), target points (M, 3)), float32,
    /// in their own frames.
    #[getter]
    fn correspondences<'py>(&self, py: Python<'py>) -> PyResult<PointPair<'py>> {
        let c = &self.inner.correspondences;
        Ok((points_out(py, &c.source)?, points_out(py, &c.target)?))
    }

    /// Indices of the correspondences in the downsampled source and target clouds, int64 (M, 2).
    #[getter]
    fn correspondence_indices<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let c = &self.inner.correspondences;
        let flat: Vec<i64> = c
            .source_index
            .iter()
            .zip(&c.target_index)
            .flat_map(|(&s, &t)| [i64::from(s), i64::from(t)])
            .collect();
        matrix_out(py, &flat, c.source_index.len().min(c.target_index.len()), 2)
    }

    /// Wall time of each stage, milliseconds: downsample_ms, normals_ms, features_ms,
    /// matching_ms, network_ms and model_load_ms (method dfc), solver_ms, refine_ms, total_ms.
    #[getter]
    fn timings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        timings_dict(py, &self.inner.timings)
    }

    /// The result in the output schema of `dfc register --json` (dfc-core's `RegistrationReport`)
    /// as plain, JSON-ready Python values: schema_version, target_from_source (4 rows of 4),
    /// verified, reason, method, the counts and ratios, fitness, rmse_m, overlap_inlier_ratio and
    /// voxel_size_m (None without clouds), voxel_auto, inlier_threshold_m, the point counts,
    /// solver_target_from_source, icp_iterations and timings_ms (downsample, normals, features,
    /// matching, network, model_load, solver, refine, total). The per-correspondence arrays are
    /// left out.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.report(py)
    }

    /// Rebuilds a Registration from its pickled state.
    #[classmethod]
    fn _from_state(_cls: &Bound<'_, PyType>, state: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(Self { inner: Self::from_state_dict(state)? })
    }

    /// `to_dict()` and the per-correspondence arrays (as little-endian bytes), to `_from_state`.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let d = self.report(py)?;
        let r = &self.inner;
        let c = &r.correspondences;
        let mask: Vec<u8> = r.inlier_mask.iter().map(|&b| u8::from(b)).collect();
        let f32_bytes =
            |v: &[[f32; 3]]| v.as_flattened().iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let u32_bytes = |v: &[u32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        d.set_item("inlier_mask", PyBytes::new(py, &mask))?;
        d.set_item("correspondences_source", PyBytes::new(py, &f32_bytes(&c.source)))?;
        d.set_item("correspondences_target", PyBytes::new(py, &f32_bytes(&c.target)))?;
        d.set_item("correspondences_source_index", PyBytes::new(py, &u32_bytes(&c.source_index)))?;
        d.set_item("correspondences_target_index", PyBytes::new(py, &u32_bytes(&c.target_index)))?;
        let ctor = py.get_type::<Self>().getattr("_from_state")?;
        Ok((ctor, PyTuple::new(py, [d])?))
    }

    /// Equal results: the same report (timings aside: two runs never take the same time; NaN
    /// fields, as `fitness` without clouds, compare equal), inlier mask and correspondences.
    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<Self>().is_ok_and(|o| same_result(&o.get().inner, &self.inner))
    }

    fn __repr__(&self) -> String {
        let r = &self.inner;
        let t = r.target_from_source.translation;
        let status = if r.verified {
            "verified=True".to_string()
        } else {
            format!("verified=False, reason={:?}", r.reason.as_deref().unwrap_or(""))
        };
        format!(
            "Registration({status}, rotation_deg={:.3}, translation_m=[{:.4}, {:.4}, {:.4}], fitness={:.3}, inliers={}/{}, method='{}', voxel_size_m={}, total_ms={:.1})",
            r.target_from_source.angle_rad().to_degrees(),
            t[0],
            t[1],
            t[2],
            r.fitness,
            r.num_inliers,
            r.num_correspondences,
            r.method.name(),
            r.voxel_size_m,
            r.timings.total_ms
        )
    }
}

/// Whether `a` and `b` are the same result, timings aside (see `Registration.__eq__`).
fn same_result(a: &Registration, b: &Registration) -> bool {
    let report = |r: &Registration| {
        let mut rep = RegistrationReport::new(r, None);
        rep.timings_ms = dfc_core::report::TimingsReport::default();
        rep
    };
    report(a) == report(b) && a.inlier_mask == b.inlier_mask && a.correspondences == b.correspondences
}
