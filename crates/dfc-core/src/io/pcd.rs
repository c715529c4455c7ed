//! PCD (Point Cloud Library format), `DATA ascii` and `DATA binary`.
//!
//! The `x`, `y` and `z` fields (`F4` or `F8`; integer types are converted too) are read, every
//! other field is skipped according to its `SIZE` and `COUNT`. Normals are not read.
//!
//! **Points with a NaN coordinate are dropped**: PCL marks the invalid points of organized clouds
//! (depth images) that way, so they carry no information. (The PLY reader, by contrast, keeps NaN
//! and lets [`crate::cloud::PointCloud::validate`] reject it.) `DATA binary_compressed` is not
//! supported.

use std::path::Path;

use super::ply::{Scalar, show_token};
use crate::cloud::PointCloud;
use crate::error::{Error, Result};

/// One field of the header.
struct Field {
    name: String,
    ty: Scalar,
    count: usize,
}

enum Data {
    Ascii,
    Binary,
}

struct Header {
    fields: Vec<Field>,
    points: usize,
    data: Data,
    body_start: usize,
    line_count: usize,
}

/// Parses a PCD file (`DATA ascii` or `DATA binary`) held in memory, dropping points that have a
/// NaN coordinate.
///
/// # Errors
/// [`Error::Format`] naming `path` if the header is malformed (unknown line, missing `FIELDS` or
/// `DATA`, inconsistent `SIZE`/`TYPE`/`COUNT`, no `x`/`y`/`z` field), uses
/// `DATA binary_compressed`, declares more points than the body can hold, if the body is
/// truncated, or if an ascii body has text where a number belongs (the message names the line).
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let header = parse_header(bytes, path)?;
    let body = bytes.get(header.body_start..).unwrap_or_default();
    // Token index (ascii) and byte offset (binary) of each field.
    let mut token = Vec::with_capacity(header.fields.len());
    let mut offset = Vec::with_capacity(header.fields.len());
    let (mut t, mut o) = (0usize, 0usize);
    for f in &header.fields {
        token.push(t);
        offset.push(o);
        t = t.checked_add(f.count).ok_or_else(|| Error::format(path, "PCD COUNT too large"))?;
        o =
            f.ty.size()
                .checked_mul(f.count)
                .and_then(|s| o.checked_add(s))
                .ok_or_else(|| Error::format(path, "PCD COUNT too large"))?;
    }
    let (tokens_per_point, stride) = (t, o);
    let mut xyz = [0usize; 3];
    for (slot, name) in xyz.iter_mut().zip(["x", "y", "z"]) {
        let i = header
            .fields
            .iter()
            .position(|f| f.name == name)
            .ok_or_else(|| Error::format(path, format!("PCD has no `{name}` field")))?;
        if header.fields.get(i).is_some_and(|f| f.count != 1) {
            return Err(Error::format(path, format!("PCD field `{name}` has COUNT other than 1")));
        }
        *slot = i;
    }
    match header.data {
        Data::Binary => read_binary(body, &header, &xyz, &offset, stride, path),
        Data::Ascii => read_ascii(body, &header, &xyz, &token, tokens_per_point, path),
    }
}

fn parse_header(bytes: &[u8], path: &Path) -> Result<Header> {
    let fmt = |message: String| Error::format(path, message);
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut types: Option<Vec<String>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut points) = (None, None, None);
    let mut pos = 0;
    let mut line_no = 0;
    let (data, body_start) = loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        if rest.is_empty() {
            return Err(fmt(if line_no == 0 {
                "empty file, expected a PCD header".into()
            } else {
                "PCD header ends before the DATA line".into()
            }));
        }
        let (raw, next) = match rest.iter().position(|&c| c == b'\n') {
            Some(i) => (rest.get(..i).unwrap_or_default(), pos + i + 1),
            None => (rest, bytes.len()),
        };
        pos = next;
        line_no += 1;
        let line = String::from_utf8_lossy(raw);
        let mut words = line.split_ascii_whitespace();
        let Some(key) = words.next() else { continue };
        if key.starts_with('#') {
            continue;
        }
        let values: Vec<&str> = words.collect();
        let ints = |what: &str| -> Result<Vec<usize>> {
            values
                .iter()
                .map(|v| {
                    v.parse::<usize>().map_err(|_| {
                        fmt(format!(
                            "PCD header line {line_no}: {what} value `{}` is not a non-negative integer",
                            show_token(v.as_bytes())
                        ))
                    })
                })
                .collect()
        };
        let one = |what: &str| -> Result<usize> {
            match ints(what)?.as_slice() {
                [v] => Ok(*v),
                _ => Err(fmt(format!("PCD header line {line_no}: {what} needs exactly one value"))),
            }
        };
        match key {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => names = Some(values.iter().map(|s| (*s).to_owned()).collect()),
            "SIZE" => sizes = Some(ints("SIZE")?),
            "TYPE" => types = Some(values.iter().map(|s| (*s).to_owned()).collect()),
            "COUNT" => counts = Some(ints("COUNT")?),
            "WIDTH" => width = Some(one("WIDTH")?),
            "HEIGHT" => height = Some(one("HEIGHT")?),
            "POINTS" => points = Some(one("POINTS")?),
            "DATA" => match values.as_slice() {
                ["ascii"] => break (Data::Ascii, next),
                ["binary"] => break (Data::Binary, next),
                ["binary_compressed"] => {
                    return Err(fmt(
                        "PCD `DATA binary_compressed` is not supported; convert the file to binary \
                         (e.g. `pcl_convert_pcd_ascii_binary in.pcd out.pcd 1`)"
                            .into(),
                    ));
                }
                _ => {
                    return Err(fmt(format!(
                        "PCD header line {line_no}: unknown DATA type `{}` (expected ascii or binary)",
                        show_token(values.join(" ").as_bytes())
                    )));
                }
            },
            _ => {
                return Err(fmt(format!(
                    "not a PCD file or malformed header: unexpected line {line_no} `{}`",
                    show_token(raw.trim_ascii())
                )));
            }
        }
    };

    let names = names.ok_or_else(|| fmt("PCD header has no FIELDS line".into()))?;
    let sizes = sizes.ok_or_else(|| fmt("PCD header has no SIZE line".into()))?;
    let types = types.ok_or_else(|| fmt("PCD header has no TYPE line".into()))?;
    let counts = counts.unwrap_or_else(|| vec![1; names.len()]);
    if sizes.len() != names.len() || types.len() != names.len() || counts.len() != names.len() {
        return Err(fmt(format!(
            "PCD header has {} FIELDS but {} SIZE, {} TYPE and {} COUNT values",
            names.len(),
            sizes.len(),
            types.len(),
            counts.len()
        )));
    }
    let mut fields = Vec::with_capacity(names.len());
    for (((name, size), ty), count) in names.into_iter().zip(sizes).zip(types).zip(counts) {
        let scalar = match (ty.as_str(), size) {
            ("F", 4) => Scalar::F32,
            ("F", 8) => Scalar::F64,
            ("I", 1) => Scalar::I8,
            ("I", 2) => Scalar::I16,
            ("I", 4) => Scalar::I32,
            ("I", 8) => Scalar::I64,
            ("U", 1) => Scalar::U8,
            ("U", 2) => Scalar::U16,
            ("U", 4) => Scalar::U32,
            ("U", 8) => Scalar::U64,
            _ => {
                return Err(fmt(format!(
                    "PCD field `{name}` has unsupported TYPE {} with SIZE {size}",
                    show_token(ty.as_bytes())
                )));
            }
        };
        fields.push(Field { name, ty: scalar, count });
    }
    let points = match (points, width, height) {
        (Some(p), ..) => p,
        (None, Some(w), h) => {
            w.checked_mul(h.unwrap_or(1)).ok_or_else(|| fmt("PCD WIDTH * HEIGHT is too large".into()))?
        }
        (None, None, _) => return Err(fmt("PCD header has neither POINTS nor WIDTH".into())),
    };
    Ok(Header { fields, points, data, body_start, line_count: line_no })
}

fn too_many(count: usize, at_most: usize, body_len: usize, path: &Path) -> Error {
    if count > body_len {
        Error::format(
            path,
            format!("PCD header declares {count} points but the body holds at most {at_most}"),
        )
    } else {
        Error::format(path, format!("PCD body ends after {at_most} of {count} points"))
    }
}

fn read_binary(
    body: &[u8],
    header: &Header,
    xyz: &[usize; 3],
    offset: &[usize],
    stride: usize,
    path: &Path,
) -> Result<PointCloud> {
    let count = header.points;
    if stride == 0 {
        return Err(Error::format(path, "PCD points have zero size"));
    }
    let at_most = body.len() / stride;
    if count > at_most {
        return Err(too_many(count, at_most, body.len(), path));
    }
    let mut plan = [(Scalar::F32, 0usize); 3];
    for (slot, &f) in plan.iter_mut().zip(xyz) {
        let ty = header.fields.get(f).map_or(Scalar::F32, |f| f.ty);
        *slot = (ty, offset.get(f).copied().unwrap_or(usize::MAX));
    }
    let data = body.get(..count * stride).unwrap_or_default();
    let mut points = Vec::with_capacity(count);
    for (i, rec) in data.chunks_exact(stride).enumerate() {
        let mut p = [0f64; 3];
        for (c, &(ty, off)) in p.iter_mut().zip(&plan) {
            *c = rec
                .get(off..)
                .and_then(|b| ty.read(b, false))
                .ok_or_else(|| Error::format(path, format!("PCD body ends after {i} of {count} points")))?;
        }
        if !p.iter().any(|c| c.is_nan()) {
            points.push(p);
        }
    }
    Ok(PointCloud::from_f64(&points, None))
}

fn read_ascii(
    body: &[u8],
    header: &Header,
    xyz: &[usize; 3],
    token: &[usize],
    tokens_per_point: usize,
    path: &Path,
) -> Result<PointCloud> {
    let count = header.points;
    // Every value is at least one byte followed by a separator (but the very last).
    let at_most = (body.len() + 1) / (2 * tokens_per_point.max(1));
    if count > body.len() {
        return Err(Error::format(
            path,
            format!("PCD header declares {count} points but the body holds at most {at_most}"),
        ));
    }
    let cols: Vec<usize> = xyz.iter().map(|&f| token.get(f).copied().unwrap_or(usize::MAX)).collect();
    let needed = cols.iter().copied().max().unwrap_or(0).saturating_add(1);
    // A moderately short body is read up to where it ends, for an exact message.
    let mut points = Vec::with_capacity(count.min(at_most));
    let mut read = 0;
    for (k, line) in body.split(|&c| c == b'\n').enumerate() {
        if read == count {
            break;
        }
        let line_no = header.line_count + 1 + k;
        let words: Vec<&[u8]> = line.split(u8::is_ascii_whitespace).filter(|w| !w.is_empty()).collect();
        if words.is_empty() {
            continue;
        }
        if words.len() < needed {
            return Err(Error::format(
                path,
                format!("PCD line {line_no}: {} values, expected {tokens_per_point}", words.len()),
            ));
        }
        let mut p = [0f64; 3];
        for ((c, &col), name) in p.iter_mut().zip(&cols).zip(["x", "y", "z"]) {
            let w = words.get(col).copied().unwrap_or_default();
            *c = std::str::from_utf8(w).ok().and_then(|s| s.parse().ok()).ok_or_else(|| {
                Error::format(
                    path,
                    format!(
                        "PCD line {line_no}: expected a number for field `{name}`, found `{}`",
                        show_token(w)
                    ),
                )
            })?;
        }
        read += 1;
        if !p.iter().any(|c| c.is_nan()) {
            points.push(p);
        }
    }
    if read < count {
        return Err(Error::format(path, format!("PCD body ends after {read} of {count} points")));
    }
    Ok(PointCloud::from_f64(&points, None))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.pcd")
    }

    fn err_msg(bytes: &[u8]) -> String {
        match parse_pcd(bytes, p()) {
            Err(Error::Format { message, .. }) => message,
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    const ASCII: &str = "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n\
                         FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 3\n\
                         HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n\
                         1 2 3 4278190080\n-0.5 1e-3 7 0\n\n4 5 6 1\n";

    #[test]
    fn ascii() {
        let c = parse_pcd(ASCII.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [-0.5, 1e-3, 7.0], [4.0, 5.0, 6.0]]);
        assert!(c.normals.is_none());
    }

    #[test]
    fn ascii_text_instead_of_number_names_the_line() {
        let bad = ASCII.replace("-0.5 1e-3", "-0.5 oops");
        let m = err_msg(bad.as_bytes());
        assert!(m.contains("line 13") && m.contains("oops"), "{m}");
    }

    #[test]
    fn ascii_truncated_and_absurd() {
        let cut = ASCII.replace("\n4 5 6 1\n", "\n");
        assert!(err_msg(cut.as_bytes()).contains("ends after 2 of 3 points"));
        let absurd = ASCII.replace("POINTS 3", "POINTS 4000000000");
        assert!(err_msg(absurd.as_bytes()).contains("declares 4000000000 points"));
    }

    fn binary(points: &[[f64; 3]], x_f8: bool) -> Vec<u8> {
        let (xs, xt) = if x_f8 { (8, "F") } else { (4, "F") };
        let mut b = format!(
            "VERSION .7\nFIELDS _ x y z intensity\nSIZE 1 {xs} 4 4 2\nTYPE U {xt} F F U\n\
             COUNT 3 1 1 1 2\nWIDTH {}\nHEIGHT 1\nPOINTS {}\nDATA binary\n",
            points.len(),
            points.len()
        )
        .into_bytes();
        for q in points {
            b.extend_from_slice(&[7, 7, 7]);
            if x_f8 {
                b.extend_from_slice(&q[0].to_le_bytes());
            } else {
                b.extend_from_slice(&(q[0] as f32).to_le_bytes());
            }
            b.extend_from_slice(&(q[1] as f32).to_le_bytes());
            b.extend_from_slice(&(q[2] as f32).to_le_bytes());
            b.extend_from_slice(&[1, 2, 3, 4]);
        }
        b
    }

    #[test]
    fn binary_with_padding_and_counts() {
        let pts = [[1.0, 2.0, 3.0], [-4.5, 0.25, 1e6]];
        for x_f8 in [false, true] {
            let c = parse_pcd(&binary(&pts, x_f8), p()).unwrap();
            assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [-4.5, 0.25, 1e6]]);
        }
    }

    #[test]
    fn binary_truncated_and_absurd() {
        let b = binary(&[[1.0, 2.0, 3.0]; 10], false);
        let m = err_msg(&b[..b.len() - 30]);
        assert!(m.contains("PCD body ends after 8 of 10 points"), "{m}");
        let at = b.windows(9).position(|w| w == b"POINTS 10").unwrap();
        let absurd = [&b[..at], b"POINTS 4000000000".as_slice(), &b[at + 9..]].concat();
        let m = err_msg(&absurd);
        assert!(m.contains("declares 4000000000 points but the body holds at most 10"), "{m}");
    }

    #[test]
    fn nan_points_are_dropped() {
        let b = binary(&[[1.0, 2.0, 3.0], [f64::NAN, 0.0, 0.0], [4.0, 5.0, f64::NAN], [7.0, 8.0, 9.0]], true);
        let c = parse_pcd(&b, p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [7.0, 8.0, 9.0]]);
        let a = ASCII.replace("-0.5 1e-3 7", "nan nan nan");
        let c = parse_pcd(a.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    }

    #[test]
    fn header_errors() {
        assert!(
            err_msg(&ASCII.replace("DATA ascii", "DATA binary_compressed").into_bytes())
                .contains("not supported")
        );
        assert!(err_msg(b"").contains("empty"));
        assert!(err_msg(b"VERSION 0.7\nFIELDS x y z\n").contains("before the DATA"));
        assert!(err_msg(b"ply\nformat ascii 1.0\n").contains("not a PCD"));
        assert!(err_msg(&[0xde, 0xad, 0xbe, 0xef]).contains("not a PCD"));
        let m = err_msg(&ASCII.replace("FIELDS x y z rgb", "FIELDS a y z rgb").into_bytes());
        assert!(m.contains("no `x` field"), "{m}");
        let m = err_msg(&ASCII.replace("SIZE 4 4 4 4", "SIZE 4 4 4").into_bytes());
        assert!(m.contains("4 FIELDS but 3 SIZE"), "{m}");
        let m = err_msg(&ASCII.replace("TYPE F F F U", "TYPE F F F Q").into_bytes());
        assert!(m.contains("unsupported TYPE"), "{m}");
        let m = err_msg(&ASCII.replace("POINTS 3", "POINTS three").into_bytes());
        assert!(m.contains("POINTS value"), "{m}");
        let m = err_msg(&ASCII.replace("COUNT 1 1 1 1", "COUNT 18446744073709551615 1 1 1").into_bytes());
        assert!(m.contains("too large") || m.contains("COUNT"), "{m}");
    }

    #[test]
    fn points_default_to_width_times_height() {
        let a = ASCII.replace("POINTS 3\n", "").replace("WIDTH 3", "WIDTH 1").replace("HEIGHT 1", "HEIGHT 3");
        assert_eq!(parse_pcd(a.as_bytes(), p()).unwrap().len(), 3);
    }

    mod fuzz {
        use proptest::prelude::*;

        use super::*;

        proptest! {
            #[test]
            fn never_panics_on_mutations(
                ascii in any::<bool>(),
                edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
                cut in any::<usize>(),
            ) {
                let mut b = if ascii {
                    ASCII.as_bytes().to_vec()
                } else {
                    binary(&[[1.0, 2.0, 3.0]; 3], false)
                };
                for (i, v) in edits {
                    let n = b.len();
                    b[i % n] = v;
                }
                let n = b.len();
                b.truncate(cut % (n + 1));
                let _ = parse_pcd(&b, p());
            }
        }
    }
}
