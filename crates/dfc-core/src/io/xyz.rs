//! XYZ / TXT: plain text, one point per line.
//!
//! Each line holds at least three numbers separated by whitespace and/or commas; the first three
//! are x, y, z and any further columns (normals, colours, intensity...) are ignored, whatever
//! their number. Empty lines and lines starting with `#` or `//` are skipped.

use std::path::Path;

use super::ply::show_token;
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// Parses an XYZ/TXT file held in memory: the first three numbers of each line are a point.
///
/// # Errors
/// [`Error::Format`] naming `path` and the (1-based) line if a line has fewer than three values
/// or one of its first three values is not a number, or if the lines end in CR alone.
pub fn parse_xyz(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes); // UTF-8 byte-order mark
    super::check_line_endings(bytes, path)?;
    let mut points = Vec::new();
    for (k, line) in bytes.split(|&c| c == b'\n').enumerate() {
        let line = line.trim_ascii();
        if line.is_empty() || line.starts_with(b"#") || line.starts_with(b"//") {
            continue;
        }
        let line_no = k + 1;
        let mut values = line.split(|&c| c.is_ascii_whitespace() || c == b',').filter(|w| !w.is_empty());
        let mut p = [0f64; 3];
        for (i, c) in p.iter_mut().enumerate() {
            let Some(w) = values.next() else {
                return Err(Error::format(
                    path,
                    format!("line {line_no}: {i} values, expected at least 3 (x y z)"),
                ));
            };
            *c = std::str::from_utf8(w).ok().and_then(|s| s.parse().ok()).ok_or_else(|| {
                Error::format(path, format!("line {line_no}: `{}` is not a number", show_token(w)))
            })?;
        }
        points.push(p);
    }
    Ok(PointCloud::from_f64(&points, None))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.xyz")
    }

    fn err_msg(bytes: &[u8]) -> String {
        match parse_xyz(bytes, p()) {
            Err(Error::Format { message, .. }) => message,
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    #[test]
    fn comments_commas_and_extra_columns() {
        let text = "\u{feff}# header comment\n// another\n\n1 2 3\n  4.5,\t-6, 7e1  \r\n\
                    8,9,10,0,0,1\n11 12 13 255 0 0 0.5\n";
        let c = parse_xyz(text.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.5, -6.0, 70.0], [8.0, 9.0, 10.0], [11.0, 12.0, 13.0]]);
        assert!(c.normals.is_none(), "six columns are not read as normals");
    }

    #[test]
    fn garbage_names_the_line() {
        let m = err_msg(b"1 2 3\n# ok\n4 five 6\n");
        assert!(m.contains("line 3") && m.contains("five"), "{m}");
        let m = err_msg(b"1 2 3\n4 5\n");
        assert!(m.contains("line 2") && m.contains("at least 3"), "{m}");
        let m = err_msg(&[0x00, 0xff, 0x13, b' ', b'1', b' ', b'2', b'\n']);
        assert!(m.contains("line 1"), "{m}");
    }

    #[test]
    fn empty_input_gives_an_empty_cloud() {
        assert!(parse_xyz(b"# nothing\n\n", p()).unwrap().is_empty());
    }

    mod fuzz {
        use proptest::prelude::*;

        use super::*;

        proptest! {
            #[test]
            fn never_panics(b in proptest::collection::vec(any::<u8>(), 0..256)) {
                let _ = parse_xyz(&b, p());
            }
        }
    }
}
