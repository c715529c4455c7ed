//! `dfc refine SOURCE TARGET --init T.txt`: local registration from a pose you have (ICP,
//! point-to-plane ICP or generalized ICP), the pose measured as `dfc evaluate` measures it.
//!
//! Doc comments on the arguments are the `--help` text, so Markdown backticks stay out of them.
#![allow(clippy::doc_markdown)]

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use dfc_core::PointCloud;
use dfc_core::local::{RefineMethod, RefineParams, refine};
use dfc_core::report::RefineReport;
use serde::Serialize;

use crate::cli::Cli;
use crate::output::{matrix_text, record};

/// `dfc refine`.
#[derive(Debug, Args)]
pub struct RefineArgs {
    /// The cloud to move (.ply, .pcd, .xyz, .txt, .npy, .bin (KITTI velodyne), .las, .laz).
    pub source: PathBuf,
    /// The fixed cloud.
    pub target: PathBuf,
    /// The initial target_from_source: a text file of 16 numbers, a 4x4 matrix row-major (4
    /// lines of 4, as gt.txt; numpy.savetxt writes one).
    #[arg(long, value_name = "T.txt")]
    pub init: PathBuf,
    /// Error metric: point-to-plane (the default), point-to-point, or gicp (generalized ICP,
    /// plane-to-plane).
    #[arg(long, value_name = "NAME", default_value = "point-to-plane", value_parser = method)]
    pub method: RefineMethod,
    /// Points farther apart are not paired, metres; also the threshold of the reported fitness
    /// (default: 2 x the voxel size dfc register would choose, its inlier threshold; with
    /// --voxel-size-m, 2 x that).
    #[arg(long, allow_negative_numbers = true, value_name = "METRES")]
    pub threshold_m: Option<f64>,
    /// Most iterations.
    #[arg(long, allow_negative_numbers = true, value_name = "N", default_value_t = RefineParams::default().max_iterations)]
    pub max_iterations: usize,
    /// Downsample both clouds first to one point per voxel of this size, metres (default: the
    /// clouds as given).
    #[arg(long, allow_negative_numbers = true, value_name = "METRES")]
    pub voxel_size_m: Option<f64>,
    /// Nearest neighbours of each point for the normals (point-to-plane) and covariances (gicp).
    #[arg(long, allow_negative_numbers = true, value_name = "K", default_value_t = RefineParams::default().num_neighbors)]
    pub neighbors: usize,
    /// Write the source, moved by the refined pose into the target frame, to this file: PLY or
    /// PCD by the extension (.ply, .pcd), normals rotated and colours kept.
    #[arg(long, value_name = "ALIGNED.ply|.pcd")]
    pub output: Option<PathBuf>,
}

/// A `--method` value ([`RefineMethod`]'s `FromStr`: `point-to-plane` or `point_to_plane`).
fn method(s: &str) -> Result<RefineMethod, dfc_core::Error> {
    s.trim().parse()
}

/// The data of `dfc refine --json` (type `refinement`): the refinement's fields and the files.
#[derive(Debug, Serialize)]
struct RefineData {
    #[serde(flatten)]
    refinement: RefineReport,
    source: String,
    target: String,
    init: String,
}

/// The source's points moved by `t` (in f64 from its own coordinates, normals rotated, colours
/// kept).
fn moved(source: &PointCloud, t: &dfc_core::Transform) -> PointCloud {
    let world: Vec<[f64; 3]> = source.coordinates_m().map(|p| t.apply_f64(p)).collect();
    let normals = source.normals.as_ref().map(|n| n.iter().map(|v| t.rotate(*v)).collect());
    PointCloud::from_f64(&world, normals).with_colors(source.colors.clone())
}

/// Runs the command: exit code 0 when it converged, 1 when not (the pose reached is printed).
pub fn run(cli: &Cli, args: &RefineArgs) -> Result<u8> {
    if let Some(c) = &cli.config {
        bail!("dfc refine takes its settings as flags, not from a config file (--config {})", c.display());
    }
    let params = RefineParams {
        method: args.method,
        threshold_m: args.threshold_m,
        max_iterations: args.max_iterations,
        voxel_size_m: args.voxel_size_m,
        num_neighbors: args.neighbors,
        ..RefineParams::default()
    };
    params.validate().map_err(|e| anyhow::anyhow!("{e} (see dfc refine --help)"))?;
    if let Some(out) = &args.output {
        // Before any work: an extension no writer knows would otherwise fail at the end.
        dfc_core::io::check_output_path(out)?;
    }
    let init = dfc_core::io::transform::read_transform(&args.init)?;
    let t = Instant::now();
    let (source, target) =
        rayon::join(|| dfc_core::io::read_cloud(&args.source), || dfc_core::io::read_cloud(&args.target));
    let (source, target) = (source?, target?);
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let r = refine(&source, &target, &init, &params)
        .with_context(|| format!("cannot refine {} onto {}", args.source.display(), args.target.display()))?;
    if let Some(out) = &args.output {
        dfc_core::io::write_cloud(out, &moved(&source, &r.target_from_source))?;
    }
    if cli.json {
        let data = RefineData {
            refinement: RefineReport::new(&r, Some(load_ms)),
            source: args.source.display().to_string(),
            target: args.target.display().to_string(),
            init: args.init.display().to_string(),
        };
        println!("{}", record("refinement", &data)?);
    } else {
        let e = &r.evaluation;
        println!("target_from_source (p_target = T * p_source, metres):");
        println!("{}", matrix_text(&r.target_from_source));
        println!(
            "{} after {} iterations ({}); fitness {:.4} ({} of {} source points within {} m{}), inlier RMSE {:.4} m",
            if r.converged { "converged" } else { "NOT converged" },
            r.iterations,
            r.method,
            e.fitness,
            e.num_correspondences,
            e.num_source_points,
            r.threshold_m,
            if r.threshold_auto { ", chosen from the clouds" } else { "" },
            e.inlier_rmse_m
        );
        // How far it moved, the translation about the working origin (as TE is measured).
        let moved_by = dfc_core::metrics::pose_error(
            &r.target_from_source.relative_to(r.origin_m),
            &r.init_target_from_source.relative_to(r.origin_m),
        );
        let tm = &r.timings;
        println!(
            "moved {:.3} deg, {:.4} m from the initial pose; time {:.0} ms (load {load_ms:.0}, downsample {:.0}, normals {:.0}, refine {:.0}, evaluate {:.0})",
            moved_by.rotation_deg,
            moved_by.translation_m,
            tm.total_ms,
            tm.downsample_ms,
            tm.normals_ms,
            tm.refine_ms,
            tm.evaluate_ms
        );
    }
    Ok(u8::from(!r.converged))
}
