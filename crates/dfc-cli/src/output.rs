//! Shared output helpers: the `--json` records (the schema of `dfc_core::report`, with what only
//! the CLI knows around it) and matrices as text.
//!
//! Every `--json` line is one record `{"type": ..., "data": {...}}` (JSON Lines).

use anyhow::Result;
use dfc_core::geometry::Transform;
use dfc_core::report::{GroundTruthReport, MultiwayReport, RegistrationReport};
use serde::Serialize;

/// One JSON Lines record, `{"type": kind, "data": data}`, as a line of text (no newline).
///
/// # Errors
/// If `data` cannot be serialised (it always can: the records hold plain values).
pub fn record<T: Serialize>(kind: &str, data: &T) -> Result<String> {
    #[derive(Serialize)]
    struct Record<'a, T> {
        #[serde(rename = "type")]
        kind: &'a str,
        data: &'a T,
    }
    Ok(serde_json::to_string(&Record { kind, data })?)
}

/// The data of `dfc register --json` (type `registration`): the registration's fields, the two
/// files, and `gt` with `--gt`.
#[derive(Debug, Serialize)]
pub struct RegisterData {
    /// The registration.
    #[serde(flatten)]
    pub registration: RegistrationReport,
    /// The source file, as given.
    pub source: String,
    /// The target file, as given.
    pub target: String,
    /// Against the `--gt` transform.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gt: Option<GroundTruthReport>,
}

/// The data of a `dfc eval --json` pair line (type `pair`): the pair's name and dataset, the
/// registration's fields, `success` (within the manifest's thresholds) and `gt`.
#[derive(Debug, Serialize)]
pub struct PairData {
    /// The pair's name in the manifest.
    pub name: String,
    /// Its dataset label.
    pub dataset: String,
    /// The registration.
    #[serde(flatten)]
    pub registration: RegistrationReport,
    /// Whether the errors are within the pair's thresholds.
    pub success: bool,
    /// Against the manifest's transform.
    pub gt: GroundTruthReport,
}

/// The data of a `dfc eval --json` summary line (type `summary`), per dataset and method.
#[derive(Debug, Serialize)]
pub struct SummaryData {
    /// [`dfc_core::report::SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The dataset label, or `all`.
    pub dataset: String,
    /// The method.
    pub method: String,
    /// Pairs registered.
    pub pairs: usize,
    /// Pairs within their thresholds.
    pub successes: usize,
    /// `successes / pairs`.
    pub recall: f64,
    /// Mean rotation error over the successful pairs, degrees.
    pub mean_re_deg: Option<f64>,
    /// Mean translation error over the successful pairs, metres.
    pub mean_te_m: Option<f64>,
    /// Median of `timings_ms.total`.
    pub median_time_ms: f64,
    /// Pairs called verified.
    pub verified: usize,
    /// Of the verified, the fraction right (`null` with none).
    pub verified_precision: Option<f64>,
    /// Of the right, the fraction verified (`null` with none).
    pub verified_recall: Option<f64>,
}

/// The data of `dfc solve --json` (type `solve`): the registration's fields, the
/// correspondence file, and `gt` with `--gt`.
#[derive(Debug, Serialize)]
pub struct SolveData {
    /// The registration (no clouds: `fitness`, `rmse_m`, `overlap_inlier_ratio` and
    /// `voxel_size_m` are `null`).
    #[serde(flatten)]
    pub registration: RegistrationReport,
    /// The correspondence file, as given.
    pub correspondences: String,
    /// Against the `--gt` transform.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gt: Option<GroundTruthReport>,
}

/// The data of `dfc multiway --json` (type `multiway`): the multiway result's fields, and `gt`
/// with `--gt`.
#[derive(Debug, Serialize)]
pub struct MultiwayData {
    /// The multiway registration.
    #[serde(flatten)]
    pub multiway: MultiwayReport,
    /// Against the `--gt` sequence.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gt: Option<TrajectoryData>,
}

/// A trajectory against the ground-truth one (`gt` of `dfc multiway --json`).
#[derive(Debug, Serialize)]
pub struct TrajectoryData {
    /// Absolute trajectory error, metres.
    pub ate_m: f64,
    /// The same, centimetres.
    pub ate_cm: f64,
    /// RMS rotation error, degrees.
    pub rotation_rmse_deg: f64,
    /// Largest rotation error, degrees.
    pub rotation_max_deg: f64,
}

/// A 4x4 matrix as four aligned lines.
pub fn matrix_text(t: &Transform) -> String {
    t.to_matrix()
        .iter()
        .map(|row| row.iter().map(|v| format!("{v:>13.9}")).collect::<Vec<_>>().join(" "))
        .collect::<Vec<_>>()
        .join("\n")
}
