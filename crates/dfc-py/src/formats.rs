//! `write_cloud`: a cloud written as PLY or PCD, chosen by the path's extension, with optional
//! normals and colours.

use std::path::PathBuf;

use dfc_core::cloud::Rgb;
use numpy::PyReadonlyArray2;
use numpy::PyUntypedArrayMethods;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::convert::{cloud_arg, points_arg};
use crate::error::{Context, to_py};
use crate::pool;

/// Colours from an (N, 3) array: integers 0-255 (any integer dtype), or floats 0-1 (Open3D's
/// convention), rounded to 8 bits.
fn colors_arg(obj: &Bound<'_, PyAny>, rows: usize) -> PyResult<Vec<Rgb>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,))?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    let want = "an (N, 3) array of integers 0-255 or floats 0-1, one row per point";
    if shape.len() != 2 || shape.get(1) != Some(&3) || shape.first() != Some(&rows) {
        return Err(PyValueError::new_err(format!(
            "`colors` must be {want}: got shape {shape:?} for {rows} points"
        )));
    }
    let a64 = arr.call_method1("astype", (np.getattr("float64")?,))?;
    let a64 = a64.extract::<PyReadonlyArray2<'_, f64>>()?;
    let scale = match kind.as_str() {
        "u" | "i" | "b" => 1.0,
        "f" => 255.0,
        _ => return Err(PyValueError::new_err(format!("`colors` must be {want}: got dtype kind `{kind}`"))),
    };
    let top = if scale == 1.0 { 255.0 } else { 1.0 };
    let view = a64.as_array();
    let mut out = Vec::with_capacity(a64.len() / 3);
    for (i, row) in view.rows().into_iter().enumerate() {
        let mut c: Rgb = [0; 3];
        for (slot, &v) in c.iter_mut().zip(row) {
            if !(0.0..=top).contains(&v) {
                return Err(PyValueError::new_err(format!(
                    "`colors` row {i} is {:?}: every value must lie in 0-{top}",
                    row.to_vec()
                )));
            }
            *slot = (v * scale).round() as u8;
        }
        out.push(c);
    }
    Ok(out)
}

/// Writes points ((N, 3) floats) as a PLY or PCD file, chosen by the extension (.ply, .pcd),
/// with optional `normals` ((N, 3) floats) and `colors` ((N, 3): integers 0-255, or floats 0-1 as
/// Open3D keeps them). Float64 coordinates far from zero are written as doubles. Raises
/// ValueError for bad arrays and OSError for another extension or a file that cannot be written.
#[pyfunction]
#[pyo3(signature = (path, points, *, normals=None, colors=None))]
fn write_cloud(
    py: Python<'_>,
    path: PathBuf,
    points: &Bound<'_, PyAny>,
    normals: Option<&Bound<'_, PyAny>>,
    colors: Option<&Bound<'_, PyAny>>,
) -> PyResult<()> {
    let mut cloud = cloud_arg(points, "points")?;
    let n = cloud.points.len();
    let normals = normals.filter(|v| !v.is_none()).map(|v| points_arg(v, "normals")).transpose()?;
    if let Some(v) = &normals
        && v.len() != n
    {
        return Err(PyValueError::new_err(format!(
            "`normals` must have one row per point: {} normals for {n} points",
            v.len()
        )));
    }
    cloud.normals = normals;
    cloud.colors = colors.filter(|v| !v.is_none()).map(|v| colors_arg(v, n)).transpose()?;
    pool::run(py, None, || dfc_core::io::write_cloud(&path, &cloud))?.map_err(|e| to_py(e, Context::File))
}

/// Adds the format functions to the module.
pub fn add(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(write_cloud, m)?)?;
    Ok(())
}
