//! Issue 17: batch registration (`dfc batch`, `dfc.register_many`) gives every pair exactly the
//! registration `Registrar::register` gives it alone, whatever the thread count and the window,
//! with configured, per-pair and automatic voxel sizes and clouds far from zero; a cloud used by
//! several pairs is read once.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use dfc_core::batch::{BatchJob, CloudSource, register_batch};
use dfc_core::pipeline::Timings;
use dfc_core::{Config, PointCloud, Preset, Registrar, Registration};

fn clouds() -> Vec<PointCloud> {
    let mut c: Vec<PointCloud> = [
        "demo/cloud_bin_0.ply",
        "demo/cloud_bin_1.ply",
        "multiway/redkitchen4/cloud_bin_4.ply",
        "multiway/redkitchen4/cloud_bin_10.ply",
    ]
    .iter()
    .map(|p| dfc_core::io::read_cloud(dfc_tests::data(p)).unwrap())
    .collect();
    // The demo pair 5000 km away, in doubles (an origin per cloud): the working frame's origin
    // is part of what a description depends on.
    let far = |k: usize| {
        let pts: Vec<[f64; 3]> = c[k]
            .points
            .iter()
            .map(|p| [f64::from(p[0]) + 5.0e6, f64::from(p[1]) - 2.0e3, f64::from(p[2])])
            .collect();
        PointCloud::from_f64(&pts, None)
    };
    let (f0, f1) = (far(0), far(1));
    c.extend([f0, f1]);
    c
}

fn untimed(mut r: Registration) -> Registration {
    r.timings = Timings::default();
    r
}

#[test]
fn batch_registers_every_pair_as_register_does() {
    let clouds = clouds();
    let registrars = [
        Registrar::new(Config::preset(Preset::Indoor)).unwrap(),
        // No voxel size: chosen from the larger cloud of each pair.
        Registrar::new(Config::preset(Preset::Object)).unwrap(),
    ];
    let job = |source, target, voxel_size_m, registrar| BatchJob { source, target, voxel_size_m, registrar };
    let jobs = [
        job(1, 0, None, 0),
        job(2, 0, None, 0),
        job(3, 1, None, 0),
        job(1, 0, Some(0.07), 0),
        job(5, 4, None, 0),
        job(2, 1, None, 1),
        job(1, 2, None, 1),
        job(1, 0, None, 0),
    ];
    let expected: Vec<Registration> = jobs
        .iter()
        .map(|j| {
            let mut c = registrars[j.registrar].config().clone();
            if let Some(v) = j.voxel_size_m {
                c.preprocess.voxel_size_m = Some(v);
            }
            untimed(Registrar::new(c).unwrap().register(&clouds[j.source], &clouds[j.target]).unwrap())
        })
        .collect();
    assert!(expected[4].origin_m[0] > 1e6, "the far pair works far from zero");
    assert!(expected[5].voxel_auto && expected[6].voxel_auto);
    let reads: Vec<AtomicUsize> = clouds.iter().map(|_| AtomicUsize::new(0)).collect();
    let load = |k: usize| {
        reads[k].fetch_add(1, Ordering::Relaxed);
        Ok(Arc::new(clouds[k].clone()))
    };
    let label = |k: usize| format!("cloud {k}");
    let source = CloudSource { count: clouds.len(), load: &load, label: &label };
    for (threads, window) in [(1, Some(1)), (2, Some(3)), (2, None)] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut got = Vec::new();
        let done: Result<(), ()> = pool.install(|| {
            register_batch(&registrars, &source, &jobs, window, |k, r| {
                got.push((k, r.unwrap()));
                Ok(())
            })
        });
        assert!(done.is_ok());
        for (k, b) in got {
            let r = untimed(b.registration);
            assert_eq!(r, expected[k], "job {k}, {threads} threads, window {window:?}");
            assert!(b.load_ms > 0.0);
        }
        let reads: Vec<usize> = reads.iter().map(|n| n.swap(0, Ordering::Relaxed)).collect();
        if window.is_none() {
            // One window: every cloud read once, however many pairs use it.
            assert_eq!(reads, vec![1; clouds.len()]);
        } else {
            // Smaller windows read a cloud again only for a description that a later window
            // needs and no earlier one made (job 3's other voxel size, the automatic ones).
            assert!(reads.iter().all(|&n| (1..=3).contains(&n)), "{reads:?}");
            assert_eq!(reads[3], 1, "{reads:?}");
        }
    }
}
