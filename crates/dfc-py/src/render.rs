//! `dfc.render`: the picture of `dfc register --render` (dfc-core's `render` module) from Python:
//! the source and the target before and after alignment, three orthographic views, as PNG bytes
//! or a file.

use std::path::PathBuf;

use dfc_core::Transform;
use dfc_core::render::{Line, RenderOptions, check_png_path, inlier_lines, registration_summary};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::convert::{cloud_arg, cloud_or_path, thread_count, transform_arg};
use crate::error::{Context, to_py};
use crate::local::PyRefinement;
use crate::pool;
use crate::registration::PyRegistration;

/// Lines from a `(source_points, target_points)` pair of (M, 3) float arrays, in the clouds' own
/// coordinates (float64 far from zero kept exact).
fn lines_arg(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Line>> {
    let want = "a (source_points, target_points) pair of (M, 3) float arrays";
    let two: Vec<Bound<'_, PyAny>> = if obj.is_instance_of::<pyo3::types::PyString>() {
        Vec::new()
    } else {
        obj.try_iter().and_then(Iterator::collect).unwrap_or_default()
    };
    let [s, t] = <[Bound<'_, PyAny>; 2]>::try_from(two).map_err(|_| {
        let what = obj.get_type().name().map_or_else(|_| "?".to_string(), |n| n.to_string());
        PyValueError::new_err(format!("`lines` must be {want}, got a {what}"))
    })?;
    let (s, t) = (cloud_arg(&s, "lines[0]")?, cloud_arg(&t, "lines[1]")?);
    if s.len() != t.len() {
        return Err(PyValueError::new_err(format!(
            "`lines` must be {want} of the same length (row i of each is one line), got {} and {}",
            s.len(),
            t.len()
        )));
    }
    Ok(s.coordinates_m().zip(t.coordinates_m()).map(|(a, b)| Line { source_m: a, target_m: b }).collect())
}

/// A size option taken as a signed integer (a negative one is a `ValueError` naming it).
fn size_arg(name: &str, v: i64) -> PyResult<u32> {
    u32::try_from(v).map_err(|_| PyValueError::new_err(format!("`{name}` must be a number >= 0, got {v}")))
}

/// Draws `source` and `target` ((N, 3) float arrays or paths of cloud files) before and after
/// alignment: the picture of `dfc register --render`, six panels (upper row before, lower row
/// after; views top, front, side), the source amber, the target blue, correspondences as green
/// lines in the upper row. Returns the PNG's bytes, or writes it to `path` (a name ending in
/// .png) and returns None. The GIL is released meanwhile.
///
/// `transform`: the target_from_source to draw: a 4x4 array-like, a Registration (its pose and
/// its inlier correspondences as the lines, and a title saying what it is), a Refinement (its
/// pose), or None (the identity: both rows the clouds as given). `lines`: correspondences to draw
/// instead, a (source_points, target_points) pair of (M, 3) arrays in the clouds' own
/// coordinates. `title`: the text line above the legend (default: the files' names when given
/// as paths, and a Registration's method, verification and inliers). `panel_px`: each panel's
/// side (64 to 4096; 400 makes a 1256 x 936 picture). `point_radius_px`: a point's square
/// splat radius (0 to 16). `max_lines`: the most lines drawn (an even subsample of more).
#[pyfunction]
#[pyo3(signature = (source, target, transform=None, path=None, *, lines=None, title=None, panel_px=400, point_radius_px=1, max_lines=200, threads=None))]
fn render<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
    transform: Option<&Bound<'py, PyAny>>,
    path: Option<PathBuf>,
    lines: Option<&Bound<'py, PyAny>>,
    title: Option<String>,
    panel_px: i64,
    point_radius_px: i64,
    max_lines: i64,
    threads: Option<i64>,
) -> PyResult<Option<Bound<'py, PyBytes>>> {
    let threads = threads.map(|n| thread_count("threads", n)).transpose()?;
    if let Some(p) = &path {
        check_png_path(p).map_err(|e| to_py(e, Context::File))?;
    }
    let max_lines = usize::try_from(max_lines)
        .map_err(|_| PyValueError::new_err(format!("`max_lines` must be a number >= 0, got {max_lines}")))?;
    let mut options = RenderOptions {
        panel_px: size_arg("panel_px", panel_px)?,
        point_radius_px: size_arg("point_radius_px", point_radius_px)?,
        max_lines,
        title: String::new(),
    };
    options.validate().map_err(|e| to_py(e, Context::Data))?;
    let transform = transform.filter(|t| !t.is_none());
    let (pose, mut drawn, summary) = match transform {
        None => (Transform::IDENTITY, Vec::new(), None),
        Some(t) => {
            if let Ok(r) = t.cast::<PyRegistration>() {
                let r = &r.get().inner;
                (r.target_from_source, inlier_lines(r), Some(registration_summary(r)))
            } else if let Ok(r) = t.cast::<PyRefinement>() {
                (r.get().inner.target_from_source, Vec::new(), None)
            } else {
                (transform_arg(t, "transform")?, Vec::new(), None)
            }
        }
    };
    if let Some(l) = lines.filter(|l| !l.is_none()) {
        drawn = lines_arg(l)?;
    }
    let (source, target) = (cloud_or_path(source, "source")?, cloud_or_path(target, "target")?);
    options.title = title.unwrap_or_else(|| {
        let files = source.file_name().zip(target.file_name()).map(|(s, t)| format!("{s} onto {t}"));
        match (files, summary) {
            (Some(f), Some(s)) => format!("{f}: {s}"),
            (Some(f), None) => f,
            (None, Some(s)) => s,
            (None, None) => String::new(),
        }
    });
    let png = pool::run(py, threads, || {
        let (s, t) = rayon::join(|| source.load(), || target.load());
        let (s, t) = (s.map_err(|e| (e, Context::File))?, t.map_err(|e| (e, Context::File))?);
        let picture =
            dfc_core::render::render(&s, &t, &pose, &drawn, &options).map_err(|e| (e, Context::Data))?;
        let bytes = picture.encode_png().map_err(|e| (e, Context::Data))?;
        if let Some(p) = &path {
            std::fs::write(p, &bytes).map_err(|e| (dfc_core::Error::io(p, e), Context::File))?;
        }
        Ok(bytes)
    })?
    .map_err(|(e, c)| to_py(e, c))?;
    Ok(path.is_none().then(|| PyBytes::new(py, &png)))
}

/// Adds `render` to the module.
pub fn add(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(render, m)?)?;
    Ok(())
}
