//! `dfc solve CORRESPONDENCES`: the robust solver alone, on correspondences the user brings.

use std::time::Instant;

use anyhow::{Context, Result, bail};
use dfc_core::Registrar;
use dfc_core::report::{GroundTruthReport, RegistrationReport};

use crate::cli::{Cli, PipelineArgs, SolveArgs};
use crate::output::{SolveData, matrix_text, record};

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
    super::apply_method(&mut config, args.method, &pipeline)?;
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
    if outcome.result.is_none() {
        bail!(
            "too few correspondences in {}: {}",
            args.correspondences.display(),
            outcome.reason.as_deref().unwrap_or("")
        );
    }
    let r = registrar.registration_of(outcome, corr, args.inlier_threshold_m, solver_ms);
    let gt = gt.map(|g| GroundTruthReport::new(&r, &g));
    let (num_inliers, n) = (r.num_inliers, r.num_correspondences);
    if cli.json {
        let data = SolveData {
            registration: RegistrationReport::new(&r, Some(load_ms)),
            correspondences: args.correspondences.display().to_string(),
            gt,
        };
        println!("{}", record("solve", &data)?);
    } else {
        println!("target_from_source (p_target = T * p_source, metres):");
        println!("{}", matrix_text(&r.target_from_source));
        let status = if r.verified {
            "verified".to_string()
        } else {
            format!("NOT verified: {}", r.reason.as_deref().unwrap_or(""))
        };
        println!(
            "{status}; {num_inliers} / {n} inliers within {} m; solver {solver_ms:.2} ms",
            args.inlier_threshold_m
        );
        if let Some(e) = gt {
            println!("against ground truth: RE {:.3} deg, TE {:.4} m", e.re_deg, e.te_m);
        }
    }
    Ok(u8::from(!r.verified)) // 0: verified, 1: no reliable transform
}
