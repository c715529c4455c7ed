//! The real `dfc` binary, run in a temporary folder: outputs, exit codes, and bad input.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dfc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dfc")).args(args).output().unwrap()
}

fn data(rel: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(rel).display().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// The one JSON Lines record of `o`'s output: checks its `type` and returns its `data`.
fn record(o: &Output, kind: &str) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(stdout(o).trim()).unwrap();
    assert_eq!(v["type"], kind, "{v}");
    assert_eq!(v["data"]["schema_version"], dfc_core::report::SCHEMA_VERSION, "{v}");
    v["data"].take()
}

#[test]
fn register_demo_pair_plain_and_json() {
    let (s, t, gt) = (data("demo/cloud_bin_1.ply"), data("demo/cloud_bin_0.ply"), data("demo/gt.txt"));
    let o = dfc(&["register", &s, &t, "--preset", "indoor", "--gt", &gt]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("against ground truth: RE"), "{}", stdout(&o));

    let o = dfc(&["register", &s, &t, "--preset", "indoor", "--gt", &gt, "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let v = record(&o, "registration");
    assert_eq!(v["verified"], true);
    let m = v["target_from_source"].as_array().unwrap();
    assert_eq!(m.len(), 4);
    assert!(m.iter().all(|r| r.as_array().unwrap().len() == 4));
    for key in ["fitness", "num_correspondences", "num_inliers", "voxel_size_m", "timings_ms"] {
        assert!(!v[key].is_null(), "missing {key}");
    }
    assert!(v["gt"]["re_deg"].as_f64().unwrap() < 5.0);
    assert!(v["gt"]["te_m"].as_f64().unwrap() < 0.1);
    assert_eq!(v["method"], "sc2", "the default, whether or not ONNX Runtime is found: {v}");
    // Method dfc: the shipped indoor model (embedded) and the fetched runtime.
    let o = dfc(&["register", &s, &t, "--preset", "indoor", "--gt", &gt, "--json", "--method", "dfc"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = record(&o, "registration");
    assert_eq!(v["method"], "dfc", "{v}");
    assert!(v["timings_ms"]["network"].as_f64().unwrap() > 0.0, "{v}");
    assert!(v["gt"]["re_deg"].as_f64().unwrap() < 5.0 && v["gt"]["te_m"].as_f64().unwrap() < 0.1, "{v}");
}

#[test]
fn method_dfc_errors_name_the_model() {
    let good = data("demo/cloud_bin_0.ply");
    let o = dfc(&["register", &good, &good, "--method", "dfc", "--model", "/nonexistent/m.onnx"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("/nonexistent/m.onnx"), "{}", stderr(&o));
    let dir = tempfile::tempdir().unwrap();
    let bogus = write(dir.path(), "bogus.onnx", b"not a model");
    let o = dfc(&["register", &good, &good, "--method", "dfc", "--model", &bogus]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("bogus.onnx") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
    // --model selects method dfc; with another method, or a folder for a file, exit 2.
    let o = dfc(&["register", &good, &good, "--model", "/nonexistent/m.onnx"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("/nonexistent/m.onnx"), "{}", stderr(&o));
    let o = dfc(&["register", &good, &good, "--method", "sc2", "--model", &bogus]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is for --method dfc, not --method sc2"), "{}", stderr(&o));
    let folder = dir.path().display().to_string();
    let o = dfc(&["register", &good, &good, "--method", "dfc", "--model", &folder]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("is a folder; expected an ONNX model file"), "{}", stderr(&o));
    let o = dfc(&["eval", &data("demo/pairs.tsv"), "--model", &bogus]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("add dfc to --methods"), "{}", stderr(&o));
    // A library file that is not one: exit 2, naming it.
    let lib = write(dir.path(), "libonnxruntime.so", b"not a library");
    let o = dfc(&["register", &good, &good, "--method", "dfc", "--onnxruntime", &lib]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("ONNX Runtime: cannot load the library"), "{}", stderr(&o));
    assert!(stderr(&o).contains(&lib) && !stderr(&o).contains("panicked"), "{}", stderr(&o));
    let o = dfc(&["register", &good, &good, "--method", "dfc", "--onnxruntime", "/nonexistent/ort"]);
    // An explicit library path that does not exist falls through to the other places; the
    // repository's third_party copy is found, so this still registers.
    assert_ne!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn output_writes_the_aligned_source() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("aligned.ply");
    let o = dfc(&[
        "register",
        &data("demo/cloud_bin_1.ply"),
        &data("demo/cloud_bin_0.ply"),
        "--output",
        out.to_str().unwrap(),
        "--no-refine",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let aligned = dfc_core::io::read_cloud(&out).unwrap();
    let source = dfc_core::io::read_cloud(data("demo/cloud_bin_1.ply")).unwrap();
    assert_eq!(aligned.len(), source.len());
}

#[test]
fn eval_demo_manifest_json_lines() {
    let o = dfc(&["eval", &data("demo/pairs.tsv"), "--methods", "geometric,ransac", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> =
        stdout(&o).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let pairs: Vec<_> = lines.iter().filter(|l| l["type"] == "pair").collect();
    assert_eq!(pairs.len(), 2);
    assert!(pairs.iter().all(|p| p["data"]["success"] == true));
    assert!(
        lines
            .iter()
            .any(|l| l["type"] == "summary" && l["data"]["dataset"] == "all" && l["data"]["recall"] == 1.0)
    );
}

/// `dfc register --json` and a `dfc eval --json` pair line on the same pair and settings: the
/// same registration fields (the schema of `dfc_core::report`), with the same values where the
/// pipeline is deterministic; each adds only its own context around them.
#[test]
fn register_and_eval_write_the_same_registration_fields() {
    let (s, t) = (data("demo/cloud_bin_1.ply"), data("demo/cloud_bin_0.ply"));
    let o = dfc(&["--json", "register", &s, &t, "--preset", "indoor", "--method", "geometric"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let reg = record(&o, "registration");
    let o = dfc(&["--json", "eval", &data("demo/pairs.tsv"), "--methods", "geometric"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let lines: Vec<serde_json::Value> =
        stdout(&o).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let pair = &lines.iter().find(|l| l["type"] == "pair").unwrap()["data"];
    assert!(lines.iter().all(|l| l["data"]["schema_version"] == dfc_core::report::SCHEMA_VERSION));

    // The schema's own keys, from the type itself.
    let r: dfc_core::report::RegistrationReport = serde_json::from_value(reg.clone()).unwrap();
    let schema = serde_json::to_value(&r).unwrap();
    let keys = |v: &serde_json::Value, extra: &[&str]| -> Vec<String> {
        let mut k: Vec<String> =
            v.as_object().unwrap().keys().filter(|k| !extra.contains(&k.as_str())).cloned().collect();
        k.sort();
        k
    };
    assert_eq!(keys(&reg, &["source", "target"]), keys(&schema, &[]));
    assert_eq!(keys(pair, &["name", "dataset", "success", "gt"]), keys(&schema, &[]));
    assert_eq!(keys(&reg["timings_ms"], &[]), keys(&pair["timings_ms"], &[]));
    for (k, v) in schema.as_object().unwrap() {
        if k != "timings_ms" {
            assert_eq!(&pair[k], v, "{k}");
        }
    }
    assert!(pair["gt"]["num_inliers"].as_u64().unwrap() > 0, "{pair}");
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

/// Every bad input: exit code 2, one message naming the file, no panic.
#[test]
fn bad_input_exits_2_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = data("demo/cloud_bin_0.ply");
    let mut header_only = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nproperty float y\nproperty float z\nend_header\n".to_vec();
    header_only.extend_from_slice(&[0u8; 120]);
    let cases: Vec<(String, &str)> = vec![
        (d.join("missing.ply").display().to_string(), "missing.ply"),
        (write(d, "empty.ply", b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n"), "no points"),
        (write(d, "nan.xyz", b"0 0 0\n1 nan 0\n"), "non-finite"),
        (write(d, "inf.xyz", b"0 0 0\n1 inf 0\n"), "non-finite"),
        (write(d, "truncated_header.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"), "truncated_header.ply"),
        (write(d, "truncated_body.ply", &header_only), "truncated_body.ply"),
        (write(d, "absurd.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0"), "4000000000"),
        (write(d, "text.ply", b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n1 one 2\n"), "text.ply"),
        (write(d, "garbage.ply", b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR"), "garbage.ply"),
        (write(d, "cloud.obj", b"v 0 0 0\n"), "unknown point-cloud format"),
        (write(d, "tiny.xyz", b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n"), "after downsampling"),
    ];
    for (path, needle) in &cases {
        let o = dfc(&["register", path, &good, "--preset", "indoor"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{path}: {err}");
        assert!(err.contains(needle), "{path}: expected `{needle}` in: {err}");
        assert!(!err.contains("panicked"), "{path}: {err}");
        let name = Path::new(path).file_name().unwrap().to_str().unwrap();
        if !needle.contains("downsampling") {
            assert!(err.contains(name), "{path}: the message must name the file: {err}");
        }
    }
}

#[test]
fn bad_options_exit_2() {
    let good = data("demo/cloud_bin_0.ply");
    for args in [
        vec!["register", &good, &good, "--preset", "underwater"],
        vec!["register", &good, &good, "--method", "magic"],
        vec!["register", &good, &good, "--voxel-size-m", "-1"],
        vec!["register", &good],
        vec!["eval", "/nonexistent/pairs.tsv"],
    ] {
        let o = dfc(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"));
    }
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "bad.toml", b"[solver]\nnum_seedz = 3\n");
    let o = dfc(&["register", &good, &good, "--config", &cfg]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("num_seedz") && stderr(&o).contains("bad.toml"), "{}", stderr(&o));
    // Settings that used to abort (allocation) or hang: refused at once, naming the field.
    for (name, text, field) in [
        ("seeds.toml", &b"[solver]\nnum_seeds = 1000000000000\n"[..], "solver.num_seeds"),
        (
            "neighbours.toml",
            &b"[features]\nfpfh_max_neighbors = 1000000000000\n"[..],
            "features.fpfh_max_neighbors",
        ),
        (
            "icp.toml",
            &b"[refine]\nmax_iterations = 100000000\ntolerance_m = -1.0\n"[..],
            "refine.max_iterations",
        ),
        ("threads.toml", &b"[model]\nthreads = 1000000\n"[..], "model.threads"),
    ] {
        let cfg = write(dir.path(), name, text);
        let t = std::time::Instant::now();
        let o = dfc(&["register", &good, &good, "--config", &cfg]);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains(field), "{name}: {}", stderr(&o));
        assert!(t.elapsed().as_secs() < 10, "{name} took {:?}", t.elapsed());
    }
    let o = dfc(&["--threads", "5000", "config"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--threads"), "{}", stderr(&o));
}

#[test]
fn unreliable_result_exits_1() {
    // A plane registered to itself: any in-plane motion fits, so nothing can be verified.
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::new();
    for i in 0..10_000 {
        writeln!(text, "{} {} 0", (i % 100) as f32 * 0.02, (i / 100) as f32 * 0.02).unwrap();
    }
    let p = write(dir.path(), "plane.xyz", text.as_bytes());
    let o = dfc(&["register", &p, &p, "--preset", "indoor", "--json"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let v = record(&o, "registration");
    assert_eq!(v["verified"], false);
    assert!(v["reason"].as_str().unwrap().contains("plane"));
}

#[test]
fn config_prints_toml_that_reads_back() {
    let o = dfc(&["config", "--preset", "outdoor"]);
    assert_eq!(o.status.code(), Some(0));
    let c = dfc_core::Config::from_toml(&stdout(&o)).unwrap();
    assert_eq!(c.preprocess.voxel_size_m, Some(0.3));
}

#[test]
fn methods_and_presets_are_checked_naming_the_valid_ones() {
    let o = dfc(&["config", "--method", " ransac", "--preset", "object"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let c = dfc_core::Config::from_toml(&stdout(&o)).unwrap();
    assert_eq!(c.solver.method, dfc_core::Method::Ransac);
    assert_eq!(c.preprocess.auto_voxel_target_points, 5000);
    // Every option under its documentation; the ones chosen from the data commented out.
    assert!(stdout(&o).contains("# Most samples.\nmax_iterations = 100000\n"), "{}", stdout(&o));
    assert!(stdout(&o).contains("\n# voxel_size_m =\n"), "{}", stdout(&o));
    for (bad, want) in [
        (vec!["config", "--method", "icp"], "`geometric`, `sc2`, `ransac` or `dfc`"),
        (vec!["eval", "pairs.tsv", "--methods", "sc2,icp"], "`geometric`, `sc2`, `ransac` or `dfc`"),
        (vec!["config", "--preset", "underwater"], "indoor, outdoor, object"),
    ] {
        let o = dfc(&bad);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(want), "{bad:?}: {}", stderr(&o));
    }
}

#[test]
fn save_correspondences_then_solve_them() {
    let dir = tempfile::tempdir().unwrap();
    let npy = dir.path().join("corr.npy");
    let o = dfc(&[
        "register",
        &data("demo/cloud_bin_1.ply"),
        &data("demo/cloud_bin_0.ply"),
        "--preset",
        "indoor",
        "--save-correspondences",
        npy.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for method in ["geometric", "ransac"] {
        let o = dfc(&[
            "solve",
            npy.to_str().unwrap(),
            "--inlier-threshold-m",
            "0.1",
            "--method",
            method,
            "--gt",
            &data("demo/gt.txt"),
            "--json",
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let v = record(&o, "solve");
        assert!(v["gt"]["re_deg"].as_f64().unwrap() < 5.0, "{v}");
        assert!(v["num_inliers"].as_u64().unwrap() > 100);
        assert!(v["gt"]["num_inliers"].as_u64().unwrap() > 100, "{v}");
        // No clouds: what needs them is null, and the report still parses as the schema.
        assert!(v["fitness"].is_null() && v["voxel_size_m"].is_null(), "{v}");
        let r: dfc_core::report::RegistrationReport = serde_json::from_value(v).unwrap();
        assert_eq!(r.method.name(), method);
    }
    let bad = write(dir.path(), "bad.txt", b"1 2 3\n");
    let o = dfc(&["solve", &bad, "--inlier-threshold-m", "0.1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.txt") && stderr(&o).contains("expected 6"), "{}", stderr(&o));
}

#[test]
fn synth_is_deterministic_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    for (out, threads) in [(&a, "1"), (&b, "2")] {
        let o = dfc(&[
            "--threads",
            threads,
            "synth",
            "--kind",
            "object",
            "--pairs",
            "2",
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    let manifest = std::fs::read_to_string(a.join("pairs.tsv")).unwrap();
    assert_eq!(manifest, std::fs::read_to_string(b.join("pairs.tsv")).unwrap());
    let pairs = dfc_core::io::manifest::read_pairs_tsv(&a.join("pairs.tsv")).unwrap();
    assert_eq!(pairs.len(), 2);
    for p in &pairs {
        let rel = p.source.strip_prefix(&a).unwrap();
        assert_eq!(std::fs::read(&p.source).unwrap(), std::fs::read(b.join(rel)).unwrap(), "{rel:?}");
    }
    let o = dfc(&["eval", a.join("pairs.tsv").to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for bad in [
        vec!["synth", "--kind", "indoor", "--pairs", "0", "--out", "x"],
        vec!["synth", "--kind", "indoor", "--pairs", "2", "--overlap", "0.5-0.2", "--out", "x"],
        vec!["synth", "--kind", "mars", "--pairs", "1", "--out", "x"],
    ] {
        let o = dfc(&bad);
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
}

#[test]
fn multiway_writes_poses_and_reports_ate() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let seq = data("multiway/redkitchen4/sequence.tsv");
    let poses = dir.join("poses.tsv").display().to_string();
    let map = dir.join("map.ply").display().to_string();
    let o = dfc(&[
        "multiway",
        "--gt",
        &seq,
        "--preset",
        "indoor",
        "--poses-out",
        &poses,
        "--map-out",
        &map,
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = record(&o, "multiway");
    assert_eq!(v["fragments"].as_array().unwrap().len(), 4);
    assert_eq!(v["pairs"], 6);
    assert!(v["gt"]["ate_cm"].as_f64().unwrap() < 2.5, "{}", v["gt"]);
    for key in ["describe", "pairwise", "graph", "refine", "total"] {
        assert!(v["timings_ms"][key].is_number(), "missing timings_ms.{key}");
    }
    // The poses file is a sequence.tsv that reads back, with the clouds it was given.
    let back = dfc_core::io::sequence::read_sequence_tsv(Path::new(&poses)).unwrap();
    assert_eq!(back.len(), 4);
    assert!(back.iter().all(|f| f.cloud.exists()), "{back:?}");
    assert!(dfc_core::io::read_cloud(&map).unwrap().len() > 5_000);

    // Plain output, the clouds given one by one.
    let clouds: Vec<String> = back.iter().map(|f| f.cloud.display().to_string()).collect();
    let mut args = vec!["multiway", "--preset", "indoor"];
    args.extend(clouds.iter().map(String::as_str));
    let o = dfc(&args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stdout(&o).contains("6 pairs: 6 verified"), "{}", stdout(&o));
}

#[test]
fn multiway_bad_input_exits_2() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let one = data("demo/cloud_bin_0.ply");
    let o = dfc(&["multiway", &one, "--preset", "indoor"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("at least two clouds"), "{}", stderr(&o));
    let missing = dir.join("nope.ply").display().to_string();
    let o = dfc(&["multiway", &one, &missing, "--preset", "indoor"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.ply"), "{}", stderr(&o));
    let seq = data("multiway/redkitchen4/sequence.tsv");
    let o = dfc(&["multiway", &one, &data("demo/cloud_bin_1.ply"), "--gt", &seq]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("has 4 fragments, but 2 clouds"), "{}", stderr(&o));
    let o = dfc(&["multiway"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn multiway_unconnected_fragment_exits_1() {
    let tmp = tempfile::tempdir().unwrap();
    // A sphere: no pair with the kitchen fragments can verify.
    let points: Vec<[f32; 3]> = (0..20_000)
        .map(|i| {
            let (u, v) = (i as f32 * 0.618_034 % 1.0, (i as f32 + 0.5) / 20_000.0);
            let (theta, z) = (u * std::f32::consts::TAU, 2.0 * v - 1.0);
            let r = (1.0 - z * z).sqrt();
            [1.5 * r * theta.cos(), 1.5 * r * theta.sin(), 1.5 * z]
        })
        .collect();
    let sphere = tmp.path().join("sphere.ply");
    dfc_core::io::write_ply(&sphere, &dfc_core::PointCloud::new(points)).unwrap();
    let sphere = sphere.display().to_string();
    let (a, b) = (data("demo/cloud_bin_0.ply"), data("demo/cloud_bin_1.ply"));
    let o = dfc(&["multiway", &a, &b, &sphere, "--preset", "indoor", "--json"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let v = record(&o, "multiway");
    assert_eq!(v["fragments"][1]["registered"], true);
    assert_eq!(v["fragments"][2]["registered"], false);
    assert_eq!(v["unregistered"][0], "sphere");
}

/// Issue 14, item 7: manifests that cannot be run are refused before any pair runs, with exit 2
/// and a message naming the manifest (and the line).
#[test]
fn eval_refuses_manifests_it_cannot_run() {
    let dir = tempfile::tempdir().unwrap();
    let header = "name\tdataset\tsource\ttarget\tre_max_deg\tte_max_m\tvoxel_m\ttarget_from_source\n";
    let id = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1";
    let demo = data("demo/cloud_bin_0.ply");
    let row =
        |name: &str, voxel: &str, m: &str| format!("{name}\tx\t{demo}\t{demo}\t15\t0.3\t{voxel}\t{m}\n");
    for (file, text, want) in [
        ("empty.tsv", header.to_string(), "the manifest holds no pairs"),
        ("zero.tsv", format!("{header}{}", row("a", "0", id)), "line 2: `voxel_m` must be a positive number"),
        (
            "twice.tsv",
            format!("{header}{}{}", row("a", "0.05", id), row("a", "0.05", id)),
            "pair `a` is already on line 2",
        ),
        (
            "scale.tsv",
            format!("{header}{}", row("a", "0.05", "2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1")),
            "is not a rigid transform",
        ),
    ] {
        let path = write(dir.path(), file, text.as_bytes());
        let t = std::time::Instant::now();
        let o = dfc(&["eval", &path]);
        assert_eq!(o.status.code(), Some(2), "{file}: {}", stderr(&o));
        assert!(stderr(&o).contains(want) && stderr(&o).contains(file), "{file}: {}", stderr(&o));
        assert!(t.elapsed().as_secs() < 10);
    }
    let good = write(dir.path(), "good.tsv", format!("{header}{}", row("a", "0.05", id)).as_bytes());
    let o = dfc(&["eval", &good, "--methods", ","]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--methods names no method"), "{}", stderr(&o));
    let o = dfc(&["eval", &good, "--datasets", "kitti"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--datasets kitti"), "{}", stderr(&o));
    let log = write(dir.path(), "gt.log", b"0 1 60\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let o = dfc(&["eval", &log]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("every fragment pair of the gt.log is missing"), "{}", stderr(&o));
}

/// Issue 17, formats: `--output` writes PLY or PCD by its extension, with the source's normals
/// and colours moved along; an unknown extension is refused before any work.
#[test]
fn output_format_by_extension_keeps_normals_and_colours() {
    let dir = tempfile::tempdir().unwrap();
    let mut source = dfc_core::io::read_cloud(data("demo/cloud_bin_1.ply")).unwrap();
    let n = source.len();
    source.normals =
        Some((0..n).map(|i| if i % 2 == 0 { [0.0, 0.0, 1.0] } else { [0.6, 0.8, 0.0] }).collect());
    source.colors = Some((0..n).map(|i| [(i % 256) as u8, (i / 256 % 256) as u8, 42]).collect());
    let src = dir.path().join("coloured.ply");
    dfc_core::io::write_cloud(&src, &source).unwrap();
    let (src, tgt) = (src.display().to_string(), data("demo/cloud_bin_0.ply"));
    for ext in ["pcd", "ply", "PCD"] {
        let out = dir.path().join(format!("aligned.{ext}"));
        let o =
            dfc(&["register", &src, &tgt, "--preset", "indoor", "--json", "--output", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let bytes = std::fs::read(&out).unwrap();
        let magic: &[u8] = if ext.eq_ignore_ascii_case("pcd") { b"# .PCD" } else { b"ply\n" };
        assert!(bytes.starts_with(magic), "{ext}: {:?}", &bytes[..8]);
        let t = record(&o, "registration")["target_from_source"].clone();
        let t: Vec<Vec<f64>> = serde_json::from_value(t).unwrap();
        let aligned = dfc_core::io::read_cloud(&out).unwrap();
        assert_eq!(aligned.colors, source.colors, "{ext}");
        for (i, (p, q)) in source.points.iter().zip(&aligned.points).enumerate().step_by(997) {
            let moved: Vec<f64> =
                (0..3).map(|r| (0..3).map(|c| t[r][c] * f64::from(p[c])).sum::<f64>() + t[r][3]).collect();
            assert!((0..3).all(|k| (moved[k] - f64::from(q[k])).abs() < 1e-5), "{ext} point {i}");
            let (a, b) = (source.normals.as_ref().unwrap()[i], aligned.normals.as_ref().unwrap()[i]);
            let rotated: Vec<f64> = (0..3).map(|r| (0..3).map(|c| t[r][c] * f64::from(a[c])).sum()).collect();
            assert!((0..3).all(|k| (rotated[k] - f64::from(b[k])).abs() < 1e-5), "{ext} normal {i}");
        }
    }
    for name in ["aligned.xyz", "aligned"] {
        let out = dir.path().join(name);
        let o = dfc(&["register", &src, &tgt, "--preset", "indoor", "--output", out.to_str().unwrap()]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("cannot write a point cloud as") && err.contains(name), "{err}");
        assert!(err.contains(".ply, .pcd") && !err.contains("panicked"), "{err}");
        assert!(!out.exists());
    }
    let o = dfc(&["multiway", &src, &tgt, "--preset", "indoor", "--map-out", "map.obj"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("`.obj`"), "{}", stderr(&o));
}

/// Issue 17, formats: the new readers' bad input exits 2 with the file named.
#[test]
fn new_formats_bad_input_exits_2_with_the_file_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = data("demo/cloud_bin_0.ply");
    let scan = std::fs::read(data("formats/kitti_000000_cut.bin")).unwrap();
    let laz = std::fs::read(data("formats/laspy_utm.laz")).unwrap();
    let las = std::fs::read(data("formats/laspy_utm.las")).unwrap();
    let pcd = std::fs::read(data("formats/open3d_compressed.pcd")).unwrap();
    let cases: Vec<(String, &str)> = vec![
        (write(d, "cut.bin", &scan[..100]), "16-byte records"),
        (write(d, "empty.bin", b""), "no points"),
        (write(d, "half.laz", &laz[..laz.len() / 2]), "cannot read LAS/LAZ"),
        (write(d, "short.las", &las[..las.len() - 260]), "declares 1029 points but the file holds 1019"),
        (write(d, "text.las", b"x y z\n1 2 3\n"), "cannot read LAS/LAZ"),
        (write(d, "cut.pcd", &pcd[..pcd.len() - 1000]), "compressed bytes but holds"),
    ];
    for (path, needle) in &cases {
        let o = dfc(&["register", path, &good, "--preset", "indoor"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{path}: {err}");
        assert!(err.contains(needle), "{path}: expected `{needle}` in: {err}");
        assert!(!err.contains("panicked"), "{path}: {err}");
        let name = Path::new(path).file_name().unwrap().to_str().unwrap();
        assert!(err.contains(name), "{path}: the message must name the file: {err}");
    }
}

/// Issue 17, formats: a KITTI velodyne `.bin` and a LAZ file register like any other cloud, the
/// LAZ one's survey coordinates kept (the source is the target moved by a known transform).
#[test]
fn kitti_bin_and_laz_register() {
    let dir = tempfile::tempdir().unwrap();
    let scan = data("formats/kitti_000000_cut.bin");
    let laz = data("formats/laspy_utm.laz");
    for (what, target) in [("kitti", scan), ("laz", laz)] {
        let cloud = dfc_core::io::read_cloud(&target).unwrap();
        // Rotate 10 degrees about z around the first point and shift 1 m: p' = R (p - c) + c + d.
        let (s, c) = 10f64.to_radians().sin_cos();
        let c0 = cloud.coordinates_m().next().unwrap();
        let moved: Vec<[f64; 3]> = cloud
            .coordinates_m()
            .map(|p| {
                let (x, y) = (p[0] - c0[0], p[1] - c0[1]);
                [c * x - s * y + c0[0] + 1.0, s * x + c * y + c0[1], p[2]]
            })
            .collect();
        let src = dir.path().join(format!("{what}_moved.ply"));
        dfc_core::io::write_cloud(&src, &dfc_core::PointCloud::from_f64(&moved, None)).unwrap();
        let o = dfc(&["register", src.to_str().unwrap(), &target, "--preset", "outdoor", "--json"]);
        assert!(matches!(o.status.code(), Some(0 | 1)), "{what}: {}", stderr(&o));
        let v = record(&o, "registration");
        let t: Vec<Vec<f64>> = serde_json::from_value(v["target_from_source"].clone()).unwrap();
        // The truth is the inverse: the yaw is -10 degrees.
        let yaw = t[1][0].atan2(t[0][0]).to_degrees();
        assert!((yaw + 10.0).abs() < 1.0, "{what}: yaw {yaw}: {v}");
        let back: Vec<f64> =
            (0..3).map(|r| (0..3).map(|k| t[r][k] * moved[0][k]).sum::<f64>() + t[r][3]).collect();
        let err = (0..3).map(|k| (back[k] - c0[k]).powi(2)).sum::<f64>().sqrt();
        assert!(err < 0.3, "{what}: the first point lands {err} m from where it belongs: {v}");
    }
}
