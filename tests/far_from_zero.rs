//! Issue 14, item 1: clouds far from zero (a site moved by kilometres, survey coordinates stored
//! as doubles) register as well as near zero, and the answer is in the clouds' own coordinates.

use dfc_core::geometry::Transform;
use dfc_core::io::manifest::read_manifest;
use dfc_core::io::ply::{encode_ply, parse_ply};
use dfc_core::io::transform::read_transform;
use dfc_core::local::{RefineMethod, RefineParams, refine};
use dfc_core::{Config, PointCloud, Preset, Registrar};

fn demo() -> (PointCloud, PointCloud, Transform) {
    let pairs = read_manifest(&dfc_tests::data("demo/pairs.tsv"), None).unwrap();
    let p = &pairs[0];
    (
        dfc_core::io::read_cloud(&p.source).unwrap(),
        dfc_core::io::read_cloud(&p.target).unwrap(),
        p.target_from_source,
    )
}

fn shifted(c: &PointCloud, by: [f64; 3]) -> Vec<[f64; 3]> {
    c.points.iter().map(|p| [0, 1, 2].map(|k| f64::from(p[k]) + by[k])).collect()
}

#[test]
fn far_and_survey_coordinates_register_as_near_zero() {
    let (s, t, truth) = demo();
    let registrar = Registrar::new(Config::preset(Preset::Indoor)).unwrap();
    let near = registrar.register(&s, &t).unwrap();
    assert_eq!(near.origin_m, [0.0; 3]);
    for by in
        [[0.0, 2000.0, 0.0], [0.0, 0.0, 10_000.0], [1000.0, 10_000.0, 0.0], [500_000.0, 5_000_000.0, 100.0]]
    {
        // The truth for the moved clouds: Tr(by) * T * Tr(-by).
        let truth_far = truth.from_relative(by);
        for (what, source, target) in [
            // Doubles, as survey software writes them: kept exact through an origin.
            (
                "f64",
                PointCloud::from_f64(&shifted(&s, by), None),
                PointCloud::from_f64(&shifted(&t, by), None),
            ),
            // f32 coordinates (what was in the file): near zero only as f32 allows.
            (
                "f32",
                PointCloud::new(shifted(&s, by).iter().map(|p| p.map(|v| v as f32)).collect()),
                PointCloud::new(shifted(&t, by).iter().map(|p| p.map(|v| v as f32)).collect()),
            ),
        ] {
            if what == "f32" && by[1] > 100_000.0 {
                continue; // 0.5 m steps: the points themselves are lost
            }
            let r = registrar.register(&source, &target).unwrap();
            let e = r.error_against(&truth_far);
            println!(
                "{by:?} {what}: RE {:.3} deg, TE {:.4} m, origin {:?}",
                e.rotation_deg, e.translation_m, r.origin_m
            );
            assert!(r.verified, "{by:?} {what}: {:?}", r.reason);
            assert!(e.rotation_deg < 2.0 && e.translation_m < 0.05, "{by:?} {what}: {e:?}");
            // Every source point lands within 5 cm of where the truth puts it.
            let worst = source
                .coordinates_m()
                .map(|w| {
                    let (a, b) = (r.target_from_source.apply_f64(w), truth_far.apply_f64(w));
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                })
                .fold(0.0f64, f64::max);
            assert!(worst < 0.05, "{by:?} {what}: a point lands {worst:.3} m off");
        }
    }
}

#[test]
fn survey_coordinates_survive_a_ply_round_trip() {
    let (s, _, _) = demo();
    let by = [500_000.25, 5_000_000.5, 100.125];
    let far = PointCloud::from_f64(&shifted(&s, by), None);
    // The origin: the first point in whole metres.
    let first = shifted(&s, by)[0];
    assert!(
        far.origin_m.iter().zip(first).all(|(o, f)| o.fract() == 0.0 && (o - f).abs() <= 0.5),
        "{:?}",
        far.origin_m
    );
    let path = std::path::Path::new("far.ply");
    let back = parse_ply(&encode_ply(&far).unwrap(), path).unwrap();
    assert!(back.origin_m.iter().zip(far.origin_m).all(|(a, b)| (a - b).abs() <= 1.0), "{:?}", back.origin_m);
    // The coordinates themselves, to a tenth of a millimetre (f32 at 5e6 m: 0.5 m steps).
    for (a, b) in far.coordinates_m().zip(back.coordinates_m()) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-4, "{a:?} {b:?}");
        }
    }
}

/// `m`'s rotation rounded to `decimals` places, as a text file printed with `%.6f` holds it: a
/// rotation to about 1e-6 only. The translation is kept.
fn rounded_rotation(m: &Transform, decimals: i32) -> Transform {
    let scale = 10f64.powi(decimals);
    Transform { rotation: m.rotation.map(|row| row.map(|v| (v * scale).round() / scale)), ..*m }
}

#[test]
fn refine_from_a_perturbed_truth_converges_far_from_zero() {
    // Issue 17: the demo pair moved 5000 km out (survey coordinates, kept as doubles), the
    // initial pose 5 deg and 20 cm from the truth moved with it. Its rotation is a rotation to
    // 1e-5 only (the perturbed `gt.txt`), or to 1e-6 (printed with 6 decimals): made a rotation
    // about the clouds' own zero, 5000 km away, that error would move the clouds by metres; it
    // must be made one in the working frame, about the clouds.
    let source = dfc_core::io::read_cloud(dfc_tests::data("demo/cloud_bin_1.ply")).unwrap();
    let target = dfc_core::io::read_cloud(dfc_tests::data("demo/cloud_bin_0.ply")).unwrap();
    let gt = read_transform(&dfc_tests::data("demo/gt.txt")).unwrap();
    let init = read_transform(&dfc_tests::data("local_registration/init_5deg_20cm.txt")).unwrap();
    let by = [500_000.0, 5_000_000.0, 100.0];
    let (far_source, far_target) = (
        PointCloud::from_f64(&shifted(&source, by), None),
        PointCloud::from_f64(&shifted(&target, by), None),
    );
    let truth_far = gt.from_relative(by);
    for (what, start) in [("init_5deg_20cm.txt", init), ("6 decimals", rounded_rotation(&init, 6))] {
        let init_far = start.from_relative(by);
        for method in RefineMethod::ALL {
            // 200 iterations: point-to-point ICP needs about 60 here (as `dfc refine`'s test).
            let params = RefineParams {
                method,
                threshold_m: Some(0.2),
                max_iterations: 200,
                ..RefineParams::default()
            };
            let near = refine(&source, &target, &start, &params).unwrap();
            let far = refine(&far_source, &far_target, &init_far, &params).unwrap();
            assert_ne!(far.origin_m, [0.0; 3]);
            // Where the refined pose puts the source's points, against the truth and against the
            // same refinement near zero.
            let worst = |t: &Transform, against: &Transform| {
                far_source
                    .coordinates_m()
                    .map(|w| {
                        let (a, b) = (t.apply_f64(w), against.apply_f64(w));
                        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                    })
                    .fold(0.0f64, f64::max)
            };
            let vs_truth = worst(&far.target_from_source, &truth_far);
            let vs_near = worst(&far.target_from_source, &near.target_from_source.from_relative(by));
            println!(
                "{what}, {method}: converged {} after {} iterations, fitness {:.5} (near zero {:.5}); source points at most {vs_truth:.4} m from the truth, {vs_near:.5} m from the refinement near zero",
                far.converged, far.iterations, far.evaluation.fitness, near.evaluation.fitness
            );
            assert!(far.converged && near.converged, "{what}, {method}: {far:?}");
            assert!(vs_truth < 0.1, "{what}, {method}: a point lands {vs_truth:.3} m from the truth");
            assert!(vs_near < 2e-3, "{what}, {method}: {vs_near:.5} m from the refinement near zero");
            assert!((far.evaluation.fitness - near.evaluation.fitness).abs() < 1e-3, "{what}, {method}");
            // The refined rotation is a rotation.
            let r = &far.target_from_source.rotation;
            for a in 0..3 {
                for b in 0..3 {
                    let dot: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
                    assert!((dot - f64::from(u8::from(a == b))).abs() < 1e-12, "{what}, {method}");
                }
            }
        }
    }
}
