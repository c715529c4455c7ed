//! Degenerate geometry must not give a confident answer: all points equal, a line, a plane.

use dfc_core::{Config, PointCloud, Preset, Registrar};

fn try_register(points: Vec<[f32; 3]>) -> Result<bool, String> {
    let target = PointCloud::new(points.iter().map(|p| [p[0] + 0.1, p[1], p[2]]).collect());
    let source = PointCloud::new(points);
    let mut c = Config::preset(Preset::Indoor);
    c.preprocess.voxel_size_m = Some(0.05);
    match Registrar::new(c).unwrap().register(&source, &target) {
        Ok(r) => {
            assert!(r.reason.is_some() || r.verified);
            Ok(r.verified)
        }
        Err(e) => Err(e.to_string()),
    }
}

#[test]
fn all_points_equal_is_an_error() {
    let e = try_register(vec![[1.0, 2.0, 3.0]; 500]).unwrap_err();
    assert!(e.contains("after downsampling"), "{e}");
}

#[test]
fn a_line_is_not_verified() {
    let line: Vec<[f32; 3]> = (0..2000).map(|i| [i as f32 * 0.005, 0.0, 0.0]).collect();
    assert_eq!(try_register(line), Ok(false));
}

#[test]
fn a_plane_is_not_verified() {
    let plane: Vec<[f32; 3]> =
        (0..40_000).map(|i| [(i % 200) as f32 * 0.01, (i / 200) as f32 * 0.01, 0.0]).collect();
    assert_eq!(try_register(plane), Ok(false));
}

#[test]
fn a_noisy_plane_is_not_verified() {
    let plane: Vec<[f32; 3]> = (0..40_000)
        .map(|i| {
            let (x, y) = ((i % 200) as f32 * 0.01, (i / 200) as f32 * 0.01);
            [x, y, 0.003 * ((i * 7919) % 13) as f32 / 13.0]
        })
        .collect();
    assert_eq!(try_register(plane), Ok(false));
}
