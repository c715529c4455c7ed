//! `dfc batch MANIFEST`: register every pair of a manifest (ground truth optional), each cloud
//! described once, one JSON Lines record per pair, resumable.
//!
//! The work is `dfc_core::batch::register_batch`; this module reads the manifest, skips the
//! pairs the output file already has, and writes the records in manifest order.

use std::collections::{HashMap, HashSet};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use dfc_core::batch::{BatchJob, BatchResult, CloudSource, register_batch};
use dfc_core::io::manifest::{BatchPairSpec, read_batch_manifest};
use dfc_core::metrics::PoseError;
use dfc_core::report::{GroundTruthReport, RegistrationReport, SCHEMA_VERSION};
use dfc_core::{Method, Registrar};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use crate::cli::{Cli, PipelineArgs};
use crate::output::record;

/// `dfc batch`.
#[derive(Debug, Args)]
#[allow(clippy::doc_markdown, reason = "the doc comments are the --help text, read in a terminal")]
pub struct BatchArgs {
    /// A pairs.tsv whose header names at least the columns name, source and target (dataset,
    /// re_max_deg, te_max_m, voxel_m and target_from_source are optional, in any order), a
    /// 3DMatch gt.log, or a folder holding one.
    pub manifest: PathBuf,
    /// Append the records to this JSON Lines file; the pairs it already has a pair record of
    /// are skipped (a truncated last line, from a killed run, is cut off and its pair redone).
    /// Default: the records go to stdout and nothing is skipped.
    #[arg(long, value_name = "RESULTS.jsonl")]
    pub out: Option<PathBuf>,
    /// Folder of the cloud_bin_*.ply fragments of a gt.log (default: beside it).
    #[arg(long, value_name = "DIR")]
    pub fragments: Option<PathBuf>,
    /// Solver: sc2 (the default), geometric, dfc or ransac.
    #[arg(long, value_name = "NAME", value_parser = method)]
    pub method: Option<Method>,
    /// Pipeline options (a pair's voxel_m column is used unless --voxel-size-m is given, and
    /// then tau is 2 x voxel unless --inlier-threshold-m is given, as in dfc eval).
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

fn method(s: &str) -> Result<Method, dfc_core::Error> {
    s.trim().parse()
}

/// The data of a `dfc batch` pair record (type `pair`): the pair's name, dataset and files, the
/// registration's fields, and with ground truth in the manifest `success` and `gt` as
/// `dfc eval` writes them (`null` without).
#[derive(Debug, Serialize)]
struct BatchPairData<'a> {
    name: &'a str,
    dataset: Option<&'a str>,
    source: String,
    target: String,
    #[serde(flatten)]
    registration: RegistrationReport,
    success: Option<bool>,
    gt: Option<GroundTruthReport>,
}

/// The data of a `dfc batch` error record (type `error`): a pair that could not be registered.
#[derive(Debug, Serialize)]
struct BatchErrorData<'a> {
    name: &'a str,
    dataset: Option<&'a str>,
    source: String,
    target: String,
    error: String,
}

/// The data of the `batch` record `--json` prints at the end.
#[derive(Debug, Serialize)]
struct BatchSummaryData {
    schema_version: u32,
    pairs: usize,
    skipped: usize,
    registered: usize,
    failed: usize,
    verified: usize,
    scored: usize,
    successes: usize,
    wall_s: f64,
    pairs_per_second: f64,
}

/// What the output file already holds, of the manifest's pairs.
#[derive(Debug, Default)]
struct Done {
    names: HashSet<String>,
    verified: usize,
    scored: usize,
    successes: usize,
}

/// Reads the pair records of an existing output file; a last line without its newline (a run
/// killed while writing it) is cut off the file, so that its pair is redone.
fn read_done(path: &Path, pairs: &[BatchPairSpec]) -> Result<Done> {
    let mut done = Done::default();
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(done),
        Err(e) => return Err(e).with_context(|| format!("cannot read the output file {}", path.display())),
    };
    let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if complete < bytes.len() {
        eprintln!(
            "dfc: the last line of {} is incomplete (an interrupted run): cut off, its pair is redone",
            path.display()
        );
        std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|f| f.set_len(complete as u64))
            .with_context(|| format!("cannot truncate the output file {}", path.display()))?;
    }
    let text = std::str::from_utf8(&bytes[..complete])
        .with_context(|| format!("the output file is not UTF-8 text: {}", path.display()))?;
    let wanted: HashSet<&str> = pairs.iter().map(|p| p.name.as_str()).collect();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| {
            anyhow::anyhow!(
                "line {} is not a JSON record ({e}); remove it, or give another --out: {}",
                i + 1,
                path.display()
            )
        })?;
        if v["type"] != "pair" {
            continue;
        }
        let Some(name) = v["data"]["name"].as_str().filter(|n| wanted.contains(n)) else { continue };
        if done.names.insert(name.to_string()) {
            done.verified += usize::from(v["data"]["verified"] == true);
            if let Some(s) = v["data"]["success"].as_bool() {
                done.scored += 1;
                done.successes += usize::from(s);
            }
        }
    }
    Ok(done)
}

/// The clouds of `pairs`, each once (by canonical path where the file exists), and per pair the
/// indices of its source and target.
fn unique_clouds(pairs: &[&BatchPairSpec]) -> (Vec<PathBuf>, Vec<(usize, usize)>) {
    let mut index: HashMap<PathBuf, usize> = HashMap::new();
    let mut paths = Vec::new();
    let mut id = |p: &Path| {
        let key = std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
        *index.entry(key).or_insert_with(|| {
            paths.push(p.to_path_buf());
            paths.len() - 1
        })
    };
    let ids = pairs.iter().map(|p| (id(&p.source), id(&p.target))).collect();
    (paths, ids)
}

/// Runs the command.
pub fn run(cli: &Cli, args: &BatchArgs) -> Result<u8> {
    let t0 = Instant::now();
    let mut base = super::build_config(cli, &args.pipeline)?;
    super::apply_method(&mut base, args.method, &args.pipeline)?;
    let pairs = read_batch_manifest(&args.manifest, args.fragments.as_deref())?;
    if pairs.is_empty() {
        anyhow::bail!("the manifest holds no pairs: {}", args.manifest.display());
    }
    let done = match &args.out {
        Some(out) => read_done(out, &pairs)?,
        None => Done::default(),
    };
    let todo: Vec<&BatchPairSpec> = pairs.iter().filter(|p| !done.names.contains(&p.name)).collect();
    for p in &todo {
        for (what, path) in [("source", &p.source), ("target", &p.target)] {
            if !path.is_file() {
                anyhow::bail!(
                    "pair `{}` of {}: its {what} cloud is not a file: {}",
                    p.name,
                    args.manifest.display(),
                    path.display()
                );
            }
        }
    }

    // A pair's voxel_m column is its voxel (and tau then 2 x voxel), as dfc eval runs it.
    let with_voxel_m = |p: &BatchPairSpec| args.pipeline.voxel_size_m.is_none() && p.voxel_m.is_some();
    let mut registrars = vec![Registrar::new(base.clone())?];
    if todo.iter().any(|p| with_voxel_m(p)) {
        let mut c = base.clone();
        if args.pipeline.inlier_threshold_m.is_none() {
            c.verify.inlier_threshold_m = None;
        }
        registrars.push(Registrar::new(c)?);
    }
    let (paths, ids) = unique_clouds(&todo);
    let jobs: Vec<BatchJob> = todo
        .iter()
        .zip(&ids)
        .map(|(p, &(source, target))| BatchJob {
            source,
            target,
            voxel_size_m: if with_voxel_m(p) { p.voxel_m } else { None },
            registrar: usize::from(with_voxel_m(p)),
        })
        .collect();

    let mut sink: Box<dyn Write + Send> = match &args.out {
        Some(out) => Box::new(std::io::BufWriter::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(out)
                .with_context(|| format!("cannot open the output file {}", out.display()))?,
        )),
        None => Box::new(std::io::stdout()),
    };
    let bar = ProgressBar::with_draw_target(
        Some(jobs.len() as u64),
        if std::io::stderr().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        },
    );
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} pairs, {elapsed} elapsed, ~{eta} left {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let (mut registered, mut verified, mut scored, mut successes) = (0, 0, 0, 0);
    let mut failures: Vec<String> = Vec::new();
    let load = |k: usize| dfc_core::io::read_cloud(&paths[k]).map(Arc::new);
    let label = |k: usize| paths[k].display().to_string();
    let clouds = CloudSource { count: paths.len(), load: &load, label: &label };
    let written =
        register_batch(&registrars, &clouds, &jobs, None, |k, result: dfc_core::Result<BatchResult>| {
            let p = todo[k];
            let (source, target) = (p.source.display().to_string(), p.target.display().to_string());
            let dataset = p.dataset.as_deref();
            let line = match result {
                Ok(BatchResult { registration: r, load_ms }) => {
                    let gt = p.target_from_source.map(|t| GroundTruthReport::new(&r, &t));
                    let success = match (gt, p.re_max_deg, p.te_max_m) {
                        (Some(g), Some(re), Some(te)) => {
                            Some(PoseError { rotation_deg: g.re_deg, translation_m: g.te_m }.success(re, te))
                        }
                        _ => None,
                    };
                    registered += 1;
                    verified += usize::from(r.verified);
                    scored += usize::from(success.is_some());
                    successes += usize::from(success == Some(true));
                    let data = BatchPairData {
                        name: &p.name,
                        dataset,
                        source,
                        target,
                        registration: RegistrationReport::new(&r, Some(load_ms)),
                        success,
                        gt,
                    };
                    record("pair", &data)?
                }
                Err(e) => {
                    let error = format!("{e:#}");
                    bar.suspend(|| eprintln!("dfc: pair `{}`: {error}", p.name));
                    failures.push(format!("{}: {error}", p.name));
                    record("error", &BatchErrorData { name: &p.name, dataset, source, target, error })?
                }
            };
            writeln!(sink, "{line}").and_then(|()| sink.flush()).context("cannot write a record")?;
            bar.set_message(p.name.clone());
            bar.inc(1);
            anyhow::Ok(())
        });
    bar.finish_and_clear();
    written.with_context(|| {
        args.out.as_ref().map_or_else(|| "stdout".to_string(), |o| o.display().to_string())
    })?;

    let wall_s = t0.elapsed().as_secs_f64();
    let summary = BatchSummaryData {
        schema_version: SCHEMA_VERSION,
        pairs: pairs.len(),
        skipped: done.names.len(),
        registered,
        failed: failures.len(),
        verified: verified + done.verified,
        scored: scored + done.scored,
        successes: successes + done.successes,
        wall_s,
        pairs_per_second: if wall_s > 0.0 { jobs.len() as f64 / wall_s } else { 0.0 },
    };
    let into = args.out.as_ref().map_or_else(String::new, |o| format!(" in {}", o.display()));
    let text = format!(
        "dfc: {} pairs: {} registered now, {} already{into}, {} failed; {} verified",
        summary.pairs, summary.registered, summary.skipped, summary.failed, summary.verified
    );
    let scored = if summary.scored > 0 {
        format!("; {} of {} within their ground-truth thresholds", summary.successes, summary.scored)
    } else {
        String::new()
    };
    eprintln!("{text}{scored}; {wall_s:.1} s, {:.2} pairs/s", summary.pairs_per_second);
    if cli.json {
        println!("{}", record("batch", &summary)?);
    }
    if let Some(first) = failures.first() {
        let retry = match &args.out {
            Some(o) => format!("their error records are in {}, and a new run retries them", o.display()),
            None => "their error records are on stdout".to_string(),
        };
        anyhow::bail!(
            "{} of {} pairs could not be registered (first: {first}); {retry}",
            failures.len(),
            jobs.len()
        );
    }
    Ok(0)
}
