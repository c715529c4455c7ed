//! The picture of a registration (`dfc register --render`): drawing and PNG encoding, on the demo
//! pair (tests/data/demo, 19k points per cloud). `cargo bench -p dfc-core --bench render`.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use dfc_core::render::{RenderOptions, render_registration};
use dfc_core::{Config, Preset, Registrar};

fn demo(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/demo").join(name)
}

fn pictures(c: &mut Criterion) {
    let source = dfc_core::io::read_cloud(demo("cloud_bin_1.ply")).unwrap();
    let target = dfc_core::io::read_cloud(demo("cloud_bin_0.ply")).unwrap();
    let r = Registrar::new(Config::preset(Preset::Indoor)).unwrap().register(&source, &target).unwrap();
    let options = RenderOptions { title: "demo pair".into(), ..RenderOptions::default() };
    let mut g = c.benchmark_group("render");
    g.sample_size(20);
    g.bench_function("draw_demo_pair", |b| {
        b.iter(|| render_registration(black_box(&source), &target, &r, &options).unwrap());
    });
    let picture = render_registration(&source, &target, &r, &options).unwrap();
    g.bench_function("encode_png", |b| b.iter(|| black_box(&picture).encode_png().unwrap()));
    g.finish();
}

criterion_group!(benches, pictures);
criterion_main!(benches);
