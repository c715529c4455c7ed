//! Local registration (`dfc refine`, `dfc evaluate`) on the demo pair (tests/data/demo, 19k points
//! per cloud): `refine` with each metric from the ground truth perturbed by 5 deg and 20 cm
//! (`tests/data/local_registration/init_5deg_20cm.txt`) at a 0.2 m threshold, 200 iterations at
//! most (each converges well before), and `evaluate` of the ground truth at 0.05 m.
//! `cargo bench -p dfc-core --bench local`.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use dfc_core::io::transform::read_transform;
use dfc_core::local::{RefineMethod, RefineParams, evaluate, refine};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(rel)
}

fn local(c: &mut Criterion) {
    let source = dfc_core::io::read_cloud(data("demo/cloud_bin_1.ply")).unwrap();
    let target = dfc_core::io::read_cloud(data("demo/cloud_bin_0.ply")).unwrap();
    let init = read_transform(&data("local_registration/init_5deg_20cm.txt")).unwrap();
    let gt = read_transform(&data("demo/gt.txt")).unwrap();
    let mut g = c.benchmark_group("local");
    g.sample_size(10);
    for method in RefineMethod::ALL {
        let params =
            RefineParams { method, threshold_m: Some(0.2), max_iterations: 200, ..RefineParams::default() };
        let r = refine(&source, &target, &init, &params).unwrap();
        assert!(r.converged, "{method}");
        eprintln!("refine {method}: {} iterations", r.iterations);
        g.bench_function(format!("refine_{method}"), |b| {
            b.iter(|| refine(black_box(&source), &target, &init, &params).unwrap());
        });
    }
    g.bench_function("evaluate", |b| b.iter(|| evaluate(black_box(&source), &target, &gt, 0.05).unwrap()));
    g.finish();
}

criterion_group!(benches, local);
criterion_main!(benches);
