//! Replays the fuzz targets' seed corpus (`fuzz/corpus/<target>/`, and any crashing input added
//! there as a regression) through the same reader calls as the fuzz targets
//! (`fuzz/src/readers.rs`), on the stable toolchain: no input may panic. Errors are fine, but the
//! valid seeds must be accepted (so the replay reaches the readers' bodies, not only their first
//! check) and the seeds that are malformed on purpose must be rejected. Each seed is also cut
//! short and has bytes flipped, a cheap deterministic taste of what the fuzzer does.

#[path = "../fuzz/src/readers.rs"]
mod readers;

use std::path::{Path, PathBuf};

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

/// The seeds that must be rejected, by file name, with a word of the message.
/// Every other seed is valid, except the inputs that libFuzzer found (`crash-*`, `timeout-*`,
/// `oom-*`), added as regressions.
const REJECTED: [(&str, &str); 4] = [
    ("misaligned_ascii.ply", "PLY line 10: vertex 1 has more values"),
    ("cr_line_endings.ply", "the file uses CR line endings"),
    ("cr_line_endings.xyz", "the file uses CR line endings"),
    ("non_rigid.tsv", "not a rigid transform"),
];

/// Cut-short and byte-flipped versions of `data`: 16 prefixes and 16 single-byte changes,
/// spread over the input.
fn variants(data: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    if data.is_empty() {
        return out;
    }
    for k in 0..16 {
        out.push(data[..data.len() * k / 16].to_vec());
        let mut flipped = data.to_vec();
        let at = (data.len() * k / 16 + k * 7) % data.len();
        flipped[at] = flipped[at].wrapping_add(0x5b);
        out.push(flipped);
    }
    out
}

#[test]
fn every_seed_replays_without_panic_and_the_valid_ones_are_read() {
    let scratch = tempfile::tempdir().unwrap();
    for target in readers::TARGETS {
        let files = corpus(target);
        assert!(!files.is_empty(), "fuzz/corpus/{target} holds no seeds");
        let mut accepted = 0;
        for file in &files {
            let name = file.file_name().unwrap().to_str().unwrap();
            let data = std::fs::read(file).unwrap();
            let got = readers::run(target, &data, scratch.path());
            match REJECTED.iter().find(|(n, _)| *n == name) {
                Some((_, word)) => {
                    let e = got.expect_err(&format!("{target}/{name} must be rejected"));
                    assert!(e.contains(word), "{target}/{name}: expected `{word}` in: {e}");
                }
                None if ["crash-", "timeout-", "oom-"].iter().any(|p| name.starts_with(p)) => {}
                None => {
                    got.unwrap_or_else(|e| panic!("{target}/{name} must be read: {e}"));
                    accepted += 1;
                }
            }
            for v in variants(&data) {
                let _ = readers::run(target, &v, scratch.path());
            }
        }
        assert!(accepted > 0, "no seed of {target} is accepted");
    }
}

#[test]
fn empty_and_random_bytes_are_rejected_by_every_reader() {
    let scratch = tempfile::tempdir().unwrap();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let noise: Vec<u8> = (0..4096)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 24) as u8
        })
        .collect();
    for target in readers::TARGETS {
        for data in [&b""[..], &noise[..]] {
            // KITTI scans have no header: any multiple of 16 bytes with finite values is one.
            // An empty gt.log is read as no pairs (`dfc eval` then refuses it), an empty config
            // file as the defaults.
            let got = readers::run(target, data, scratch.path());
            let exempt =
                if data.is_empty() { ["gt_log", "config"].contains(&target) } else { target == "kitti_bin" };
            if !exempt {
                assert!(got.is_err(), "{target} accepted {} bytes of noise", data.len());
            }
        }
    }
}
