//! `dfc solve CORRESPONDENCES`: the robust solver alone, on correspondences the user brings.

use std::time::Instant;

use anyhow::{Context, Result};
use dfc_core::Registrar;
use dfc_core::metrics::pose_error;
use serde_json::json;

use crate::cli::{Cli, PipelineArgs, SolveArgs};
use crate::output::{matrix_json, matrix_text};

/// Runs the command.
pub fn run(cli: &Cli, args: &SolveArgs) -> Result<u8> {
    let pipeline = PipelineArgs {
        preset: None,
        voxel_size_m: None,
        inlier_threshold_m: Some(args.inlier_threshold_m),
        no_refine: true,
        seed: args.seed,
        model: args.model.clone(),
        onnxruntime: None,
    };
    let mut config = super::build_config(cli, &pipeline)?;
    if let Some(m) = args.method {
        config.solver.method = m;
    }
    let gt = args.gt.as_deref().map(super::register::read_gt).transpose()?;
    let registrar = Registrar::new(config)?;
    let t = Instant::now();
    let corr = dfc_core::io::correspondences::read_correspondences(&args.correspondences)?;
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let outcome = registrar
        .solve_correspondences(&corr, args.inlier_threshold_m)
        .with_context(|| format!("cannot solve {}", args.correspondences.display()))?;
    let solver_ms = t.elapsed().as_secs_f64() * 1e3;
    let (transform, num_inliers) =
        outcome.result.as_ref().map(|r| (r.target_from_source, r.num_inliers)).with_context(|| {
            format!(
                "too few correspondences in {}: {}",
                args.correspondences.display(),
                outcome.reason.as_deref().unwrap_or("")
            )
        })?;
    let err = gt.map(|g| pose_error(&transform, &g));
    let n = corr.len();
    if cli.json {
        let mut v = json!({
            "type": "solve",
            "target_from_source": matrix_json(&transform),
            "verified": outcome.verified,
            "reason": outcome.reason,
            "method": registrar.config().solver.method.name(),
            "num_correspondences": n,
            "num_inliers": num_inliers,
            "inlier_ratio": num_inliers as f64 / n as f64,
            "inlier_threshold_m": args.inlier_threshold_m,
            "timings_ms": {"load": load_ms, "solver": solver_ms},
        });
        if let Some(e) = err {
            v["gt"] = json!({"re_deg": e.rotation_deg, "te_m": e.translation_m});
        }
        println!("{v}");
    } else {
        println!("target_from_source (p_target = T * p_source, metres):");
        println!("{}", matrix_text(&transform));
        let status = if outcome.verified {
            "verified".to_string()
        } else {
            format!("NOT verified: {}", outcome.reason.as_deref().unwrap_or(""))
        };
        println!(
            "{status}; {num_inliers} / {n} inliers within {} m; solver {solver_ms:.2} ms",
            args.inlier_threshold_m
        );
        if let Some(e) = err {
            println!("against ground truth: RE {:.3} deg, TE {:.4} m", e.rotation_deg, e.translation_m);
        }
    }
    Ok(u8::from(!outcome.verified)) // 0: verified, 1: no reliable transform
}
