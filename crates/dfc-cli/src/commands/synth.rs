//! `dfc synth`: synthetic pairs with ground truth, multiway sequences of fragments with exact
//! poses (`--sequence`), lower-overlap pairs cropped from real ones (`--from-real`), and the
//! realism statistics of a manifest.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dfc_synth::crop::{CropEvent, CropOptions, parse_dataset_crops, write_from_real};
use dfc_synth::sequence::{SequenceEvent, SequenceOptions, write_sequence};
use dfc_synth::stats::pair_stats;
use dfc_synth::{Kind, SynthOptions, parse_overlap, write_dataset};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::{Cli, SynthArgs};

/// Runs `dfc synth`; returns the exit code.
pub fn run(cli: &Cli, args: &SynthArgs) -> Result<u8> {
    if let Some(manifest) = &args.stats {
        return stats(cli, manifest);
    }
    if let Some(manifest) = &args.from_real {
        return from_real(cli, args, manifest);
    }
    let kind: Kind = args.kind.parse()?;
    // clap's `requires` is skipped when the required flag conflicts with one that is present
    // (clap-rs/clap#4520: `--pairs`), so it is checked here as well.
    if args.frames_per_fragment.is_some() && args.sequence.is_none() {
        bail!("--frames-per-fragment needs --sequence N");
    }
    if let Some(fragments) = args.sequence {
        if kind != Kind::Indoor {
            bail!("--sequence needs --kind indoor (got --kind {})", kind.name());
        }
        return sequence(cli, args, fragments);
    }
    let mut options = SynthOptions::new(kind, args.seed);
    if let Some(o) = &args.overlap {
        options.overlap = Some(parse_overlap(o)?);
    }
    options.noise = !args.noiseless;
    options.validate()?;
    let pairs = args.pairs.context("--pairs N is required")?;
    if pairs == 0 {
        bail!("--pairs must be at least 1");
    }
    let out = args.out.as_deref().context("--out DIR is required")?;
    let bar = ProgressBar::new(pairs as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} pairs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("dfc synth {}", kind.name()));
    let start = Instant::now();
    let specs = write_dataset(&options, pairs, out, &|_| bar.inc(1))
        .with_context(|| format!("cannot generate the pairs in {}", out.display()))?;
    bar.finish_and_clear();
    let mut by_dataset: BTreeMap<&str, usize> = BTreeMap::new();
    for s in &specs {
        *by_dataset.entry(s.dataset.as_str()).or_default() += 1;
    }
    let secs = start.elapsed().as_secs_f64();
    if cli.json {
        let counts: serde_json::Map<String, serde_json::Value> =
            by_dataset.iter().map(|(k, v)| ((*k).to_string(), (*v).into())).collect();
        let msg = serde_json::json!({"type": "synth", "data": {
            "kind": kind.name(), "pairs": specs.len(), "datasets": counts, "seed": args.seed,
            "manifest": out.join("pairs.tsv"), "seconds": secs}});
        println!("{msg}");
    } else {
        let counts: Vec<String> = by_dataset.iter().map(|(k, v)| format!("{k}: {v}")).collect();
        println!(
            "wrote {} pairs ({}) to {} in {secs:.1} s",
            specs.len(),
            counts.join(", "),
            out.join("pairs.tsv").display()
        );
    }
    Ok(0)
}

/// `dfc synth --kind indoor --sequence N --out DIR`.
fn sequence(cli: &Cli, args: &SynthArgs, fragments: usize) -> Result<u8> {
    let mut options = SequenceOptions::new(fragments, args.seed);
    if let Some(k) = args.frames_per_fragment {
        options.frames_per_fragment = k;
    }
    options.noise = !args.noiseless;
    options.validate()?;
    let out = args.out.as_deref().context("--out DIR is required")?;
    let bar = ProgressBar::new(fragments as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} fragments, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix("dfc synth sequence");
    let start = Instant::now();
    let json = cli.json;
    let seq = write_sequence(&options, out, &|event| match event {
        SequenceEvent::Fragment { index, .. } => bar.set_position(index as u64 + 1),
        SequenceEvent::Rejected { attempt, reason } => {
            bar.set_position(0);
            if !json {
                bar.println(format!("scene {attempt} rejected: {reason}; trying another"));
            }
        }
        SequenceEvent::Overlaps => bar.set_message("overlaps"),
    })
    .with_context(|| format!("cannot generate the sequence in {}", out.display()))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let count = |lo: f64, hi: f64, loops_only: bool| {
        seq.overlaps
            .iter()
            .filter(|o| o.overlap >= lo && o.overlap < hi && (!loops_only || o.j > o.i + 1))
            .count()
    };
    let (high, low, high_loops, low_loops) =
        (count(0.3, 2.0, false), count(0.1, 0.3, false), count(0.3, 2.0, true), count(0.1, 0.3, true));
    let odometry_min =
        seq.overlaps.iter().filter(|o| o.j == o.i + 1).map(|o| o.overlap).fold(f64::INFINITY, f64::min);
    let mut points: Vec<f64> = seq.fragments.iter().map(|f| f.points_at_voxel as f64).collect();
    let points_median = median(&mut points);
    let (points_min, points_max) = (points[0], points[points.len() - 1]);
    if json {
        let msg = serde_json::json!({"type": "synth", "data": {
            "kind": Kind::Indoor.name(), "sequence": seq.fragments.len(), "frames_per_fragment": options.frames_per_fragment,
            "seed": args.seed, "rejected_scenes": seq.rejected_scenes,
            "points_at_5cm": {"min": points_min, "median": points_median, "max": points_max},
            "pairs": seq.overlaps.len(), "pairs_above_0_3": high, "pairs_0_1_to_0_3": low,
            "loop_closures_above_0_3": high_loops, "loop_closures_0_1_to_0_3": low_loops,
            "odometry_min_overlap": odometry_min,
            "manifest": out.join("sequence.tsv"), "overlaps": out.join("overlaps.tsv"), "seconds": secs}});
        println!("{msg}");
    } else {
        println!(
            "wrote {} fragments ({points_min:.0} / {points_median:.0} / {points_max:.0} points min / median / max at 5 cm) to {} in {secs:.1} s",
            seq.fragments.len(),
            out.join("sequence.tsv").display()
        );
        println!(
            "pair overlaps ({}): {high} above 0.3 ({high_loops} of them loop closures, i.e. not consecutive), {low} in 0.1-0.3 ({low_loops} loop closures); consecutive fragments at least {odometry_min:.3}",
            out.join("overlaps.tsv").display()
        );
    }
    Ok(0)
}

/// `dfc synth --from-real MANIFEST --out DIR`.
fn from_real(cli: &Cli, args: &SynthArgs, manifest: &Path) -> Result<u8> {
    let out = args.out.as_deref().context("--out DIR is required")?;
    let options = CropOptions {
        seed: args.seed,
        crops_per_pair: args.crops_per_pair,
        dataset_crops: args
            .dataset_crops
            .as_deref()
            .map(parse_dataset_crops)
            .transpose()?
            .unwrap_or_default(),
        overlap: match &args.overlap {
            Some(o) => parse_overlap(o)?,
            None => (0.1, 0.3),
        },
        min_keep: args.min_keep,
        downsample_voxels: args.downsample_voxels,
        ..CropOptions::default()
    };
    options.validate()?;
    let pairs = dfc_core::io::manifest::read_manifest(manifest, None)?;
    if pairs.is_empty() {
        bail!("{} lists no pairs", manifest.display());
    }
    let start = Instant::now();
    let json = cli.json;
    let summary = write_from_real(&pairs, out, &options, &|event| match event {
        CropEvent::Prepared { name, overlap } => {
            if !json {
                eprintln!("{name}: uncropped overlap {overlap:.3}");
            }
        }
        CropEvent::Written(r) => {
            if !json {
                eprintln!(
                    "  {}: overlap {:.3} ({} {}, kept {:.0} % / {:.0} %, {} / {} points)",
                    r.name,
                    r.overlap,
                    r.shape,
                    r.mode,
                    100.0 * r.source_kept,
                    100.0 * r.target_kept,
                    r.source_points,
                    r.target_points
                );
            }
        }
        CropEvent::Skipped { name, reason } => eprintln!("  skipped {name}: {reason}"),
    })
    .with_context(|| format!("cannot crop the pairs of {} into {}", manifest.display(), out.display()))?;
    let mut by_dataset: BTreeMap<&str, usize> = BTreeMap::new();
    for s in &summary.specs {
        *by_dataset.entry(s.dataset.as_str()).or_default() += 1;
    }
    let mut overlaps: Vec<f64> = summary.records.iter().map(|r| r.overlap).collect();
    let median_overlap = median(&mut overlaps);
    let secs = start.elapsed().as_secs_f64();
    if json {
        let counts: serde_json::Map<String, serde_json::Value> =
            by_dataset.iter().map(|(k, v)| ((*k).to_string(), (*v).into())).collect();
        let skipped: Vec<serde_json::Value> =
            summary.skipped.iter().map(|(n, r)| serde_json::json!({"name": n, "reason": r})).collect();
        let msg = serde_json::json!({"type": "synth", "data": {
            "from_real": manifest, "pairs": summary.specs.len(), "datasets": counts, "seed": args.seed,
            "median_overlap": median_overlap, "skipped": skipped,
            "manifest": out.join("pairs.tsv"), "seconds": secs}});
        println!("{msg}");
    } else {
        let counts: Vec<String> = by_dataset.iter().map(|(k, v)| format!("{k}: {v}")).collect();
        println!(
            "wrote {} cropped pairs ({}; median overlap {median_overlap:.3}; {} skipped) to {} in {secs:.1} s",
            summary.specs.len(),
            counts.join(", "),
            summary.skipped.len(),
            out.join("pairs.tsv").display()
        );
    }
    Ok(0)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

/// `dfc synth --stats MANIFEST`.
fn stats(cli: &Cli, manifest: &Path) -> Result<u8> {
    let pairs = dfc_core::io::manifest::read_manifest(manifest, None)?;
    if !cli.json {
        println!("name\tdataset\tsrc_pts\ttgt_pts\tdensity_m2\toverlap\tcorr\tinlier_ratio");
    }
    let mut per: BTreeMap<String, Vec<[f64; 3]>> = BTreeMap::new();
    for p in &pairs {
        let source = dfc_core::io::read_cloud(&p.source)?;
        let target = dfc_core::io::read_cloud(&p.target)?;
        let s = pair_stats(&source, &target, &p.target_from_source, p.voxel_m, 2.0 * p.voxel_m)?;
        if cli.json {
            let msg = serde_json::json!({"type": "pair_stats", "data": {"name": p.name, "dataset": p.dataset,
                "source_points": s.source_points, "target_points": s.target_points, "density_per_m2": s.density_per_m2,
                "overlap": s.overlap, "correspondences": s.correspondences, "inlier_ratio": s.inlier_ratio,
                "voxel_m": p.voxel_m, "inlier_threshold_m": 2.0 * p.voxel_m}});
            println!("{msg}");
        } else {
            println!(
                "{}\t{}\t{}\t{}\t{:.0}\t{:.3}\t{}\t{:.4}",
                p.name,
                p.dataset,
                s.source_points,
                s.target_points,
                s.density_per_m2,
                s.overlap,
                s.correspondences,
                s.inlier_ratio
            );
        }
        per.entry(p.dataset.clone()).or_default().push([s.density_per_m2, s.overlap, s.inlier_ratio]);
    }
    for (dataset, rows) in &per {
        let col = |k: usize| rows.iter().map(|r| r[k]).collect::<Vec<f64>>();
        let range = |k: usize| {
            let mut v = col(k);
            let m = median(&mut v);
            (v[0], m, v[v.len() - 1])
        };
        let (d, o, i) = (range(0), range(1), range(2));
        if cli.json {
            let msg = serde_json::json!({"type": "summary", "data": {"dataset": dataset, "pairs": rows.len(),
                "density_per_m2": {"min": d.0, "median": d.1, "max": d.2},
                "overlap": {"min": o.0, "median": o.1, "max": o.2},
                "inlier_ratio": {"min": i.0, "median": i.1, "max": i.2}}});
            println!("{msg}");
        } else {
            println!(
                "# {dataset} ({} pairs), min / median / max: density {:.0} / {:.0} / {:.0} per m^2, overlap {:.3} / {:.3} / {:.3}, inlier ratio {:.4} / {:.4} / {:.4}",
                rows.len(),
                d.0,
                d.1,
                d.2,
                o.0,
                o.1,
                o.2,
                i.0,
                i.1,
                i.2
            );
        }
    }
    Ok(0)
}
