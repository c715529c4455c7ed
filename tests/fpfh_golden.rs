//! dfc's FPFH against `Open3D`'s on the same points and normals (`tests/data/fpfh_golden`, made once
//! with `Open3D` 0.20 by `scripts/make_fpfh_golden.py`). Prints the per-bin differences.

use dfc_core::features::compute_fpfh;
use dfc_core::geometry::PointIndex;

fn read_rows(name: &str) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dfc_tests::data(name)).unwrap();
    text.lines().map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect()).collect()
}

#[test]
fn fpfh_matches_open3d() {
    let input = read_rows("fpfh_golden/input.txt");
    let want = read_rows("fpfh_golden/fpfh_open3d.txt");
    assert_eq!(input.len(), want.len());
    let points: Vec<[f32; 3]> = input.iter().map(|r| [r[0] as f32, r[1] as f32, r[2] as f32]).collect();
    let normals: Vec<[f32; 3]> = input.iter().map(|r| [r[3] as f32, r[4] as f32, r[5] as f32]).collect();
    let index = PointIndex::new(&points).unwrap();
    let got = compute_fpfh(&points, &normals, &index, 0.25, 100);

    let mut per_bin_max = [0.0f64; 33];
    let mut per_bin_sum = [0.0f64; 33];
    let mut rows_close = 0usize;
    for (g, w) in got.iter().zip(&want) {
        let mut row_max = 0.0f64;
        for k in 0..33 {
            let d = (f64::from(g[k]) - w[k]).abs();
            per_bin_max[k] = per_bin_max[k].max(d);
            per_bin_sum[k] += d;
            row_max = row_max.max(d);
        }
        if row_max < 1e-2 {
            rows_close += 1;
        }
    }
    let n = got.len() as f64;
    let mean: f64 = per_bin_sum.iter().sum::<f64>() / (n * 33.0);
    let max = per_bin_max.iter().copied().fold(0.0, f64::max);
    println!(
        "FPFH vs Open3D on {} points: mean |diff| per bin {mean:.3e}, max {max:.3e}, rows within 1e-2: {rows_close}",
        got.len()
    );
    for k in 0..33 {
        println!("  bin {k:2}: mean {:.3e}  max {:.3e}", per_bin_sum[k] / n, per_bin_max[k]);
    }
    // Inputs are f32 here (Open3D used f64), so a neighbour exactly at the radius can differ;
    // everything else must agree to rounding.
    assert!(rows_close as f64 >= 0.99 * n, "only {rows_close} of {n} rows agree");
    assert!(mean < 1e-3, "mean per-bin difference {mean}");
}
