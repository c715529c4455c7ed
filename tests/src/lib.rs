//! Helpers for the cross-crate tests: where the committed test data lives.

use std::path::PathBuf;

/// `tests/data/<rel>` in this repository.
#[must_use]
pub fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data").join(rel)
}

/// Arrays of an `.npz` (numpy's zip of `.npy` files), each as its shape and its values widened
/// to f64. Reads the little-endian dtypes the golden files use: f4, f8, i8.
///
/// # Panics
/// On anything else: this is test support for committed files.
#[must_use]
pub fn read_npz(path: &std::path::Path) -> std::collections::HashMap<String, (Vec<usize>, Vec<f64>)> {
    use std::io::Read;
    let file = std::fs::File::open(path).unwrap();
    let mut zip = zip::ZipArchive::new(file).unwrap();
    let mut out = std::collections::HashMap::new();
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).unwrap();
        let name = entry.name().unwrap().trim_end_matches(".npy").to_string();
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).unwrap();
        let (hlen, start) = if bytes[6] == 1 {
            (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10)
        } else {
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        };
        let header = String::from_utf8_lossy(&bytes[start..start + hlen]).to_string();
        let data = &bytes[start + hlen..];
        let shape_text = header.split("'shape': (").nth(1).unwrap().split(')').next().unwrap();
        let shape: Vec<usize> = shape_text
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(|s| s.trim().parse().unwrap())
            .collect();
        let values: Vec<f64> = if header.contains("'<f4'") {
            data.chunks_exact(4).map(|c| f64::from(f32::from_le_bytes(c.try_into().unwrap()))).collect()
        } else if header.contains("'<f8'") {
            data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect()
        } else if header.contains("'<i8'") {
            data.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f64).collect()
        } else {
            continue;
        };
        let values = if header.contains("'fortran_order': True") && shape.len() == 2 {
            let (r, c) = (shape[0], shape[1]);
            (0..r * c).map(|i| values[(i % c) * r + i / c]).collect()
        } else {
            values
        };
        out.insert(name, (shape, values));
    }
    out
}

/// `models/<rel>` in this repository.
#[must_use]
pub fn models(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models").join(rel)
}

/// The spatial-compatibility degree input of a model that takes one (see
/// `dfc_core::model::OnnxModel::run`): as the pipeline computes it, with sigma = tau.
#[must_use]
pub fn degree_for(model: &dfc_core::model::OnnxModel, rows: &[[f32; 6]], tau_m: f32) -> Option<Vec<f32>> {
    model.takes_degree().then(|| dfc_core::solver::compatibility::degrees_of_rows(rows, tau_m))
}
