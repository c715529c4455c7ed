//! Multiway registration on the committed redkitchen4 sequence (3DMatch redkitchen fragments 0,
//! 1, 4 and 10, downsampled; `tests/data/multiway/redkitchen4`): the trajectory against ground
//! truth, a planted wrong edge that must not move it, and independence from the thread count.

use dfc_core::geometry::Transform;
use dfc_core::io::sequence::read_sequence_tsv;
use dfc_core::metrics::trajectory_error;
use dfc_core::multiway::{EdgeStatus, build_map, register_pairs};
use dfc_core::{Config, PointCloud, Preset, Registrar};

fn sequence() -> (Vec<PointCloud>, Vec<String>, Vec<Transform>) {
    let seq = read_sequence_tsv(&dfc_tests::data("multiway/redkitchen4/sequence.tsv")).unwrap();
    let clouds = seq.iter().map(|f| dfc_core::io::read_cloud(&f.cloud).unwrap()).collect();
    (
        clouds,
        seq.iter().map(|f| f.name.clone()).collect(),
        seq.iter().map(|f| f.world_from_fragment).collect(),
    )
}

fn registrar() -> Registrar {
    Registrar::new(Config::preset(Preset::Indoor)).unwrap()
}

#[test]
fn redkitchen4_trajectory_within_centimetres() {
    let (clouds, names, truth) = sequence();
    let r = registrar();
    let m = dfc_core::multiway::register_multiway(&r, &clouds, &names, &|_, _| {}).unwrap();
    assert!(m.registered.iter().all(|&ok| ok));
    assert_eq!(m.world_from_fragment[0], Transform::IDENTITY);
    let e = trajectory_error(&m.world_from_fragment, &truth).unwrap();
    assert!(e.ate_m < 0.025 && e.rotation_rmse_deg < 2.0, "{e:?}");
    assert!(m.edges.iter().filter(|e| e.status == EdgeStatus::Kept).count() >= 3);
}

#[test]
fn a_planted_wrong_edge_moves_the_trajectory_by_under_a_centimetre() {
    let (clouds, names, truth) = sequence();
    let r = registrar();
    let pairs = register_pairs(&r, &clouds, &names, &|_, _| {}).unwrap();
    let clean = build_map(&r, &clouds, &pairs).unwrap();
    let clean_ate = trajectory_error(&clean.world_from_fragment, &truth).unwrap().ate_m;

    // The pair cloud_bin_10 -> cloud_bin_1 made to look like the strongest verified pair, 25
    // degrees and 40 cm off.
    let mut planted = pairs;
    let k = planted.edges.iter().position(|e| e.target == 1 && e.source == 3).unwrap();
    let e = &mut planted.edges[k];
    e.target_from_source = Transform::from_axis_angle([0.2, 0.3, 1.0], 25f64.to_radians(), [0.4, -0.1, 0.05])
        * e.target_from_source;
    e.verified = true;
    e.reason = None;
    e.num_inliers = 4000;
    e.fitness = 0.9;
    let m = build_map(&r, &clouds, &planted).unwrap();
    assert!(m.registered.iter().all(|&ok| ok));
    assert_ne!(m.edges[k].status, EdgeStatus::Kept, "{:?}", m.edges[k]);
    let ate = trajectory_error(&m.world_from_fragment, &truth).unwrap().ate_m;
    assert!((ate - clean_ate).abs() < 0.01, "ATE {clean_ate} -> {ate}");
}

#[test]
fn poses_do_not_depend_on_the_thread_count() {
    let (clouds, names, _) = sequence();
    let r = registrar();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| {
            dfc_core::multiway::register_multiway(&r, &clouds, &names, &|_, _| {})
                .unwrap()
                .world_from_fragment
        })
    };
    assert_eq!(run(1), run(2));
}

/// Issue 14, item 1: the same sequence in survey coordinates (doubles, 5000 km from zero) gives
/// the same trajectory, in the fragments' own coordinates.
#[test]
fn survey_coordinates_give_the_same_trajectory() {
    let (clouds, names, truth) = sequence();
    let by = [500_000.0, 5_000_000.0, 100.0];
    let far: Vec<PointCloud> = clouds
        .iter()
        .map(|c| {
            let p: Vec<[f64; 3]> =
                c.points.iter().map(|p| [0, 1, 2].map(|k| f64::from(p[k]) + by[k])).collect();
            PointCloud::from_f64(&p, None)
        })
        .collect();
    let m = dfc_core::multiway::register_multiway(&registrar(), &far, &names, &|_, _| {}).unwrap();
    assert!(m.registered.iter().all(|&ok| ok));
    // Poses of moved coordinates: back about `by`, they are the near-zero ones.
    let local: Vec<Transform> = m.world_from_fragment.iter().map(|w| w.relative_to(by)).collect();
    let e = trajectory_error(&local, &truth).unwrap();
    assert!(e.ate_m < 0.025 && e.rotation_rmse_deg < 2.0, "{e:?}");
}
