//! Exact nearest neighbours in FPFH space: the brute-force kernel against the k-d tree, at the
//! descriptor counts of a registration (the demo pair's FPFH at three voxel sizes: about 4k, 11k
//! and 25k descriptors), 5000 queries each. `cargo bench -p dfc-core --bench matching`.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use dfc_core::config::FeatureConfig;
use dfc_core::features::{Fpfh, compute_fpfh};
use dfc_core::geometry::{PointIndex, estimate_normals, voxel_down};
use dfc_core::matching::{DescriptorBlocks, FeatureIndex};
use rayon::prelude::*;

fn fpfh(name: &str, voxel: f64) -> Vec<Fpfh> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/demo").join(name);
    let cloud = voxel_down(&dfc_core::io::read_cloud(path).unwrap(), voxel).unwrap();
    let index = PointIndex::new(&cloud.points).unwrap();
    let f = FeatureConfig::default();
    let normals = estimate_normals(
        &cloud.points,
        &index,
        f.normal_radius_voxels * voxel,
        f.normal_max_neighbors,
        f.normal_orientation,
    );
    compute_fpfh(&cloud.points, &normals, &index, f.fpfh_radius_voxels * voxel, f.fpfh_max_neighbors)
}

fn nearest(c: &mut Criterion) {
    let queries: Vec<Fpfh> = fpfh("cloud_bin_1.ply", 0.05).into_iter().take(5000).collect();
    let mut g = c.benchmark_group("descriptor_nn");
    g.sample_size(10);
    g.throughput(Throughput::Elements(queries.len() as u64));
    for voxel in [0.05, 0.03, 0.02] {
        let targets = fpfh("cloud_bin_0.ply", voxel);
        let n = targets.len();
        g.bench_with_input(BenchmarkId::new("brute_force", n), &targets, |b, t| {
            b.iter(|| DescriptorBlocks::new(t).nearest_two_many(black_box(&queries)));
        });
        g.bench_with_input(BenchmarkId::new("kd_tree", n), &targets, |b, t| {
            b.iter(|| {
                let index = FeatureIndex::new(t).unwrap();
                black_box(&queries).par_iter().map(|q| index.nearest_two(q)).collect::<Vec<_>>()
            });
        });
    }
    g.finish();
}

criterion_group!(benches, nearest);
criterion_main!(benches);
