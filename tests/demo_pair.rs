//! Golden tests on the shipped demo pair (3DMatch redkitchen fragments 1 -> 0, downsampled):
//! registration within the thresholds, inversion when the clouds swap, determinism across thread
//! counts, and the RANSAC baseline.

use dfc_core::config::Method;
use dfc_core::geometry::Transform;
use dfc_core::io::manifest::read_manifest;
use dfc_core::metrics::pose_error;
use dfc_core::{Config, PointCloud, Preset, Registrar, Registration};

fn demo() -> (PointCloud, PointCloud, Transform) {
    let pairs = read_manifest(&dfc_tests::data("demo/pairs.tsv"), None).unwrap();
    let p = &pairs[0];
    let s = dfc_core::io::read_cloud(&p.source).unwrap();
    let t = dfc_core::io::read_cloud(&p.target).unwrap();
    (s, t, p.target_from_source)
}

fn register(config: Config, s: &PointCloud, t: &PointCloud) -> Registration {
    Registrar::new(config).unwrap().register(s, t).unwrap()
}

#[test]
fn demo_pair_registers_within_thresholds() {
    let (s, t, truth) = demo();
    for method in [Method::Geometric, Method::Ransac] {
        let mut c = Config::preset(Preset::Indoor);
        c.solver.method = method;
        let r = register(c, &s, &t);
        let e = pose_error(&r.target_from_source, &truth);
        println!(
            "{method:?}: RE {:.3} deg, TE {:.4} m, {} / {} inliers",
            e.rotation_deg, e.translation_m, r.num_inliers, r.num_correspondences
        );
        assert!(r.verified, "{:?}", r.reason);
        assert!(e.rotation_deg < 5.0 && e.translation_m < 0.10, "{e:?}");
    }
}

#[test]
fn swapping_source_and_target_inverts_the_result() {
    let (s, t, _) = demo();
    let forward = register(Config::preset(Preset::Indoor), &s, &t);
    let backward = register(Config::preset(Preset::Indoor), &t, &s);
    let loop_ = forward.target_from_source * backward.target_from_source;
    let e = pose_error(&loop_, &Transform::IDENTITY);
    assert!(e.rotation_deg < 1.0 && e.translation_m < 0.03, "{e:?}");
}

#[test]
fn deterministic_whatever_the_thread_count() {
    let (s, t, _) = demo();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| register(Config::preset(Preset::Indoor), &s, &t))
    };
    let (a, b) = (run(1), run(3));
    assert_eq!(a.target_from_source, b.target_from_source);
    assert_eq!(a.num_inliers, b.num_inliers);
    assert_eq!(a.correspondences, b.correspondences);
    let mut c = Config::preset(Preset::Indoor);
    c.solver.method = Method::Ransac;
    let r1 = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| register(c.clone(), &s, &t));
    let r2 = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| register(c.clone(), &s, &t));
    assert_eq!(r1.target_from_source, r2.target_from_source);
}

#[test]
fn registers_a_rigidly_moved_copy_of_itself() {
    // Any rotation about any axis: the source is the target moved by a large motion.
    let (_, t, _) = demo();
    let truth = Transform::from_axis_angle([0.4, -0.7, 0.6], 2.5, [3.0, -1.0, 0.5]);
    let moved = PointCloud::new(t.points.iter().map(|p| truth.inverse().apply(*p)).collect());
    let r = register(Config::preset(Preset::Indoor), &moved, &t);
    let e = pose_error(&r.target_from_source, &truth);
    assert!(r.verified && e.rotation_deg < 0.5 && e.translation_m < 0.02, "{e:?}");
}

#[test]
fn automatic_voxel_is_reported_and_works() {
    let (s, t, truth) = demo();
    let r = register(Config::default(), &s, &t);
    assert!(r.voxel_auto);
    assert!(r.voxel_size_m > 0.01 && r.voxel_size_m < 0.2, "{}", r.voxel_size_m);
    let e = pose_error(&r.target_from_source, &truth);
    assert!(e.rotation_deg < 5.0 && e.translation_m < 0.1, "voxel {}: {e:?}", r.voxel_size_m);
}
