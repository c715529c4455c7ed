//! `dfc.register_many` and `Registrar.register_many`: many pairs in, one `Registration` per pair
//! out, each cloud described once (dfc-core's `batch` module).

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use dfc_core::batch::{BatchJob, CloudSource, register_batch};
use dfc_core::{PointCloud, Registrar, Registration};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::config::{apply_model, build_config, with_python_onnxruntime};
use crate::convert::{cloud_arg, thread_count};
use crate::error::{Context, to_py};
use crate::pool;
use crate::registration::PyRegistration;

/// One distinct cloud of the pairs: an array copied while the GIL was held, or a file read
/// (and read again if needed) while it is released.
enum Input {
    Array(Arc<PointCloud>),
    File(PathBuf),
}

/// The pairs of a call: their distinct clouds, a label per cloud, per pair its two indices.
struct Pairs {
    inputs: Vec<Input>,
    labels: Vec<String>,
    ids: Vec<(usize, usize)>,
}

/// The distinct clouds of `pairs` (an array given twice, the same object, and a file named
/// twice, by its canonical path, count once), their labels, and per pair its two indices.
///
/// # Errors
/// `ValueError` for something that is not a sequence of (source, target) pairs, or a malformed
/// array (named `pairs[i][0]` or `pairs[i][1]`).
fn pairs_arg(pairs: &Bound<'_, PyAny>) -> PyResult<Pairs> {
    let want = "a sequence of (source, target) pairs, each an (N, 3) float array or a path";
    let what = |o: &Bound<'_, PyAny>| o.get_type().name().map_or_else(|_| "?".to_string(), |n| n.to_string());
    if pairs.is_none() || pairs.is_instance_of::<PyString>() {
        return Err(PyValueError::new_err(format!("`pairs` must be {want}, got a {}", what(pairs))));
    }
    let items = pairs
        .try_iter()
        .map_err(|_| PyValueError::new_err(format!("`pairs` must be {want}, got a {}", what(pairs))))?;
    let (mut inputs, mut labels, mut ids) = (Vec::new(), Vec::new(), Vec::new());
    let mut by_object: HashMap<usize, usize> = HashMap::new();
    let mut by_path: HashMap<PathBuf, usize> = HashMap::new();
    for (k, item) in items.enumerate() {
        let item = item?;
        let two: Vec<Bound<'_, PyAny>> = if item.is_instance_of::<PyString>() {
            Vec::new()
        } else {
            item.try_iter().and_then(Iterator::collect).unwrap_or_default()
        };
        let [source, target] = <[Bound<'_, PyAny>; 2]>::try_from(two).map_err(|_| {
            PyValueError::new_err(format!(
                "`pairs[{k}]` must be a (source, target) pair of (N, 3) float arrays or paths, got a {}",
                what(&item)
            ))
        })?;
        let mut id = |obj: &Bound<'_, PyAny>, side: usize| -> PyResult<usize> {
            let label = format!("pairs[{k}][{side}]");
            if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
                let path: PathBuf = obj.extract()?;
                let key = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
                Ok(*by_path.entry(key).or_insert_with(|| {
                    labels.push(path.display().to_string());
                    inputs.push(Input::File(path));
                    inputs.len() - 1
                }))
            } else {
                // The same array object in several pairs is one cloud (the pairs hold it alive,
                // so its address cannot be reused meanwhile).
                let addr = obj.as_ptr() as usize;
                if let Some(&i) = by_object.get(&addr) {
                    return Ok(i);
                }
                let cloud = cloud_arg(obj, &label)?;
                inputs.push(Input::Array(Arc::new(cloud)));
                labels.push(label);
                by_object.insert(addr, inputs.len() - 1);
                Ok(inputs.len() - 1)
            }
        };
        ids.push((id(&source, 0)?, id(&target, 1)?));
    }
    Ok(Pairs { inputs, labels, ids })
}

/// Registers every pair of `pairs` with `registrar` (the GIL released, in the pool of `threads`
/// threads); raises the first pair's error, in order, if any pair fails.
pub fn register_many_pairs(
    py: Python<'_>,
    registrar: &Registrar,
    pairs: &Bound<'_, PyAny>,
    threads: Option<usize>,
) -> PyResult<Vec<PyRegistration>> {
    let Pairs { inputs, labels, ids } = pairs_arg(pairs)?;
    let jobs: Vec<BatchJob> = ids
        .iter()
        .map(|&(source, target)| BatchJob { source, target, voxel_size_m: None, registrar: 0 })
        .collect();
    let results = pool::run(py, threads, || {
        let load = |k: usize| match &inputs[k] {
            Input::Array(c) => Ok(Arc::clone(c)),
            Input::File(p) => dfc_core::io::read_cloud(p).map(Arc::new),
        };
        let label = |k: usize| labels[k].clone();
        let clouds = CloudSource { count: inputs.len(), load: &load, label: &label };
        let mut out: Vec<dfc_core::Result<Registration>> = Vec::with_capacity(jobs.len());
        let registrars = std::slice::from_ref(registrar);
        let done: Result<(), std::convert::Infallible> =
            register_batch(registrars, &clouds, &jobs, None, |_, r| {
                out.push(r.map(|b| b.registration));
                Ok(())
            });
        let Ok(()) = done;
        out
    })?;
    results
        .into_iter()
        .map(|r| r.map(|inner| PyRegistration { inner }).map_err(|e| to_py(e, Context::Data)))
        .collect()
}

/// Registers many pairs: `pairs` is a sequence of (source, target), each an (N, 3) float array
/// or a path to a point-cloud file (read while the GIL is released). Returns one Registration
/// per pair, in order, each the one `register` returns for that pair alone; a cloud that appears
/// in several pairs (the same array object, or the same file) is downsampled and described once,
/// and the pairs run in parallel. Raises the error of the first pair that fails. The options are
/// those of `register`; the result does not depend on `threads`.
#[pyfunction]
#[pyo3(signature = (pairs, *, preset=None, voxel_size_m=None, inlier_threshold_m=None, method=None, refine=true, seed=0, model=None, threads=None))]
pub fn register_many(
    py: Python<'_>,
    pairs: &Bound<'_, PyAny>,
    preset: Option<&str>,
    voxel_size_m: Option<f64>,
    inlier_threshold_m: Option<f64>,
    method: Option<&str>,
    refine: bool,
    seed: u64,
    model: Option<&Bound<'_, PyAny>>,
    threads: Option<i64>,
) -> PyResult<Vec<PyRegistration>> {
    let threads = threads.map(|n| thread_count("threads", n)).transpose()?;
    let mut config = build_config(preset, voxel_size_m, inlier_threshold_m, method, refine, seed)?;
    apply_model(&mut config, model, method.is_some())?;
    if let Some(n) = threads {
        config.model.threads = n;
    }
    let config = with_python_onnxruntime(py, config)?;
    let registrar = Registrar::new(config).map_err(|e| to_py(e, Context::Data))?;
    register_many_pairs(py, &registrar, pairs, threads)
}
