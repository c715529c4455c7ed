//! Issue 17, formats: each reader on a file written by the tool that defines the format
//! (`tests/data/formats/README.md` says how each was made), and the writers chosen by extension.

use dfc_core::PointCloud;
use dfc_core::io::{read_cloud, write_cloud};

/// The colour `scripts/make_format_data.py` gives point `i`.
fn test_colour(i: usize) -> [u8; 3] {
    [(7 * i % 256) as u8, (13 * i % 256) as u8, (29 * i % 256) as u8]
}

#[test]
fn open3d_compressed_pcd_matches_its_source_and_its_ascii_twin() {
    let compressed = read_cloud(dfc_tests::data("formats/open3d_compressed.pcd")).unwrap();
    let ascii = read_cloud(dfc_tests::data("formats/open3d_ascii.pcd")).unwrap();
    // Open3D stores f64 and writes `F 4`: the positions are the demo cloud's f32, exactly.
    let demo = read_cloud(dfc_tests::data("demo/cloud_bin_0.ply")).unwrap();
    let every_16th: Vec<_> = demo.points.iter().step_by(16).copied().collect();
    assert_eq!(compressed.len(), 1187);
    assert_eq!(compressed.points, every_16th);
    let colors = compressed.colors.as_ref().unwrap();
    assert!(colors.iter().enumerate().all(|(i, c)| *c == test_colour(i)), "{:?}", &colors[..4]);
    let normals = compressed.normals.as_ref().unwrap();
    assert!(normals.iter().all(|n| (n.iter().map(|c| c * c).sum::<f32>() - 1.0).abs() < 1e-5));
    // The same cloud through Open3D's ascii writer (its own code path: the f64 normals printed
    // with ten significant digits, so they round to f32 a last bit differently now and then).
    assert_eq!(ascii.points, compressed.points);
    assert_eq!(ascii.colors, compressed.colors);
    for (a, c) in ascii.normals.as_ref().unwrap().iter().zip(normals) {
        assert!((0..3).all(|k| (a[k] - c[k]).abs() < 1e-7), "{a:?} vs {c:?}");
    }
}

#[test]
fn kitti_velodyne_bin_cut_small() {
    let scan = read_cloud(dfc_tests::data("formats/kitti_000000_cut.bin")).unwrap();
    let bytes = std::fs::metadata(dfc_tests::data("formats/kitti_000000_cut.bin")).unwrap().len();
    assert_eq!(scan.len() as u64, bytes / 16);
    assert_eq!(scan.len(), 4113);
    // The first and last records as numpy printed them when the file was made.
    assert_eq!(scan.points[0], [62.080_463, 5.705_713_7, 2.316_811_8]);
    assert_eq!(scan.points[4112], [3.543_884_8, -1.627_709_3, -1.663_512_6]);
    assert_eq!(scan.origin_m, [0.0; 3]);
    // The bounds as numpy gives them (`a[:, :3].min(0)`, `.max(0)`).
    let (lo, hi) = scan.bounds().unwrap();
    assert_eq!(lo, [-74.335_54, -77.571_365, -12.270_272]);
    assert_eq!(hi, [77.904_93, 73.598_89, 2.395_218_8]);
    // A velodyne HDL-64 sweep: the median point is on the road, about 1.6 m below the sensor.
    let mut z: Vec<f32> = scan.points.iter().map(|p| p[2]).collect();
    z.sort_by(f32::total_cmp);
    assert!((z[z.len() / 2] + 1.576).abs() < 1e-3, "{}", z[z.len() / 2]);
}

#[test]
fn laspy_las_and_laz_keep_survey_coordinates_and_colours() {
    let scan = read_cloud(dfc_tests::data("formats/kitti_000000_cut.bin")).unwrap();
    let las = read_cloud(dfc_tests::data("formats/laspy_utm.las")).unwrap();
    let laz = read_cloud(dfc_tests::data("formats/laspy_utm.laz")).unwrap();
    assert_eq!(las, laz);
    assert_eq!(las.len(), 1029);
    // Every 4th point of the KITTI cut plus (455000, 5430000, 250) m, stored in millimetres.
    let shift = [455_000.0, 5_430_000.0, 250.0];
    let first: Vec<f64> = (0..3).map(|k| f64::from(scan.points[0][k]) + shift[k]).collect();
    assert_eq!(las.origin_m, [first[0].round(), first[1].round(), first[2].round()]);
    for (got, p) in las.coordinates_m().zip(scan.points.iter().step_by(4)) {
        for k in 0..3 {
            let want = f64::from(p[k]) + shift[k];
            // Half a millimetre of quantisation, and f32 relative to the origin (within 120 m).
            assert!((got[k] - want).abs() < 0.5e-3 + 2e-5, "{got:?} vs {p:?} + {shift:?}");
        }
    }
    let colors = las.colors.as_ref().unwrap();
    assert!(colors.iter().enumerate().all(|(i, c)| *c == test_colour(i)), "{:?}", &colors[..4]);
}

#[test]
fn written_pcd_and_ply_read_back_with_normals_and_colours() {
    let dir = tempfile::tempdir().unwrap();
    let open3d = read_cloud(dfc_tests::data("formats/open3d_compressed.pcd")).unwrap();
    let survey = read_cloud(dfc_tests::data("formats/laspy_utm.laz")).unwrap();
    for (what, cloud) in [("open3d", &open3d), ("survey", &survey)] {
        for ext in ["pcd", "ply"] {
            let path = dir.path().join(format!("{what}.{ext}"));
            write_cloud(&path, cloud).unwrap();
            let back: PointCloud = read_cloud(&path).unwrap();
            assert_eq!(back.colors, cloud.colors, "{what}.{ext}");
            assert_eq!(back.normals, cloud.normals, "{what}.{ext}");
            for (a, b) in back.coordinates_m().zip(cloud.coordinates_m()) {
                // Written as f64 far from zero, so exact up to the f32 offsets' rounding.
                assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-6), "{what}.{ext}: {a:?} vs {b:?}");
            }
        }
    }
}
