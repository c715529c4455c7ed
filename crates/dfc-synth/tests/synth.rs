//! End-to-end tests of the generator: exact ground truth, overlap in range, determinism.

use std::path::Path;

use dfc_core::geometry::PointIndex;
use dfc_core::geometry::{NormalOrientation, Transform, estimate_normals, voxel_down};
use dfc_core::metrics::pose_error;
use dfc_core::{Config, PointCloud, Preset, Registrar};
use dfc_synth::stats::overlap_ratio;
use dfc_synth::{Kind, SynthOptions, generate_pair, write_dataset};

/// Small, fast settings (a few hundred milliseconds per pair in the test profile).
fn small(kind: Kind, seed: u64) -> SynthOptions {
    let mut o = SynthOptions::new(kind, seed);
    o.indoor.frames_per_fragment = 20;
    o.indoor.pixel_stride = 16;
    o.indoor.search_step_frames = 5;
    o.indoor.max_offset_frames = 300;
    o.indoor.min_points = 800;
    o.outdoor.azimuth_step_deg = 0.8;
    o.object.ray_spacing_m = 0.0016;
    o
}

/// Median point-to-plane distance of the source moved by `t` to the target, metres.
fn median_plane_distance(source: &PointCloud, target: &PointCloud, t: &Transform) -> f64 {
    let tgt = voxel_down(target, 0.02).unwrap();
    let index = PointIndex::new(&tgt.points).unwrap();
    let normals = estimate_normals(&tgt.points, &index, 0.06, 30, NormalOrientation::TowardsCentroid);
    let mut d: Vec<f64> = source
        .points
        .iter()
        .filter_map(|p| {
            let q = t.apply(*p);
            let (j, d2) = index.nearest(&q)?;
            (d2 < 0.03 * 0.03).then(|| {
                let (a, n) = (tgt.points[j as usize], normals[j as usize]);
                f64::from(((q[0] - a[0]) * n[0] + (q[1] - a[1]) * n[1] + (q[2] - a[2]) * n[2]).abs())
            })
        })
        .collect();
    assert!(d.len() > 200, "only {} source points near the target", d.len());
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

#[test]
fn noiseless_indoor_pair_has_exact_ground_truth() {
    let mut o = small(Kind::Indoor, 5);
    o.noise = false;
    o.overlap = Some((0.5, 1.0));
    let pair = generate_pair(&o, 0).unwrap();
    let gt = pair.target_from_source;
    // Shared surfaces coincide under the ground truth (to the fusion voxel's planarity), and
    // a 1 cm error in the transform is plainly visible.
    let exact = median_plane_distance(&pair.source, &pair.target, &gt);
    let off = Transform {
        translation: [gt.translation[0] + 0.01, gt.translation[1] - 0.01, gt.translation[2] + 0.01],
        ..gt
    };
    let wrong = median_plane_distance(&pair.source, &pair.target, &off);
    assert!(exact < 5e-4, "median point-to-plane distance {exact} m under the ground truth");
    assert!(wrong > 2.0 * exact + 2e-3, "a perturbed transform gives {wrong} m against {exact} m");
    // And the pipeline registers it to the stated transform.
    let result =
        Registrar::new(Config::preset(Preset::Indoor)).unwrap().register(&pair.source, &pair.target).unwrap();
    let err = pose_error(&result.target_from_source, &gt);
    assert!(err.rotation_deg < 1.0 && err.translation_m < 0.03, "{err:?}");
}

#[test]
fn noiseless_object_pair_registers_to_the_ground_truth() {
    let mut o = small(Kind::Object, 9);
    o.object.ray_spacing_m = 0.0008;
    o.noise = false;
    o.overlap = Some((0.6, 1.0));
    let pair = generate_pair(&o, 0).unwrap();
    let mut config = Config::preset(Preset::Object);
    config.preprocess.voxel_size_m = Some(pair.voxel_m);
    let result = Registrar::new(config).unwrap().register(&pair.source, &pair.target).unwrap();
    let err = pose_error(&result.target_from_source, &pair.target_from_source);
    assert!(err.success(pair.re_max_deg, pair.te_max_m), "{err:?}");
}

#[test]
fn overlap_lands_in_the_asked_range() {
    for (kind, range, voxel) in
        [(Kind::Indoor, (0.1, 0.3), 0.05), (Kind::Indoor, (0.3, 1.0), 0.05), (Kind::Outdoor, (0.3, 1.0), 0.3)]
    {
        let mut o = small(kind, 21);
        o.overlap = Some(range);
        for i in 0..2 {
            let pair = generate_pair(&o, i).unwrap();
            let ov = overlap_ratio(&pair.source.points, &pair.target.points, &pair.target_from_source, voxel)
                .unwrap();
            assert_eq!(ov, pair.overlap);
            assert!(ov >= range.0 && ov <= range.1, "{kind:?} pair {i}: overlap {ov} outside {range:?}");
            if kind == Kind::Indoor {
                assert_eq!(pair.dataset, if range.0 < 0.3 { "3dlomatch" } else { "3dmatch" });
            }
        }
    }
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in [dir.to_path_buf(), dir.join("clouds")] {
        let mut names: Vec<_> =
            std::fs::read_dir(&sub).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_file()).collect();
        names.sort();
        for p in names {
            out.push((p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_files_whatever_the_thread_count() {
    for kind in [Kind::Indoor, Kind::Outdoor, Kind::Object] {
        let o = small(kind, 77);
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        one.install(|| write_dataset(&o, 2, a.path(), &|_| {})).unwrap();
        three.install(|| write_dataset(&o, 2, b.path(), &|_| {})).unwrap();
        let (fa, fb) = (files(a.path()), files(b.path()));
        assert_eq!(fa.len(), 5, "{kind:?}: pairs.tsv and 4 clouds");
        assert!(fa == fb, "{kind:?}: outputs differ");
        // A different seed gives different clouds.
        let c = tempfile::tempdir().unwrap();
        write_dataset(&small(kind, 78), 2, c.path(), &|_| {}).unwrap();
        assert!(files(c.path()) != fa, "{kind:?}: seed ignored");
        // The manifest reads back with the stated transforms.
        let specs = dfc_core::io::manifest::read_manifest(&a.path().join("pairs.tsv"), None).unwrap();
        assert_eq!(specs.len(), 2);
        let again = generate_pair(&o, 1).unwrap();
        let e = pose_error(&specs[1].target_from_source, &again.target_from_source);
        // The manifest keeps 9 decimals: RE ~ 1e-3 deg from rounding the matrix, TE ~ 1e-9 m.
        assert!(e.rotation_deg < 0.01 && e.translation_m < 1e-6, "{e:?}");
    }
}

#[test]
fn bad_options_are_errors() {
    let mut o = SynthOptions::new(Kind::Indoor, 0);
    o.overlap = Some((0.5, 0.2));
    assert!(generate_pair(&o, 0).is_err());
    let dir = tempfile::tempdir().unwrap();
    assert!(write_dataset(&SynthOptions::new(Kind::Indoor, 0), 0, dir.path(), &|_| {}).is_err());
    assert!("forest".parse::<Kind>().is_err());
}
