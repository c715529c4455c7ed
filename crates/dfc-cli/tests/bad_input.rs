//! Issue 14: bad input of every kind, as a table run through the real `dfc` binary. Each case is
//! a command line and the files it names (written into a temporary folder); each must end with
//! its exit code (2: the input cannot be used) and the first line of the error message must hold
//! the expected words, with no panic, within a time limit (the binary is killed after it, a failure)
//! and under a memory limit (its peak resident memory, sampled while it runs).

use std::fmt::Write as _;
use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{npy, ply_binary};

/// A case that takes longer has hung (a good one takes well under a second; a debug build of the
/// test binary on a loaded machine gets the slack).
const TIME_LIMIT: Duration = Duration::from_secs(20);
/// A case whose process grows larger has allocated from an unchecked number.
const MEMORY_LIMIT_BYTES: u64 = 1 << 30;

/// One row of the table.
struct Case {
    /// What the case is, for the failure message.
    name: &'static str,
    /// The command line; `{dir}` is the temporary folder, `{good}` a valid cloud.
    args: &'static [&'static str],
    /// Files to write into the temporary folder first.
    files: Vec<(&'static str, Vec<u8>)>,
    /// The expected exit code.
    code: i32,
    /// Words the first line of the error message must hold.
    first_line: &'static [&'static str],
    /// Environment variables to set; `{dir}` is the temporary folder.
    env: &'static [(&'static str, &'static str)],
}

fn case(
    name: &'static str,
    args: &'static [&'static str],
    files: Vec<(&'static str, Vec<u8>)>,
    first_line: &'static [&'static str],
) -> Case {
    Case { name, args, files, code: 2, first_line, env: &[] }
}

/// A file named `name` holding `bytes`.
fn file(name: &'static str, bytes: impl Into<Vec<u8>>) -> Vec<(&'static str, Vec<u8>)> {
    vec![(name, bytes.into())]
}

fn good_cloud() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/demo/cloud_bin_0.ply")
        .display()
        .to_string()
}

/// An ASCII PLY header for `n` vertices with float x, y, z.
fn ply_ascii(n: usize, body: &str) -> String {
    format!(
        "ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n{body}"
    )
}

/// A PCD header for `n` points of x, y, z floats, with the given DATA line.
fn pcd(n: &str, data: &str) -> String {
    format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
}

const PAIRS_HEADER: &str =
    "name\tdataset\tsource\ttarget\tre_max_deg\tte_max_m\tvoxel_m\ttarget_from_source\n";
const IDENTITY: &str = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";

/// A `pairs.tsv` of rows (`name`, `voxel_m`, `target_from_source`), each pairing the demo cloud with
/// itself.
fn pairs(rows: &[(&str, &str, &str)]) -> Vec<u8> {
    let good = good_cloud();
    let mut text = PAIRS_HEADER.to_string();
    for (name, voxel, m) in rows {
        writeln!(text, "{name}\tx\t{good}\t{good}\t15\t0.3\t{voxel}\t{m}").unwrap();
    }
    text.into_bytes()
}

/// A grid of `side`^3 points spaced `step_m` apart.
fn cube(side: usize, step_m: f32) -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(side * side * side);
    for i in 0..side {
        for j in 0..side {
            for k in 0..side {
                out.push([i as f32 * step_m, j as f32 * step_m, k as f32 * step_m]);
            }
        }
    }
    out
}

/// A pseudo-random binary blob (xorshift), not text.
fn binary_blob(len: usize) -> Vec<u8> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    (0..len)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 32) as u8
        })
        .collect()
}

fn cases() -> Vec<Case> {
    let mut ply_body_shifted = String::new();
    for i in 0..40 {
        // One value too many on the second vertex: every later vertex would shift.
        let extra = if i == 1 { " 0.5" } else { "" };
        writeln!(ply_body_shifted, "{} {} {}{extra}", i as f32 * 0.1, (i % 7) as f32 * 0.1, (i % 3) as f32)
            .unwrap();
    }
    let mut ply_body_missing = String::new();
    for i in 0..40 {
        // One value missing on the third vertex, a stray one later: the count still adds up.
        match i {
            2 => writeln!(ply_body_missing, "{} {}", i as f32 * 0.1, 0.2).unwrap(),
            20 => writeln!(ply_body_missing, "{} {} {} 0.7", i as f32 * 0.1, 0.2, 0.3).unwrap(),
            _ => writeln!(ply_body_missing, "{} {} {}", i as f32 * 0.1, (i % 5) as f32 * 0.1, 1.0).unwrap(),
        }
    }
    let mut header_only_binary = ply_binary(&[]);
    header_only_binary = String::from_utf8(header_only_binary)
        .unwrap()
        .replace("element vertex 0", "element vertex 1000")
        .into_bytes();
    header_only_binary.extend_from_slice(&[0u8; 120]);
    let f4: Vec<u8> = (0..30).flat_map(|i| (i as f32 * 0.1).to_le_bytes()).collect();
    let huge = ply_ascii(3, "0 0 0\n3e38 3e38 3e38\n-3e38 -3e38 -3e38\n");

    vec![
        // PLY headers.
        case(
            "PLY: a property line with two names",
            &["register", "{dir}/prop.ply", "{good}"],
            file(
                "prop.ply",
                "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x y\nproperty float z\nend_header\n0 0 0\n1 1 1\n",
            ),
            &[
                "prop.ply",
                "PLY header line 4: expected `property <type> <name>`",
                "found `property float x y`",
            ],
        ),
        case(
            "PLY: an unknown header keyword",
            &["register", "{dir}/keyword.ply", "{good}"],
            file("keyword.ply", "ply\nformat ascii 1.0\nelemnt vertex 2\nend_header\n"),
            &["keyword.ply", "PLY header line 3: `elemnt` is not a header keyword"],
        ),
        case(
            "PLY: a header without end_header",
            &["register", "{dir}/truncated_header.ply", "{good}"],
            file("truncated_header.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"),
            &["truncated_header.ply"],
        ),
        case(
            "PLY: four billion vertices in 4 bytes",
            &["register", "{dir}/absurd.ply", "{good}"],
            file(
                "absurd.ply",
                "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0",
            ),
            &["absurd.ply", "4000000000"],
        ),
        case(
            "PLY: no z property",
            &["register", "{dir}/no_z.ply", "{good}"],
            file(
                "no_z.ply",
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n0 0\n",
            ),
            &["no_z.ply"],
        ),
        case(
            "PLY: not a PLY at all (a PNG)",
            &["register", "{dir}/png.ply", "{good}"],
            file("png.ply", &b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR"[..]),
            &["png.ply"],
        ),
        case(
            "PLY: CR-only line endings",
            &["register", "{dir}/cr.ply", "{good}"],
            file("cr.ply", ply_ascii(1, "0 0 0\n").replace('\n', "\r")),
            &["cr.ply", "the file uses CR line endings"],
        ),
        // PLY bodies.
        case(
            "PLY: a binary body shorter than its count",
            &["register", "{dir}/short_body.ply", "{good}"],
            file("short_body.ply", header_only_binary),
            &["short_body.ply"],
        ),
        case(
            "PLY: a word where a number belongs",
            &["register", "{dir}/word.ply", "{good}"],
            file("word.ply", ply_ascii(2, "0 0 0\n1 one 2\n")),
            &["word.ply", "line 9"],
        ),
        case(
            "PLY: misaligned ASCII, one value too many",
            &["register", "{dir}/shifted.ply", "{good}"],
            file("shifted.ply", ply_ascii(40, &ply_body_shifted)),
            &["shifted.ply", "line 9", "vertex 1 has more values than its properties"],
        ),
        case(
            "PLY: misaligned ASCII, one value missing and a stray one later",
            &["register", "{dir}/missing.ply", "{good}"],
            file("missing.ply", ply_ascii(40, &ply_body_missing)),
            &["missing.ply", "line 10", "vertex 2"],
        ),
        case(
            "PLY: no vertices",
            &["register", "{dir}/empty.ply", "{good}"],
            file("empty.ply", ply_ascii(0, "")),
            &["empty.ply", "no points"],
        ),
        case(
            "PLY: a NaN coordinate",
            &["register", "{dir}/nan.ply", "{good}"],
            file("nan.ply", ply_ascii(2, "0 0 0\n1 nan 0\n")),
            &["nan.ply", "non-finite"],
        ),
        case(
            "PLY: a cloud spanning +-3e38 m",
            &["register", "{dir}/huge.ply", "{good}"],
            file("huge.ply", huge),
            &["huge.ply", "the cloud's extent is too large", "6.000e38 x 6.000e38 x 6.000e38 m"],
        ),
        // PCD.
        case(
            "PCD: SIZE and FIELDS disagree",
            &["register", "{dir}/sizes.pcd", "{good}"],
            file("sizes.pcd", pcd("1", "ascii").replace("SIZE 4 4 4", "SIZE 4 4") + "0 0 0\n"),
            &["sizes.pcd"],
        ),
        case(
            "PCD: no DATA line",
            &["register", "{dir}/no_data.pcd", "{good}"],
            file("no_data.pcd", pcd("1", "ascii").replace("DATA ascii\n", "")),
            &["no_data.pcd", "DATA"],
        ),
        case(
            "PCD: a binary body shorter than POINTS",
            &["register", "{dir}/short.pcd", "{good}"],
            file("short.pcd", [pcd("1000", "binary").into_bytes(), vec![0u8; 24]].concat()),
            &["short.pcd"],
        ),
        case(
            "PCD: a billion points declared",
            &["register", "{dir}/absurd.pcd", "{good}"],
            file("absurd.pcd", pcd("1000000000", "binary")),
            &["absurd.pcd"],
        ),
        case(
            "PCD: an unknown DATA type",
            &["register", "{dir}/data.pcd", "{good}"],
            file("data.pcd", pcd("1", "zip")),
            &["data.pcd", "unknown DATA type"],
        ),
        case(
            "PCD: a word in an ASCII body",
            &["register", "{dir}/word.pcd", "{good}"],
            file("word.pcd", pcd("2", "ascii") + "0 0 0\n1 x 2\n"),
            &["word.pcd"],
        ),
        // XYZ.
        case(
            "XYZ: two values on a line",
            &["register", "{dir}/two.xyz", "{good}"],
            file("two.xyz", "0 0 0\n1 2\n"),
            &["two.xyz", "line 2"],
        ),
        case(
            "XYZ: words",
            &["register", "{dir}/words.xyz", "{good}"],
            file("words.xyz", "x y z\n"),
            &["words.xyz", "line 1"],
        ),
        case(
            "XYZ: an infinite coordinate",
            &["register", "{dir}/inf.xyz", "{good}"],
            file("inf.xyz", "0 0 0\n1 inf 0\n"),
            &["inf.xyz", "non-finite"],
        ),
        case(
            "XYZ: CR-only line endings",
            &["register", "{dir}/cr.xyz", "{good}"],
            file("cr.xyz", "0 0 0\r1 0 0\r0 1 0\r0 0 1\r"),
            &["cr.xyz", "the file uses CR line endings"],
        ),
        // NPY.
        case(
            "NPY: no magic string",
            &["register", "{dir}/magic.npy", "{good}"],
            file("magic.npy", &b"NUMPY\x01\x00\x10\x00{}"[..]),
            &["magic.npy", "magic"],
        ),
        case(
            "NPY: integers",
            &["register", "{dir}/ints.npy", "{good}"],
            file("ints.npy", npy("{'descr': '<i4', 'fortran_order': False, 'shape': (10, 3), }", &f4[..120])),
            &["ints.npy", "'<i4'"],
        ),
        case(
            "NPY: two columns",
            &["register", "{dir}/cols.npy", "{good}"],
            file("cols.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (15, 2), }", &f4)),
            &["cols.npy", "(15, 2)"],
        ),
        case(
            "NPY: data shorter than the shape",
            &["register", "{dir}/short.npy", "{good}"],
            file(
                "short.npy",
                npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000, 3), }", &f4),
            ),
            &["short.npy"],
        ),
        case(
            "NPY: a header that runs past the end",
            &["register", "{dir}/header.npy", "{good}"],
            file("header.npy", &b"\x93NUMPY\x01\x00\xff\xff{'descr'"[..]),
            &["header.npy"],
        ),
        // KITTI and LAS.
        case(
            "KITTI .bin: not a multiple of 16 bytes",
            &["register", "{dir}/scan.bin", "{good}"],
            file("scan.bin", vec![0u8; 100]),
            &["scan.bin", "16"],
        ),
        case(
            "LAS: not a LAS file",
            &["register", "{dir}/noise.las", "{good}"],
            file("noise.las", binary_blob(2000)),
            &["noise.las", "LAS"],
        ),
        case(
            "LAZ: not a LAZ file",
            &["register", "{dir}/noise.laz", "{good}"],
            file("noise.laz", binary_blob(2000)),
            &["noise.laz", "LAS"],
        ),
        // Manifests.
        case(
            "eval: a binary file as the manifest",
            &["eval", "{dir}/binary.tsv"],
            file("binary.tsv", binary_blob(3000)),
            &["binary.tsv", "not a text file (binary data at byte"],
        ),
        case(
            "eval: a header-only manifest",
            &["eval", "{dir}/header_only.tsv"],
            file("header_only.tsv", PAIRS_HEADER),
            &["header_only.tsv", "the manifest holds no pairs"],
        ),
        case(
            "eval: voxel_m = 0",
            &["eval", "{dir}/zero.tsv"],
            file("zero.tsv", pairs(&[("a", "0", IDENTITY)])),
            &["zero.tsv", "line 2", "voxel_m"],
        ),
        case(
            "eval: voxel_m = -0.05",
            &["eval", "{dir}/negative.tsv"],
            file("negative.tsv", pairs(&[("a", "-0.05", IDENTITY)])),
            &["negative.tsv", "line 2", "voxel_m"],
        ),
        case(
            "eval: a name twice",
            &["eval", "{dir}/twice.tsv"],
            file("twice.tsv", pairs(&[("a", "0.05", IDENTITY), ("a", "0.05", IDENTITY)])),
            &["twice.tsv", "pair `a` is already on line 2"],
        ),
        case(
            "eval: ground truth with scale 2",
            &["eval", "{dir}/scale.tsv"],
            file("scale.tsv", pairs(&[("a", "0.05", "2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1")])),
            &["scale.tsv", "is not a rigid transform"],
        ),
        case(
            "eval: ground truth all zeros",
            &["eval", "{dir}/zeros.tsv"],
            file("zeros.tsv", pairs(&[("a", "0.05", "0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0")])),
            &["zeros.tsv", "is not a rigid transform"],
        ),
        case(
            "eval: --methods names none",
            &["eval", "{dir}/one.tsv", "--methods", ","],
            file("one.tsv", pairs(&[("a", "0.05", IDENTITY)])),
            &["--methods names no method"],
        ),
        case(
            "eval: a gt.log whose fragments are all missing",
            &["eval", "{dir}/gt.log"],
            file("gt.log", "0 1 60\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
            &["every fragment pair of the gt.log is missing"],
        ),
        case(
            "batch: a binary file as the manifest",
            &["batch", "{dir}/binary.tsv"],
            file("binary.tsv", binary_blob(3000)),
            &["binary.tsv", "not a text file (binary data at byte"],
        ),
        // Settings.
        case(
            "config: num_seeds = 1e12",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[solver]\nnum_seeds = 1000000000000\n"),
            &["c.toml", "solver.num_seeds"],
        ),
        case(
            "config: num_seeds past usize / 3",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[solver]\nnum_seeds = 6148914691236517206\n"),
            &["c.toml", "solver.num_seeds"],
        ),
        case(
            "config: normal_max_neighbors = 1e12",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[features]\nnormal_max_neighbors = 1000000000000\n"),
            &["c.toml", "features.normal_max_neighbors"],
        ),
        case(
            "config: fpfh_max_neighbors = 1e12",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[features]\nfpfh_max_neighbors = 1000000000000\n"),
            &["c.toml", "features.fpfh_max_neighbors"],
        ),
        case(
            "config: max_iterations = 1e8 with a NaN tolerance",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[refine]\nmax_iterations = 100000000\ntolerance_m = nan\n"),
            &["c.toml", "refine."],
        ),
        case(
            "config: a NaN tolerance",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[refine]\ntolerance_rad = nan\n"),
            &["c.toml", "refine.tolerance_rad"],
        ),
        case(
            "config: a negative tolerance",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[refine]\ntolerance_m = -1.0\n"),
            &["c.toml", "refine.tolerance_m"],
        ),
        case(
            "config: threads = 1000000",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[model]\nthreads = 1000000\n"),
            &["c.toml", "model.threads"],
        ),
        case(
            "config: an unknown field",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[solver]\nnum_seedz = 3\n"),
            &["c.toml", "TOML parse error at line 2"],
        ),
        case(
            "config: a binary file",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", binary_blob(500)),
            &["c.toml", "not a text file"],
        ),
        case(
            "config: not TOML",
            &["register", "{good}", "{good}", "--config", "{dir}/c.toml"],
            file("c.toml", "[solver\n"),
            &["c.toml", "TOML parse error at line 1"],
        ),
        case(
            "--threads 5000",
            &["--threads", "5000", "register", "{good}", "{good}"],
            vec![],
            &["--threads must be at most 1024, got 5000"],
        ),
        case("--threads 5000 config", &["--threads", "5000", "config"], vec![], &["--threads"]),
        case(
            "--threads -1",
            &["--threads", "-1", "config"],
            vec![],
            &["invalid value '-1' for '--threads <N>'"],
        ),
        case(
            "--inlier-threshold-m nan",
            &["register", "{good}", "{good}", "--inlier-threshold-m", "NaN"],
            vec![],
            &["--inlier-threshold-m must be a positive number of metres, got NaN"],
        ),
        case(
            "--voxel-size-m -1",
            &["register", "{good}", "{good}", "--voxel-size-m", "-1"],
            vec![],
            &["--voxel-size-m must be a positive number of metres, got -1"],
        ),
        case(
            "--voxel-size-m=-1",
            &["register", "{good}", "{good}", "--voxel-size-m=-1"],
            vec![],
            &["--voxel-size-m must be a positive number of metres, got -1"],
        ),
        case(
            "--voxel-size-m 1e-6 on a 10 m cloud",
            &["register", "{dir}/cube.ply", "{good}", "--voxel-size-m", "1e-6"],
            file("cube.ply", ply_binary(&cube(10, 1.0))),
            &["voxel size 0.000001 m is too small"],
        ),
        case(
            "--voxel-size-m 1e-6 on a 1 m cube of a million points",
            &["register", "{dir}/cube_1m.ply", "{good}", "--voxel-size-m", "1e-6"],
            file("cube_1m.ply", ply_binary(&cube(100, 0.01))),
            &[
                "cube_1m.ply",
                "the source cloud: voxel size 0.000001 m is too small for a cloud spanning 0.990 x 0.990 x 0.990 m",
                "it keeps 1000000 of its 1000000 points",
            ],
        ),
        case(
            "solve: more correspondences than method sc2 takes",
            &["solve", "{dir}/many.npy", "--inlier-threshold-m", "0.1"],
            file(
                "many.npy",
                npy(
                    "{'descr': '<f4', 'fortran_order': False, 'shape': (32769, 6), }",
                    &(0..32769 * 6)
                        .flat_map(|i| ((i % 1013) as f32 * 0.01).to_le_bytes())
                        .collect::<Vec<u8>>(),
                ),
            ),
            &["many.npy", "32769 correspondences: method sc2 takes at most 32768"],
        ),
        // Models.
        case(
            "--model missing.onnx",
            &["register", "{good}", "{good}", "--model", "{dir}/missing.onnx"],
            vec![],
            &["missing.onnx"],
        ),
        case(
            "--model DIR",
            &["register", "{good}", "{good}", "--model", "{dir}"],
            vec![],
            &["is a folder; expected an ONNX model file"],
        ),
        case(
            "--model not-a-model.onnx",
            &["register", "{good}", "{good}", "--model", "{dir}/bogus.onnx"],
            file("bogus.onnx", "not a model"),
            &["bogus.onnx"],
        ),
        Case {
            env: &[("ORT_DYLIB_PATH", "{dir}/libonnxruntime.so")],
            ..case(
                "--method dfc with ORT_DYLIB_PATH at a file that is not a library",
                &["register", "{good}", "{good}", "--method", "dfc"],
                file("libonnxruntime.so", "not a library"),
                &["ONNX Runtime: cannot load the library", "libonnxruntime.so"],
            )
        },
        // The default method needs no ONNX Runtime: a broken ORT_DYLIB_PATH is never loaded.
        Case {
            code: 0,
            env: &[("ORT_DYLIB_PATH", "{dir}/libonnxruntime.so")],
            ..case(
                "the default method with ORT_DYLIB_PATH at a file that is not a library",
                &["register", "{good}", "{good}"],
                file("libonnxruntime.so", "not a library"),
                &[],
            )
        },
        case(
            "--method sc2 with --model",
            &["register", "{good}", "{good}", "--method", "sc2", "--model", "{dir}/bogus.onnx"],
            file("bogus.onnx", "not a model"),
            &["is for --method dfc, not --method sc2"],
        ),
    ]
}

/// What one run of the binary gave.
struct Run {
    code: Option<i32>,
    stderr: String,
    elapsed: Duration,
    peak_rss_bytes: Option<u64>,
}

/// The peak resident memory of process `pid` so far (Linux; `None` elsewhere or once it exited).
fn peak_rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
}

/// Runs the binary with `args` and the environment variables `env` in `dir`, killing it after
/// [`TIME_LIMIT`].
fn run(dir: &Path, args: &[String], env: &[(&str, String)]) -> Run {
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dfc"))
        .args(args)
        .envs(env.iter().map(|(k, v)| (k, v)))
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Stderr is read on its own thread so that a chatty child cannot block on a full pipe.
    let mut pipe = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = pipe.read_to_string(&mut s);
        s
    });
    let mut peak = None;
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.code();
        }
        peak = peak_rss_bytes(child.id()).max(peak);
        if start.elapsed() > TIME_LIMIT {
            child.kill().unwrap();
            child.wait().unwrap();
            break None;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    Run { code, stderr: reader.join().unwrap(), elapsed: start.elapsed(), peak_rss_bytes: peak }
}

#[test]
fn every_bad_input_exits_with_its_message_in_bounded_time_and_memory() {
    let good = good_cloud();
    let mut failures = Vec::new();
    for case in cases() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().display().to_string();
        for (name, bytes) in &case.files {
            std::fs::write(dir.path().join(name), bytes).unwrap();
        }
        let args: Vec<String> =
            case.args.iter().map(|a| a.replace("{dir}", &d).replace("{good}", &good)).collect();
        let env: Vec<(&str, String)> = case.env.iter().map(|(k, v)| (*k, v.replace("{dir}", &d))).collect();
        let r = run(dir.path(), &args, &env);
        // The message's first line (warnings may come before it).
        let first = r.stderr.lines().find(|l| l.contains("error")).unwrap_or_default();
        let mut wrong = Vec::new();
        if r.code.is_none() {
            wrong.push(format!("killed after {:?} (or ended by a signal)", r.elapsed));
        } else if r.code != Some(case.code) {
            wrong.push(format!("exit code {:?}, expected {}", r.code, case.code));
        }
        for word in case.first_line {
            if !first.contains(word) {
                wrong.push(format!("the message's first line lacks `{word}`"));
            }
        }
        if r.stderr.contains("panicked") {
            wrong.push("panicked".to_string());
        }
        if let Some(peak) = r.peak_rss_bytes.filter(|&p| p > MEMORY_LIMIT_BYTES) {
            wrong.push(format!("peak memory {} MB", peak >> 20));
        }
        if !wrong.is_empty() {
            failures.push(format!(
                "{}: {}\n  dfc {}\n  stderr: {}",
                case.name,
                wrong.join("; "),
                args.join(" "),
                r.stderr.trim()
            ));
        }
    }
    assert!(failures.is_empty(), "{} cases failed:\n{}", failures.len(), failures.join("\n"));
}
