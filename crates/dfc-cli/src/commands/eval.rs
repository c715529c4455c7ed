//! `dfc eval MANIFEST`: every pair, every method, per-pair lines and per-dataset summaries.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::time::Instant;

use anyhow::{Context, Result};
use dfc_core::io::manifest::{PairSpec, read_manifest};
use dfc_core::metrics::{PoseError, summarize};
use dfc_core::report::{GroundTruthReport, RegistrationReport, SCHEMA_VERSION};
use dfc_core::{PointCloud, Registrar};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::cli::{Cli, EvalArgs};
use crate::output::{PairData, SummaryData, record};

struct Outcome {
    dataset: String,
    method: String,
    error: PoseError,
    success: bool,
    verified: bool,
    time_ms: f64,
}

/// Of the answers called verified, the fraction that are right (precision; NaN with none), and
/// of the right answers, the fraction called verified (recall; NaN with none).
fn verified_precision_recall(os: &[&Outcome]) -> (usize, f64, f64) {
    let verified = os.iter().filter(|o| o.verified).count();
    let right = os.iter().filter(|o| o.success).count();
    let both = os.iter().filter(|o| o.verified && o.success).count();
    let ratio = |a: usize, b: usize| if b == 0 { f64::NAN } else { a as f64 / b as f64 };
    (verified, ratio(both, verified), ratio(both, right))
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn load_pair(p: &PairSpec) -> Result<(PointCloud, PointCloud)> {
    let (s, t) = rayon::join(|| dfc_core::io::read_cloud(&p.source), || dfc_core::io::read_cloud(&p.target));
    Ok((s.with_context(|| format!("pair {}", p.name))?, t.with_context(|| format!("pair {}", p.name))?))
}

/// Runs the command.
pub fn run(cli: &Cli, args: &EvalArgs) -> Result<u8> {
    let methods: Vec<_> = args.methods.iter().flatten().map(|&m| (m.name().to_string(), m)).collect();
    if methods.is_empty() {
        anyhow::bail!("--methods names no method (expected a comma-separated list such as sc2,geometric)");
    }
    if let Some(model) = &args.pipeline.model
        && !methods.iter().any(|(_, m)| *m == dfc_core::Method::Dfc)
    {
        anyhow::bail!("--model {} is for method dfc: add dfc to --methods", model.display());
    }
    let base = super::build_config(cli, &args.pipeline)?;
    let mut pairs = read_manifest(&args.manifest, args.fragments.as_deref())?;
    if pairs.is_empty() {
        anyhow::bail!("the manifest holds no pairs: {}", args.manifest.display());
    }
    if !args.datasets.is_empty() {
        pairs.retain(|p| args.datasets.iter().any(|d| d == &p.dataset));
        if pairs.is_empty() {
            anyhow::bail!(
                "no pair of the manifest is in --datasets {}: {}",
                args.datasets.join(","),
                args.manifest.display()
            );
        }
    }
    let is_gt_log = args.manifest.extension().is_some_and(|e| e == "log")
        || (args.manifest.is_dir() && !args.manifest.join("pairs.tsv").is_file());
    let missing: Vec<String> = if is_gt_log {
        pairs.iter().filter(|p| !p.source.is_file() || !p.target.is_file()).map(|p| p.name.clone()).collect()
    } else {
        Vec::new()
    };
    if !missing.is_empty() {
        eprintln!(
            "dfc: skipping {} gt.log pairs whose fragments are missing (first: {})",
            missing.len(),
            missing[0]
        );
        pairs.retain(|p| !missing.contains(&p.name));
        if pairs.is_empty() {
            anyhow::bail!(
                "every fragment pair of the gt.log is missing (first: {}); give their folder with --fragments: {}",
                missing[0],
                args.manifest.display()
            );
        }
    }
    if let Some(n) = args.limit {
        pairs.truncate(n);
    }
    if let Some(dir) = &args.render_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the picture folder {}", dir.display()))?;
    }
    let total = (pairs.len() * methods.len()) as u64;
    let bar = ProgressBar::with_draw_target(
        Some(total),
        if std::io::stderr().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} pairs x methods, {elapsed} elapsed, ~{eta} left {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut outcomes: Vec<Outcome> = Vec::new();
    if !cli.json {
        println!(
            "{:<28} {:<10} {:<10} {:>7} {:>9} {:>9} {:>9} {:>14}",
            "pair", "dataset", "method", "result", "RE (deg)", "TE (m)", "time (ms)", "inliers"
        );
    }
    for p in &pairs {
        bar.set_message(p.name.clone());
        let t = Instant::now();
        let (source, target) = load_pair(p)?;
        let load_ms = t.elapsed().as_secs_f64() * 1e3;
        for (name, method) in &methods {
            let mut config = base.clone();
            config.solver.method = *method;
            if args.pipeline.voxel_size_m.is_none() {
                config.preprocess.voxel_size_m = Some(p.voxel_m);
                if args.pipeline.inlier_threshold_m.is_none() {
                    config.verify.inlier_threshold_m = None;
                }
            }
            let r = Registrar::new(config)?
                .register(&source, &target)
                .with_context(|| format!("pair {}", p.name))?;
            // RE, TE, and how many of the correspondences the ground truth supports (the front
            // end's quality).
            let gt = GroundTruthReport::new(&r, &p.target_from_source);
            let e = PoseError { rotation_deg: gt.re_deg, translation_m: gt.te_m };
            let success = e.success(p.re_max_deg, p.te_max_m);
            let time_ms = r.timings.total_ms;
            if let Some(dir) = &args.render_dir {
                let title = format!(
                    "{} ({}): {}, {}, RE {:.2} deg, TE {:.3} m",
                    p.name,
                    p.dataset,
                    crate::picture::summary(&r),
                    if success { "a success" } else { "a failure" },
                    e.rotation_deg,
                    e.translation_m
                );
                let path = crate::picture::pair_path(dir, &p.name, name);
                crate::picture::write(&path, &source, &target, &r, title)?;
            }
            if cli.json {
                let data = PairData {
                    name: p.name.clone(),
                    dataset: p.dataset.clone(),
                    registration: RegistrationReport::new(&r, Some(load_ms)),
                    success,
                    gt,
                };
                let line = record("pair", &data)?;
                bar.suspend(|| println!("{line}"));
            } else {
                let result = match (success, r.verified) {
                    (true, true) => "ok",
                    (true, false) => "ok?",
                    (false, true) => "WRONG",
                    (false, false) => "fail",
                };
                bar.suspend(|| {
                    println!(
                        "{:<28} {:<10} {:<10} {:>7} {:>9.3} {:>9.4} {:>9.1} {:>14}",
                        p.name,
                        p.dataset,
                        name,
                        result,
                        e.rotation_deg,
                        e.translation_m,
                        time_ms,
                        format!("{}/{}", r.num_inliers, r.num_correspondences)
                    );
                });
            }
            outcomes.push(Outcome {
                dataset: p.dataset.clone(),
                method: name.clone(),
                error: e,
                success,
                verified: r.verified,
                time_ms,
            });
            bar.inc(1);
        }
    }
    bar.finish_and_clear();

    // Summaries per (dataset, method), then per method over all datasets.
    let mut groups: BTreeMap<(String, String), Vec<&Outcome>> = BTreeMap::new();
    for o in &outcomes {
        groups.entry((o.dataset.clone(), o.method.clone())).or_default().push(o);
        groups.entry(("all".to_string(), o.method.clone())).or_default().push(o);
    }
    if !cli.json {
        println!();
        println!(
            "{:<10} {:<10} {:>6} {:>8} {:>13} {:>11} {:>17} {:>9} {:>10} {:>10}",
            "dataset",
            "method",
            "pairs",
            "recall",
            "mean RE (deg)",
            "mean TE (m)",
            "median time (ms)",
            "verified",
            "precision",
            "v. recall"
        );
    }
    for ((dataset, method), os) in &groups {
        let s = summarize(&os.iter().map(|o| (o.error, o.success)).collect::<Vec<_>>());
        let med = median(os.iter().map(|o| o.time_ms).collect());
        let (verified, precision, recall) = verified_precision_recall(os);
        if cli.json {
            let data = SummaryData {
                schema_version: SCHEMA_VERSION,
                dataset: dataset.clone(),
                method: method.clone(),
                pairs: s.pairs,
                successes: s.successes,
                recall: s.recall,
                mean_re_deg: s.mean_re_deg,
                mean_te_m: s.mean_te_m,
                median_time_ms: med,
                verified,
                verified_precision: Some(precision).filter(|v| v.is_finite()),
                verified_recall: Some(recall).filter(|v| v.is_finite()),
            };
            println!("{}", record("summary", &data)?);
        } else {
            let opt = |v: Option<f64>, d: usize| v.map_or_else(|| "-".to_string(), |x| format!("{x:.d$}"));
            println!(
                "{:<10} {:<10} {:>6} {:>7.1}% {:>13} {:>11} {:>17.1} {:>9} {:>10} {:>10}",
                dataset,
                method,
                s.pairs,
                100.0 * s.recall,
                opt(s.mean_re_deg, 3),
                opt(s.mean_te_m, 4),
                med,
                verified,
                opt(Some(precision).filter(|v| v.is_finite()), 3),
                opt(Some(recall).filter(|v| v.is_finite()), 3)
            );
        }
    }
    Ok(0)
}
