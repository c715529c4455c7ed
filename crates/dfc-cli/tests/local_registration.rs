//! `dfc refine` and `dfc evaluate` (issue 17, local registration), the real binary: convergence
//! from a perturbed ground truth on the demo pair, `Open3D`'s numbers, `--output`, and bad input.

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

fn transform(v: &serde_json::Value) -> dfc_core::Transform {
    let mut m = [[0.0; 4]; 4];
    for (r, row) in v.as_array().unwrap().iter().enumerate() {
        for (c, x) in row.as_array().unwrap().iter().enumerate() {
            m[r][c] = x.as_f64().unwrap();
        }
    }
    dfc_core::Transform::from_matrix(&m)
}

fn demo() -> (String, String, dfc_core::Transform) {
    let gt = dfc_core::io::transform::read_transform(Path::new(&data("demo/gt.txt"))).unwrap();
    (data("demo/cloud_bin_1.ply"), data("demo/cloud_bin_0.ply"), gt)
}

#[test]
fn refine_converges_from_a_perturbed_truth_with_every_method() {
    let (s, t, gt) = demo();
    let init = data("local_registration/init_5deg_20cm.txt");
    let start = dfc_core::metrics::pose_error(
        &dfc_core::io::transform::read_transform(Path::new(&init)).unwrap(),
        &gt,
    );
    // 5 deg (5.011: gt.txt's rotation is orthonormal to 1e-5 only) and 20 cm.
    assert!((start.rotation_deg - 5.0).abs() < 0.02 && (start.translation_m - 0.2).abs() < 1e-9, "{start:?}");
    for method in ["point-to-point", "point-to-plane", "gicp"] {
        let o = dfc(&[
            "refine",
            &s,
            &t,
            "--init",
            &init,
            "--method",
            method,
            "--threshold-m",
            "0.2",
            "--max-iterations",
            "200",
            "--json",
        ]);
        assert_eq!(o.status.code(), Some(0), "{method}: {}{}", stdout(&o), stderr(&o));
        let v = record(&o, "refinement");
        assert_eq!(v["converged"], true, "{method}: {v}");
        assert_eq!(v["method"], method.replace('-', "_"));
        assert_eq!((v["threshold_m"].as_f64(), v["threshold_auto"].as_bool()), (Some(0.2), Some(false)));
        assert_eq!(v["init"], init);
        let e = dfc_core::metrics::pose_error(&transform(&v["target_from_source"]), &gt);
        println!(
            "{method}: {} iterations, RE {:.3} deg, TE {:.4} m, fitness {}",
            v["iterations"], e.rotation_deg, e.translation_m, v["fitness"]
        );
        assert!(e.rotation_deg < 1.5 && e.translation_m < 0.05, "{method}: {e:?}");
        assert!(v["fitness"].as_f64().unwrap() > 0.9, "{method}: {v}");
        for key in ["load", "downsample", "normals", "refine", "evaluate", "total"] {
            assert!(v["timings_ms"][key].as_f64().is_some(), "{method}: no timings_ms.{key}: {v}");
        }
    }
    // The plain text names what happened.
    let o = dfc(&["refine", &s, &t, "--init", &init, "--threshold-m", "0.2"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("converged after") && stdout(&o).contains("point_to_plane"),
        "{}",
        stdout(&o)
    );
}

/// `t` as a 4x4 text file with every digit (`{:.17e}`).
fn write_transform(path: &Path, t: &dfc_core::Transform) {
    let mut text = String::new();
    for r in t.to_matrix() {
        writeln!(text, "{:.17e} {:.17e} {:.17e} {:.17e}", r[0], r[1], r[2], r[3]).unwrap();
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn refine_converges_far_from_zero() {
    // The demo pair moved 5000 km out, written as PLY doubles, and the perturbed truth moved with
    // it, its rotation printed with 6 decimals (a rotation to 1e-6 only: made one about the far
    // zero instead of about the clouds, that would move them by metres).
    let (s, t, gt) = demo();
    let dir = tempfile::tempdir().unwrap();
    let by = [500_000.0, 5_000_000.0, 100.0];
    let far = |path: &str, name: &str| {
        let c = dfc_core::io::read_cloud(Path::new(path)).unwrap();
        let moved: Vec<[f64; 3]> = c.coordinates_m().map(|p| [0, 1, 2].map(|k| p[k] + by[k])).collect();
        let out = dir.path().join(name);
        dfc_core::io::write_ply(&out, &dfc_core::PointCloud::from_f64(&moved, None)).unwrap();
        out.display().to_string()
    };
    let (fs, ft) = (far(&s, "far_source.ply"), far(&t, "far_target.ply"));
    let mut init =
        dfc_core::io::transform::read_transform(Path::new(&data("local_registration/init_5deg_20cm.txt")))
            .unwrap();
    init.rotation = init.rotation.map(|row| row.map(|v| (v * 1e6).round() / 1e6));
    let init_path = dir.path().join("init_far.txt");
    write_transform(&init_path, &init.from_relative(by));
    let o =
        dfc(&["refine", &fs, &ft, "--init", init_path.to_str().unwrap(), "--threshold-m", "0.2", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));
    let v = record(&o, "refinement");
    let refined = transform(&v["target_from_source"]);
    let e = dfc_core::metrics::pose_error(&refined.relative_to(by), &gt);
    println!(
        "far from zero: {} iterations, RE {:.3} deg, TE {:.4} m, fitness {}",
        v["iterations"], e.rotation_deg, e.translation_m, v["fitness"]
    );
    assert!(e.rotation_deg < 1.5 && e.translation_m < 0.05, "{e:?}");
    assert!(v["fitness"].as_f64().unwrap() > 0.9, "{v}");
    assert_ne!(v["origin_m"], serde_json::json!([0.0, 0.0, 0.0]), "{v}");
}

#[test]
fn refine_that_does_not_converge_exits_1_with_its_pose() {
    let (s, t, _) = demo();
    let init = data("local_registration/init_5deg_20cm.txt");
    let o =
        dfc(&["refine", &s, &t, "--init", &init, "--threshold-m", "0.2", "--max-iterations", "1", "--json"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let v = record(&o, "refinement");
    assert_eq!((v["converged"].as_bool(), v["iterations"].as_u64()), (Some(false), Some(1)));
}

#[test]
fn refine_output_is_the_source_moved_and_evaluate_agrees() {
    let (s, t, _) = demo();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("aligned.ply");
    let init = data("demo/gt.txt");
    let o = dfc(&[
        "refine",
        &s,
        &t,
        "--init",
        &init,
        "--method",
        "gicp",
        "--output",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = record(&o, "refinement");
    // No --threshold-m: twice the voxel register would choose.
    assert_eq!(v["threshold_auto"], true);
    let thr = v["threshold_m"].as_f64().unwrap();
    assert!(thr > 0.01 && thr < 0.2, "{v}");
    // The written cloud is the source moved by the result: it evaluates as the result does,
    // under the identity.
    let tmat = dir.path().join("t.txt");
    let refined = transform(&v["target_from_source"]);
    let mut text = String::new();
    for r in refined.to_matrix() {
        writeln!(text, "{:.17e} {:.17e} {:.17e} {:.17e}", r[0], r[1], r[2], r[3]).unwrap();
    }
    std::fs::write(&tmat, text).unwrap();
    let thr_s = thr.to_string();
    let direct = record(
        &dfc(&["evaluate", &s, &t, "--transform", tmat.to_str().unwrap(), "--threshold-m", &thr_s, "--json"]),
        "evaluation",
    );
    assert_eq!(direct["num_correspondences"], v["num_correspondences"], "{direct} {v}");
    assert_eq!(direct["fitness"], v["fitness"]);
    let ident = dir.path().join("identity.txt");
    std::fs::write(&ident, "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").unwrap();
    let moved = record(
        &dfc(&[
            "evaluate",
            out.to_str().unwrap(),
            &t,
            "--transform",
            ident.to_str().unwrap(),
            "--threshold-m",
            &thr_s,
            "--json",
        ]),
        "evaluation",
    );
    assert_eq!(moved["num_source_points"], v["num_source_points"]);
    // f32 rounding of the written points may move a point across the threshold, no more.
    let (a, b) = (moved["num_correspondences"].as_i64().unwrap(), v["num_correspondences"].as_i64().unwrap());
    assert!((a - b).abs() <= 2, "{a} vs {b}");
}

#[test]
fn refine_output_is_ply_or_pcd_by_the_extension_with_colours_kept() {
    let (_, t, _) = demo();
    let dir = tempfile::tempdir().unwrap();
    // A coloured source, so that the colours' way through --output shows.
    let mut coloured = dfc_core::io::read_cloud(Path::new(&data("demo/cloud_bin_1.ply"))).unwrap();
    let colours: Vec<[u8; 3]> = (0..coloured.len()).map(|i| [(i % 251) as u8, (i % 13) as u8, 200]).collect();
    coloured = coloured.with_colors(Some(colours.clone()));
    let s = dir.path().join("coloured.ply");
    dfc_core::io::write_cloud(&s, &coloured).unwrap();
    let s = s.display().to_string();
    let init = data("demo/gt.txt");
    let mut clouds = Vec::new();
    for name in ["aligned.ply", "aligned.pcd", "ALIGNED.PCD"] {
        let out = dir.path().join(name);
        let o = dfc(&["refine", &s, &t, "--init", &init, "--output", out.to_str().unwrap(), "--json"]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
        let bytes = std::fs::read(&out).unwrap();
        let pcd = name.to_ascii_lowercase().ends_with(".pcd");
        assert_eq!(bytes.starts_with(b"ply\n"), !pcd, "{name}: PLY bytes only for .ply");
        let back = dfc_core::io::read_cloud(&out).unwrap();
        assert_eq!(back.colors.as_deref(), Some(colours.as_slice()), "{name}: the colours are kept");
        clouds.push(back.coordinates_m().collect::<Vec<_>>());
    }
    assert_eq!(clouds[0], clouds[1], "the same points in PLY and PCD");
    // Another extension: exit 2 naming the file, before any work, nothing written.
    let bad = dir.path().join("aligned.xyz");
    let o = dfc(&["refine", &s, &t, "--init", &init, "--output", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("aligned.xyz") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
    assert!(!bad.exists());
}

#[test]
fn evaluate_prints_open3d_numbers() {
    let (s, t, _) = demo();
    let golden: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("local_registration/open3d.json")).unwrap())
            .unwrap();
    let case = golden["evaluations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["transform"] == "gt" && c["threshold_m"] == 0.05)
        .unwrap();
    let gt = data("demo/gt.txt");
    let o = dfc(&["evaluate", &s, &t, "--transform", &gt, "--threshold-m", "0.05", "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let v = record(&o, "evaluation");
    assert_eq!(v["num_correspondences"], case["num_correspondences"]);
    assert!((v["fitness"].as_f64().unwrap() - case["fitness"].as_f64().unwrap()).abs() <= 1e-6);
    assert_eq!((v["source"].as_str(), v["transform"].as_str()), (Some(s.as_str()), Some(gt.as_str())));
    let info = v["information_matrix"].as_array().unwrap();
    assert!(info.len() == 6 && info.iter().all(|r| r.as_array().unwrap().len() == 6), "{v}");
    let o = dfc(&["evaluate", &s, &t, "--transform", &gt, "--threshold-m", "0.05"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        stdout(&o)
            .contains(&format!("({} of 19082 source points within 0.05 m", case["num_correspondences"])),
        "{}",
        stdout(&o)
    );
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.display().to_string()
}

/// Bad input and bad options: exit code 2, a message naming the file or the option, no panic.
#[test]
fn bad_input_exits_2_naming_the_problem() {
    let (s, t, _) = demo();
    let dir = tempfile::tempdir().unwrap();
    let gt = data("demo/gt.txt");
    let short = write(dir.path(), "short.txt", b"1 0 0 0\n0 1 0 0\n0 0 1 0\n");
    let shear = write(dir.path(), "shear.txt", b"1 0.5 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    let words = write(dir.path(), "words.txt", b"identity\n");
    let garbage = write(dir.path(), "garbage.ply", b"not a ply file at all");
    let missing = dir.path().join("missing.txt").display().to_string();
    let config = write(dir.path(), "c.toml", b"seed = 1\n");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["refine", &s, &t, "--init", &missing], "missing.txt"),
        (vec!["refine", &s, &t, "--init", &short], "holds 12 numbers, expected 16"),
        (vec!["refine", &s, &t, "--init", &shear], "not a rigid transform"),
        (vec!["refine", &s, &t, "--init", &words], "`identity`, which is not a number"),
        (vec!["refine", &garbage, &t, "--init", &gt], "garbage.ply"),
        (vec!["refine", &s, &missing, "--init", &gt], "missing.txt"),
        (
            vec!["refine", &s, &t, "--init", &gt, "--method", "icp"],
            "`point_to_point`, `point_to_plane` or `gicp`",
        ),
        (vec!["refine", &s, &t, "--init", &gt, "--threshold-m=-1"], "threshold_m"),
        (vec!["refine", &s, &t, "--init", &gt, "--threshold-m", "nan"], "threshold_m"),
        (vec!["refine", &s, &t, "--init", &gt, "--max-iterations", "0"], "max_iterations"),
        (vec!["refine", &s, &t, "--init", &gt, "--neighbors", "2"], "num_neighbors"),
        (vec!["refine", &s, &t, "--init", &gt, "--voxel-size-m", "0"], "voxel_size_m"),
        (vec!["refine", &s, &t], "--init"),
        (vec!["--config", &config, "refine", &s, &t, "--init", &gt], "c.toml"),
        (vec!["evaluate", &s, &t, "--transform", &gt], "--threshold-m"),
        (vec!["evaluate", &s, &t, "--transform", &gt, "--threshold-m", "0"], "--threshold-m"),
        (vec!["evaluate", &s, &t, "--transform", &short, "--threshold-m", "0.1"], "short.txt"),
        (vec!["evaluate", &s, &garbage, "--transform", &gt, "--threshold-m", "0.1"], "garbage.ply"),
        (vec!["evaluate", &s, &t, "--threshold-m", "0.1"], "--transform"),
    ];
    for (args, want) in cases {
        let o = dfc(&args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: wanted {want:?} in {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
