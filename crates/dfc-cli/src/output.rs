//! Shared output helpers: the JSON form of a registration, matrices, timings.

use dfc_core::Registration;
use dfc_core::geometry::Transform;
use serde_json::{Value, json};

/// A transform as an array of 4 rows of 4 numbers.
pub fn matrix_json(t: &Transform) -> Value {
    json!(t.to_matrix())
}

/// Per-stage times, milliseconds, rounded to microseconds.
pub fn timings_json(r: &Registration, load_ms: f64) -> Value {
    let t = &r.timings;
    let round = |v: f64| (v * 1000.0).round() / 1000.0;
    json!({
        "load": round(load_ms),
        "downsample": round(t.downsample_ms),
        "normals": round(t.normals_ms),
        "features": round(t.features_ms),
        "matching": round(t.matching_ms),
        "network": round(t.network_ms),
        "model_load": round(t.model_load_ms),
        "solver": round(t.solver_ms),
        "refine": round(t.refine_ms),
        "total": round(t.total_ms),
    })
}

/// The fields every registration reports, as a JSON object.
pub fn registration_json(r: &Registration, load_ms: f64) -> serde_json::Map<String, Value> {
    let v = json!({
        "target_from_source": matrix_json(&r.target_from_source),
        "verified": r.verified,
        "reason": r.reason,
        "method": r.method.name(),
        "fitness": r.fitness,
        "rmse_m": r.rmse_m,
        "num_correspondences": r.num_correspondences,
        "num_inliers": r.num_inliers,
        "runner_up_inliers": r.runner_up_inliers,
        "overlap_inlier_ratio": r.overlap_inlier_ratio,
        "inlier_ratio": r.inlier_ratio,
        "voxel_size_m": r.voxel_size_m,
        "voxel_auto": r.voxel_auto,
        "inlier_threshold_m": r.inlier_threshold_m,
        "num_source_points": r.num_source_points,
        "num_target_points": r.num_target_points,
        "icp_iterations": r.icp_iterations,
        "timings_ms": timings_json(r, load_ms),
    });
    match v {
        Value::Object(m) => m,
        _ => serde_json::Map::new(),
    }
}

/// A 4x4 matrix as four aligned lines.
pub fn matrix_text(t: &Transform) -> String {
    t.to_matrix()
        .iter()
        .map(|row| row.iter().map(|v| format!("{v:>13.9}")).collect::<Vec<_>>().join(" "))
        .collect::<Vec<_>>()
        .join("\n")
}
