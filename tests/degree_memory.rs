//! Issue 14, item 3: the compatibility degrees (the first stage of the `geometric` solver and the
//! learned model's degree input) take memory linear in the number of correspondences. Its own
//! test binary, so the process's peak memory is this test's.

use dfc_core::Correspondences;
use dfc_core::solver::compatibility::SoaCorrespondences;

/// The process's peak resident memory, bytes (Linux; `None` elsewhere).
fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[test]
fn degrees_of_150k_correspondences_fit_in_150_mb() {
    let n = 150_000usize;
    let mut state = 7u64;
    let mut rnd = move || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((state >> 40) as f32) / (1u64 << 24) as f32 * 10.0 - 5.0
    };
    let source: Vec<[f32; 3]> = (0..n).map(|_| [rnd(), rnd(), rnd()]).collect();
    let target: Vec<[f32; 3]> = (0..n).map(|_| [rnd(), rnd(), rnd()]).collect();
    let corr = Correspondences::from_points(source, target).unwrap();
    let before = peak_rss_bytes();
    let degrees = SoaCorrespondences::new(&corr).degrees(100.0);
    assert_eq!(degrees.len(), n);
    assert!(degrees.iter().all(|d| d.is_finite() && *d >= 0.0));
    let (Some(before), Some(after)) = (before, peak_rss_bytes()) else {
        println!("skipped the memory check: no /proc/self/status on this system");
        return;
    };
    // One block-private vector per block at once was N / 64 x N floats: 1.4 GB here.
    let grown = after.saturating_sub(before);
    println!("peak memory grew by {} MB", grown / 1_000_000);
    assert!(grown < 150_000_000, "the degrees took {} MB", grown / 1_000_000);
}
