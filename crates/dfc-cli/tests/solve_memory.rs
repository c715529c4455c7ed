//! Issue 14, defect 3: `dfc solve` takes memory linear in the number of correspondences with
//! `geometric`, and sc2's bit matrix stays within its bound at its limit of 32768. The
//! million-correspondence run takes minutes (the degrees are N^2 / 2 pair tests), so it is a
//! script, `scripts/memory_large_n.py` (BENCHMARKS.md, "Memory at large N"); this test keeps
//! 100 000 in the suite.

use std::process::{Command, Stdio};
use std::time::Duration;

mod common;

/// `n` correspondences in a 10 m cube, the first 5 % following a rotation of 90 degrees about z
/// and a translation of (1, 2, 3) m, as an (n, 6) float32 NPY.
fn npy(n: usize) -> Vec<u8> {
    let mut state = 11u64;
    let mut rnd = move || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((state >> 40) as f32) / (1u64 << 24) as f32 * 10.0 - 5.0
    };
    let mut data = Vec::with_capacity(n * 24);
    for i in 0..n {
        let p = [rnd(), rnd(), rnd()];
        let q = if i < n / 20 { [-p[1] + 1.0, p[0] + 2.0, p[2] + 3.0] } else { [rnd(), rnd(), rnd()] };
        for v in p.iter().chain(&q) {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    common::npy(&format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({n}, 6), }}"), &data)
}

/// Runs `dfc solve FILE --method METHOD --json`: the exit code, the number of inliers and the
/// peak resident memory in bytes (sampled from /proc; `None` elsewhere).
fn solve(file: &std::path::Path, method: &str) -> (Option<i32>, u64, Option<u64>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dfc"))
        .args(["--threads", "2", "solve"])
        .arg(file)
        .args(["--inlier-threshold-m", "0.1", "--method", method, "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut s).unwrap();
        s
    });
    let mut peak = None;
    let code = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status.code();
        }
        let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).ok();
        let hwm = status.as_deref().and_then(|s| {
            let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
            Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
        });
        peak = peak.max(hwm);
        std::thread::sleep(Duration::from_millis(5));
    };
    let v: serde_json::Value = serde_json::from_str(reader.join().unwrap().trim()).unwrap();
    (code, v["data"]["num_inliers"].as_u64().unwrap(), peak)
}

#[test]
fn solve_memory_stays_linear() {
    let dir = tempfile::tempdir().unwrap();
    // (count, method, bound): measured 26 MB (geometric, 100k) and 135 MB (sc2, 32768).
    for (n, method, bound_mb) in [(100_000usize, "geometric", 100u64), (32_768, "sc2", 250)] {
        let file = dir.path().join(format!("c{n}.npy"));
        std::fs::write(&file, npy(n)).unwrap();
        let (code, inliers, peak) = solve(&file, method);
        assert_eq!(code, Some(0), "{method} at {n}");
        assert!(inliers >= (n / 20) as u64, "{method} at {n}: {inliers} inliers");
        if let Some(peak) = peak {
            println!("{method} at {n}: peak {} MB", peak >> 20);
            assert!(peak < bound_mb << 20, "{method} at {n}: peak {} MB", peak >> 20);
        }
    }
}
