//! One module per subcommand, and the configuration layering they share:
//! defaults <- preset <- config file <- flags.

pub mod batch;
mod eval;
pub mod evaluate;
mod multiway;
pub mod refine;
mod register;
mod solve;
mod synth;

use anyhow::{Context, Result};
use dfc_core::{Config, Method};

use crate::cli::{Cli, Command, PipelineArgs};

/// Runs the parsed command; returns the exit code.
pub fn run(cli: &Cli) -> Result<u8> {
    if let Some(n) = cli.threads {
        if n > dfc_core::config::MAX_THREADS {
            anyhow::bail!("--threads must be at most {}, got {n}", dfc_core::config::MAX_THREADS);
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .context("cannot set up the thread pool")?;
    }
    match &cli.command {
        Command::Register(args) => register::run(cli, args),
        Command::Eval(args) => eval::run(cli, args),
        Command::Batch(args) => batch::run(cli, args),
        Command::Multiway(args) => multiway::run(cli, args),
        Command::Solve(args) => solve::run(cli, args),
        Command::Synth(args) => synth::run(cli, args),
        Command::Refine(args) => refine::run(cli, args),
        Command::Evaluate(args) => evaluate::run(cli, args),
        Command::Config(args) => {
            let mut config = build_config(cli, &args.pipeline)?;
            apply_method(&mut config, args.method, &args.pipeline)?;
            println!("{}", config.to_toml_commented()?);
            Ok(0)
        }
    }
}

/// The configuration from the preset, the config file and the flags, in that order.
pub fn build_config(cli: &Cli, p: &PipelineArgs) -> Result<Config> {
    let mut config = match (&cli.config, &p.preset) {
        (Some(path), _) => {
            let text = dfc_core::io::read_text(path, "a TOML config file")
                .with_context(|| format!("cannot read the config file {}", path.display()))?;
            let mut c =
                Config::from_toml(&text).with_context(|| format!("in the config file {}", path.display()))?;
            if let Some(preset) = p.preset {
                // A preset with a file: the preset's lengths, the file's everything else.
                let preset = Config::preset(preset);
                c.preprocess.voxel_size_m = c.preprocess.voxel_size_m.or(preset.preprocess.voxel_size_m);
                c.verify.inlier_threshold_m =
                    c.verify.inlier_threshold_m.or(preset.verify.inlier_threshold_m);
            }
            c
        }
        (None, Some(preset)) => Config::preset(*preset),
        (None, None) => Config::default(),
    };
    for (flag, value) in [("--voxel-size-m", p.voxel_size_m), ("--inlier-threshold-m", p.inlier_threshold_m)]
    {
        if let Some(v) = value
            && !(v.is_finite() && v > 0.0)
        {
            anyhow::bail!("{flag} must be a positive number of metres, got {v}");
        }
    }
    if let Some(v) = p.voxel_size_m {
        config.preprocess.voxel_size_m = Some(v);
    }
    if let Some(v) = p.inlier_threshold_m {
        config.verify.inlier_threshold_m = Some(v);
    }
    if p.no_refine {
        config.refine.enabled = false;
    }
    if let Some(s) = p.seed {
        config.seed = s;
    }
    if let Some(m) = &p.model {
        config.model.path = Some(m.clone());
    }
    if let Some(l) = &p.onnxruntime {
        config.model.onnxruntime_path = Some(l.clone());
    }
    config.validate()?;
    Ok(config)
}

/// Sets the method from `--method` (`explicit`); `--model` is for the learned method, so without
/// `--method` it selects `dfc`, and with another method it is an error.
pub fn apply_method(config: &mut Config, explicit: Option<Method>, p: &PipelineArgs) -> Result<()> {
    match (explicit, &p.model) {
        (Some(m), Some(model)) if m != Method::Dfc => anyhow::bail!(
            "--model {} is for --method dfc, not --method {m} (leave --method out, or give dfc)",
            model.display()
        ),
        (Some(m), _) => config.solver.method = m,
        (None, Some(_)) => config.solver.method = Method::Dfc,
        (None, None) => {}
    }
    Ok(())
}
