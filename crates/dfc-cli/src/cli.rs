//! Command-line arguments (clap derive).
//!
//! Doc comments here are the `--help` text users read, so Markdown backticks stay out of them.
#![allow(clippy::doc_markdown)]

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
use dfc_core::{Method, Preset};

/// dfc: fast, robust global point-cloud registration.
///
/// Two scans of the same place in, the rigid transform that aligns them out, with no initial
/// guess. Exit codes: 0 success, 1 no reliable transform found, 2 error.
#[derive(Debug, Parser)]
#[command(name = "dfc", version, propagate_version = true)]
pub struct Cli {
    /// Machine-readable output on stdout (see each command's help for the fields).
    #[arg(long, global = true)]
    pub json: bool,
    /// A TOML configuration file (`dfc config` prints the defaults). Flags override it.
    #[arg(long, global = true, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long, allow_negative_numbers = true, global = true, value_name = "N")]
    pub threads: Option<usize>,
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Register SOURCE onto TARGET and print `target_from_source`.
    #[command(
        after_help = "Examples:\n  dfc register tests/data/demo/cloud_bin_1.ply tests/data/demo/cloud_bin_0.ply --preset indoor --gt tests/data/demo/gt.txt\n  dfc register scan_a.pcd scan_b.pcd --preset outdoor --output a_aligned.ply --json\n  dfc register velodyne/000010.bin velodyne/000000.bin --preset outdoor --output 000010_aligned.pcd\n  dfc register survey_a.laz survey_b.las --preset outdoor\n  dfc register tests/data/demo/cloud_bin_1.ply tests/data/demo/cloud_bin_0.ply --preset indoor --render result.png\n\nFormats read (by the extension): .ply, .pcd (ascii, binary, binary_compressed), .xyz/.txt, .npy,\n.bin (KITTI velodyne: float32 x y z intensity), .las/.laz. Written (--output): .ply, .pcd."
    )]
    Register(RegisterArgs),
    /// Run every pair of a benchmark manifest and print recall, errors and times.
    #[command(
        after_help = "Examples:\n  dfc eval tests/data/demo/pairs.tsv\n  dfc eval ../shared/data/real/pairs.tsv --methods geometric,ransac\n  dfc eval tests/data/demo/pairs.tsv --render-dir pictures\n  dfc eval 3DMatch/7-scenes-redkitchen/gt.log --fragments fragments/7-scenes-redkitchen --json"
    )]
    Eval(EvalArgs),
    /// Register every pair of a manifest (ground truth optional), each cloud described once,
    /// pairs in parallel: one JSON Lines record per pair, resumable with --out.
    #[command(
        after_help = "Examples:\n  dfc batch tests/data/demo/pairs.tsv --out results.jsonl\n  dfc batch pairs.tsv --preset indoor --method sc2 --threads 8 --out results.jsonl --json\n\nA pair record (type pair) holds the pair's name, dataset, source and target, the fields of\ndfc register --json (target_from_source, verified, timings_ms, ...), and, when the manifest has\nground truth, success and gt as dfc eval writes them (null without). Records are in manifest\norder and do not depend on --threads. A pair that cannot be registered gets an error record\n(type error) and the exit code is 2; with --out a new run skips the pairs that have a pair\nrecord and retries the others."
    )]
    Batch(crate::commands::batch::BatchArgs),
    /// Register many fragments of one scene into the first one's frame (pairwise registration
    /// of every pair, then a robust pose graph) and write the poses.
    #[command(
        after_help = "Examples:\n  dfc multiway tests/data/demo/cloud_bin_0.ply tests/data/demo/cloud_bin_1.ply tests/data/multiway/redkitchen4/cloud_bin_4.ply tests/data/multiway/redkitchen4/cloud_bin_10.ply --preset indoor --poses-out poses.tsv\n  dfc multiway --gt tests/data/multiway/redkitchen4/sequence.tsv --preset indoor --map-out map.ply --json\n\nWith --gt and no CLOUD, the clouds are the sequence's. Exit code 1 when some fragment could not be\nconnected to the first by trusted pairs (`registered` false; its pose is then a guess from its best\nuntrusted pair, `guessed` true, or the identity)."
    )]
    Multiway(MultiwayArgs),
    /// Run the robust solver on correspondences you bring (N x 6: source xyz, target xyz).
    #[command(
        after_help = "Examples:\n  dfc solve matches.npy --inlier-threshold-m 0.1\n  dfc solve matches.txt --inlier-threshold-m 0.6 --method ransac --json"
    )]
    Solve(SolveArgs),
    /// Refine a pose you have (INIT, e.g. from dfc register or odometry) by ICP: point-to-plane,
    /// point-to-point or generalized ICP; prints the refined target_from_source and its fitness.
    #[command(
        after_help = "Examples:\n  dfc refine tests/data/demo/cloud_bin_1.ply tests/data/demo/cloud_bin_0.ply --init tests/data/demo/gt.txt --threshold-m 0.1\n  dfc refine scan_a.pcd scan_b.pcd --init guess.txt --method gicp --voxel-size-m 0.3 --output a_aligned.ply --json\n\nExit code 1 when it did not converge within --max-iterations (the pose reached is still printed)."
    )]
    Refine(crate::commands::refine::RefineArgs),
    /// Measure how well a transform aligns SOURCE with TARGET: fitness, inlier RMSE, the
    /// correspondence count and the 6x6 information matrix (Open3D's evaluate_registration).
    #[command(
        after_help = "Example:\n  dfc evaluate tests/data/demo/cloud_bin_1.ply tests/data/demo/cloud_bin_0.ply --transform tests/data/demo/gt.txt --threshold-m 0.05 --json"
    )]
    Evaluate(crate::commands::evaluate::EvaluateArgs),
    /// Print the configuration (defaults, a preset, or a config file with flags applied) as TOML, every option under its documentation (unit, meaning, choices).
    #[command(after_help = "Example:\n  dfc config --preset outdoor > outdoor.toml")]
    Config(ConfigArgs),
    /// Generate synthetic scan pairs with exact ground truth (a pairs.tsv manifest and PLY files),
    /// or a multiway sequence of fragments with exact poses (--sequence).
    #[command(
        after_help = "Examples:\n  dfc synth --kind indoor --pairs 100 --overlap 0.3-1 --seed 1 --out synth/3dmatch\n  dfc synth --kind indoor --pairs 100 --overlap 0.1-0.3 --seed 2 --out synth/3dlomatch\n  dfc synth --kind outdoor --pairs 50 --seed 3 --out synth/kitti\n  dfc synth --kind object --pairs 20 --seed 4 --out synth/object\n  dfc synth --kind indoor --sequence 20 --seed 1 --out synth/sequence   (multiway: sequence.tsv, overlaps.tsv)\n  dfc synth --stats synth/3dmatch/pairs.tsv   (realism statistics of any manifest)"
    )]
    Synth(SynthArgs),
}

/// Options shared by the commands that register.
#[derive(Debug, Args, Clone)]
pub struct PipelineArgs {
    /// Preset: indoor (voxel 0.05 m, tau 0.10 m), outdoor (0.30 m, 0.60 m), object (voxel from the clouds).
    #[arg(long, value_name = "NAME")]
    pub preset: Option<Preset>,
    /// Voxel size in metres (default: from the preset, or chosen from the clouds).
    #[arg(long, allow_negative_numbers = true, value_name = "METRES")]
    pub voxel_size_m: Option<f64>,
    /// Inlier threshold tau in metres (default: 2 x voxel).
    #[arg(long, allow_negative_numbers = true, value_name = "METRES")]
    pub inlier_threshold_m: Option<f64>,
    /// Skip the ICP refinement.
    #[arg(long)]
    pub no_refine: bool,
    /// Seed of every random choice.
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Method dfc: the ONNX model (default: the shipped dfc_indoor.onnx, or dfc_outdoor.onnx
    /// when tau >= 0.3 m). Without --method it selects method dfc.
    #[arg(long, value_name = "FILE.onnx")]
    pub model: Option<PathBuf>,
    /// Method dfc: the ONNX Runtime library, a file or a folder (default: searched: ORT_DYLIB_PATH,
    /// next to the executable, third_party/onnxruntime, the onnxruntime Python package).
    #[arg(long, value_name = "PATH")]
    pub onnxruntime: Option<PathBuf>,
}

/// `dfc register`.
#[derive(Debug, Args)]
pub struct RegisterArgs {
    /// The cloud to move (.ply, .pcd, .xyz, .txt, .npy, .bin (KITTI velodyne), .las, .laz).
    pub source: PathBuf,
    /// The fixed cloud.
    pub target: PathBuf,
    /// Solver: sc2 (second-order consistency, the default), geometric (first-order
    /// consistency), dfc (the trained network + deep feature matching; needs ONNX Runtime) or
    /// ransac.
    #[arg(long, value_name = "NAME", value_parser = method)]
    pub method: Option<Method>,
    /// Write the source, moved into the target frame, to this file: PLY or PCD by the extension
    /// (.ply, .pcd; another is an error), with the source's normals and colours.
    #[arg(long, value_name = "ALIGNED.ply|ALIGNED.pcd")]
    pub output: Option<PathBuf>,
    /// Ground truth `target_from_source` (16 numbers, row-major): print RE and TE against it.
    #[arg(long, value_name = "FILE")]
    pub gt: Option<PathBuf>,
    /// Write the FPFH correspondences the solver saw as an (N, 6) float32 .npy (source xyz,
    /// target xyz), for `dfc solve`, other tools, or training.
    #[arg(long, value_name = "FILE.npy")]
    pub save_correspondences: Option<PathBuf>,
    /// Write a picture of the result to this PNG: source (amber) and target (blue) before and
    /// after alignment, in three orthographic views (top, front, side), with the inlier
    /// correspondences as green lines.
    #[arg(long, value_name = "FILE.png")]
    pub render: Option<PathBuf>,
    /// Pipeline options.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// `dfc eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A pairs.tsv manifest, a 3DMatch gt.log, or a folder holding one.
    pub manifest: PathBuf,
    /// Folder of the cloud_bin_*.ply fragments of a gt.log (default: beside it).
    #[arg(long, value_name = "DIR")]
    pub fragments: Option<PathBuf>,
    /// Comma-separated solvers to compare in one run (sc2, geometric, dfc, ransac).
    #[arg(long, value_name = "A,B", default_value = "sc2", value_delimiter = ',', value_parser = method_item)]
    pub methods: Vec<Option<Method>>,
    /// Only pairs whose dataset label is in this comma-separated list.
    #[arg(long, value_name = "A,B", value_delimiter = ',')]
    pub datasets: Vec<String>,
    /// Only the first N pairs.
    #[arg(long, allow_negative_numbers = true, value_name = "N")]
    pub limit: Option<usize>,
    /// Write one picture per pair and method into DIR (created): NAME_METHOD.png, as
    /// `dfc register --render` draws it.
    #[arg(long, value_name = "DIR")]
    pub render_dir: Option<PathBuf>,
    /// Pipeline options (the manifest's voxel_m is used unless --voxel-size-m is given).
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// `dfc multiway`.
#[derive(Debug, Args)]
pub struct MultiwayArgs {
    /// The fragments (.ply, .pcd, .xyz, .txt, .npy, .bin, .las, .laz), in order; the first defines the world frame.
    pub clouds: Vec<PathBuf>,
    /// Solver for the pairs: sc2 (the default), geometric, dfc or ransac.
    #[arg(long, value_name = "NAME", value_parser = method)]
    pub method: Option<Method>,
    /// Write the poses as a sequence.tsv (name, cloud, world_from_fragment).
    #[arg(long, value_name = "POSES.tsv")]
    pub poses_out: Option<PathBuf>,
    /// Write every registered fragment, moved into the world frame and voxelised, to this PLY or
    /// PCD (by the extension; colours kept when every fragment has them).
    #[arg(long, value_name = "MAP.ply|MAP.pcd")]
    pub map_out: Option<PathBuf>,
    /// Ground truth: a sequence.tsv with the same fragments in the same order (or, without
    /// CLOUD arguments, the fragments themselves): print ATE and rotation errors against it.
    #[arg(long, value_name = "SEQUENCE.tsv")]
    pub gt: Option<PathBuf>,
    /// Pipeline options.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// `dfc solve`.
#[derive(Debug, Args)]
pub struct SolveArgs {
    /// Correspondences: an (N, 6) float .npy, or text with six numbers per line.
    pub correspondences: PathBuf,
    /// Inlier threshold tau, metres (10 cm for indoor scans, 60 cm for outdoor ones).
    #[arg(long, allow_negative_numbers = true, value_name = "METRES")]
    pub inlier_threshold_m: f64,
    /// Solver: sc2 (second-order consistency, the default), geometric, dfc or ransac.
    #[arg(long, value_name = "NAME", value_parser = method)]
    pub method: Option<Method>,
    /// The ONNX model for method dfc (default: the shipped one for the inlier threshold).
    #[arg(long, value_name = "FILE.onnx")]
    pub model: Option<PathBuf>,
    /// Ground truth `target_from_source` (16 numbers, row-major): print RE and TE against it.
    #[arg(long, value_name = "FILE")]
    pub gt: Option<PathBuf>,
    /// Seed of every random choice.
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
}

/// `dfc config`.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// Solver to put in the configuration (sc2, geometric, dfc or ransac).
    #[arg(long, value_name = "NAME", value_parser = method)]
    pub method: Option<Method>,
    /// Pipeline options.
    #[command(flatten)]
    pub pipeline: PipelineArgs,
}

/// `dfc synth`.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// What to scan: indoor (3DMatch-like RGB-D fragments), outdoor (KITTI-like LiDAR sweeps),
    /// object (Stanford-bunny-like range scans).
    #[arg(long, value_name = "KIND", default_value = "indoor")]
    pub kind: String,
    /// Number of pairs to generate.
    #[arg(long, allow_negative_numbers = true, value_name = "N", required_unless_present_any = ["stats", "from_real", "sequence"])]
    pub pairs: Option<usize>,
    /// Instead of pairs, one multiway sequence of N fragments (needs --kind indoor): a camera
    /// walk through one generated room that comes back to where it started, each fragment in
    /// its first camera's frame: DIR/sequence.tsv (name, cloud, world_from_fragment),
    /// DIR/overlaps.tsv (every pair's overlap at the true poses) and DIR/clouds/frag_*.ply.
    #[arg(long, allow_negative_numbers = true, value_name = "N", conflicts_with_all = ["pairs", "overlap", "stats", "from_real"])]
    pub sequence: Option<usize>,
    /// With --sequence: depth frames fused per fragment, spread over its part of the walk
    /// [default: 15].
    #[arg(long, allow_negative_numbers = true, value_name = "K", requires = "sequence")]
    pub frames_per_fragment: Option<usize>,
    /// Accepted overlap range LO-HI, fractions (default: 0.3-1 indoor and object, 0-1 outdoor;
    /// 0.1-0.3 with --from-real). Indoor pairs are labelled 3dmatch (overlap >= 0.3) or 3dlomatch.
    #[arg(long, value_name = "LO-HI")]
    pub overlap: Option<String>,
    /// Instead of generating, cut lower-overlap pairs out of the real pairs of this pairs.tsv
    /// manifest (plane cuts, view cones, partial sweeps; the source moved by a random rigid
    /// motion, the ground truth kept exact): DIR/pairs.tsv, DIR/crops.tsv, DIR/clouds/*.ply.
    #[arg(long, value_name = "MANIFEST", conflicts_with_all = ["pairs", "stats", "kind", "noiseless"])]
    pub from_real: Option<PathBuf>,
    /// With --from-real: crops made from each manifest row (crops that cannot reach the
    /// overlap range are skipped and reported).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "N",
        default_value_t = 4,
        requires = "from_real"
    )]
    pub crops_per_pair: usize,
    /// With --from-real: per-dataset crop counts overriding --crops-per-pair, by the input
    /// rows' dataset label, for example `3dmatch=6,kitti=6,object=2` (0 leaves a dataset out).
    #[arg(long, value_name = "LABEL=N,...", requires = "from_real")]
    pub dataset_crops: Option<String>,
    /// With --from-real: the least fraction of its points each cropped cloud keeps.
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "FRACTION",
        default_value_t = 0.3,
        requires = "from_real"
    )]
    pub min_keep: f64,
    /// With --from-real: voxelise the clouds at this many protocol voxels (the row's voxel_m)
    /// before cropping, to keep the files small (0: keep every point).
    #[arg(
        long,
        allow_negative_numbers = true,
        value_name = "VOXELS",
        default_value_t = 0.5,
        requires = "from_real"
    )]
    pub downsample_voxels: f64,
    /// Master seed: the same seed and options give byte-identical files.
    #[arg(long, allow_negative_numbers = true, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// Output folder (created): DIR/pairs.tsv (DIR/sequence.tsv with --sequence) and DIR/clouds/*.ply.
    #[arg(long, value_name = "DIR", required_unless_present = "stats")]
    pub out: Option<PathBuf>,
    /// No sensor noise, quantisation or random dropouts (points lie exactly on the surfaces).
    #[arg(long)]
    pub noiseless: bool,
    /// Instead of generating, print the realism statistics (points, density, overlap, FPFH
    /// inlier ratio) of every pair of this manifest.
    #[arg(long, value_name = "MANIFEST", conflicts_with_all = ["pairs", "out"])]
    pub stats: Option<PathBuf>,
}

/// A `--method` value: [`Method`]'s `FromStr`, surrounding spaces ignored.
fn method(s: &str) -> Result<Method, dfc_core::Error> {
    s.trim().parse()
}

/// One item of `--methods`: as [`method`], but an empty item (`sc2,` or `sc2,,ransac`) is
/// `None`, skipped.
fn method_item(s: &str) -> Result<Option<Method>, dfc_core::Error> {
    let s = s.trim();
    if s.is_empty() { Ok(None) } else { s.parse().map(Some) }
}
