//! End-to-end tests of the multiway sequences: exact poses, odometry and loop-closure overlaps,
//! determinism.

use dfc_core::Transform;
use dfc_core::geometry::{NormalOrientation, PointIndex, estimate_normals};
use dfc_synth::sequence::{Sequence, SequenceOptions, generate_sequence, write_sequence};

/// Coarse, fast settings (well under a second for 20 fragments in the test profile).
fn small(fragments: usize, seed: u64) -> SequenceOptions {
    let mut o = SequenceOptions::new(fragments, seed);
    o.frames_per_fragment = 4;
    o.indoor.pixel_stride = 16;
    o.indoor.min_points = 800;
    o
}

fn overlap(seq: &Sequence, i: usize, j: usize) -> f64 {
    seq.overlaps.iter().find(|o| o.i == i && o.j == j).map(|o| o.overlap).unwrap()
}

#[test]
fn fragment_0_is_the_world_and_poses_are_rigid() {
    let seq = generate_sequence(&small(4, 3), &|_| {}).unwrap();
    assert_eq!(seq.fragments.len(), 4);
    assert_eq!(seq.fragments[0].world_from_fragment, Transform::IDENTITY);
    assert_eq!(seq.fragments[2].name, "frag_002");
    for f in &seq.fragments[1..] {
        let r = f.world_from_fragment.rotation;
        for a in 0..3 {
            for b in 0..3 {
                let d: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
                assert!((d - f64::from(u8::from(a == b))).abs() < 1e-12);
            }
        }
        assert!(f.world_from_fragment != Transform::IDENTITY);
    }
    // Every pair once, in order.
    let pairs: Vec<(usize, usize)> = seq.overlaps.iter().map(|o| (o.i, o.j)).collect();
    assert_eq!(pairs, [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]);
}

#[test]
fn noiseless_fragments_coincide_at_the_true_poses() {
    let mut o = small(2, 9);
    o.noise = false;
    o.frames_per_fragment = 8;
    o.indoor.pixel_stride = 8;
    let seq = generate_sequence(&o, &|_| {}).unwrap();
    let (a, b) = (&seq.fragments[0], &seq.fragments[1]);
    let index = PointIndex::new(&a.cloud.points).unwrap();
    let normals = estimate_normals(&a.cloud.points, &index, 0.06, 30, NormalOrientation::TowardsCentroid);
    // Median point-to-plane distance of fragment 1's points to fragment 0's, where both see the
    // same surfaces.
    let median = |t: &Transform| {
        let mut d: Vec<f32> = b
            .cloud
            .points
            .iter()
            .filter_map(|p| {
                let q = t.apply(*p);
                let (j, d2) = index.nearest(&q)?;
                let (c, n) = (a.cloud.points[j as usize], normals[j as usize]);
                (d2 < 0.04 * 0.04)
                    .then(|| ((q[0] - c[0]) * n[0] + (q[1] - c[1]) * n[1] + (q[2] - c[2]) * n[2]).abs())
            })
            .collect();
        assert!(d.len() > 500, "{} points near fragment 0", d.len());
        d.sort_by(f32::total_cmp);
        d[d.len() / 2]
    };
    let gt = b.world_from_fragment;
    let exact = median(&gt);
    let t = gt.translation;
    let off = median(&Transform { translation: [t[0] + 0.01, t[1] - 0.01, t[2] + 0.01], ..gt });
    assert!(exact < 0.002, "median distance {exact} m at the true pose");
    assert!(off > 0.005, "a 1.7 cm pose error moves the median only from {exact} to {off}");
}

#[test]
fn twenty_fragments_have_odometry_and_loop_closures() {
    let seq = generate_sequence(&small(20, 1), &|_| {}).unwrap();
    assert_eq!(seq.overlaps.len(), 190);
    for i in 0..19 {
        let ov = overlap(&seq, i, i + 1);
        assert!(ov > 0.3, "fragments {i} and {} overlap {ov}", i + 1);
    }
    // A revisit after (most of) a lap: a loop closure.
    let loops: Vec<_> = seq.overlaps.iter().filter(|o| o.j >= o.i + 10 && o.overlap > 0.3).collect();
    assert!(!loops.is_empty(), "no loop closure: {:?}", seq.overlaps);
    // And low-overlap pairs beyond odometry, as 3DLoMatch has them.
    let low = seq.overlaps.iter().filter(|o| o.j > o.i + 1 && (0.1..0.3).contains(&o.overlap)).count();
    assert!(low >= 3, "only {low} non-consecutive pairs overlap 0.1-0.3");
    for f in &seq.fragments {
        assert!(f.points_at_voxel >= 800, "{}: {} points", f.name, f.points_at_voxel);
    }
}

#[test]
fn files_are_identical_for_a_seed_whatever_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let o = small(3, 5);
    for (sub, threads) in [("a", 1), ("b", 2)] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| write_sequence(&o, &dir.path().join(sub), &|_| {})).unwrap();
    }
    let read = |sub: &str, file: &str| std::fs::read(dir.path().join(sub).join(file)).unwrap();
    for file in ["sequence.tsv", "overlaps.tsv", "clouds/frag_000.ply", "clouds/frag_002.ply"] {
        assert_eq!(read("a", file), read("b", file), "{file}");
    }
    let manifest = String::from_utf8(read("a", "sequence.tsv")).unwrap();
    let lines: Vec<&str> = manifest.lines().collect();
    assert_eq!(lines[0], "name\tcloud\tworld_from_fragment");
    assert_eq!(lines.len(), 4);
    let cols: Vec<&str> = lines[1].split('\t').collect();
    assert_eq!(cols[..2], ["frag_000", "clouds/frag_000.ply"]);
    let nums: Vec<f64> = cols[2].split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(nums.len(), 16);
    assert_eq!(Transform::from_row_major(&nums.try_into().unwrap()), Transform::IDENTITY);
    assert!(cols[2].starts_with("1.000000000 0.000000000 "));
    // Another seed, another sequence.
    let other = generate_sequence(&small(3, 6), &|_| {}).unwrap();
    assert_ne!(
        other.fragments[1].world_from_fragment,
        generate_sequence(&o, &|_| {}).unwrap().fragments[1].world_from_fragment
    );
    let cloud = dfc_core::io::read_cloud(dir.path().join("a/clouds/frag_001.ply")).unwrap();
    assert!(cloud.len() > 1000);
}
