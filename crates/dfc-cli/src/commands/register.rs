//! `dfc register SOURCE TARGET`.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dfc_core::geometry::Transform;
use dfc_core::report::{GroundTruthReport, RegistrationReport};
use dfc_core::{PointCloud, Registrar};

use crate::cli::{Cli, RegisterArgs};
use crate::output::{RegisterData, matrix_text, record};

/// Reads a ground-truth file: 16 numbers (a 4x4 matrix, row-major), any whitespace.
pub fn read_gt(path: &Path) -> Result<Transform> {
    let text = dfc_core::io::read_text(path, "a text file of 16 numbers (a 4x4 transform)")
        .with_context(|| format!("cannot read the ground-truth file {}", path.display()))?;
    let nums: Vec<f64> = text
        .split_whitespace()
        .map(|s| s.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .with_context(|| {
            format!("the ground-truth file holds something that is not a number: {}", path.display())
        })?;
    let Ok(m) = <[f64; 16]>::try_from(nums.as_slice()) else {
        bail!(
            "the ground-truth file holds {} numbers, expected 16 (a 4x4 matrix): {}",
            nums.len(),
            path.display()
        );
    };
    Ok(Transform::from_row_major(&m))
}

/// Runs the command.
pub fn run(cli: &Cli, args: &RegisterArgs) -> Result<u8> {
    let mut config = super::build_config(cli, &args.pipeline)?;
    super::apply_method(&mut config, args.method, &args.pipeline)?;
    let gt = args.gt.as_deref().map(read_gt).transpose()?;
    if let Some(out) = &args.output {
        // Before any work: an extension no writer knows would otherwise fail at the end.
        dfc_core::io::check_output_path(out)?;
    }
    if let Some(path) = &args.render {
        crate::picture::check_path(path)?;
    }
    let registrar = Registrar::new(config)?;
    let t = Instant::now();
    let (source, target) =
        rayon::join(|| dfc_core::io::read_cloud(&args.source), || dfc_core::io::read_cloud(&args.target));
    let (source, target) = (source?, target?);
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let r = registrar.register(&source, &target).with_context(|| {
        format!("cannot register {} onto {}", args.source.display(), args.target.display())
    })?;
    if let Some(out) = &args.output {
        // In f64 from the source's own coordinates: far from zero, f32 alone would lose them.
        let world: Vec<[f64; 3]> =
            source.coordinates_m().map(|p| r.target_from_source.apply_f64(p)).collect();
        let normals =
            source.normals.as_ref().map(|n| n.iter().map(|v| r.target_from_source.rotate(*v)).collect());
        let moved = PointCloud::from_f64(&world, normals).with_colors(source.colors.clone());
        dfc_core::io::write_cloud(out, &moved)?;
    }
    if let Some(out) = &args.save_correspondences {
        let c = &r.correspondences;
        let flat: Vec<f32> =
            c.source.iter().zip(&c.target).flat_map(|(s, t)| [s[0], s[1], s[2], t[0], t[1], t[2]]).collect();
        std::fs::write(out, dfc_core::io::npy::encode_npy_f32(&flat, 6))
            .with_context(|| format!("cannot write the correspondences to {}", out.display()))?;
    }
    let gt = gt.map(|g| GroundTruthReport::new(&r, &g));
    if let Some(path) = &args.render {
        let errors =
            gt.as_ref().map_or_else(String::new, |e| format!(", RE {:.2} deg, TE {:.3} m", e.re_deg, e.te_m));
        let title = format!(
            "{} onto {}: {}{errors}",
            crate::picture::file_label(&args.source),
            crate::picture::file_label(&args.target),
            crate::picture::summary(&r)
        );
        crate::picture::write(path, &source, &target, &r, title)?;
    }
    if cli.json {
        let data = RegisterData {
            registration: RegistrationReport::new(&r, Some(load_ms)),
            source: args.source.display().to_string(),
            target: args.target.display().to_string(),
            gt,
        };
        println!("{}", record("registration", &data)?);
    } else {
        println!("target_from_source (p_target = T * p_source, metres):");
        println!("{}", matrix_text(&r.target_from_source));
        let status = if r.verified {
            "verified".to_string()
        } else {
            format!("NOT verified: {}", r.reason.as_deref().unwrap_or(""))
        };
        println!(
            "{status}; method {}, {} / {} inlier correspondences ({:.1} %), fitness {:.3}, voxel {} m{}, tau {} m",
            r.method.name(),
            r.num_inliers,
            r.num_correspondences,
            100.0 * r.inlier_ratio,
            r.fitness,
            r.voxel_size_m,
            if r.voxel_auto { " (chosen from the clouds)" } else { "" },
            r.inlier_threshold_m
        );
        let tm = &r.timings;
        println!(
            "time {:.0} ms (load {:.0}, downsample {:.0}, normals {:.0}, features {:.0}, matching {:.0}, {}solver {:.1}, refine {:.0}); {} + {} points after downsampling",
            tm.total_ms,
            load_ms,
            tm.downsample_ms,
            tm.normals_ms,
            tm.features_ms,
            tm.matching_ms,
            if tm.network_ms > 0.0 {
                format!("model load {:.0}, network {:.0}, ", tm.model_load_ms, tm.network_ms)
            } else {
                String::new()
            },
            tm.solver_ms,
            tm.refine_ms,
            r.num_source_points,
            r.num_target_points
        );
        if let Some(e) = gt {
            println!("against ground truth: RE {:.3} deg, TE {:.4} m", e.re_deg, e.te_m);
        }
    }
    Ok(u8::from(!r.verified))
}
