//! numpy in, numpy out: the checked conversion of array-likes into owned Rust values (done while
//! the GIL is held, before the heavy work releases it) and of results back into arrays.

use dfc_core::Point;
use dfc_core::geometry::Transform;
use numpy::ndarray::ArrayView2;
use numpy::{
    PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray2, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyList;

/// A 2-D float array copied out of Python: `rows x cols` values, row-major, as f32.
pub struct Matrix {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// The values, row-major.
    pub data: Vec<f32>,
}

/// What the caller gave, with an article: "a numpy array", "a list", "None".
fn describe(obj: &Bound<'_, PyAny>) -> String {
    if obj.is_none() {
        return "None".into();
    }
    match obj.get_type().name().map(|n| n.to_string()) {
        Ok(n) if n == "ndarray" => "a numpy array".into(),
        Ok(n) => format!("a {n}"),
        Err(_) => "an object".into(),
    }
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ")),
    }
}

/// How an object that is not array-like exposes its values without importing its library: an
/// attribute that `numpy.asarray` converts, in rows (`transposed` false) or in columns.
#[derive(Debug, Clone, Copy)]
pub struct View {
    /// The attribute's name.
    pub attribute: &'static str,
    /// Whether the attribute holds one column, not one row, per item.
    pub transposed: bool,
}

impl View {
    /// An Open3D `PointCloud`: `np.asarray(pcd.points)` is (N, 3) float64.
    pub const POINTS: Self = Self { attribute: "points", transposed: false };
    /// An Open3D `Feature` (`compute_fpfh_feature`'s result): `np.asarray(f.data)` is (33, N).
    pub const FEATURE: Self = Self { attribute: "data", transposed: true };
}

/// `numpy.asarray(obj)`, as an array.
fn as_array<'py>(
    np: &Bound<'py, PyModule>,
    obj: &Bound<'py, PyAny>,
    name: &str,
    want: &str,
    what: &str,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    let arr = np.call_method1("asarray", (obj,)).map_err(|e| {
        PyValueError::new_err(format!("`{name}` must be {want}; numpy cannot convert {what}: {e}"))
    })?;
    arr.cast_into::<PyUntypedArray>()
        .map_err(|_| PyValueError::new_err(format!("`{name}` must be {want}, got {what}")))
}

/// The hint for a 2-D shape that the transpose would fix: (3, N) points (TEASER++'s and Eigen's
/// convention), (33, N) features (an Open3D `Feature.data`).
fn transpose_hint(shape: &[usize], cols_ok: &impl Fn(usize) -> bool) -> &'static str {
    match shape {
        [rows, cols] if !cols_ok(*cols) && cols_ok(*rows) => {
            " (one row per point is expected; did you mean to transpose it (`arr.T`)?)"
        }
        _ => "",
    }
}

/// Copies a 2-D floating-point array-like into a [`Matrix`]. `name` names the argument in
/// errors; `want` describes what is expected ("an (N, 3) array of floats"); `cols_ok` accepts a
/// column count.
///
/// An object that numpy sees as one opaque value but that has `view`'s attribute (an Open3D
/// `PointCloud`'s `points`, a `Feature`'s `data`) is read through `numpy.asarray` of that
/// attribute (transposed for [`View::FEATURE`]), without importing its library.
///
/// # Errors
/// `ValueError` naming the argument and what was received, for something numpy cannot turn into
/// an array, a dtype that is not floating point, a wrong shape (with a transpose hint where the
/// transpose has the right shape), or a NaN / infinite value (also a float64 value too large for
/// float32).
pub fn float_matrix(
    obj: &Bound<'_, PyAny>,
    name: &str,
    want: &str,
    cols_ok: impl Fn(usize) -> bool,
    view: View,
) -> PyResult<Matrix> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let mut what = describe(obj);
    let mut arr = as_array(&np, obj, name, want, &what)?;
    let opaque = |a: &Bound<'_, PyUntypedArray>| a.ndim() == 0 && a.dtype().kind() == b'O';
    let View { attribute, transposed } = view;
    let mut why_opaque = format!(" and has no `{attribute}` attribute");
    if opaque(&arr) && obj.hasattr(attribute)? {
        what = format!("{what}'s `{attribute}`{}", if transposed { ", transposed," } else { "" });
        arr = as_array(&np, &obj.getattr(attribute)?, name, want, &what)?;
        if transposed {
            arr = arr.getattr("T")?.cast_into::<PyUntypedArray>()?;
        }
        why_opaque.clear();
    }
    if opaque(&arr) {
        return Err(PyValueError::new_err(format!(
            "`{name}` must be {want}, got {what}, which numpy does not see as an array{why_opaque}"
        )));
    }
    let dtype = arr.dtype();
    let dtype_name = dtype.str().map_or_else(|_| "?".to_string(), |s| s.to_string());
    let shape = arr.shape().to_vec();
    if dtype.kind() != b'f' {
        return Err(PyValueError::new_err(format!(
            "`{name}` must be {want}, got {what} with dtype {dtype_name} and shape {} (convert it with .astype(float))",
            shape_text(&shape)
        )));
    }
    if shape.len() != 2 || !cols_ok(shape[1]) {
        return Err(PyValueError::new_err(format!(
            "`{name}` must be {want}, got {what} with shape {}{}",
            shape_text(&shape),
            transpose_hint(&shape, &cols_ok)
        )));
    }
    let (rows, cols) = (shape[0], shape[1]);
    let data = if let Ok(a) = arr.extract::<PyReadonlyArray2<'_, f32>>() {
        copy_checked(&a.as_array(), name, |v| v)?
    } else {
        // float16 / float64 / longdouble / byte-swapped: through native float64.
        let a64 = arr.call_method1("astype", (np.getattr("float64")?,))?;
        let a64 = a64.extract::<PyReadonlyArray2<'_, f64>>()?;
        copy_checked(&a64.as_array(), name, |v| v as f32)?
    };
    Ok(Matrix { rows, cols, data })
}

fn copy_checked<T: Copy + std::fmt::Debug + Into<f64>>(
    a: &ArrayView2<'_, T>,
    name: &str,
    to_f32: impl Fn(T) -> f32,
) -> PyResult<Vec<f32>> {
    let mut data = Vec::with_capacity(a.len());
    for (i, row) in a.rows().into_iter().enumerate() {
        for &v in row {
            let f = to_f32(v);
            if !f.is_finite() {
                let values: Vec<f64> = row.iter().map(|&x| x.into()).collect();
                let why = if v.into().is_finite() { "too large for float32" } else { "NaN or infinite" };
                return Err(PyValueError::new_err(format!(
                    "`{name}` row {i} is {values:?}: every value must be finite ({why})"
                )));
            }
            data.push(f);
        }
    }
    Ok(data)
}

/// Copies an (N, 3) float array-like into points.
///
/// # Errors
/// As [`float_matrix`].
pub fn points_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Point>> {
    let m = float_matrix(obj, name, "an (N, 3) array of floats", |c| c == 3, View::POINTS)?;
    Ok(m.data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// A cloud from an (N, 3) float array-like (as [`points_arg`]). Float64 coordinates far from zero
/// (survey or map coordinates) are kept in f64 relative to an origin
/// ([`dfc_core::PointCloud::from_f64`]), so that the centimetres survive.
///
/// # Errors
/// As [`float_matrix`].
pub fn cloud_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<dfc_core::PointCloud> {
    let points = points_arg(obj, name)?;
    let far = points
        .first()
        .is_some_and(|p| p.iter().any(|c| f64::from(c.abs()) > dfc_core::cloud::FAR_FROM_ZERO_M));
    if !far {
        return Ok(dfc_core::PointCloud::new(points));
    }
    // Read again as float64: the array itself, or its `points` (an Open3D cloud).
    let np = obj.py().import("numpy")?;
    let f64_of = |o: &Bound<'_, PyAny>| -> Option<Vec<[f64; 3]>> {
        let a = np.call_method1("asarray", (o, np.getattr("float64").ok()?)).ok()?;
        let a = a.extract::<PyReadonlyArray2<'_, f64>>().ok()?;
        let a = a.as_array();
        (a.ncols() == 3 && a.nrows() == points.len())
            .then(|| a.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect())
    };
    let exact = f64_of(obj).or_else(|| obj.getattr("points").ok().and_then(|p| f64_of(&p)));
    Ok(exact.map_or_else(|| dfc_core::PointCloud::new(points), |e| dfc_core::PointCloud::from_f64(&e, None)))
}

/// A cloud's points in its own coordinates: an (N, 3) float32 array, or float64 (the origin added
/// back) for a cloud stored relative to a non-zero origin (coordinates far from zero).
///
/// # Errors
/// Only if numpy fails to allocate.
pub fn cloud_out<'py>(py: Python<'py>, cloud: &dfc_core::PointCloud) -> PyResult<Bound<'py, PyAny>> {
    if cloud.origin_m == [0.0; 3] {
        return Ok(points_out(py, &cloud.points)?.into_any());
    }
    let world: Vec<f64> = cloud.coordinates_m().flatten().collect();
    Ok(PyArray1::from_vec(py, world).reshape([cloud.points.len(), 3])?.into_any())
}

/// Points as an (N, 3) float32 array.
///
/// # Errors
/// Only if numpy fails to allocate.
pub fn points_out<'py>(py: Python<'py>, points: &[Point]) -> PyResult<Bound<'py, PyArray2<f32>>> {
    PyArray1::from_slice(py, points.as_flattened()).reshape([points.len(), 3])
}

/// A row-major matrix as a (rows, cols) array.
///
/// # Errors
/// Only if numpy fails to allocate.
pub fn matrix_out<'py, T: numpy::Element + Copy>(
    py: Python<'py>,
    flat: &[T],
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<T>>> {
    PyArray1::from_slice(py, flat).reshape([rows, cols])
}

/// A transform as a 4x4 float64 array.
///
/// # Errors
/// Only if numpy fails to allocate.
pub fn transform_out<'py>(py: Python<'py>, t: &Transform) -> PyResult<Bound<'py, PyArray2<f64>>> {
    matrix_out(py, t.to_matrix().as_flattened(), 4, 4)
}

/// A transform as a list of four lists of four floats (JSON-ready).
///
/// # Errors
/// Only if Python fails to allocate.
pub fn transform_list<'py>(py: Python<'py>, t: &Transform) -> PyResult<Bound<'py, PyList>> {
    PyList::new(py, t.to_matrix())
}

/// Checks a length or radius argument: finite and positive.
///
/// # Errors
/// `ValueError` naming the argument.
pub fn positive(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(PyValueError::new_err(format!("`{name}` must be a positive number, got {v}")))
    }
}

/// Checks a count argument: at least 1.
///
/// # Errors
/// `ValueError` naming the argument.
pub fn at_least_one(name: &str, v: usize) -> PyResult<usize> {
    if v >= 1 { Ok(v) } else { Err(PyValueError::new_err(format!("`{name}` must be at least 1, got {v}"))) }
}

/// Checks a thread count: at least 1 (taken as a signed integer, so that a negative one is a
/// `ValueError` like the rest, not an `OverflowError`).
///
/// # Errors
/// `ValueError` naming the argument.
pub fn thread_count(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v)
        .ok()
        .filter(|&n| n >= 1)
        .ok_or_else(|| PyValueError::new_err(format!("`{name}` must be at least 1, got {v}")))
}

/// A cloud argument that may be an array (copied while the GIL is held) or a path (read while it
/// is released, [`CloudInput::load`]).
pub enum CloudInput {
    /// The copied array.
    Array(dfc_core::PointCloud),
    /// A file to read (any format `dfc.read_cloud` reads).
    File(std::path::PathBuf),
}

impl CloudInput {
    /// The cloud: the array, or the file read.
    ///
    /// # Errors
    /// The reader's error for a file (to be raised with [`crate::error::Context::File`]).
    pub fn load(&self) -> dfc_core::Result<std::borrow::Cow<'_, dfc_core::PointCloud>> {
        match self {
            Self::Array(c) => Ok(std::borrow::Cow::Borrowed(c)),
            Self::File(p) => dfc_core::io::read_cloud(p).map(std::borrow::Cow::Owned),
        }
    }

    /// The file's name alone, for a picture's title (None for an array).
    pub fn file_name(&self) -> Option<String> {
        match self {
            Self::Array(_) => None,
            Self::File(p) => Some(
                p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned()),
            ),
        }
    }
}

/// A cloud argument: a `str` or `os.PathLike` is a file to read, anything else an (N, 3) float
/// array-like ([`cloud_arg`]).
///
/// # Errors
/// As [`cloud_arg`].
pub fn cloud_or_path(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<CloudInput> {
    if obj.is_instance_of::<pyo3::types::PyString>() || obj.hasattr("__fspath__")? {
        return Ok(CloudInput::File(obj.extract()?));
    }
    cloud_arg(obj, name).map(CloudInput::Array)
}

/// A rigid transform from a 4x4 array-like of numbers (read as float64: translations far from
/// zero keep their digits), checked as `dfc refine --init` checks a file
/// ([`dfc_core::io::transform::check_rigid`]: a rotation within 1e-3, last row `0 0 0 1`).
///
/// # Errors
/// `ValueError` naming the argument: not numbers, not 4x4, or not rigid (saying why).
pub fn transform_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Transform> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let want = "a 4x4 rigid transform (an array-like of numbers, p_target = T @ p_source)";
    let what = describe(obj);
    let hint = if obj.hasattr("target_from_source")? { " (give its `.target_from_source`)" } else { "" };
    let arr = np
        .call_method1("asarray", (obj, np.getattr("float64")?))
        .map_err(|_| PyValueError::new_err(format!("`{name}` must be {want}, got {what}{hint}")))?;
    let arr = arr.extract::<PyReadonlyArray2<'_, f64>>().map_err(|_| {
        let shape: Vec<usize> = arr.getattr("shape").and_then(|s| s.extract()).unwrap_or_default();
        PyValueError::new_err(format!(
            "`{name}` must be {want}, got {what} with shape {}",
            shape_text(&shape)
        ))
    })?;
    let view = arr.as_array();
    if view.shape() != [4, 4] {
        return Err(PyValueError::new_err(format!(
            "`{name}` must be {want}, got {what} with shape {}",
            shape_text(view.shape())
        )));
    }
    let mut m = [0.0f64; 16];
    for (slot, v) in m.iter_mut().zip(view.iter()) {
        *slot = *v;
    }
    dfc_core::io::transform::check_rigid(&m)
        .map_err(|why| PyValueError::new_err(format!("`{name}` is not a rigid transform ({why})")))
}
