//! Throughput of every pipeline stage on the demo pair (3DMatch redkitchen 1 -> 0, shipped in
//! tests/data/demo), and of the whole pipeline. `cargo bench -p dfc-core --bench stages`.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use dfc_core::config::Method;
use dfc_core::features::{Fpfh, compute_fpfh};
use dfc_core::geometry::PointIndex;
use dfc_core::geometry::{estimate_normals, voxel_down};
use dfc_core::matching::match_features;
use dfc_core::refine::{IcpMethod, IcpParams, icp};
use dfc_core::solver::consistency::{self, ConsistencyParams};
use dfc_core::solver::ransac::{self, RansacParams};
use dfc_core::{Config, PointCloud, Preset, Registrar};

fn demo(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/demo").join(name)
}

fn stages(c: &mut Criterion) {
    let src_path = demo("cloud_bin_1.ply");
    let source = dfc_core::io::read_cloud(&src_path).unwrap();
    let target = dfc_core::io::read_cloud(demo("cloud_bin_0.ply")).unwrap();
    let bytes = std::fs::read(&src_path).unwrap();
    let voxel = 0.05;

    let mut g = c.benchmark_group("stages");
    g.sample_size(20);
    g.throughput(Throughput::Elements(source.len() as u64));
    g.bench_function("ply_read", |b| {
        b.iter(|| dfc_core::io::ply::parse_ply(black_box(&bytes), &src_path).unwrap());
    });
    g.bench_function("voxel_down", |b| b.iter(|| voxel_down(black_box(&source), voxel).unwrap()));

    let s = voxel_down(&source, voxel).unwrap();
    let t = voxel_down(&target, voxel).unwrap();
    let si = PointIndex::new(&s.points).unwrap();
    let ti = PointIndex::new(&t.points).unwrap();
    g.throughput(Throughput::Elements(s.len() as u64));
    // The pipeline's settings (the 3DMatch protocol's), from the config's defaults.
    let f = dfc_core::config::FeatureConfig::default();
    let normals = |c: &dfc_core::PointCloud, i: &PointIndex| {
        estimate_normals(
            &c.points,
            i,
            f.normal_radius_voxels * voxel,
            f.normal_max_neighbors,
            f.normal_orientation,
        )
    };
    g.bench_function("normals", |b| b.iter(|| normals(&s, &si)));
    let (sn, tn) = (normals(&s, &si), normals(&t, &ti));
    let fpfh = |c: &dfc_core::PointCloud, n: &[[f32; 3]], i: &PointIndex| {
        compute_fpfh(&c.points, n, i, f.fpfh_radius_voxels * voxel, f.fpfh_max_neighbors)
    };
    g.bench_function("fpfh", |b| b.iter(|| fpfh(&s, &sn, &si)));
    let (sf, tf) = (fpfh(&s, &sn, &si), fpfh(&t, &tn, &ti));
    let opts = dfc_core::config::MatchingConfig::default().options(0);
    g.bench_function("matching_5000", |b| {
        b.iter(|| match_features(&s.points, &sf, &t.points, &tf, &opts).unwrap());
    });
    // The sizes exactly: 5000 queries against 5000 descriptors, the demo pair's
    // descriptors with each side topped up from the other's.
    let five =
        |a: &[[f32; 3]], b: &[[f32; 3]]| -> Vec<[f32; 3]> { a.iter().chain(b).take(5000).copied().collect() };
    let five_f = |a: &[Fpfh], b: &[Fpfh]| -> Vec<Fpfh> { a.iter().chain(b).take(5000).copied().collect() };
    let (qp, qf) = (five(&s.points, &t.points), five_f(&sf, &tf));
    let (dp, df) = (five(&t.points, &s.points), five_f(&tf, &sf));
    g.bench_function("matching_5000x5000", |b| {
        b.iter(|| match_features(&qp, &qf, &dp, &df, &opts).unwrap());
    });
    // FPFH of 5000 points: the demo source at the voxel that leaves a little over 5000 (the
    // radii in voxels, as the pipeline sets them), its first 5000.
    let v5 = voxel * (s.len() as f64 / 5000.0).sqrt() * 0.98;
    let mut p5 = voxel_down(&source, v5).unwrap().points;
    assert!(p5.len() >= 5000, "{} points at {v5} m", p5.len());
    p5.truncate(5000);
    let i5 = PointIndex::new(&p5).unwrap();
    let n5 =
        estimate_normals(&p5, &i5, f.normal_radius_voxels * v5, f.normal_max_neighbors, f.normal_orientation);
    g.bench_function("fpfh_5000", |b| {
        b.iter(|| compute_fpfh(&p5, &n5, &i5, f.fpfh_radius_voxels * v5, f.fpfh_max_neighbors));
    });
    let corr = match_features(&s.points, &sf, &t.points, &tf, &opts).unwrap();

    g.throughput(Throughput::Elements(corr.len() as u64));
    let rows: Vec<[f32; 6]> =
        corr.source.iter().zip(&corr.target).map(|(a, b)| [a[0], a[1], a[2], b[0], b[1], b[2]]).collect();
    g.bench_function("knn_graph_6d", |b| {
        b.iter(|| dfc_core::model::graph::knn_graph(black_box(&rows), 8).unwrap());
    });
    let tau = 0.1;
    let cp = ConsistencyParams {
        num_seeds: 200,
        k: 40,
        sigma_m: tau,
        nms_radius_m: tau,
        inlier_threshold_m: tau,
        power_iterations: 20,
        refine_iterations: 20,
        degree_stride: 1,
    };
    g.bench_function("solver_geometric", |b| b.iter(|| consistency::solve(black_box(&corr), &cp).unwrap()));
    let sp = dfc_core::config::SolverConfig::default().sc2_params(tau);
    g.bench_function("solver_sc2", |b| {
        b.iter(|| dfc_core::solver::sc2::solve(black_box(&corr), &sp).unwrap());
    });
    // The learned path (network + solver) on the same real correspondences.
    let mut dfc_config = Config::preset(Preset::Indoor);
    dfc_config.solver.method = Method::Dfc;
    let dfc = Registrar::new(dfc_config).expect("the ONNX Runtime library (scripts/fetch_onnxruntime.sh)");
    g.bench_function("network_and_solver_dfc", |b| {
        b.iter(|| dfc.solve_correspondences(black_box(&corr), tau).unwrap());
    });
    let strided = ConsistencyParams { degree_stride: 4, ..cp };
    g.bench_function("solver_geometric_degree_stride_4", |b| {
        b.iter(|| consistency::solve(black_box(&corr), &strided).unwrap());
    });
    let one = ConsistencyParams { num_seeds: 1, ..cp };
    g.bench_function("solver_geometric_1_seed", |b| {
        b.iter(|| consistency::solve(black_box(&corr), &one).unwrap());
    });
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    g.bench_function("solver_geometric_1_thread", |b| {
        b.iter(|| single.install(|| consistency::solve(black_box(&corr), &cp).unwrap()));
    });
    let rp = RansacParams {
        max_iterations: 100_000,
        confidence: 0.999,
        edge_ratio: 0.9,
        inlier_threshold_m: tau,
        seed: 0,
    };
    g.bench_function("solver_ransac_100k", |b| b.iter(|| ransac::solve(black_box(&corr), &rp).unwrap()));
    let idx: Vec<u32> = (0..41).collect();
    let w = vec![1.0; 41];
    g.throughput(Throughput::Elements(41));
    g.bench_function("procrustes_41", |b| {
        b.iter(|| {
            dfc_core::solver::svd::weighted_procrustes(&corr.source, &corr.target, black_box(&idx), &w)
        });
    });
    let m: Vec<f32> = (0..41 * 41).map(|i| ((i * 7919) % 101) as f32 / 101.0).collect();
    g.bench_function("principal_vector_41", |b| {
        b.iter(|| consistency::principal_vector(black_box(&m), 41, 20));
    });
    g.throughput(Throughput::Elements(corr.len() as u64));
    let soa = dfc_core::solver::compatibility::SoaCorrespondences::new(&corr);
    g.bench_function("compatibility_degrees", |b| b.iter(|| soa.degrees(100.0)));
    let mut row = vec![0.0f32; soa.len()];
    g.bench_function("compatibility_row", |b| b.iter(|| soa.row(black_box(7), 100.0, &mut row)));
    soa.row(7, 100.0, &mut row);
    let mut top = Vec::new();
    g.bench_function("top_k_40", |b| b.iter(|| consistency::top_k(black_box(&row), 40, &mut top)));
    let m34 = dfc_core::geometry::Transform::IDENTITY.to_f32();
    g.bench_function("count_inliers", |b| b.iter(|| soa.count_inliers(black_box(&m34), 0.01)));
    g.bench_function("local_matrix_41", |b| {
        b.iter(|| {
            let mut s = 0.0f32;
            for a in 0..41 {
                for c in (a + 1)..41 {
                    s += soa.pair(black_box(a * 3), c * 5, 100.0);
                }
            }
            s
        });
    });

    let init = consistency::solve(&corr, &cp).unwrap().target_from_source;
    let ip = IcpParams {
        method: IcpMethod::PointToPlane,
        max_correspondence_distance_m: 1.5 * voxel,
        max_iterations: 30,
        tolerance_rad: 1e-6,
        tolerance_m: 1e-6,
    };
    g.throughput(Throughput::Elements(s.len() as u64));
    g.bench_function("icp_point_to_plane", |b| {
        b.iter(|| icp(&s.points, &t.points, Some(&tn), &ti, &init, &ip));
    });
    g.finish();

    let mut g = c.benchmark_group("pipeline");
    g.sample_size(10);
    g.throughput(Throughput::Elements((source.len() + target.len()) as u64));
    for method in [Method::Sc2, Method::Geometric, Method::Ransac, Method::Dfc] {
        let mut config = Config::preset(Preset::Indoor);
        config.solver.method = method;
        let r = Registrar::new(config).unwrap();
        g.bench_function(format!("demo_pair_{}", method.name()), |b| {
            b.iter(|| r.register(&source, &target).unwrap());
        });
    }
    g.finish();
    let _ = PointCloud::default();
}

/// The degree input of `model` (sigma = tau = 0.1 m), as the pipeline computes it.
fn degree(model: &dfc_core::model::OnnxModel, rows: &[[f32; 6]]) -> Option<Vec<f32>> {
    model.takes_degree().then(|| dfc_core::solver::compatibility::degrees_of_rows(rows, 0.1))
}

/// Correspondences with a known motion: a fraction `inlier_ratio` with 1 cm noise, the rest
/// uniform in a 6 m cube (a 3DMatch-like scale).
fn synthetic(n: usize, inlier_ratio: f64, seed: u64) -> dfc_core::Correspondences {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let truth = dfc_core::Transform::from_axis_angle([0.3, 1.0, -0.2], 1.0, [0.5, -1.0, 0.2]);
    let mut s = Vec::with_capacity(n);
    let mut t = Vec::with_capacity(n);
    for i in 0..n {
        let x: [f32; 3] = [0, 1, 2].map(|_| rng.random_range(-3.0f32..3.0));
        s.push(x);
        if (i as f64) < inlier_ratio * n as f64 {
            t.push(truth.apply(x).map(|v| v + rng.random_range(-0.01f32..0.01)));
        } else {
            t.push([0, 1, 2].map(|_| rng.random_range(-3.0f32..3.0)));
        }
    }
    dfc_core::Correspondences::from_points(s, t).unwrap()
}

/// The solver over the number of correspondences N and of seeds `N_S` (5 % inliers).
fn solver_sweep(c: &mut Criterion) {
    let mut g = c.benchmark_group("solver_sweep");
    g.sample_size(10);
    let tau = 0.1;
    for n in [1000usize, 2500, 5000, 10_000] {
        let corr = synthetic(n, 0.05, 1);
        g.throughput(Throughput::Elements(n as u64));
        for seeds in [100usize, 200, 500] {
            let cp = ConsistencyParams {
                num_seeds: seeds,
                k: 40,
                sigma_m: tau,
                nms_radius_m: tau,
                inlier_threshold_m: tau,
                power_iterations: 20,
                refine_iterations: 20,
                degree_stride: 1,
            };
            g.bench_function(format!("geometric_n{n}_seeds{seeds}"), |b| {
                b.iter(|| consistency::solve(black_box(&corr), &cp).unwrap());
            });
        }
        for inliers in [0.01f64, 0.05] {
            let corr = synthetic(n, inliers, 1);
            let sp = dfc_core::config::SolverConfig::default().sc2_params(tau);
            g.bench_function(format!("sc2_n{n}_inliers{}pct", (inliers * 100.0).round()), |b| {
                b.iter(|| dfc_core::solver::sc2::solve(black_box(&corr), &sp).unwrap());
            });
            // The wide search alone (1000 seeds, every candidate): what a hard pair adds.
            let wide = dfc_core::config::SolverConfig::default().sc2_wide_params(tau);
            g.bench_function(format!("sc2_wide_n{n}_inliers{}pct", (inliers * 100.0).round()), |b| {
                b.iter(|| dfc_core::solver::sc2::solve(black_box(&corr), &wide).unwrap());
            });
        }
        let rp = RansacParams {
            max_iterations: 100_000,
            confidence: 0.999,
            edge_ratio: 0.9,
            inlier_threshold_m: tau,
            seed: 0,
        };
        g.bench_function(format!("ransac_n{n}"), |b| {
            b.iter(|| ransac::solve(black_box(&corr), &rp).unwrap());
        });
    }
    g.finish();
}

/// The DFC path at N = 5000 (the matcher's cap) on the demo pair's scale: the Rust 6-D graph, the
/// shipped indoor model's ONNX forward (graph included), deep feature matching, and all of it.
/// Needs the ONNX Runtime library (`scripts/fetch_onnxruntime.sh`).
fn network(c: &mut Criterion) {
    use dfc_core::model::{Network, graph::knn_graph};
    use dfc_core::solver::dfm::{self, DfmParams, Weighting};
    let corr = synthetic(5000, 0.05, 2);
    let rows: Vec<[f32; 6]> =
        corr.source.iter().zip(&corr.target).map(|(a, b)| [a[0], a[1], a[2], b[0], b[1], b[2]]).collect();
    let mut config = Config::preset(Preset::Indoor);
    config.solver.method = Method::Dfc;
    let net = Network::new(&config.model).expect("the ONNX Runtime library (scripts/fetch_onnxruntime.sh)");
    let model = net.model(0.1).expect("the shipped indoor model");
    let mut g = c.benchmark_group("network");
    g.sample_size(10);
    g.throughput(Throughput::Elements(5000));
    let k = model.graph_k().unwrap_or(16);
    g.bench_function("knn_graph_6d_n5000", |b| b.iter(|| knn_graph(black_box(&rows), k).unwrap()));
    g.bench_function("forward_n5000", |b| {
        b.iter(|| model.run(black_box(&rows), 0.1, degree(&model, &rows).as_deref()).unwrap());
    });
    for n in [1000usize, 10_000] {
        let c = synthetic(n, 0.05, 3);
        let r: Vec<[f32; 6]> =
            c.source.iter().zip(&c.target).map(|(a, b)| [a[0], a[1], a[2], b[0], b[1], b[2]]).collect();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("forward_n{n}"), |b| {
            b.iter(|| model.run(black_box(&r), 0.1, degree(&model, &r).as_deref()).unwrap());
        });
    }
    g.throughput(Throughput::Elements(5000));
    let out = model.run(&rows, 0.1, degree(&model, &rows).as_deref()).unwrap();
    let p = DfmParams {
        num_seeds: 200,
        k: 40,
        sigma: 1.0,
        inlier_threshold_m: 0.1,
        power_iterations: 20,
        weighting: Weighting::Power,
        refine_iterations: 20,
        nms_radius_m: 0.0,
    };
    let seeds: Vec<u32> = (0..200).map(|i| i * 25).collect();
    g.bench_function("dfm_seed_similarities_n5000", |b| {
        b.iter(|| dfm::seed_similarities(black_box(&out.features), 256, &seeds));
    });
    g.bench_function("dfm_n5000", |b| {
        b.iter(|| dfm::solve(black_box(&corr), &out.features, 256, &out.confidence, &p));
    });
    // DFM as the pipeline runs it: right after a forward (fresh features, caches and cores just
    // used by ONNX Runtime), timing DFM only.
    g.bench_function("dfm_after_forward_n5000", |b| {
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                let o = model.run(&rows, 0.1, degree(&model, &rows).as_deref()).unwrap();
                let t = std::time::Instant::now();
                black_box(dfm::solve(black_box(&corr), &o.features, 256, &o.confidence, &p));
                total += t.elapsed();
            }
            total
        });
    });
    let r = Registrar::new(config).unwrap();
    g.bench_function("network_and_solver_n5000", |b| {
        b.iter(|| r.solve_correspondences(black_box(&corr), 0.1).unwrap());
    });
    g.finish();
}

criterion_group!(benches, stages, solver_sweep, network);
criterion_main!(benches);
