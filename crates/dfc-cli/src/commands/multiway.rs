//! `dfc multiway CLOUD...`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dfc_core::io::sequence::{FragmentSpec, format_sequence_tsv, read_sequence_tsv};
use dfc_core::metrics::trajectory_error;
use dfc_core::multiway::{EdgeStatus, register_multiway};
use dfc_core::report::MultiwayReport;
use dfc_core::{PointCloud, Registrar};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use crate::cli::{Cli, MultiwayArgs};
use crate::output::{MultiwayData, TrajectoryData, record};

fn stem(path: &Path) -> String {
    path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned())
}

/// Runs the command.
pub fn run(cli: &Cli, args: &MultiwayArgs) -> Result<u8> {
    let mut config = super::build_config(cli, &args.pipeline)?;
    super::apply_method(&mut config, args.method, &args.pipeline)?;
    let gt = args.gt.as_deref().map(read_sequence_tsv).transpose()?;
    if let Some(out) = &args.map_out {
        dfc_core::io::check_output_path(out)?;
    }
    let (paths, names): (Vec<PathBuf>, Vec<String>) = match (&gt, args.clouds.is_empty()) {
        (Some(seq), true) => {
            (seq.iter().map(|f| f.cloud.clone()).collect(), seq.iter().map(|f| f.name.clone()).collect())
        }
        (None, true) => bail!("give the fragments (two or more clouds), or a sequence with --gt"),
        (_, false) => (args.clouds.clone(), args.clouds.iter().map(|p| stem(p)).collect()),
    };
    if paths.len() < 2 {
        bail!("multiway registration needs at least two clouds, got {}", paths.len());
    }
    if let Some(seq) = &gt
        && seq.len() != paths.len()
    {
        bail!(
            "the ground-truth sequence {} has {} fragments, but {} clouds were given",
            args.gt.as_deref().unwrap_or(Path::new("")).display(),
            seq.len(),
            paths.len()
        );
    }
    let registrar = Registrar::new(config)?;
    let t = Instant::now();
    let clouds: Vec<PointCloud> = paths
        .par_iter()
        .map(|p| {
            dfc_core::io::read_cloud(p).with_context(|| format!("cannot read the fragment {}", p.display()))
        })
        .collect::<Result<_>>()?;
    let load_ms = t.elapsed().as_secs_f64() * 1e3;

    let pairs = paths.len() * (paths.len() - 1) / 2;
    let bar = ProgressBar::new(pairs as u64);
    if cli.json {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("dfc multiway [{bar:30}] {pos}/{len} pairs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let m = register_multiway(&registrar, &clouds, &names, &|done, _| {
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();

    let fragments: Vec<FragmentSpec> = paths
        .iter()
        .zip(&names)
        .zip(&m.world_from_fragment)
        .map(|((p, n), t)| FragmentSpec { name: n.clone(), cloud: p.clone(), world_from_fragment: *t })
        .collect();
    if let Some(out) = &args.poses_out {
        let base = out.parent().filter(|b| !b.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let base = std::fs::canonicalize(base).unwrap_or_else(|_| base.to_path_buf());
        let absolute: Vec<FragmentSpec> = fragments
            .iter()
            .map(|f| FragmentSpec {
                cloud: std::fs::canonicalize(&f.cloud).unwrap_or_else(|_| f.cloud.clone()),
                ..f.clone()
            })
            .collect();
        std::fs::write(out, format_sequence_tsv(&absolute, &base))
            .with_context(|| format!("cannot write the poses to {}", out.display()))?;
    }
    if let Some(out) = &args.map_out {
        // In f64 from each fragment's own coordinates (far from zero, f32 alone would lose them).
        let points: Vec<[f64; 3]> = clouds
            .iter()
            .zip(&m.world_from_fragment)
            .zip(&m.registered)
            .filter(|(_, ok)| **ok)
            .flat_map(|((c, t), _)| c.coordinates_m().map(move |p| t.apply_f64(p)))
            .collect();
        // Colours are kept when every fragment in the map has them.
        let kept: Vec<&PointCloud> =
            clouds.iter().zip(&m.registered).filter(|(_, ok)| **ok).map(|(c, _)| c).collect();
        let colors =
            kept.iter().map(|c| c.colors.as_deref()).collect::<Option<Vec<_>>>().map(|all| all.concat());
        let map = PointCloud::from_f64(&points, None).with_colors(colors);
        let map = dfc_core::geometry::voxel_down(&map, m.voxel_size_m)?;
        dfc_core::io::write_cloud(out, &map)?;
    }

    let error = gt.as_ref().and_then(|seq| {
        let truth: Vec<_> = seq.iter().map(|f| f.world_from_fragment).collect();
        trajectory_error(&m.world_from_fragment, &truth)
    });
    let count = |s: EdgeStatus| m.edges.iter().filter(|e| e.status == s).count();
    let unregistered: Vec<&str> =
        names.iter().zip(&m.registered).filter(|(_, ok)| !**ok).map(|(n, _)| n.as_str()).collect();
    if cli.json {
        let clouds: Vec<String> = fragments.iter().map(|f| f.cloud.display().to_string()).collect();
        let data = MultiwayData {
            multiway: MultiwayReport::new(&m, &names, Some(&clouds), Some(load_ms)),
            gt: error.map(|e| TrajectoryData {
                ate_m: e.ate_m,
                ate_cm: 100.0 * e.ate_m,
                rotation_rmse_deg: e.rotation_rmse_deg,
                rotation_max_deg: e.rotation_max_deg,
            }),
        };
        println!("{}", record("multiway", &data)?);
    } else {
        println!("world_from_fragment per fragment (translation, metres):");
        for (f, (ok, guess)) in fragments.iter().zip(m.registered.iter().zip(&m.guessed)) {
            let t = f.world_from_fragment.translation;
            let state = match (ok, guess) {
                (true, _) => "",
                (false, true) => "  NOT registered (pose guessed from an untrusted pair)",
                (false, false) => "  NOT registered (no pair reaches it)",
            };
            println!("  {:<24} {:>9.4} {:>9.4} {:>9.4}{state}", f.name, t[0], t[1], t[2]);
        }
        println!(
            "{} pairs: {} verified, {} dropped as inconsistent, {} pruned by the pose graph, {} kept; voxel {} m, tau {} m",
            m.edges.len(),
            m.edges.iter().filter(|e| e.verified).count(),
            count(EdgeStatus::Inconsistent),
            count(EdgeStatus::Pruned),
            count(EdgeStatus::Kept),
            m.voxel_size_m,
            m.inlier_threshold_m
        );
        println!(
            "time {:.0} ms (load {:.0}, describe {:.0}, pairwise {:.0}, pose graph {:.1} (optimisation {:.1}), refine {:.0})",
            m.timings.total_ms + load_ms,
            load_ms,
            m.timings.describe_ms,
            m.timings.pairwise_ms,
            m.timings.graph_ms,
            m.timings.optimize_ms,
            m.timings.refine_ms
        );
        if let Some(e) = error {
            println!(
                "against ground truth: ATE {:.2} cm, rotation RMSE {:.3} deg (max {:.3})",
                100.0 * e.ate_m,
                e.rotation_rmse_deg,
                e.rotation_max_deg
            );
        }
        if !unregistered.is_empty() {
            eprintln!("dfc: not connected to {} by trusted pairs: {}", names[0], unregistered.join(", "));
        }
    }
    Ok(u8::from(!unregistered.is_empty()))
}
