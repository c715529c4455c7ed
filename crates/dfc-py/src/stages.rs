//! The pipeline's stages one by one, for people who build their own pipeline: downsampling,
//! normals, FPFH, descriptor matching.

use dfc_core::features::{Fpfh, compute_fpfh};
use dfc_core::geometry::PointIndex;
use dfc_core::geometry::{
    NormalOrientation, estimate_normals as core_normals, voxel_down as core_voxel_down,
};
use dfc_core::matching::{MatchOptions, match_features as core_match};
use dfc_core::{Point, PointCloud};
use numpy::PyArray2;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyString;

use crate::convert::{View, at_least_one, float_matrix, matrix_out, points_arg, points_out, positive};
use crate::error::{Context, to_py};
use crate::pool::run;

/// Length of an FPFH descriptor, and the most dimensions `match_features` takes.
const FEATURE_DIM: usize = size_of::<Fpfh>() / size_of::<f32>();

fn index(py: Python<'_>, points: &[Point]) -> PyResult<PointIndex> {
    run(py, None, || PointIndex::new(points))?.map_err(|e| to_py(e, Context::Data))
}

fn orientation_arg(obj: &Bound<'_, PyAny>) -> PyResult<NormalOrientation> {
    if let Ok(s) = obj.cast::<PyString>() {
        return match s.to_cow()?.as_ref() {
            "towards_centroid" => Ok(NormalOrientation::TowardsCentroid),
            "none" => Ok(NormalOrientation::None),
            other => Err(PyValueError::new_err(format!(
                "`orientation` must be 'towards_centroid', 'none' or a viewpoint (x, y, z), got '{other}'"
            ))),
        };
    }
    let p: [f64; 3] = obj.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "`orientation` must be 'towards_centroid', 'none' or a viewpoint (x, y, z), got {}",
            obj.repr().map_or_else(|_| "?".to_string(), |r| r.to_string())
        ))
    })?;
    if p.iter().all(|v| v.is_finite()) {
        Ok(NormalOrientation::TowardsPoint(p))
    } else {
        Err(PyValueError::new_err(format!("the `orientation` viewpoint must be finite, got {p:?}")))
    }
}

/// Downsamples `points` ((N, 3) floats) to one point (the centroid) per occupied voxel of edge
/// `voxel_size_m` metres; returns (M, 3) float32, sorted by voxel.
#[pyfunction]
fn voxel_down<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    voxel_size_m: f64,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let voxel = positive("voxel_size_m", voxel_size_m)?;
    let cloud = PointCloud::new(points_arg(points, "points")?);
    let down = run(py, None, || core_voxel_down(&cloud, voxel))?.map_err(|e| to_py(e, Context::Data))?;
    points_out(py, &down.points)
}

/// Unit normals ((N, 3) float32) by PCA over each point's `max_neighbors` nearest neighbours
/// within `radius_m`. `orientation`: 'towards_centroid' (the default: invariant under rigid
/// motion), 'none' (the sign PCA gives), or a viewpoint (x, y, z) to face.
#[pyfunction]
#[pyo3(signature = (points, *, radius_m, max_neighbors=30, orientation=None))]
fn estimate_normals<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    radius_m: f64,
    max_neighbors: usize,
    orientation: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let radius = positive("radius_m", radius_m)?;
    let k = at_least_one("max_neighbors", max_neighbors)?;
    let orientation = orientation.map_or(Ok(NormalOrientation::TowardsCentroid), orientation_arg)?;
    let points = points_arg(points, "points")?;
    let idx = index(py, &points)?;
    let normals = run(py, None, || core_normals(&points, &idx, radius, k, orientation))?;
    points_out(py, &normals)
}

/// 33-bin FPFH descriptors ((N, 33) float32, Open3D's definition) of `points` with neighbours
/// within `radius_m` (at most `max_neighbors`). Without `normals`, they are estimated first with
/// `normal_radius_m` (default: 0.4 x `radius_m`, i.e. 2 voxels for a 5-voxel FPFH radius) and
/// `normal_max_neighbors`, oriented towards the centroid.
#[pyfunction]
#[pyo3(signature = (points, *, radius_m, max_neighbors=100, normals=None, normal_radius_m=None, normal_max_neighbors=30))]
fn fpfh<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    radius_m: f64,
    max_neighbors: usize,
    normals: Option<&Bound<'py, PyAny>>,
    normal_radius_m: Option<f64>,
    normal_max_neighbors: usize,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let radius = positive("radius_m", radius_m)?;
    let k = at_least_one("max_neighbors", max_neighbors)?;
    let normal_radius = positive("normal_radius_m", normal_radius_m.unwrap_or(0.4 * radius))?;
    let normal_k = at_least_one("normal_max_neighbors", normal_max_neighbors)?;
    let points = points_arg(points, "points")?;
    let normals = normals.filter(|n| !n.is_none()).map(|n| points_arg(n, "normals")).transpose()?;
    if let Some(n) = &normals
        && n.len() != points.len()
    {
        return Err(PyValueError::new_err(format!(
            "`normals` must have one row per point: {} normals for {} points",
            n.len(),
            points.len()
        )));
    }
    let idx = index(py, &points)?;
    let features = run(py, None, || {
        let normals = normals.unwrap_or_else(|| {
            core_normals(&points, &idx, normal_radius, normal_k, NormalOrientation::TowardsCentroid)
        });
        compute_fpfh(&points, &normals, &idx, radius, k)
    })?;
    matrix_out(py, features.as_flattened(), features.len(), FEATURE_DIM)
}

fn features_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Fpfh>> {
    let dims_ok = |c| (1..=FEATURE_DIM).contains(&c);
    let m = float_matrix(obj, name, "an (N, D) array of floats with 1 <= D <= 33", dims_ok, View::FEATURE)?;
    if m.rows == 0 {
        return Err(PyValueError::new_err(format!("`{name}` has no rows")));
    }
    // Zero-padding to 33 dimensions leaves every Euclidean distance unchanged.
    Ok(m.data
        .chunks_exact(m.cols)
        .map(|row| {
            let mut f = [0.0f32; FEATURE_DIM];
            f[..row.len()].copy_from_slice(row);
            f
        })
        .collect())
}

/// Matches each source descriptor to its nearest target descriptor (Euclidean; (N, D) float
/// arrays with D <= 33, e.g. FPFH or a 32-d learned descriptor; an Open3D `Feature`, whose
/// `data` is (33, N), is read transposed). `mutual` keeps only pairs that
/// are each other's nearest neighbour; at most `max_correspondences` pairs are kept (a seeded
/// uniform subsample). Returns (M, 2) int64: rows (source index, target index).
#[pyfunction]
#[pyo3(signature = (source_features, target_features, *, mutual=false, max_correspondences=5000, seed=0))]
fn match_features<'py>(
    py: Python<'py>,
    source_features: &Bound<'py, PyAny>,
    target_features: &Bound<'py, PyAny>,
    mutual: bool,
    max_correspondences: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    let max_correspondences = at_least_one("max_correspondences", max_correspondences)?;
    let sf = features_arg(source_features, "source_features")?;
    let tf = features_arg(target_features, "target_features")?;
    let options = MatchOptions {
        mutual,
        max_correspondences,
        seed,
        ..dfc_core::config::MatchingConfig::default().options(seed)
    };
    let corr = run(py, None, || {
        // The matcher copies points into the result; indices are all that is returned here.
        let (sp, tp) = (vec![[0.0f32; 3]; sf.len()], vec![[0.0f32; 3]; tf.len()]);
        core_match(&sp, &sf, &tp, &tf, &options)
    })?
    .map_err(|e| to_py(e, Context::Data))?;
    let flat: Vec<i64> = corr
        .source_index
        .iter()
        .zip(&corr.target_index)
        .flat_map(|(&s, &t)| [i64::from(s), i64::from(t)])
        .collect();
    matrix_out(py, &flat, corr.len(), 2)
}

/// Adds the stage functions to the module.
pub fn add(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(voxel_down, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_normals, m)?)?;
    m.add_function(wrap_pyfunction!(fpfh, m)?)?;
    m.add_function(wrap_pyfunction!(match_features, m)?)?;
    Ok(())
}
