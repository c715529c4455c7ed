//! Overlap of every pair of a manifest at several radii: `overlap_radius MANIFEST`.
#![allow(missing_docs, clippy::unwrap_used)]
use dfc_core::geometry::PointIndex;
use dfc_core::geometry::voxel_down;
fn main() {
    let path = std::env::args().nth(1).unwrap();
    for p in dfc_core::io::manifest::read_manifest(std::path::Path::new(&path), None).unwrap() {
        let s = voxel_down(&dfc_core::io::read_cloud(&p.source).unwrap(), p.voxel_m).unwrap();
        let t = voxel_down(&dfc_core::io::read_cloud(&p.target).unwrap(), p.voxel_m).unwrap();
        let ti = PointIndex::new(&t.points).unwrap();
        let si = PointIndex::new(&s.points).unwrap();
        let inv = p.target_from_source.inverse();
        let row: Vec<String> = [0.5, 0.75, 1.0, 1.5, 2.0]
            .iter()
            .map(|k| {
                let a = dfc_synth::stats::overlap_of_downsampled(
                    &s.points,
                    &ti,
                    &p.target_from_source,
                    k * p.voxel_m,
                );
                let b = dfc_synth::stats::overlap_of_downsampled(&t.points, &si, &inv, k * p.voxel_m);
                format!("{k}v: {a:.3}/{b:.3}")
            })
            .collect();
        println!("{} {}", p.name, row.join("  "));
    }
}
