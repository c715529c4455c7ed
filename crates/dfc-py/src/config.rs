//! `dfc.Config`: the whole pipeline configuration, to and from TOML and dict.

use dfc_core::Config;
use dfc_core::config::{Method, Preset};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple, PyType};
use serde_json::Value;

use crate::convert::positive;
use crate::error::{Context, DfcError, to_py};

/// A serde value as a Python object (floats stay bit-exact: no text in between).
pub fn value_to_py<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => PyBool::new(py, *b).to_owned().into_any(),
        Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                u.into_pyobject(py)?.into_any()
            } else if let Some(i) = n.as_i64() {
                i.into_pyobject(py)?.into_any()
            } else {
                n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any()
            }
        }
        Value::String(s) => PyString::new(py, s).into_any(),
        Value::Array(a) => {
            PyList::new(py, a.iter().map(|x| value_to_py(py, x)).collect::<PyResult<Vec<_>>>()?)?.into_any()
        }
        Value::Object(m) => {
            let d = PyDict::new(py);
            for (k, x) in m {
                d.set_item(k, value_to_py(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// A Python object (dict, list, str, int, float, bool, None) as a serde value. `at` is the key
/// path, for errors.
pub fn py_to_value(obj: &Bound<'_, PyAny>, at: &str) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(u) = obj.extract::<u64>() {
            return Ok(Value::from(u));
        }
        return Ok(Value::from(obj.extract::<i64>()?));
    }
    if obj.is_instance_of::<PyFloat>() {
        let f: f64 = obj.extract()?;
        return serde_json::Number::from_f64(f)
            .map(Value::Number)
            .ok_or_else(|| PyValueError::new_err(format!("`{at}` must be finite, got {f}")));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.to_cow()?.into_owned()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut m = serde_json::Map::new();
        for (k, v) in d.iter() {
            let k: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err(format!("config keys must be strings (in `{at}`)")))?;
            let path = if at.is_empty() { k.clone() } else { format!("{at}.{k}") };
            m.insert(k, py_to_value(&v, &path)?);
        }
        return Ok(Value::Object(m));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = obj.extract()?;
        return Ok(Value::Array(items.iter().map(|x| py_to_value(x, at)).collect::<PyResult<_>>()?));
    }
    Err(PyTypeError::new_err(format!(
        "`{at}` must be a dict, list, str, int, float, bool or None, got {}",
        obj.get_type().name()?
    )))
}

/// Parses a method name ([`Method`]'s `FromStr`: `sc2`, `geometric`, `ransac` or `dfc`).
///
/// # Errors
/// `ValueError` for another name, listing the valid ones.
pub fn parse_method(name: &str) -> PyResult<Method> {
    name.parse().map_err(|_| {
        PyValueError::new_err(format!(
            "`method` must be {}, got '{name}'",
            dfc_core::config::one_of(Method::ALL.map(Method::name), '\'')
        ))
    })
}

/// Applies `model=` (a path to an ONNX model, or None for the shipped one): it implies method
/// `dfc` unless `method_given` (the caller named a method, already in `config`) says another.
///
/// # Errors
/// `TypeError` for something that is not a path; `ValueError` for a model with another method.
pub fn apply_model(
    config: &mut Config,
    model: Option<&Bound<'_, PyAny>>,
    method_given: bool,
) -> PyResult<()> {
    let Some(m) = model.filter(|m| !m.is_none()) else {
        return Ok(());
    };
    let path: std::path::PathBuf = m.extract().map_err(|_| {
        pyo3::exceptions::PyTypeError::new_err("`model` must be a path (str or os.PathLike) to an .onnx file")
    })?;
    if method_given && config.solver.method != Method::Dfc {
        return Err(PyValueError::new_err(format!(
            "`model` is for method 'dfc', not '{}'",
            config.solver.method
        )));
    }
    config.solver.method = Method::Dfc;
    config.model.path = Some(path);
    Ok(())
}

/// The oldest ONNX Runtime the `ort` binding accepts (its `api-31` feature): the floor of the
/// wheel's `learned` extra, `onnxruntime>=1.31`.
const ONNXRUNTIME_MIN: (u32, u32) = (1, 31);

/// With method `dfc` and no configured runtime: the ONNX Runtime library of the `onnxruntime`
/// package of this interpreter (the wheel's `learned` extra), unless `ORT_DYLIB_PATH` is set.
///
/// # Errors
/// `dfc.OnnxRuntimeError` when the package is older than [`ONNXRUNTIME_MIN`], naming its version
/// and the install command that upgrades it (rather than the binding's load error).
pub fn with_python_onnxruntime(py: Python<'_>, mut config: Config) -> PyResult<Config> {
    if config.solver.method != Method::Dfc
        || config.model.onnxruntime_path.is_some()
        || std::env::var_os("ORT_DYLIB_PATH").is_some()
    {
        return Ok(config);
    }
    let found = (|| -> PyResult<Option<std::path::PathBuf>> {
        let spec = py.import("importlib.util")?.call_method1("find_spec", ("onnxruntime",))?;
        if spec.is_none() {
            return Ok(None);
        }
        let locations = spec.getattr("submodule_search_locations")?;
        if locations.is_none() {
            return Ok(None);
        }
        let first: String =
            locations.try_iter()?.next().transpose()?.map_or(Ok(String::new()), |x| x.extract())?;
        Ok((!first.is_empty()).then(|| std::path::PathBuf::from(first).join("capi")))
    })();
    if let Ok(Some(dir)) = found
        && dir.is_dir()
    {
        let version: Option<String> = py
            .import("importlib.metadata")
            .and_then(|m| m.call_method1("version", ("onnxruntime",)))
            .and_then(|v| v.extract())
            .ok();
        if let Some(v) = version
            && parse_major_minor(&v).is_some_and(|mm| mm < ONNXRUNTIME_MIN)
        {
            let (major, minor) = ONNXRUNTIME_MIN;
            return Err(crate::error::OnnxRuntimeError::new_err(format!(
                "method 'dfc' needs onnxruntime {major}.{minor} or later, but onnxruntime {v} is installed; \
                 `pip install \"dfc-registration[learned]\"` (or `pip install \"onnxruntime>={major}.{minor}\"`) upgrades it: {}",
                dir.display()
            )));
        }
        config.model.onnxruntime_path = Some(dir);
    }
    Ok(config)
}

/// `(major, minor)` of a version string such as `1.22.0` or `1.32.0.dev1`.
fn parse_major_minor(version: &str) -> Option<(u32, u32)> {
    let mut parts = version.split('.');
    let major = parts.next()?.parse().ok()?;
    let minor: String = parts.next()?.chars().take_while(char::is_ascii_digit).collect();
    Some((major, minor.parse().ok()?))
}

/// The configuration the keyword options describe: a preset (or the defaults), then each option.
///
/// # Errors
/// `ValueError` for an unknown preset or an out-of-range value.
pub fn build_config(
    preset: Option<&str>,
    voxel_size_m: Option<f64>,
    inlier_threshold_m: Option<f64>,
    method: Option<&str>,
    refine: bool,
    seed: u64,
) -> PyResult<Config> {
    let mut c = match preset {
        Some(name) => Config::preset(name.parse::<Preset>().map_err(|e| to_py(e, Context::Data))?),
        None => Config::default(),
    };
    if let Some(v) = voxel_size_m {
        c.preprocess.voxel_size_m = Some(positive("voxel_size_m", v)?);
    }
    if let Some(v) = inlier_threshold_m {
        c.verify.inlier_threshold_m = Some(positive("inlier_threshold_m", v)?);
    }
    if let Some(m) = method {
        c.solver.method = parse_method(m)?;
    }
    c.refine.enabled = refine;
    c.seed = seed;
    c.validate().map_err(|e| to_py(e, Context::Data))?;
    Ok(c)
}

/// The whole pipeline configuration (sections preprocess, features, matching, model, solver,
/// verify, refine, multiway; every field documented in dfc-core's config.rs). Immutable: change a copy of
/// `to_dict()` and build a new one with `Config.from_dict`.
#[pyclass(module = "dfc", name = "Config", frozen, eq, from_py_object)]
#[derive(Debug, Clone, PartialEq)]
pub struct PyConfig {
    /// The Rust configuration.
    pub inner: Config,
}

#[pymethods]
impl PyConfig {
    /// A configuration from a preset (`indoor`, `outdoor`, `object`; None: the defaults) and the
    /// same keyword options as `dfc.register`.
    #[new]
    #[pyo3(signature = (*, preset=None, voxel_size_m=None, inlier_threshold_m=None, method=None, refine=true, seed=0))]
    fn new(
        preset: Option<&str>,
        voxel_size_m: Option<f64>,
        inlier_threshold_m: Option<f64>,
        method: Option<&str>,
        refine: bool,
        seed: u64,
    ) -> PyResult<Self> {
        Ok(Self { inner: build_config(preset, voxel_size_m, inlier_threshold_m, method, refine, seed)? })
    }

    /// Parses a TOML document (as `dfc config` prints); missing fields take their defaults,
    /// unknown fields raise ValueError.
    #[classmethod]
    fn from_toml(_cls: &Bound<'_, PyType>, text: &str) -> PyResult<Self> {
        Ok(Self { inner: Config::from_toml(text).map_err(|e| to_py(e, Context::Data))? })
    }

    /// The configuration as TOML (fields that are None are left out: they take their default).
    fn to_toml(&self) -> PyResult<String> {
        self.inner.to_toml().map_err(|e| to_py(e, Context::Data))
    }

    /// A configuration from a (possibly partial) nested dict, as `to_dict` returns; missing
    /// fields take their defaults, unknown fields raise ValueError.
    #[classmethod]
    fn from_dict(_cls: &Bound<'_, PyType>, data: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !data.is_instance_of::<PyDict>() {
            return Err(PyTypeError::new_err(format!(
                "`data` must be a dict, got {}",
                data.get_type().name()?
            )));
        }
        let value = py_to_value(data, "")?;
        let inner: Config = serde_json::from_value(value)
            .map_err(|e| PyValueError::new_err(format!("invalid configuration: {e}")))?;
        inner.validate().map_err(|e| to_py(e, Context::Data))?;
        Ok(Self { inner })
    }

    /// Every field, with its value (defaults included), as a nested dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let v = serde_json::to_value(&self.inner).map_err(|e| DfcError::new_err(e.to_string()))?;
        value_to_py(py, &v)
    }

    /// Seed of every random choice.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }

    /// The solver: 'sc2', 'geometric', 'ransac' or 'dfc'.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.solver.method.name()
    }

    /// The voxel size, metres (None: chosen from the clouds).
    #[getter]
    fn voxel_size_m(&self) -> Option<f64> {
        self.inner.preprocess.voxel_size_m
    }

    /// The inlier threshold tau, metres (None: 2 voxels).
    #[getter]
    fn inlier_threshold_m(&self) -> Option<f64> {
        self.inner.verify.inlier_threshold_m
    }

    /// Whether ICP refinement runs.
    #[getter]
    fn refine(&self) -> bool {
        self.inner.refine.enabled
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!("dfc.Config.from_dict({})", self.to_dict(py)?.repr()?))
    }

    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyAny>,))> {
        let from_dict = py.get_type::<Self>().getattr("from_dict")?;
        Ok((from_dict, (self.to_dict(py)?,)))
    }
}
