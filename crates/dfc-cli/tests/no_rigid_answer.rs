//! Issue 14, defect 5: geometry that supports no rigid answer comes back `NOT verified` (exit 1)
//! from every method, through the real binary. A noisy flat floor (4 cm noise) has no features
//! that fix the motion within its plane; a cloud mirrored in x has no rigid motion onto itself.
//! Both used to be `verified` (the floor by `geometric` and `dfc` in some seeds, with chance
//! inlier counts; the mirror by every method at the indoor preset, with about 700 inliers).
//! The data are generated here, deterministically.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

const METHODS: [&str; 4] = ["sc2", "geometric", "ransac", "dfc"];

/// A binary little-endian PLY of `points`.
fn write_ply(path: &Path, points: &[[f32; 3]]) {
    std::fs::write(path, common::ply_binary(points)).unwrap();
}

/// The points of the demo cloud (a binary PLY of float x, y, z).
fn demo_cloud() -> Vec<[f32; 3]> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/demo/cloud_bin_0.ply");
    let bytes = std::fs::read(path).unwrap();
    let end = b"end_header\n";
    let body = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    bytes[body..]
        .chunks_exact(12)
        .map(|c| std::array::from_fn(|k| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap())))
        .collect()
}

/// Uniform numbers in [0, 1) from a 64-bit LCG seeded by `seed`.
fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(1);
    move || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// 20000 points uniform on a 4 x 4 m floor, heights Gaussian with a 4 cm standard deviation.
fn noisy_floor(seed: u64) -> Vec<[f32; 3]> {
    let mut u = uniform(seed);
    (0..20_000)
        .map(|_| {
            let (x, y) = (4.0 * u(), 4.0 * u());
            // Box-Muller.
            let z = 0.04 * (-2.0 * (1.0 - u()).ln()).sqrt() * (std::f64::consts::TAU * u()).cos();
            [x as f32, y as f32, z as f32]
        })
        .collect()
}

/// `dfc register SOURCE TARGET --json ARGS`: the exit code and the registration record.
fn register(source: &Path, target: &Path, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let o = Command::new(env!("CARGO_BIN_EXE_dfc"))
        .arg("register")
        .args([source, target])
        .arg("--json")
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!stderr.contains("panicked"), "{stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let v: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("not a JSON record ({e}): {stdout}\n{stderr}"));
    (o.status.code(), v["data"].clone())
}

#[test]
fn a_noisy_flat_floor_is_not_verified_by_any_method() {
    let dir = tempfile::tempdir().unwrap();
    let runs: Vec<(u64, &str)> = (0..4)
        .map(|s| (s, "sc2"))
        .chain(METHODS[1..].iter().enumerate().map(|(i, m)| (10 + i as u64, *m)))
        .collect();
    for (seed, method) in runs {
        let (a, b) = (dir.path().join(format!("a{seed}.ply")), dir.path().join(format!("b{seed}.ply")));
        write_ply(&a, &noisy_floor(2 * seed));
        write_ply(&b, &noisy_floor(2 * seed + 1));
        let (code, r) = register(&a, &b, &["--preset", "indoor", "--method", method]);
        assert_eq!(code, Some(1), "floor {seed}, {method}: {r}");
        assert_eq!(r["verified"], false, "floor {seed}, {method}: {r}");
        let reason = r["reason"].as_str().unwrap_or_default();
        assert!(
            reason.contains("of the points lie within the inlier threshold (0.100 m) of one plane"),
            "floor {seed}, {method}: {reason}"
        );
    }
}

#[test]
fn a_cloud_against_its_mirror_image_is_not_verified_by_any_method() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = demo_cloud();
    let (mirrored, original) = (dir.path().join("mirrored.ply"), dir.path().join("original.ply"));
    write_ply(&mirrored, &cloud.iter().map(|p| [-p[0], p[1], p[2]]).collect::<Vec<_>>());
    write_ply(&original, &cloud);
    let mut runs: Vec<(&str, &[&str])> = METHODS.iter().map(|m| (*m, &["--preset", "indoor"][..])).collect();
    // The automatic voxel (0.016 m here): `geometric` verified it with 138 inliers.
    runs.push(("geometric", &[]));
    for (method, args) in runs {
        let (code, r) = register(&mirrored, &original, &[args, &["--method", method]].concat());
        assert_eq!(code, Some(1), "{method} {args:?}: {r}");
        assert_eq!(r["verified"], false, "{method} {args:?}: {r}");
        let reason = r["reason"].as_str().unwrap_or_default();
        assert!(
            reason.starts_with("mirror image: a reflection explains") || reason.starts_with("ambiguous"),
            "{method} {args:?}: {reason}"
        );
    }
}
