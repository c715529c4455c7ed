//! Rigid transforms in text files: 16 numbers, a 4x4 matrix row-major (4 lines of 4, as
//! `gt.txt`, `Open3D`'s and numpy's `savetxt` write it; any whitespace), and the check that 16
//! numbers are a rigid transform.

use std::path::Path;

use crate::error::{Error, Result};
use crate::geometry::Transform;

/// How far a rotation may be from orthonormal (largest entry of `R^T R - I`), and its
/// determinant from 1: the rounding of matrices printed with 6 to 9 digits passes.
const ROTATION_TOLERANCE: f64 = 1e-3;

/// Checks that 16 row-major numbers are a rigid transform: finite, a rotation (orthonormal
/// columns, determinant +1, both within 1e-3) and a last row `0 0 0 1` (within 1e-6).
///
/// # Errors
/// What is wrong, in words (`its rotation's determinant is -1.0000`), for the caller to put in
/// context.
pub fn check_rigid(m: &[f64; 16]) -> std::result::Result<Transform, String> {
    if let Some(v) = m.iter().find(|v| !v.is_finite()) {
        return Err(format!("a number is not finite ({v})"));
    }
    let t = Transform::from_row_major(m);
    let r = &t.rotation;
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(format!("its rotation's determinant is {det:.4}"));
    }
    // Orthonormal columns (a shear can have determinant 1) and a last row of 0 0 0 1.
    let off = (0..3)
        .flat_map(|a| (0..3).map(move |b| (a, b)))
        .map(|(a, b)| {
            let dot: f64 = (0..3).map(|k| r[k][a] * r[k][b]).sum();
            (dot - if a == b { 1.0 } else { 0.0 }).abs()
        })
        .fold(0.0f64, f64::max);
    let last_row =
        m[12..].iter().zip([0.0, 0.0, 0.0, 1.0]).map(|(x, want)| (x - want).abs()).fold(0.0, f64::max);
    if !(off <= ROTATION_TOLERANCE && last_row <= 1e-6) {
        return Err("not a rotation and a translation with last row 0 0 0 1".into());
    }
    Ok(t)
}

/// Reads a rigid transform from a text file of 16 numbers (see the module docs).
///
/// # Errors
/// [`Error::Io`] if the file cannot be read; [`Error::Format`] naming the file for a word that
/// is not a number, another count than 16, or a matrix that is not rigid ([`check_rigid`]).
pub fn read_transform(path: &Path) -> Result<Transform> {
    let text = super::read_text(path, "a text file of 16 numbers (a 4x4 transform)")?;
    let mut nums = Vec::with_capacity(16);
    for word in text.split_whitespace() {
        let v = word.parse::<f64>().map_err(|_| {
            Error::format(path, format!("the transform file holds `{word}`, which is not a number"))
        })?;
        nums.push(v);
    }
    let m: [f64; 16] = nums.as_slice().try_into().map_err(|_| {
        Error::format(
            path,
            format!("the transform file holds {} numbers, expected 16 (a 4x4 matrix, row-major)", nums.len()),
        )
    })?;
    check_rigid(&m)
        .map_err(|why| Error::format(path, format!("the transform file is not a rigid transform ({why})")))
}

#[cfg(test)]
mod tests {
    use std::fmt::Write as _;

    use super::*;

    #[test]
    fn reads_a_matrix_and_refuses_what_is_not_rigid() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.txt");
        let t = Transform::from_axis_angle([0.2, 1.0, 0.3], 0.4, [1.0, -2.0, 3.5]);
        let mut text = String::new();
        for r in t.to_matrix() {
            writeln!(text, "{} {} {} {}", r[0], r[1], r[2], r[3]).unwrap();
        }
        std::fs::write(&path, text).unwrap();
        assert_eq!(read_transform(&path).unwrap(), t);

        for (body, want) in [
            ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", "holds 12 numbers, expected 16"),
            ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 x", "`x`, which is not a number"),
            ("2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1", "determinant is 2.0000"),
            ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1", "last row 0 0 0 1"),
            ("1 0.5 0 0 0 1 0 0 0 0 1 0 0 0 0 1", "last row 0 0 0 1"),
            ("1 0 0 nan 0 1 0 0 0 0 1 0 0 0 0 1", "(a number is not finite (NaN))"),
        ] {
            std::fs::write(&path, body).unwrap();
            let e = read_transform(&path).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("t.txt"), "{body:?}: {e}");
        }
        let e = read_transform(&dir.path().join("missing.txt")).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e}");
    }
}
