//! Issue 17, local registration: `dfc_core::local::evaluate` gives `Open3D`'s numbers
//! (`evaluate_registration`, `get_information_matrix_from_point_clouds`) on the demo pair, and
//! `refine` lands where `Open3D`'s ICPs do from the same perturbed start. Those numbers are the
//! golden file `data/local_registration/open3d.json` (`scripts/open3d_local_golden.py`, `Open3D`
//! 0.20), so this runs without `Open3D`.

use dfc_core::PointCloud;
use dfc_core::geometry::Transform;
use dfc_core::io::transform::read_transform;
use dfc_core::local::{RefineMethod, RefineParams, evaluate, refine};
use dfc_core::metrics::pose_error;

fn demo() -> (PointCloud, PointCloud) {
    (
        dfc_core::io::read_cloud(dfc_tests::data("demo/cloud_bin_1.ply")).unwrap(),
        dfc_core::io::read_cloud(dfc_tests::data("demo/cloud_bin_0.ply")).unwrap(),
    )
}

fn golden() -> serde_json::Value {
    let text = std::fs::read_to_string(dfc_tests::data("local_registration/open3d.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn transform(name: &str) -> Transform {
    match name {
        "gt" => read_transform(&dfc_tests::data("demo/gt.txt")).unwrap(),
        "init_5deg_20cm" => {
            read_transform(&dfc_tests::data("local_registration/init_5deg_20cm.txt")).unwrap()
        }
        other => panic!("no transform {other}"),
    }
}

fn matrix<const N: usize>(v: &serde_json::Value) -> [[f64; N]; N] {
    let mut m = [[0.0; N]; N];
    for (r, row) in v.as_array().unwrap().iter().enumerate() {
        for (c, x) in row.as_array().unwrap().iter().enumerate() {
            m[r][c] = x.as_f64().unwrap();
        }
    }
    m
}

#[test]
fn evaluate_gives_open3d_numbers() {
    let (source, target) = demo();
    let g = golden();
    let cases = g["evaluations"].as_array().unwrap();
    assert_eq!(cases.len(), 6);
    for case in cases {
        let name = case["transform"].as_str().unwrap();
        let thr = case["threshold_m"].as_f64().unwrap();
        let e = evaluate(&source, &target, &transform(name), thr).unwrap();
        let what = format!("{name} at {thr} m");
        println!(
            "{what}: fitness {} (Open3D {}), rmse {} (Open3D {})",
            e.fitness, case["fitness"], e.inlier_rmse_m, case["inlier_rmse_m"]
        );
        assert_eq!(e.num_correspondences as u64, case["num_correspondences"].as_u64().unwrap(), "{what}");
        assert!((e.fitness - case["fitness"].as_f64().unwrap()).abs() <= 1e-6, "{what}");
        let rmse = case["inlier_rmse_m"].as_f64().unwrap();
        assert!((e.inlier_rmse_m - rmse).abs() <= 1e-9 * rmse, "{what}: {} vs {rmse}", e.inlier_rmse_m);
        let want: [[f64; 6]; 6] = matrix(&case["information_matrix"]);
        let mut worst = 0.0f64;
        for r in 0..6 {
            for c in 0..6 {
                let (a, b) = (e.information[r][c], want[r][c]);
                worst = worst.max((a - b).abs() / b.abs().max(1.0));
                assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{what} [{r}][{c}]: {a} vs {b}");
            }
        }
        println!("{what}: information matrix within {worst:.1e} of Open3D's (relative)");
    }
}

#[test]
fn refine_lands_where_open3d_does_and_near_the_truth() {
    let (source, target) = demo();
    let g = golden();
    let init = transform("init_5deg_20cm");
    let gt = transform("gt");
    let start = pose_error(&init, &gt);
    // 5 deg (5.011: gt.txt's rotation is orthonormal to 1e-5 only) and 20 cm.
    assert!((start.rotation_deg - 5.0).abs() < 0.02 && (start.translation_m - 0.2).abs() < 1e-9, "{start:?}");
    for case in g["refinements"].as_array().unwrap() {
        let method: RefineMethod = case["method"].as_str().unwrap().parse().unwrap();
        let params = RefineParams {
            method,
            threshold_m: case["threshold_m"].as_f64(),
            max_iterations: case["max_iterations"].as_u64().unwrap() as usize,
            ..RefineParams::default()
        };
        let r = refine(&source, &target, &init, &params).unwrap();
        let theirs = Transform::from_matrix(&matrix(&case["target_from_source"]));
        // The two poses compared by where they put the source's points (the angle between two
        // matrices that are rotations to 1e-5 only, as Open3D's is from gt.txt, is not).
        let vs_open3d = source
            .coordinates_m()
            .map(|p| {
                let (a, b) = (r.target_from_source.apply_f64(p), theirs.apply_f64(p));
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .fold(0.0f64, f64::max);
        let vs_truth = pose_error(&r.target_from_source, &gt);
        let open3d_vs_truth = pose_error(&theirs, &gt);
        println!(
            "{method}: {} iterations, converged {}; source points at most {:.5} m from where Open3D puts them; against the truth {:.3} deg {:.4} m (Open3D {:.3} deg {:.4} m); fitness {:.5} (Open3D {:.5})",
            r.iterations,
            r.converged,
            vs_open3d,
            vs_truth.rotation_deg,
            vs_truth.translation_m,
            open3d_vs_truth.rotation_deg,
            open3d_vs_truth.translation_m,
            r.evaluation.fitness,
            case["fitness"].as_f64().unwrap()
        );
        assert!(vs_truth.rotation_deg < 1.5 && vs_truth.translation_m < 0.05, "{method}: {vs_truth:?}");
        assert!(vs_open3d < 2e-4, "{method}: {vs_open3d} m");
        assert!((r.evaluation.fitness - case["fitness"].as_f64().unwrap()).abs() < 5e-4, "{method}");
    }
}
