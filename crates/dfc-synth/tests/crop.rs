//! `dfc synth --from-real`: cropped pairs keep an exact ground truth, land in the overlap range,
//! and are reproducible (same seed, any thread count: identical files).

use std::path::Path;

use dfc_core::io::manifest::{PairSpec, format_pairs_tsv, read_pairs_tsv};
use dfc_core::{Point, PointCloud, Transform};
use dfc_synth::crop::{CropOptions, CropResult, PreparedPair, write_from_real};
use dfc_synth::stats::overlap_ratio;

/// A small room in world coordinates (metres): a floor, two walls, a box and a ball, sampled
/// every 4 cm, with a little deterministic jitter so that no two surfaces are grids alike.
fn room() -> Vec<[f64; 3]> {
    let mut pts = Vec::new();
    let s = 0.04;
    let n = (3.0 / s) as i32;
    let jitter = |i: i32, j: i32| f64::from((i * 7919 + j * 104_729).rem_euclid(97)) / 97.0 * 0.01;
    for i in 0..n {
        for j in 0..n {
            let (u, v) = (f64::from(i) * s, f64::from(j) * s);
            pts.push([u + jitter(i, j), v, 0.0]); // floor
            if j < n * 2 / 3 {
                pts.push([u, 0.0, v + jitter(j, i)]); // wall y = 0
                pts.push([0.0, u + jitter(i, j), v]); // wall x = 0
            }
        }
    }
    // A box on the floor.
    for i in 0..15 {
        for j in 0..15 {
            let (u, v) = (0.8 + f64::from(i) * s, 0.8 + f64::from(j) * s);
            pts.push([u, v, 0.6]);
            pts.push([u, 0.8, v - 0.2]);
            pts.push([0.8, u, v - 0.2]);
        }
    }
    // A ball.
    for i in 0..40 {
        for j in 0..20 {
            let (a, b) =
                (f64::from(i) * std::f64::consts::TAU / 40.0, f64::from(j) * std::f64::consts::PI / 20.0);
            pts.push([2.0 + 0.3 * b.sin() * a.cos(), 1.8 + 0.3 * b.sin() * a.sin(), 0.5 + 0.3 * b.cos()]);
        }
    }
    pts
}

fn to_point(p: [f64; 3]) -> Point {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}

/// A pair with about 50 % overlap: the target sees x < 2 (its frame is the world's), the source
/// sees x > 0.9, in its own frame.
fn pair() -> (PointCloud, PointCloud, Transform) {
    let gt = Transform::from_axis_angle([0.3, -0.2, 0.9], 0.7, [0.4, -1.1, 0.25]);
    let world = room();
    let target = PointCloud::new(world.iter().filter(|p| p[0] < 2.0).map(|p| to_point(*p)).collect());
    let inv = gt.inverse();
    let source =
        PointCloud::new(world.iter().filter(|p| p[0] > 0.9).map(|p| to_point(inv.apply_f64(*p))).collect());
    (source, target, gt)
}

const VOXEL: f64 = 0.05;

fn options(seed: u64) -> CropOptions {
    CropOptions { seed, crops_per_pair: 4, downsample_voxels: 0.0, ..CropOptions::default() }
}

fn made(r: CropResult) -> dfc_synth::crop::CroppedPair {
    match r {
        CropResult::Made(c) => *c,
        CropResult::Skipped { reason } => panic!("crop skipped: {reason}"),
    }
}

#[test]
fn cropped_and_moved_ground_truth_is_exact() {
    let (source, target, gt) = pair();
    let o = options(3);
    let prepared = PreparedPair::new(&source, &target, &gt, VOXEL, &o).unwrap();
    assert!(prepared.overlap > 0.35, "uncropped overlap {}", prepared.overlap);
    let mut max_angle = 0.0f64;
    for k in 0..6 {
        let c = made(prepared.crop(&o, 0, k).unwrap());
        assert_eq!(c.source.len(), c.source_indices.len());
        for (p, &i) in c.source.points.iter().zip(&c.source_indices) {
            // The cropped, moved source point mapped by the new ground truth lands where the
            // original source point lands under the original ground truth.
            let a = c.target_from_source.apply_f64([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
            let orig = source.points[i as usize];
            let b = gt.apply_f64([f64::from(orig[0]), f64::from(orig[1]), f64::from(orig[2])]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            assert!(d < 2e-5, "crop {k}: point {i} off by {d} m");
        }
        // The ground truth is the composition with the inverse motion, exactly.
        let expect = gt * c.motion.inverse();
        assert_eq!(c.target_from_source, expect);
        // No pair is left near the identity or the original pose.
        let t = c.motion.translation;
        assert!(c.motion.angle_rad() > 1e-3 || (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() > 1e-2);
        max_angle = max_angle.max(c.motion.angle_rad());
        // Target points are unmoved originals.
        for p in c.target.points.iter().take(200) {
            assert!(target.points.contains(p));
        }
    }
    assert!(max_angle > 0.5, "motions too small: max angle {max_angle} rad");
}

#[test]
fn overlap_lands_in_range_with_enough_points_kept() {
    let (source, target, gt) = pair();
    for (seed, range) in [(1, (0.1, 0.3)), (2, (0.15, 0.25)), (3, (0.1, 0.3))] {
        let o = CropOptions { overlap: range, ..options(seed) };
        let prepared = PreparedPair::new(&source, &target, &gt, VOXEL, &o).unwrap();
        for k in 0..5 {
            let c = made(prepared.crop(&o, 7, k).unwrap());
            let ov = overlap_ratio(&c.source.points, &c.target.points, &c.target_from_source, VOXEL).unwrap();
            assert_eq!(ov, c.overlap);
            assert!(ov >= range.0 && ov <= range.1, "seed {seed} crop {k}: overlap {ov} outside {range:?}");
            assert!(c.source_kept >= o.min_keep && c.target_kept >= o.min_keep, "{c:?}");
            assert!(c.source.len() as f64 >= o.min_keep * source.len() as f64);
            assert!(c.target.len() as f64 >= o.min_keep * target.len() as f64);
        }
    }
}

#[test]
fn an_unreachable_range_is_skipped() {
    let (source, target, gt) = pair();
    let o = CropOptions { overlap: (0.97, 1.0), max_attempts: 4, ..options(1) };
    let prepared = PreparedPair::new(&source, &target, &gt, VOXEL, &o).unwrap();
    match prepared.crop(&o, 0, 0).unwrap() {
        CropResult::Skipped { reason } => assert!(reason.contains("0.97"), "{reason}"),
        CropResult::Made(c) => panic!("overlap {} made from a pair of {}", c.overlap, prepared.overlap),
    }
}

fn write_manifest(dir: &Path) -> std::path::PathBuf {
    let (source, target, gt) = pair();
    dfc_core::io::write_ply(&dir.join("s.ply"), &source).unwrap();
    dfc_core::io::write_ply(&dir.join("t.ply"), &target).unwrap();
    let spec = |name: &str, dataset: &str| PairSpec {
        name: name.into(),
        dataset: dataset.into(),
        source: dir.join("s.ply"),
        target: dir.join("t.ply"),
        re_max_deg: 15.0,
        te_max_m: 0.3,
        voxel_m: VOXEL,
        target_from_source: gt,
    };
    let path = dir.join("pairs.tsv");
    std::fs::write(&path, format_pairs_tsv(&[spec("room", "3dmatch"), spec("room2", "object")], dir))
        .unwrap();
    path
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = Vec::new();
    for sub in [dir.to_path_buf(), dir.join("clouds")] {
        for e in std::fs::read_dir(&sub).unwrap() {
            let p = e.unwrap().path();
            if p.is_file() {
                out.push((p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_gives_identical_files_whatever_the_thread_count() {
    let input = tempfile::tempdir().unwrap();
    let manifest = write_manifest(input.path());
    let pairs = read_pairs_tsv(&manifest).unwrap();
    let o = CropOptions { crops_per_pair: 3, dataset_crops: vec![("object".into(), 2)], ..options(11) };
    let (a, b, c) =
        (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let sa = write_from_real(&pairs, a.path(), &o, &|_| {}).unwrap();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    one.install(|| write_from_real(&pairs, b.path(), &o, &|_| {})).unwrap();
    assert_eq!(sa.specs.len(), 5, "skipped: {:?}", sa.skipped);
    assert_eq!(files(a.path()), files(b.path()));
    // The manifest reads back with the row's thresholds, labels and names.
    let back = read_pairs_tsv(&a.path().join("pairs.tsv")).unwrap();
    assert_eq!(back.len(), 5);
    assert_eq!(back[0].name, "room-crop0");
    assert_eq!(back[0].dataset, "3dlomatch-crop");
    assert_eq!(back[4].name, "room2-crop1");
    assert_eq!(back[4].dataset, "object-crop");
    assert!(back.iter().all(|p| p.re_max_deg == 15.0 && p.te_max_m == 0.3 && p.voxel_m == VOXEL));
    // Another seed gives other pairs.
    write_from_real(&pairs, c.path(), &CropOptions { seed: 12, ..o }, &|_| {}).unwrap();
    assert_ne!(files(a.path()), files(c.path()));
}
