//! Issue 14, item 1: clouds far from zero (a site moved by kilometres, survey coordinates stored
//! as doubles) register as well as near zero, and the answer is in the clouds' own coordinates.

use dfc_core::geometry::Transform;
use dfc_core::io::manifest::read_manifest;
use dfc_core::io::ply::{encode_ply, parse_ply};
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
