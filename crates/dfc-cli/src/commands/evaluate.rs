//! `dfc evaluate SOURCE TARGET --transform T.txt --threshold-m X`: how well a pose aligns two
//! clouds (fitness, inlier RMSE, correspondences, the 6x6 information matrix), with Open3D's
//! definitions (`evaluate_registration`, `get_information_matrix_from_point_clouds`).
//!
//! Doc comments on the arguments are the `--help` text, so Markdown backticks stay out of them.
#![allow(clippy::doc_markdown)]

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use dfc_core::local::evaluate;
use dfc_core::report::EvaluationReport;
use serde::Serialize;

use crate::cli::Cli;
use crate::output::record;

/// `dfc evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The cloud the transform moves (.ply, .pcd, .xyz, .txt, .npy, .bin (KITTI velodyne), .las, .laz).
    pub source: PathBuf,
    /// The fixed cloud.
    pub target: PathBuf,
    /// The target_from_source to measure: a text file of 16 numbers, a 4x4 matrix row-major.
    #[arg(long, value_name = "T.txt")]
    pub transform: PathBuf,
    /// A moved source point is paired with its nearest target point when closer than this, metres.
    #[arg(long, allow_negative_numbers = true, value_name = "METRES")]
    pub threshold_m: f64,
}

/// The data of `dfc evaluate --json` (type `evaluation`): the evaluation's fields and the files.
#[derive(Debug, Serialize)]
struct EvaluateData {
    #[serde(flatten)]
    evaluation: EvaluationReport,
    source: String,
    target: String,
    transform: String,
}

/// Runs the command (exit code 0 whatever the fitness: it is a measurement).
pub fn run(cli: &Cli, args: &EvaluateArgs) -> Result<u8> {
    if let Some(c) = &cli.config {
        bail!("dfc evaluate takes no config file (--config {})", c.display());
    }
    if !(args.threshold_m.is_finite() && args.threshold_m > 0.0) {
        bail!("--threshold-m must be a positive number of metres, got {}", args.threshold_m);
    }
    let t = dfc_core::io::transform::read_transform(&args.transform)?;
    let (source, target) =
        rayon::join(|| dfc_core::io::read_cloud(&args.source), || dfc_core::io::read_cloud(&args.target));
    let (source, target) = (source?, target?);
    let e = evaluate(&source, &target, &t, args.threshold_m).with_context(|| {
        format!("cannot evaluate {} against {}", args.source.display(), args.target.display())
    })?;
    if cli.json {
        let data = EvaluateData {
            evaluation: EvaluationReport::new(&e),
            source: args.source.display().to_string(),
            target: args.target.display().to_string(),
            transform: args.transform.display().to_string(),
        };
        println!("{}", record("evaluation", &data)?);
    } else {
        println!(
            "fitness {:.6} ({} of {} source points within {} m of the target), inlier RMSE {:.6} m",
            e.fitness, e.num_correspondences, e.num_source_points, e.threshold_m, e.inlier_rmse_m
        );
        println!("information matrix (6x6, twists [omega; v], about the clouds' origin):");
        for row in &e.information {
            println!("{}", row.iter().map(|v| format!("{v:>14.6}")).collect::<Vec<_>>().join(" "));
        }
    }
    Ok(0)
}
