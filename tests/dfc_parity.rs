//! Parity of the Rust + ONNX Runtime DFC path with the PyTorch reference
//! (`models/golden/`, written by `models/train/dfc_train/export.py`): the network's outputs, the
//! seeds, the local sets, the per-seed transforms and the winner. The model there is a parity
//! fixture (a one-minute smoke run), not a registration model.

use dfc_core::Correspondences;
use dfc_core::model::ModelOutput;
use dfc_core::model::{OnnxModel, find_onnxruntime};
use dfc_core::solver::dfm::{DfmParams, DfmTrace, Weighting, solve_traced};

/// The golden `corr` ([N, 6], f64 in the file) as the f32 rows the network takes.
fn golden_rows(corr: &[f64]) -> Vec<[f32; 6]> {
    corr.chunks_exact(6).map(|r| std::array::from_fn(|k| r[k] as f32)).collect()
}

/// The largest absolute difference between an f32 output and its f64 reference.
fn max_diff(a: &[f32], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (f64::from(*x) - y).abs()).fold(0.0, f64::max)
}

type Golden = std::collections::HashMap<String, (Vec<usize>, Vec<f64>)>;

/// A golden file's correspondences (`models/` relative paths) through `model`, its confidences
/// and features checked against the reference's within 1e-4 (`label` names the comparison in
/// the output): the golden arrays, the rows, tau and the network's outputs.
fn golden_forward(golden: &str, model: &str, label: &str) -> (Golden, Vec<[f32; 6]>, f64, ModelOutput) {
    let g = dfc_tests::read_npz(&dfc_tests::models(golden));
    let tau = g["tau"].1[0];
    let rows = golden_rows(&g["corr"].1);
    let lib = find_onnxruntime(None).expect("run scripts/fetch_onnxruntime.sh first");
    let model = OnnxModel::load(&dfc_tests::models(model), &lib, 1).unwrap();
    let out =
        model.run(&rows, tau as f32, dfc_tests::degree_for(&model, &rows, tau as f32).as_deref()).unwrap();
    let dc = max_diff(&out.confidence, &g["confidence"].1);
    let df = max_diff(&out.features, &g["features"].1);
    println!("{label}: confidence {dc:.2e}, features {df:.2e}");
    assert!(dc < 1e-4 && df < 1e-4);
    (g, rows, tau, out)
}

/// DFM with the reference's settings (`dfm.py` defaults, no refinement) on the network's outputs.
fn golden_dfm(rows: &[[f32; 6]], tau: f64, out: &ModelOutput) -> DfmTrace {
    let c = Correspondences::from_points(
        rows.iter().map(|r| [r[0], r[1], r[2]]).collect(),
        rows.iter().map(|r| [r[3], r[4], r[5]]).collect(),
    )
    .unwrap();
    let p = DfmParams {
        num_seeds: 200,
        k: 40,
        sigma: 1.0,
        inlier_threshold_m: tau,
        power_iterations: 20,
        weighting: Weighting::Power,
        refine_iterations: 0,
        nms_radius_m: 0.0,
    };
    solve_traced(&c, &out.features, 256, &out.confidence, &p).unwrap().1
}

/// The largest entry difference between the winner and the golden row-major 4x4.
fn winner_diff(trace: &DfmTrace, want: &[f64]) -> f64 {
    let m = trace.winner.to_matrix();
    (0..16).map(|i| (m[i / 4][i % 4] - want[i]).abs()).fold(0.0, f64::max)
}

#[test]
fn rust_and_onnx_match_the_pytorch_reference() {
    let (g, rows, tau, out) =
        golden_forward("golden/dfc_parity_n500.npz", "golden/parity_model.onnx", "ONNX vs PyTorch");
    assert_eq!(g["corr"].0, vec![500, 6]);

    let trace = golden_dfm(&rows, tau, &out);
    let seeds: Vec<u32> = g["seeds"].1.iter().map(|&v| v as u32).collect();
    assert_eq!(trace.seeds, seeds, "seeds (confidence gap at the cut: {})", g["seed_conf_gap"].1[0]);
    let local = &g["local"].1;
    for (s, l) in trace.local.iter().enumerate() {
        let want: Vec<u32> = local[s * 41..(s + 1) * 41].iter().map(|&v| v as u32).collect();
        assert_eq!(l, &want, "local set of seed {s} (knn gap {})", g["knn_gap"].1[s]);
    }
    let transforms = &g["transforms"].1;
    let mut worst = 0.0f64;
    for (s, h) in trace.hypotheses.iter().enumerate() {
        let m = h.unwrap().to_matrix();
        for r in 0..4 {
            for k in 0..4 {
                worst = worst.max((m[r][k] - transforms[s * 16 + r * 4 + k]).abs());
            }
        }
    }
    println!("per-seed transforms: max diff {worst:.2e}");
    assert!(worst < 1e-5);
    let counts: Vec<usize> = g["counts"].1.iter().map(|&v| v as usize).collect();
    assert_eq!(trace.counts, counts);
    assert_eq!(trace.best, g["best"].1[0] as usize);
    let wd = winner_diff(&trace, &g["target_from_source"].1);
    println!("winner: max diff {wd:.2e}");
    assert!(wd < 1e-5);
}

/// The Rust-built 6-D graph against the PyTorch one, and the `knn_index` model fed with it.
#[test]
fn rust_graph_matches_and_feeds_the_knn_input_model() {
    let g = dfc_tests::read_npz(&dfc_tests::models("golden/dfc_parity_n500.npz"));
    let (_, corr) = &g["corr"];
    let tau = g["tau"].1[0];
    let rows = golden_rows(corr);
    let graph = dfc_core::model::graph::knn_graph(&rows, 16).unwrap();
    let want: Vec<i64> = g["knn_index"].1.iter().map(|&v| v as i64).collect();
    // Rows may differ only where 6-D distances nearly tie (rounding of the in-graph expansion);
    // as sets, the first 8 and all 16 (the two cuts the network sees) must agree almost always.
    let mut differing = 0;
    for i in 0..rows.len() {
        let set = |v: &[i64]| {
            let mut s = v.to_vec();
            s.sort_unstable();
            s
        };
        let (a, b) = (&graph[i * 16..(i + 1) * 16], &want[i * 16..(i + 1) * 16]);
        if set(&a[..8]) != set(&b[..8]) || set(a) != set(b) {
            differing += 1;
        }
        assert_eq!(a[0], i as i64);
    }
    println!("graph rows differing from PyTorch's at a cut: {differing} / {}", rows.len());
    assert!(differing <= 5, "{differing} rows differ");

    let lib = find_onnxruntime(None).expect("run scripts/fetch_onnxruntime.sh first");
    let model = OnnxModel::load(&dfc_tests::models("golden/parity_model_knn_input.onnx"), &lib, 1).unwrap();
    assert_eq!(model.graph_k(), Some(16));
    let out =
        model.run(&rows, tau as f32, dfc_tests::degree_for(&model, &rows, tau as f32).as_deref()).unwrap();
    let worst = out
        .confidence
        .iter()
        .zip(&g["confidence"].1)
        .enumerate()
        .filter(|(i, _)| graph[i * 16..(i + 1) * 16] == want[i * 16..(i + 1) * 16])
        .map(|(_, (x, y))| (f64::from(*x) - y).abs())
        .fold(0.0, f64::max);
    println!("knn_index model with the Rust graph vs PyTorch: confidence {worst:.2e}");
    assert!(worst < 1e-4);
}

/// The shipped indoor model (the `knn_index` + degree variant) through Rust + ORT against the
/// PyTorch reference of the same checkpoint on a fixture pair (`models/golden/dfc_indoor_n500.npz`):
/// the Rust graph and the Rust compatibility degree feed it.
#[test]
fn shipped_indoor_model_matches_its_pytorch_reference() {
    let (g, rows, tau, out) = golden_forward(
        "golden/dfc_indoor_n500.npz",
        "dfc_indoor.onnx",
        "shipped indoor model, Rust + ORT vs PyTorch",
    );
    let trace = golden_dfm(&rows, tau, &out);
    let seeds: Vec<u32> = g["seeds"].1.iter().map(|&v| v as u32).collect();
    assert_eq!(trace.seeds, seeds, "seeds (confidence gap at the cut: {})", g["seed_conf_gap"].1[0]);
    let wd = winner_diff(&trace, &g["target_from_source"].1);
    println!("winner: max diff {wd:.2e}");
    assert!(wd < 1e-5);
}
