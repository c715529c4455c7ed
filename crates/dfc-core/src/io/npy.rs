//! NPY (`numpy.save`): a single `(N, 3)` array of `float32` or `float64`, either byte order.
//!
//! Format versions 1.0, 2.0 and 3.0 are accepted. Both memory orders are read correctly:
//! `'fortran_order': True` (column-major, as written for a transposed or Fortran-ordered array)
//! is handled, not rejected. Any other dtype or shape is an error naming what was found.

use std::path::Path;

use super::ply::Scalar;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

const MAGIC: &[u8] = b"\x93NUMPY";

/// Parses an NPY file held in memory: an `(N, 3)` array of `<f4`, `<f8`, `>f4` or `>f8`.
///
/// # Errors
/// [`Error::Format`] naming `path` if the magic string or version is wrong, the header is
/// truncated or malformed, the dtype or shape is not one of the above (the message names what
/// was found), or the data is shorter than the shape requires.
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let (_, data) = parse_npy_values(bytes, path, 3)?;
    let points: Vec<[f64; 3]> = data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(PointCloud::from_f64(&points, None))
}

/// Parses an NPY file holding an `(N, cols)` float array; returns `N` and the values row-major as
/// f32.
///
/// # Errors
/// As [`parse_npy`], with `cols` in place of 3.
pub fn parse_npy_matrix(bytes: &[u8], path: &Path, cols: usize) -> Result<(usize, Vec<f32>)> {
    let (n, values) = parse_npy_values(bytes, path, cols)?;
    Ok((n, values.into_iter().map(|v| v as f32).collect()))
}

/// [`parse_npy_matrix`] with the values as f64 (exact for both dtypes).
fn parse_npy_values(bytes: &[u8], path: &Path, cols: usize) -> Result<(usize, Vec<f64>)> {
    let fmt = |message: String| Error::format(path, message);
    if !bytes.starts_with(MAGIC) {
        return Err(fmt("not an NPY file: missing the `\\x93NUMPY` magic string".into()));
    }
    let Some(&[major, minor]) = bytes.get(6..8) else {
        return Err(fmt("NPY file ends inside its preamble".into()));
    };
    let (len_bytes, header_start) = match major {
        1 => (2, 10),
        2 | 3 => (4, 12),
        _ => return Err(fmt(format!("unsupported NPY format version {major}.{minor}"))),
    };
    let header_len = match bytes.get(8..8 + len_bytes) {
        Some(&[a, b]) => usize::from(u16::from_le_bytes([a, b])),
        Some(&[a, b, c, d]) => u32::from_le_bytes([a, b, c, d]) as usize,
        _ => return Err(fmt("NPY file ends inside its preamble".into())),
    };
    let data_start = header_start + header_len;
    let header = bytes
        .get(header_start..data_start)
        .ok_or_else(|| fmt(format!("NPY header declares {header_len} bytes but the file ends first")))?;
    let header = String::from_utf8_lossy(header);

    let descr = dict_value(&header, "descr")
        .ok_or_else(|| fmt(format!("NPY header has no 'descr': {}", header.trim())))?;
    let (ty, big_endian) = match unquote(descr) {
        Some("<f4") => (Scalar::F32, false),
        Some("<f8") => (Scalar::F64, false),
        Some(">f4") => (Scalar::F32, true),
        Some(">f8") => (Scalar::F64, true),
        _ => {
            return Err(fmt(format!(
                "NPY dtype {descr} is not supported (expected '<f4', '<f8', '>f4' or '>f8')"
            )));
        }
    };
    let fortran = match dict_value(&header, "fortran_order") {
        Some("False") => false,
        Some("True") => true,
        other => {
            return Err(fmt(format!(
                "NPY header has an invalid 'fortran_order': {}",
                other.unwrap_or("(missing)")
            )));
        }
    };
    let shape_text = dict_value(&header, "shape")
        .ok_or_else(|| fmt(format!("NPY header has no 'shape': {}", header.trim())))?;
    let wrong_shape = || fmt(format!("NPY array has shape {shape_text}, expected (N, {cols})"));
    let dims = parse_shape(shape_text).ok_or_else(wrong_shape)?;
    let n = match dims.as_slice() {
        [n, c] if *c == cols => *n,
        _ => return Err(wrong_shape()),
    };

    let data = bytes.get(data_start..).unwrap_or_default();
    let row = cols * ty.size();
    let at_most = data.len() / row.max(1);
    if n > at_most {
        return Err(fmt(format!(
            "NPY header declares shape ({n}, {cols}) but the data holds at most {at_most} rows"
        )));
    }
    let item = ty.size();
    let mut values = Vec::with_capacity(n * cols);
    for i in 0..n {
        for j in 0..cols {
            let index = if fortran { j * n + i } else { i * cols + j };
            values.push(
                data.get(index * item..)
                    .and_then(|b| ty.read(b, big_endian))
                    .ok_or_else(|| fmt(format!("NPY data ends inside row {i}")))?,
            );
        }
    }
    Ok((n, values))
}

/// Encodes a row-major `(rows, cols)` float32 array as an NPY (version 1.0) file.
#[must_use]
pub fn encode_npy_f32(values: &[f32], cols: usize) -> Vec<u8> {
    let rows = values.len().checked_div(cols).unwrap_or(0);
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is padded to a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * values.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in &values[..rows * cols] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The raw text of `key`'s value in the Python dict literal `header`: a quoted string (quotes
/// kept), a bracketed tuple or list (brackets kept) or a bare word.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = [format!("'{key}'"), format!("\"{key}\"")]
        .iter()
        .find_map(|k| header.find(k.as_str()).map(|i| i + k.len()))?;
    let rest = header.get(at..)?.trim_start().strip_prefix(':')?.trim_start();
    let first = rest.chars().next()?;
    let end = match first {
        '\'' | '"' => rest.get(1..)?.find(first)? + 2,
        '(' => rest.find(')')? + 1,
        '[' => rest.find(']')? + 1,
        _ => rest.find([',', '}']).unwrap_or(rest.len()),
    };
    Some(rest.get(..end)?.trim())
}

fn unquote(s: &str) -> Option<&str> {
    s.strip_prefix('\'')
        .and_then(|s| s.strip_suffix('\''))
        .or_else(|| s.strip_prefix('"').and_then(|s| s.strip_suffix('"')))
}

/// `(258342, 3)` -> `[258342, 3]`; Python 2's `3L` suffix is accepted.
fn parse_shape(s: &str) -> Option<Vec<usize>> {
    s.strip_prefix('(')?
        .strip_suffix(')')?
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.strip_suffix('L').unwrap_or(d).parse().ok())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.npy")
    }

    fn err_msg(bytes: &[u8]) -> String {
        match parse_npy(bytes, p()) {
            Err(Error::Format { message, .. }) => message,
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    /// An NPY file as `numpy.save` writes it (header padded so the data is 64-byte aligned).
    fn npy(version: u8, dict: &str, data: &[u8]) -> Vec<u8> {
        let pre = if version == 1 { 10 } else { 12 };
        let mut header = dict.to_owned();
        while !(pre + header.len() + 1).is_multiple_of(64) {
            header.push(' ');
        }
        header.push('\n');
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&[version, 0]);
        if version == 1 {
            b.extend_from_slice(&(header.len() as u16).to_le_bytes());
        } else {
            b.extend_from_slice(&(header.len() as u32).to_le_bytes());
        }
        b.extend_from_slice(header.as_bytes());
        b.extend_from_slice(data);
        b
    }

    const PTS: [[f32; 3]; 2] = [[1.0, 2.0, 3.0], [-4.5, 0.125, 1e7]];

    #[test]
    fn f4_little_endian() {
        let data: Vec<u8> = PTS.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
        let b = npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", &data);
        assert_eq!(parse_npy(&b, p()).unwrap().points, PTS.to_vec());
    }

    #[test]
    fn f8_both_byte_orders_and_versions() {
        let le: Vec<u8> = PTS.iter().flatten().flat_map(|&v| f64::from(v).to_le_bytes()).collect();
        let be: Vec<u8> = PTS.iter().flatten().flat_map(|&v| f64::from(v).to_be_bytes()).collect();
        let b = npy(2, "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }", &le);
        assert_eq!(parse_npy(&b, p()).unwrap().points, PTS.to_vec());
        let b = npy(3, "{\"descr\": \">f8\", \"fortran_order\": False, \"shape\": (2L, 3L)}", &be);
        assert_eq!(parse_npy(&b, p()).unwrap().points, PTS.to_vec());
    }

    #[test]
    fn fortran_order_is_read_column_major() {
        let data: Vec<u8> =
            (0..3).flat_map(|j| PTS.iter().map(move |q| q[j])).flat_map(f32::to_le_bytes).collect();
        let b = npy(1, "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }", &data);
        assert_eq!(parse_npy(&b, p()).unwrap().points, PTS.to_vec());
    }

    #[test]
    fn encoder_round_trips() {
        let v: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
        let bytes = encode_npy_f32(&v, 6);
        assert_eq!(parse_npy_matrix(&bytes, p(), 6).unwrap(), (2, v));
    }

    #[test]
    fn wrong_shape_or_dtype() {
        let data = [0u8; 64];
        let m = err_msg(&npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (4, 4), }", &data));
        assert!(m.contains("shape (4, 4)"), "{m}");
        let m = err_msg(&npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (12,), }", &data));
        assert!(m.contains("shape (12,)"), "{m}");
        let m = err_msg(&npy(1, "{'descr': '<i4', 'fortran_order': False, 'shape': (2, 3), }", &data));
        assert!(m.contains("dtype '<i4'"), "{m}");
        let m = err_msg(&npy(
            1,
            "{'descr': [('x', '<f4'), ('y', '<f4')], 'fortran_order': False, 'shape': (2,), }",
            &data,
        ));
        assert!(m.contains("dtype [('x', '<f4'), ('y', '<f4')]"), "{m}");
    }

    #[test]
    fn size_checks() {
        let data = [0u8; 24];
        let m =
            err_msg(&npy(1, "{'descr': '<f4', 'fortran_order': False, 'shape': (4000000000, 3), }", &data));
        assert!(m.contains("at most 2 rows"), "{m}");
        let m = err_msg(&npy(
            1,
            "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999999, 3), }",
            &data,
        ));
        assert!(m.contains("shape"), "{m}");
        assert!(err_msg(b"\x93NUMPY\x01\x00\xff\xff{'descr'").contains("file ends first"));
        assert!(err_msg(b"\x93NUMPY\x01").contains("preamble"));
        assert!(err_msg(b"\x93NUMPY\x09\x00\x00\x00").contains("version 9.0"));
        assert!(err_msg(b"PK\x03\x04").contains("not an NPY"));
    }

    mod fuzz {
        use proptest::prelude::*;

        use super::*;

        proptest! {
            #[test]
            fn never_panics_on_mutations(
                edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
                cut in any::<usize>(),
            ) {
                let data: Vec<u8> = PTS.iter().flatten().flat_map(|v| v.to_le_bytes()).collect();
                let dict = "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }";
                let mut b = npy(1, dict, &data);
                for (i, v) in edits {
                    let n = b.len();
                    b[i % n] = v;
                }
                let n = b.len();
                b.truncate(cut % (n + 1));
                let _ = parse_npy(&b, p());
            }
        }
    }
}
