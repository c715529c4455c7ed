//! PCD (Point Cloud Library format): `DATA ascii`, `DATA binary` and `DATA binary_compressed`
//! are read, `DATA binary` is written.
//!
//! The `x`, `y` and `z` fields (`F4` or `F8`; integer types are converted too) are read, and when
//! present `normal_x`, `normal_y`, `normal_z` as normals and `rgb` (or `rgba`; 4 bytes holding
//! `0x00RRGGBB`, whether its TYPE says `F`, as PCL writes it, or `U`, as `Open3D` does) as colours.
//! Every other field is skipped according to its `SIZE` and `COUNT`.
//!
//! `binary_compressed` (what PCL's `savePCDFileBinaryCompressed` and `Open3D`'s
//! `write_point_cloud(..., compressed=True)` write) holds two little-endian u32, the compressed
//! and the uncompressed size, then LZF-compressed data laid out field by field (every point's
//! `x`, then every point's `y`, ...) rather than point by point. It is decompressed by
//! [`lzf_decompress`] (about forty lines: the `lzf` crate is deprecated and `pcd-rs` would
//! replace this reader, which keeps `F8` coordinates exact far from zero).
//!
//! **Points with a NaN coordinate are dropped**: PCL marks the invalid points of organized clouds
//! (depth images) that way, so they carry no information. (The PLY reader, by contrast, keeps NaN
//! and lets [`crate::cloud::PointCloud::validate`] reject it.)

use std::fmt::Write as _;
use std::path::Path;

use super::ply::{Scalar, show_token};
use crate::cloud::{Point, PointCloud, Rgb};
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
    BinaryCompressed,
}

struct Header {
    fields: Vec<Field>,
    points: usize,
    data: Data,
    body_start: usize,
    line_count: usize,
}

/// Where the values the reader keeps sit in a point: the field's type and its byte offset
/// (binary) or token index (ascii).
struct Layout {
    xyz: [(Scalar, usize); 3],
    normals: Option<[(Scalar, usize); 3]>,
    rgb: Option<(Scalar, usize)>,
}

/// What is read, point by point; a point with a NaN coordinate is dropped with its attributes.
struct Collected {
    points: Vec<[f64; 3]>,
    normals: Option<Vec<Point>>,
    colors: Option<Vec<Rgb>>,
}

impl Collected {
    fn new(layout: &Layout, capacity: usize) -> Self {
        Self {
            points: Vec::with_capacity(capacity),
            normals: layout.normals.map(|_| Vec::with_capacity(capacity)),
            colors: layout.rgb.map(|_| Vec::with_capacity(capacity)),
        }
    }

    fn push(&mut self, p: [f64; 3], normal: Point, packed_rgb: u32) {
        if p.iter().any(|c| c.is_nan()) {
            return;
        }
        self.points.push(p);
        if let Some(n) = &mut self.normals {
            n.push(normal);
        }
        if let Some(c) = &mut self.colors {
            let [_, r, g, b] = packed_rgb.to_be_bytes();
            c.push([r, g, b]);
        }
    }

    fn into_cloud(self) -> PointCloud {
        PointCloud::from_f64(&self.points, self.normals).with_colors(self.colors)
    }
}

/// Parses a PCD file (`DATA ascii`, `binary` or `binary_compressed`) held in memory, dropping
/// points that have a NaN coordinate.
///
/// # Errors
/// [`Error::Format`] naming `path` if the header is malformed (unknown line, missing `FIELDS` or
/// `DATA`, inconsistent `SIZE`/`TYPE`/`COUNT`, no `x`/`y`/`z` field, an `rgb` field that is not
/// 4 bytes), declares more points than the body can hold, if the body is truncated, if
/// compressed data is corrupt or does not decompress to the declared size, or if an ascii body
/// has text where a number belongs (the message names the line).
pub fn parse_pcd(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    super::check_line_endings(bytes, path)?;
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
    let find = |name: &str| -> Result<Option<usize>> {
        match header.fields.iter().position(|f| f.name == name) {
            Some(i) if header.fields.get(i).is_some_and(|f| f.count != 1) => {
                Err(Error::format(path, format!("PCD field `{name}` has COUNT other than 1")))
            }
            found => Ok(found),
        }
    };
    let mut xyz = [0usize; 3];
    for (slot, name) in xyz.iter_mut().zip(["x", "y", "z"]) {
        *slot = find(name)?.ok_or_else(|| Error::format(path, format!("PCD has no `{name}` field")))?;
    }
    let normals = match [find("normal_x")?, find("normal_y")?, find("normal_z")?] {
        [Some(a), Some(b), Some(c)] => Some([a, b, c]),
        _ => None,
    };
    let rgb = match find("rgb")? {
        Some(i) => Some(i),
        None => find("rgba")?,
    };
    if let Some(f) = rgb.and_then(|i| header.fields.get(i))
        && f.ty.size() != 4
    {
        return Err(Error::format(
            path,
            format!("PCD field `{}` has SIZE {}, expected 4 (packed 0x00RRGGBB)", f.name, f.ty.size()),
        ));
    }
    let ty = |i: usize| header.fields.get(i).map_or(Scalar::F32, |f| f.ty);
    let at = |i: usize, positions: &[usize]| (ty(i), positions.get(i).copied().unwrap_or(usize::MAX));
    let layout_for = |positions: &[usize]| Layout {
        xyz: xyz.map(|i| at(i, positions)),
        normals: normals.map(|n| n.map(|i| at(i, positions))),
        rgb: rgb.map(|i| at(i, positions)),
    };
    match header.data {
        Data::Binary => read_binary(body, header.points, &layout_for(&offset), stride, path),
        Data::BinaryCompressed => {
            let aos = decompress_body(body, &header, &offset, stride, path)?;
            read_binary(&aos, header.points, &layout_for(&offset), stride, path)
        }
        Data::Ascii => read_ascii(body, &header, &layout_for(&token), tokens_per_point, path),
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
                ["binary_compressed"] => break (Data::BinaryCompressed, next),
                _ => {
                    return Err(fmt(format!(
                        "PCD header line {line_no}: unknown DATA type `{}` (expected ascii, binary or \
                         binary_compressed)",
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

/// The body of a `binary_compressed` file, decompressed and laid out point by point (as
/// `DATA binary`): `[compressed size u32][uncompressed size u32][LZF data]`, the data holding
/// each field's values for all points in turn.
fn decompress_body(
    body: &[u8],
    header: &Header,
    offset: &[usize],
    stride: usize,
    path: &Path,
) -> Result<Vec<u8>> {
    let fmt = |message: String| Error::format(path, message);
    let word = |i: usize| -> Option<usize> {
        let b: [u8; 4] = body.get(i..i + 4)?.try_into().ok()?;
        usize::try_from(u32::from_le_bytes(b)).ok()
    };
    let (Some(compressed), Some(uncompressed)) = (word(0), word(4)) else {
        return Err(fmt("PCD binary_compressed body ends before its two size words".into()));
    };
    let data = body.get(8..).unwrap_or_default();
    let data = data.get(..compressed).ok_or_else(|| {
        fmt(format!(
            "PCD binary_compressed body declares {compressed} compressed bytes but holds {}",
            data.len()
        ))
    })?;
    let count = header.points;
    let expected =
        count.checked_mul(stride).ok_or_else(|| fmt("PCD POINTS * point size is too large".into()))?;
    if uncompressed != expected {
        return Err(fmt(format!(
            "PCD binary_compressed body declares {uncompressed} uncompressed bytes, but {count} points of \
             {stride} bytes take {expected}"
        )));
    }
    let soa = lzf_decompress(data, expected)
        .map_err(|why| fmt(format!("PCD binary_compressed data is corrupt ({why})")))?;
    // Field f's values for all points start at count * offset[f], each `size` bytes.
    let mut aos = vec![0u8; expected];
    for (f, &off) in header.fields.iter().zip(offset) {
        let size = f.ty.size() * f.count;
        let column = soa.get(count * off..count * (off + size)).unwrap_or_default();
        for (rec, value) in aos.chunks_exact_mut(stride).zip(column.chunks_exact(size)) {
            if let Some(dst) = rec.get_mut(off..off + size) {
                dst.copy_from_slice(value);
            }
        }
    }
    Ok(aos)
}

/// Decompresses LZF data (Marc Lehmann's liblzf format, what PCL and `Open3D` use) that must
/// decompress to exactly `expected_len` bytes.
///
/// Each chunk starts with a control byte `c`: below 32, a literal run of `c + 1` bytes follows;
/// otherwise a back reference copies `len + 2` bytes from `distance + 1` bytes back in the
/// output, where `len = c >> 5` (7 meaning 7 plus the next byte) and `distance` is `c & 31`
/// shifted left 8 bits plus the following byte.
///
/// # Errors
/// A short description if the data is truncated, refers back before the start of the output, or
/// decompresses to more or fewer than `expected_len` bytes.
pub fn lzf_decompress(input: &[u8], expected_len: usize) -> std::result::Result<Vec<u8>, String> {
    // A 3-byte back reference yields at most 264 bytes: a larger claim cannot be true, and is
    // refused before anything is allocated for it.
    if expected_len > input.len().saturating_mul(88) {
        return Err(format!("{} compressed bytes cannot hold {expected_len}", input.len()));
    }
    let mut out: Vec<u8> = Vec::with_capacity(expected_len);
    let mut ip = 0;
    let too_long = || format!("the data decompresses to more than {expected_len} bytes");
    while let Some(&ctrl) = input.get(ip) {
        ip += 1;
        if ctrl < 32 {
            let len = usize::from(ctrl) + 1;
            let lit = input.get(ip..ip + len).ok_or("a literal run is cut short")?;
            if out.len() + len > expected_len {
                return Err(too_long());
            }
            out.extend_from_slice(lit);
            ip += len;
        } else {
            let mut len = usize::from(ctrl >> 5);
            if len == 7 {
                len += usize::from(*input.get(ip).ok_or("a back reference is cut short")?);
                ip += 1;
            }
            let low = usize::from(*input.get(ip).ok_or("a back reference is cut short")?);
            ip += 1;
            let distance = ((usize::from(ctrl & 0x1f) << 8) | low) + 1;
            let len = len + 2;
            let start = out.len().checked_sub(distance).ok_or("a back reference points before the start")?;
            if out.len() + len > expected_len {
                return Err(too_long());
            }
            // Byte by byte: the source may overlap what is being written (runs).
            for k in start..start + len {
                let b = out.get(k).copied().unwrap_or_default();
                out.push(b);
            }
        }
    }
    if out.len() == expected_len {
        Ok(out)
    } else {
        Err(format!("the data decompresses to {} bytes, expected {expected_len}", out.len()))
    }
}

fn read_binary(body: &[u8], count: usize, layout: &Layout, stride: usize, path: &Path) -> Result<PointCloud> {
    if stride == 0 {
        return Err(Error::format(path, "PCD points have zero size"));
    }
    let at_most = body.len() / stride;
    if count > at_most {
        return Err(too_many(count, at_most, body.len(), path));
    }
    let data = body.get(..count * stride).unwrap_or_default();
    let mut out = Collected::new(layout, count);
    for (i, rec) in data.chunks_exact(stride).enumerate() {
        let ends = || Error::format(path, format!("PCD body ends after {i} of {count} points"));
        let value =
            |(ty, off): (Scalar, usize)| rec.get(off..).and_then(|b| ty.read(b, false)).ok_or_else(ends);
        let mut p = [0f64; 3];
        for (c, &at) in p.iter_mut().zip(&layout.xyz) {
            *c = value(at)?;
        }
        let mut n: Point = [0.0; 3];
        if let Some(normals) = layout.normals {
            for (c, at) in n.iter_mut().zip(normals) {
                *c = value(at)? as f32;
            }
        }
        let rgb = match layout.rgb {
            Some((_, off)) => rec
                .get(off..off + 4)
                .and_then(|b| b.try_into().ok())
                .map(u32::from_le_bytes)
                .ok_or_else(ends)?,
            None => 0,
        };
        out.push(p, n, rgb);
    }
    Ok(out.into_cloud())
}

fn read_ascii(
    body: &[u8],
    header: &Header,
    layout: &Layout,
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
    let needed = layout
        .xyz
        .iter()
        .chain(layout.normals.iter().flatten())
        .chain(&layout.rgb)
        .map(|&(_, col)| col)
        .max()
        .unwrap_or(0)
        .saturating_add(1);
    // A moderately short body is read up to where it ends, for an exact message.
    let mut out = Collected::new(layout, count.min(at_most));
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
        let word = |col: usize| words.get(col).copied().unwrap_or_default();
        let bad = |name: &str, w: &[u8]| {
            Error::format(
                path,
                format!(
                    "PCD line {line_no}: expected a number for field `{name}`, found `{}`",
                    show_token(w)
                ),
            )
        };
        let number = |col: usize, name: &str| -> Result<f64> {
            let w = word(col);
            std::str::from_utf8(w).ok().and_then(|s| s.parse().ok()).ok_or_else(|| bad(name, w))
        };
        let mut p = [0f64; 3];
        for ((c, &(_, col)), name) in p.iter_mut().zip(&layout.xyz).zip(["x", "y", "z"]) {
            *c = number(col, name)?;
        }
        let mut n: Point = [0.0; 3];
        if let Some(normals) = layout.normals {
            for ((c, (_, col)), name) in n.iter_mut().zip(normals).zip(["normal_x", "normal_y", "normal_z"]) {
                *c = number(col, name)? as f32;
            }
        }
        // PCL writes a packed `rgb` as the integer it holds even where TYPE says F; older writers
        // printed the float whose bits it is.
        let rgb = match layout.rgb {
            Some((_, col)) => {
                let w = word(col);
                let text = std::str::from_utf8(w).ok();
                text.and_then(|s| s.parse::<u32>().ok())
                    .or_else(|| text.and_then(|s| s.parse::<f32>().ok()).map(f32::to_bits))
                    .ok_or_else(|| bad("rgb", w))?
            }
            None => 0,
        };
        read += 1;
        out.push(p, n, rgb);
    }
    if read < count {
        return Err(Error::format(path, format!("PCD body ends after {read} of {count} points")));
    }
    Ok(out.into_cloud())
}

/// Encodes a cloud as a `DATA binary` PCD (v0.7): `x y z` as `F 4` (`F 8`, with the origin added
/// back, for a cloud stored relative to a non-zero origin), plus `normal_x normal_y normal_z`
/// (`F 4`) if the cloud has normals and `rgb` (`F 4` holding `0x00RRGGBB`, as PCL's
/// `PointXYZRGB`) if it has colours; an unorganized cloud (`HEIGHT 1`).
///
/// # Errors
/// [`Error::InvalidInput`] if the cloud has normals or colours but not one per point.
pub fn encode_pcd(cloud: &PointCloud) -> Result<Vec<u8>> {
    super::check_attributes(cloud, "PCD")?;
    let normals = cloud.normals.as_deref();
    let colors = cloud.colors.as_deref();
    let far = cloud.origin_m != [0.0; 3];
    let xyz_size = if far { 8 } else { 4 };
    let (mut fields, mut sizes) = (String::from("x y z"), format!("{xyz_size} {xyz_size} {xyz_size}"));
    let mut types = String::from("F F F");
    if normals.is_some() {
        fields.push_str(" normal_x normal_y normal_z");
        sizes.push_str(" 4 4 4");
        types.push_str(" F F F");
    }
    if colors.is_some() {
        fields.push_str(" rgb");
        sizes.push_str(" 4");
        types.push_str(" F");
    }
    let n = cloud.points.len();
    let columns = fields.split(' ').count();
    let mut header =
        String::from("# .PCD v0.7 - Point Cloud Data file format (written by dfc)\nVERSION 0.7\n");
    let counts = vec!["1"; columns].join(" ");
    // Writing to a String cannot fail.
    let _ = write!(
        header,
        "FIELDS {fields}\nSIZE {sizes}\nTYPE {types}\nCOUNT {counts}\nWIDTH {n}\nHEIGHT 1\n\
         VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    );
    let per_point =
        3 * xyz_size + if normals.is_some() { 12 } else { 0 } + if colors.is_some() { 4 } else { 0 };
    let mut out = Vec::with_capacity(header.len() + per_point * n);
    out.extend_from_slice(header.as_bytes());
    let o = cloud.origin_m;
    for (i, p) in cloud.points.iter().enumerate() {
        if far {
            for (c, o) in p.iter().zip(o) {
                out.extend_from_slice(&(f64::from(*c) + o).to_le_bytes());
            }
        } else {
            for c in p {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if let Some(nrm) = normals.and_then(|v| v.get(i)) {
            for c in nrm {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if let Some(&[r, g, b]) = colors.and_then(|v| v.get(i)) {
            out.extend_from_slice(&u32::from_be_bytes([0, r, g, b]).to_le_bytes());
        }
    }
    Ok(out)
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
        let m = err_msg(&ASCII.replace("DATA ascii", "DATA binary_compressed").into_bytes());
        assert!(m.contains("compressed bytes but holds 32"), "{m}");
        let m = err_msg(b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n\x10\0");
        assert!(m.contains("before its two size words"), "{m}");
        let m = err_msg(&ASCII.replace("DATA ascii", "DATA zip").into_bytes());
        assert!(m.contains("unknown DATA type `zip`"), "{m}");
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

    /// A small LZF compressor (greedy, a 4096-entry hash of 3-byte prefixes), the shape of
    /// liblzf's, so that the decompressor is tested on many inputs besides `Open3D`'s file
    /// (`tests/formats.rs`).
    fn lzf_compress(data: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut lit: Vec<u8> = Vec::new();
        let flush = |out: &mut Vec<u8>, lit: &mut Vec<u8>| {
            for run in lit.chunks(32) {
                out.push((run.len() - 1) as u8);
                out.extend_from_slice(run);
            }
            lit.clear();
        };
        let mut table = vec![usize::MAX; 4096];
        let mut i = 0;
        while i < data.len() {
            let mut matched = 0;
            if i + 3 <= data.len() {
                let h =
                    (usize::from(data[i]) << 8 ^ usize::from(data[i + 1]) << 4 ^ usize::from(data[i + 2]))
                        % 4096;
                let r = table[h];
                table[h] = i;
                if r != usize::MAX && i - r <= 8192 && data[r..r + 3] == data[i..i + 3] {
                    let max = (data.len() - i).min(264);
                    while matched < max && data[r + matched] == data[i + matched] {
                        matched += 1;
                    }
                    if matched >= 3 {
                        flush(&mut out, &mut lit);
                        let (len, off) = (matched - 2, i - r - 1);
                        if len < 7 {
                            out.push(((len << 5) | (off >> 8)) as u8);
                        } else {
                            out.push(((7 << 5) | (off >> 8)) as u8);
                            out.push((len - 7) as u8);
                        }
                        out.push((off & 0xff) as u8);
                        i += matched;
                        continue;
                    }
                }
            }
            lit.push(data[i]);
            i += 1;
        }
        flush(&mut out, &mut lit);
        out
    }

    /// `binary(points)` as `DATA binary_compressed`: columns, LZF, the two size words.
    fn compressed(points: &[[f64; 3]], x_f8: bool) -> Vec<u8> {
        let b = binary(points, x_f8);
        let at = b.windows(12).position(|w| w == b"DATA binary\n").unwrap();
        let (head, body) = (&b[..at], &b[at + 12..]);
        let sizes = [3, if x_f8 { 8 } else { 4 }, 4, 4, 4];
        let stride: usize = sizes.iter().sum();
        let mut soa = Vec::new();
        let mut off = 0;
        for size in sizes {
            for rec in body.chunks_exact(stride) {
                soa.extend_from_slice(&rec[off..off + size]);
            }
            off += size;
        }
        let lzf = lzf_compress(&soa);
        assert_eq!(lzf_decompress(&lzf, soa.len()).unwrap(), soa);
        let mut out = head.to_vec();
        out.extend_from_slice(b"DATA binary_compressed\n");
        out.extend_from_slice(&(lzf.len() as u32).to_le_bytes());
        out.extend_from_slice(&(soa.len() as u32).to_le_bytes());
        out.extend_from_slice(&lzf);
        out
    }

    #[test]
    fn binary_compressed_reads_as_binary() {
        let pts: Vec<[f64; 3]> =
            (0..300).map(|i| [f64::from(i) * 0.5, 1.0, if i % 50 == 7 { f64::NAN } else { -2.25 }]).collect();
        for x_f8 in [false, true] {
            let want = parse_pcd(&binary(&pts, x_f8), p()).unwrap();
            assert_eq!(want.len(), 294);
            let c = compressed(&pts, x_f8);
            assert!(c.len() < binary(&pts, x_f8).len() / 2, "the runs compress");
            assert_eq!(parse_pcd(&c, p()).unwrap(), want);
        }
    }

    #[test]
    fn lzf_by_hand() {
        // A literal run of 3, then a back reference of length 3 + 2 at distance 2 + 1 (reading
        // what it writes), then one of length 7 + 2 + 2 = 11 at distance 0 + 1 (a run).
        let data = [2, b'a', b'b', b'c', 3 << 5, 2, 7 << 5, 2, 0];
        let want = b"abcabcabbbbbbbbbbbb";
        assert_eq!(lzf_decompress(&data, want.len()).unwrap(), want.as_slice());
        assert!(lzf_decompress(&data, 18).unwrap_err().contains("more than 18"));
        assert!(lzf_decompress(&data, 20).unwrap_err().contains("to 19 bytes, expected 20"));
        assert!(lzf_decompress(&[1 << 5, 0], 3).unwrap_err().contains("before the start"));
        assert!(lzf_decompress(&[5, b'a'], 6).unwrap_err().contains("cut short"));
        assert!(lzf_decompress(&[0, b'a', 7 << 5], 40).unwrap_err().contains("cut short"));
        assert!(lzf_decompress(&[0, b'a'], 1 << 30).unwrap_err().contains("cannot hold"));
        assert_eq!(lzf_decompress(&[], 0).unwrap(), Vec::<u8>::new());
    }

    #[test]
    fn binary_compressed_errors() {
        let c = compressed(&[[1.0, 2.0, 3.0]; 20], false);
        let at = c.windows(23).position(|w| w == b"DATA binary_compressed\n").unwrap() + 23;
        let m = err_msg(&c[..c.len() - 3]);
        assert!(m.contains("declares") && m.contains("compressed bytes but holds"), "{m}");
        let mut wrong_size = c.clone();
        wrong_size[at + 4..at + 8].copy_from_slice(&999u32.to_le_bytes());
        let m = err_msg(&wrong_size);
        assert!(m.contains("999 uncompressed bytes, but 20 points of 19 bytes take 380"), "{m}");
        let mut corrupt = c.clone();
        corrupt[at + 8] = 0xff; // a back reference as the very first chunk
        let m = err_msg(&corrupt);
        assert!(m.contains("data is corrupt"), "{m}");
        let big = String::from_utf8_lossy(&c[..at]).replace("POINTS 20", "POINTS 4000000000");
        let mut absurd = big.into_bytes();
        absurd.extend_from_slice(&c[at..]);
        let m = err_msg(&absurd);
        assert!(m.contains("uncompressed bytes, but 4000000000 points"), "{m}");
    }

    #[test]
    fn normals_and_colours_binary_and_ascii() {
        let a = "VERSION 0.7\nFIELDS x y z normal_x normal_y normal_z curvature rgb\nSIZE 4 4 4 4 4 4 4 4\n\
                 TYPE F F F F F F F F\nCOUNT 1 1 1 1 1 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n\
                 1 2 3 0 0 1 0.5 16711680\nnan nan nan 0 0 0 0 0\n4 5 6 0.6 0.8 0 0 4.2108e+06\n";
        let c = parse_pcd(a.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(c.normals, Some(vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]]));
        // 0xFF0000 is red; 4.2108e+06 as a float's bits is 0x4A8080E0 (an old writer's habit).
        assert_eq!(c.colors, Some(vec![[255, 0, 0], [0x80, 0x80, 0xe0]]));
        let back = parse_pcd(&encode_pcd(&c).unwrap(), p()).unwrap();
        assert_eq!(back, c);
        let rgba = a.replace(" rgb\n", " rgba\n").replace("TYPE F F F F F F F F", "TYPE F F F F F F F U");
        assert_eq!(parse_pcd(rgba.as_bytes(), p()).unwrap().colors, c.colors);
        let wide = a.replace("SIZE 4 4 4 4 4 4 4 4", "SIZE 4 4 4 4 4 4 4 8");
        let m = err_msg(wide.as_bytes());
        assert!(m.contains("field `rgb` has SIZE 8, expected 4"), "{m}");
        let partial = a.replace("normal_z", "nz");
        assert!(parse_pcd(partial.as_bytes(), p()).unwrap().normals.is_none());
    }

    #[test]
    fn written_pcd_header_is_pcl_shaped() {
        let c = PointCloud::new(vec![[1.0, 2.0, 3.0]]).with_colors(Some(vec![[1, 2, 3]]));
        let b = encode_pcd(&c).unwrap();
        let text = String::from_utf8_lossy(&b);
        assert!(
            text.contains("FIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 1\n"),
            "{text}"
        );
        assert!(b.ends_with(&[3, 2, 1, 0]), "rgb is 0x00RRGGBB, little-endian");
        let far = PointCloud::from_f64(&[[5e6, 1.0, 2.0]], None);
        let text = String::from_utf8_lossy(&encode_pcd(&far).unwrap()).to_string();
        assert!(text.contains("FIELDS x y z\nSIZE 8 8 8\n"), "{text}");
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
                kind in 0..3u8,
                edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
                cut in any::<usize>(),
            ) {
                let mut b = match kind {
                    0 => ASCII.as_bytes().to_vec(),
                    1 => binary(&[[1.0, 2.0, 3.0]; 3], false),
                    _ => compressed(&[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [1.0, 2.0, 3.0]], true),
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
