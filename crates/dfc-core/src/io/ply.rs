//! PLY (Stanford polygon file format): ascii, `binary_little_endian` and `binary_big_endian`.
//!
//! The header is parsed with `ply-rs`; the body is read by the code here, which is much faster
//! than `ply-rs`'s per-vertex hash maps (a 300k-vertex binary cloud loads in a few milliseconds).
//! Only the `vertex` element is read: its `x`, `y`, `z` properties (any scalar type), when all
//! three are present `nx`, `ny`, `nz` as normals, and `red`, `green`, `blue` as colours (`uchar`
//! as they are; other integer types clamped to 0-255; `float`/`double` as fractions, times 255).
//! Other vertex properties (alpha, intensity, curvature...) are skipped, elements before `vertex`
//! (such as `face` with list properties) are walked over and elements after it are ignored. NaN
//! coordinates are kept here and rejected later by [`PointCloud::validate`].

use std::borrow::Cow;
use std::path::Path;

use ply_rs::ply::{Encoding, PropertyType, ScalarType};

use crate::cloud::{PointCloud, Rgb};
use crate::error::{Error, Result};

/// A scalar type of a binary field, shared by the PLY and PCD readers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

/// Reads a `$t` from the start of `$b` (`None` if `$b` is too short) in the given byte order.
macro_rules! read_as {
    ($t:ty, $b:expr, $big:expr) => {{
        const N: usize = std::mem::size_of::<$t>();
        let arr: [u8; N] = $b.get(..N)?.try_into().ok()?;
        if $big { <$t>::from_be_bytes(arr) } else { <$t>::from_le_bytes(arr) }
    }};
}

impl Scalar {
    /// Size in bytes.
    pub(super) const fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }

    /// Whether the type is an integer type (usable as a list length).
    const fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }

    /// Decodes the value at the start of `b`; `None` if `b` is shorter than [`Self::size`].
    #[inline]
    pub(super) fn read(self, b: &[u8], big_endian: bool) -> Option<f64> {
        Some(match self {
            Self::I8 => f64::from(read_as!(i8, b, big_endian)),
            Self::U8 => f64::from(read_as!(u8, b, big_endian)),
            Self::I16 => f64::from(read_as!(i16, b, big_endian)),
            Self::U16 => f64::from(read_as!(u16, b, big_endian)),
            Self::I32 => f64::from(read_as!(i32, b, big_endian)),
            Self::U32 => f64::from(read_as!(u32, b, big_endian)),
            Self::I64 => read_as!(i64, b, big_endian) as f64,
            Self::U64 => read_as!(u64, b, big_endian) as f64,
            Self::F32 => f64::from(read_as!(f32, b, big_endian)),
            Self::F64 => read_as!(f64, b, big_endian),
        })
    }

    const fn from_ply(t: &ScalarType) -> Self {
        match t {
            ScalarType::Char => Self::I8,
            ScalarType::UChar => Self::U8,
            ScalarType::Short => Self::I16,
            ScalarType::UShort => Self::U16,
            ScalarType::Int => Self::I32,
            ScalarType::UInt => Self::U32,
            ScalarType::Float => Self::F32,
            ScalarType::Double => Self::F64,
        }
    }
}

/// One property of an element, as far as the body reader cares.
#[derive(Debug, Clone, Copy)]
enum Prop {
    Scalar(Scalar),
    /// A list: the type of its length, then the type of its items.
    List(Scalar, Scalar),
}

impl Prop {
    /// Smallest number of bytes one value of this property takes in a binary body.
    const fn min_size(self) -> usize {
        match self {
            Self::Scalar(s) | Self::List(s, _) => s.size(),
        }
    }
}

/// An element of the header: name, declared count and properties (names and types).
struct Element {
    name: String,
    count: usize,
    props: Vec<(String, Prop)>,
}

impl Element {
    /// Byte size of one instance if it has no list property.
    fn fixed_stride(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|(_, p)| match p {
                Prop::Scalar(s) => Some(s.size()),
                Prop::List(..) => None,
            })
            .sum()
    }

    /// Smallest byte size one instance can have (lists count their length field only).
    fn min_stride(&self) -> usize {
        self.props.iter().map(|(_, p)| p.min_size()).sum()
    }
}

/// The parsed header: encoding, elements, where the body starts and how many lines precede it.
struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    body_start: usize,
    line_count: usize,
}

/// Where the coordinates (and normals and colours) sit among the vertex properties.
struct VertexLayout {
    /// Property index of x, y, z, then, if present, of nx, ny, nz, then of red, green, blue.
    /// Target `k` is decoded into slot `k` of a vertex's values.
    targets: Vec<usize>,
    /// Whether `targets` holds nx, ny, nz (slots 3..6).
    normals: bool,
    /// Whether `targets` holds red, green, blue (the last three slots).
    colors: bool,
    /// Whether the colours are floating point (fractions of 1) rather than integers (of 255).
    colors_float: bool,
}

impl VertexLayout {
    /// Number of slots holding positions and normals (3 or 6): the colours follow.
    const fn geometry(&self) -> usize {
        if self.normals { 6 } else { 3 }
    }
}

/// Slots of decoded values per vertex: positions, normals, colours.
const SLOTS: usize = 9;

/// One colour channel from its decoded value: a fraction of 1 for floating-point properties,
/// else an integer clamped to 0-255.
fn channel(v: f64, float: bool) -> u8 {
    let v = if float { v * 255.0 } else { v };
    if v.is_nan() { 0 } else { v.round().clamp(0.0, 255.0) as u8 }
}

/// Parses a PLY file (ascii, binary little- or big-endian) held in memory.
///
/// Reads the `vertex` element's `x`, `y`, `z` (any scalar type, converted to `f32`) and, if all
/// three are present, `nx`, `ny`, `nz` as normals and `red`, `green`, `blue` as colours. Other
/// properties and elements are skipped.
/// Non-finite coordinates are returned as they are (see [`PointCloud::validate`]).
///
/// # Errors
/// [`Error::Format`] naming `path` if the file does not start with `ply`, the header is malformed
/// or has no `end_header` line, there is no `vertex` element or no `x`/`y`/`z` property, the
/// header declares more vertices than the body can hold, the body is truncated, or an ascii body
/// has text where a number belongs (the message names the line).
pub fn parse_ply(bytes: &[u8], path: &Path) -> Result<PointCloud> {
    let fmt = |message: String| Error::format(path, message);
    let header = parse_header(bytes, path)?;
    let body = bytes.get(header.body_start..).unwrap_or_default();
    let vertex_index = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| fmt("PLY header has no `vertex` element".into()))?;
    let layout = vertex_layout(&header.elements[vertex_index], path)?;
    let before = &header.elements[..vertex_index];
    let vertex = &header.elements[vertex_index];
    match header.encoding {
        Encoding::Ascii => read_ascii(body, header.line_count, before, vertex, &layout, path),
        Encoding::BinaryLittleEndian => read_binary(body, false, before, vertex, &layout, path),
        Encoding::BinaryBigEndian => read_binary(body, true, before, vertex, &layout, path),
    }
}

/// Finds `x`, `y`, `z` (required, scalar), `nx`, `ny`, `nz` and `red`, `green`, `blue` (optional,
/// all or nothing).
fn vertex_layout(vertex: &Element, path: &Path) -> Result<VertexLayout> {
    let find = |name: &str| -> Result<Option<usize>> {
        match vertex.props.iter().position(|(n, _)| n == name) {
            None => Ok(None),
            Some(i) => match vertex.props.get(i) {
                Some((_, Prop::Scalar(_))) => Ok(Some(i)),
                _ => Err(Error::format(
                    path,
                    format!("PLY vertex property `{name}` is a list, expected a number"),
                )),
            },
        }
    };
    let mut targets = Vec::with_capacity(6);
    for name in ["x", "y", "z"] {
        let i = find(name)?
            .ok_or_else(|| Error::format(path, format!("PLY vertex element has no `{name}` property")))?;
        targets.push(i);
    }
    let normals = [find("nx")?, find("ny")?, find("nz")?];
    let has_normals = if let [Some(a), Some(b), Some(c)] = normals {
        targets.extend([a, b, c]);
        true
    } else {
        false
    };
    let colors = [find("red")?, find("green")?, find("blue")?];
    let (has_colors, colors_float) = if let [Some(a), Some(b), Some(c)] = colors {
        targets.extend([a, b, c]);
        let float = [a, b, c]
            .iter()
            .any(|&i| matches!(vertex.props.get(i), Some((_, Prop::Scalar(Scalar::F32 | Scalar::F64)))));
        (true, float)
    } else {
        (false, false)
    };
    Ok(VertexLayout { targets, normals: has_normals, colors: has_colors, colors_float })
}

/// Splits off the header (up to and including the `end_header` line), checks it for inputs that
/// make `ply-rs` panic or silently lose information, then parses it with `ply-rs`.
fn parse_header(bytes: &[u8], path: &Path) -> Result<Header> {
    let fmt = |message: String| Error::format(path, message);
    // Walk the header lines ourselves: find `end_header` and count the element and property
    // lines, to cross-check what ply-rs reports (it keeps elements and properties in maps keyed
    // by name, so a repeated name would silently change the layout).
    let mut pos = 0;
    let mut line_no = 0;
    let mut declared: Vec<usize> = Vec::new(); // property lines per element line
    let body_start = loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        if rest.is_empty() {
            return Err(fmt(if line_no == 0 {
                "empty file, expected a PLY header".into()
            } else {
                "PLY header ends before `end_header`".into()
            }));
        }
        let (line, next) = match rest.iter().position(|&c| c == b'\n') {
            Some(i) => (rest.get(..i).unwrap_or_default(), pos + i + 1),
            None => (rest, bytes.len()),
        };
        line_no += 1;
        let line = line.trim_ascii_end();
        if line_no == 1 {
            super::check_line_endings(bytes, path)?;
            if line != b"ply" {
                return Err(fmt("not a PLY file: the first line is not `ply`".into()));
            }
        } else if line == b"end_header" {
            break next;
        } else {
            check_header_line(line, line_no, path)?;
        }
        let is_keyword = |kw: &[u8]| {
            line.strip_prefix(kw).is_some_and(|r| r.first().is_some_and(|&c| c == b' ' || c == b'\t'))
        };
        if is_keyword(b"element") || is_keyword(b"format") {
            // ply-rs parses the numbers of these lines with `u64::from_str(..).unwrap()`.
            check_digit_runs(line, line_no, path)?;
            if is_keyword(b"element") {
                declared.push(0);
            }
        } else if is_keyword(b"property")
            && let Some(n) = declared.last_mut()
        {
            *n += 1;
        }
        pos = next;
    };

    let text: Cow<'_, str> = String::from_utf8_lossy(bytes.get(..body_start).unwrap_or_default());
    let mut reader = text.as_bytes();
    let parsed = ply_rs::parser::Parser::<ply_rs::ply::DefaultElement>::new()
        .read_header(&mut reader)
        .map_err(|e| {
            // Every line passed `check_header_line`, so what is left is the header as a whole
            // (no `format` line, say); ply-rs's first line says which, its parser state is not
            // kept.
            let msg = e.to_string();
            let first = msg.lines().next().unwrap_or_default().trim_end_matches('.');
            fmt(format!("invalid PLY header ({first})"))
        })?;

    let elements: Vec<Element> = parsed
        .elements
        .iter()
        .map(|(name, e)| Element {
            name: name.clone(),
            count: e.count,
            props: e
                .properties
                .iter()
                .map(|(pname, p)| {
                    let prop = match &p.data_type {
                        PropertyType::Scalar(s) => Prop::Scalar(Scalar::from_ply(s)),
                        PropertyType::List(c, s) => Prop::List(Scalar::from_ply(c), Scalar::from_ply(s)),
                    };
                    (pname.clone(), prop)
                })
                .collect(),
        })
        .collect();
    let consistent =
        elements.len() == declared.len() && elements.iter().zip(&declared).all(|(e, &n)| e.props.len() == n);
    if !consistent {
        return Err(fmt("PLY header repeats an element or property name".into()));
    }
    for e in &elements {
        if let Some((name, _)) =
            e.props.iter().find(|(_, p)| matches!(p, Prop::List(c, _) if !c.is_integer()))
        {
            return Err(fmt(format!(
                "PLY list property `{name}` of element `{}` has a non-integer length type",
                e.name
            )));
        }
    }
    Ok(Header { encoding: parsed.encoding, elements, body_start, line_count: line_no })
}

/// The scalar type names of the PLY header grammar (as `ply-rs` accepts them).
const PLY_SCALARS: [&str; 16] = [
    "char", "uchar", "short", "ushort", "int", "uint", "float", "double", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "float32", "float64",
];

/// Checks one header line (after the first) against the PLY header grammar, so that a
/// malformed line is reported in our words (the line, what was expected, what was found) rather
/// than as `ply-rs`'s parser state.
fn check_header_line(line: &[u8], line_no: usize, path: &Path) -> Result<()> {
    let words: Vec<&[u8]> = line.split(|&c| c == b' ' || c == b'\t').filter(|w| !w.is_empty()).collect();
    let Some((&keyword, rest)) = words.split_first() else {
        return Err(Error::format(path, format!("PLY header line {line_no} is empty")));
    };
    let found = || show_token(line);
    let expected = |what: &str| {
        Error::format(path, format!("PLY header line {line_no}: expected `{what}`, found `{}`", found()))
    };
    let is_ident = |w: &[u8]| {
        w.first().is_some_and(|c| c.is_ascii_alphabetic() || *c == b'_')
            && w.iter().all(|c| c.is_ascii_alphanumeric() || *c == b'_' || *c == b'-')
    };
    let is_uint = |w: &[u8]| !w.is_empty() && w.iter().all(u8::is_ascii_digit);
    let is_scalar = |w: &[u8]| PLY_SCALARS.iter().any(|s| s.as_bytes() == w);
    match keyword {
        b"comment" | b"obj_info" => Ok(()),
        b"format" => {
            let version_ok = |v: &[u8]| {
                let mut parts = v.splitn(2, |&c| c == b'.');
                parts.next().is_some_and(is_uint) && parts.next().is_some_and(is_uint)
            };
            match rest {
                [enc, v]
                    if matches!(*enc, b"ascii" | b"binary_little_endian" | b"binary_big_endian")
                        && version_ok(v) =>
                {
                    Ok(())
                }
                _ => Err(expected("format ascii|binary_little_endian|binary_big_endian 1.0")),
            }
        }
        b"element" => match rest {
            [name, count] if is_ident(name) && is_uint(count) => Ok(()),
            _ => Err(expected("element <name> <count>")),
        },
        b"property" => match rest {
            [ty, name] if is_scalar(ty) && is_ident(name) => Ok(()),
            [list, count, item, name]
                if *list == b"list" && is_scalar(count) && is_scalar(item) && is_ident(name) =>
            {
                Ok(())
            }
            _ => Err(expected("property <type> <name>` or `property list <count type> <item type> <name>")),
        },
        b"ply" | b"end_header" => Err(expected(&String::from_utf8_lossy(keyword))),
        _ => Err(Error::format(
            path,
            format!(
                "PLY header line {line_no}: `{}` is not a header keyword (expected format, comment, obj_info, element, property or end_header)",
                show_token(keyword)
            ),
        )),
    }
}

/// Rejects a header line with a run of digits that does not fit a `u64` (ply-rs would panic).
fn check_digit_runs(line: &[u8], line_no: usize, path: &Path) -> Result<()> {
    for run in line.split(|c| !c.is_ascii_digit()) {
        if !run.is_empty() && std::str::from_utf8(run).ok().and_then(|s| s.parse::<u64>().ok()).is_none() {
            return Err(Error::format(path, format!("PLY header line {line_no}: number too large")));
        }
    }
    Ok(())
}

/// The error for a header count that exceeds what the body can hold. When the count is larger
/// than the number of bytes in the body, the header is corrupt rather than the file truncated.
fn too_many(count: usize, at_most: usize, body_len: usize, path: &Path) -> Error {
    if count > body_len {
        Error::format(
            path,
            format!("PLY header declares {count} vertices but the body holds at most {at_most}"),
        )
    } else {
        Error::format(path, format!("PLY body ends after {at_most} of {count} vertices"))
    }
}

fn truncated(done: usize, count: usize, path: &Path) -> Error {
    Error::format(path, format!("PLY body ends after {done} of {count} vertices"))
}

/// A cloud from per-vertex values read as f64 (positions, then normals and colours as `layout`
/// says): positions far from zero keep their precision through [`PointCloud::from_f64`].
fn assemble(values: &[[f64; SLOTS]], layout: &VertexLayout) -> PointCloud {
    let points: Vec<[f64; 3]> = values.iter().map(|v| [v[0], v[1], v[2]]).collect();
    let normals =
        layout.normals.then(|| values.iter().map(|v| [v[3] as f32, v[4] as f32, v[5] as f32]).collect());
    let g = layout.geometry();
    let float = layout.colors_float;
    let colors = layout.colors.then(|| {
        values
            .iter()
            .map(|v| [channel(v[g], float), channel(v[g + 1], float), channel(v[g + 2], float)])
            .collect()
    });
    PointCloud::from_f64(&points, normals).with_colors(colors)
}

// ---------------------------------------------------------------------------------------------
// Binary bodies
// ---------------------------------------------------------------------------------------------

/// Byte length of one instance of `props` starting at `b[0]`, or `None` if `b` is too short or a
/// list length is negative. `on_scalar(i, offset)` is called for each scalar property.
#[inline]
fn walk_instance(
    b: &[u8],
    props: &[(String, Prop)],
    big_endian: bool,
    mut on_scalar: impl FnMut(usize, usize),
) -> Option<usize> {
    let mut off = 0usize;
    for (i, (_, p)) in props.iter().enumerate() {
        match *p {
            Prop::Scalar(s) => {
                on_scalar(i, off);
                off = off.checked_add(s.size())?;
            }
            Prop::List(c, s) => {
                let n = c.read(b.get(off..)?, big_endian)?;
                if n < 0.0 {
                    return None;
                }
                off = off.checked_add(c.size())?.checked_add((n as usize).checked_mul(s.size())?)?;
            }
        }
        if off > b.len() {
            return None;
        }
    }
    Some(off)
}

/// Skips the elements before `vertex`, returning the remaining body.
fn skip_binary<'a>(
    mut body: &'a [u8],
    big_endian: bool,
    before: &[Element],
    path: &Path,
) -> Result<&'a [u8]> {
    for e in before {
        let ends = |i: usize| {
            Error::format(
                path,
                format!("PLY body ends inside element `{}` ({i} of {} read)", e.name, e.count),
            )
        };
        if let Some(stride) = e.fixed_stride() {
            let len = e.count.checked_mul(stride).ok_or_else(|| ends(0))?;
            body = body.get(len..).ok_or_else(|| ends(body.len() / stride.max(1)))?;
        } else {
            // Each instance has a list, hence at least one byte: this loop ends within
            // `body.len()` iterations.
            for i in 0..e.count {
                let len = walk_instance(body, &e.props, big_endian, |_, _| {}).ok_or_else(|| ends(i))?;
                body = body.get(len..).ok_or_else(|| ends(i))?;
            }
        }
    }
    Ok(body)
}

/// Three f32 values at byte offsets `at` (each `+ 4 <= stride`) of every `stride`-byte record.
fn read_f32_triples(data: &[u8], stride: usize, at: [usize; 3], big_endian: bool) -> Vec<[f32; 3]> {
    fn read<const BIG: bool>(data: &[u8], stride: usize, at: [usize; 3]) -> Vec<[f32; 3]> {
        let f = |rec: &[u8], o: usize| {
            rec.get(o..o + 4)
                .and_then(|s| <[u8; 4]>::try_from(s).ok())
                .map_or(f32::NAN, |b| if BIG { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) })
        };
        data.chunks_exact(stride).map(|rec| at.map(|o| f(rec, o))).collect()
    }
    if big_endian { read::<true>(data, stride, at) } else { read::<false>(data, stride, at) }
}

fn read_binary(
    body: &[u8],
    big_endian: bool,
    before: &[Element],
    vertex: &Element,
    layout: &VertexLayout,
    path: &Path,
) -> Result<PointCloud> {
    let body = skip_binary(body, big_endian, before, path)?;
    let count = vertex.count;
    let min_stride = vertex.min_stride().max(1);
    let at_most = body.len() / min_stride;
    let with_normals = layout.normals;
    let geometry = layout.geometry();
    let types: Vec<Scalar> = layout
        .targets
        .iter()
        .map(|&i| match vertex.props.get(i) {
            Some((_, Prop::Scalar(s))) => *s,
            _ => Scalar::F32, // unreachable: vertex_layout only returns scalar properties
        })
        .collect();

    if let Some(stride) = vertex.fixed_stride() {
        if count > at_most {
            return Err(too_many(count, at_most, body.len(), path));
        }
        // Offsets of the targets within a vertex record.
        let starts: Vec<usize> = vertex
            .props
            .iter()
            .scan(0, |off, (_, p)| {
                let start = *off;
                *off += p.min_size();
                Some(start)
            })
            .collect();
        let offsets: Vec<usize> =
            layout.targets.iter().map(|&t| starts.get(t).copied().unwrap_or(usize::MAX)).collect();
        let data = body.get(..count * stride).unwrap_or_default();
        // Every read below is in bounds (offset + size <= stride == rec.len()); the `None`
        // branch only exists to avoid a panic path.
        let read_f64 = |rec: &[u8], k: usize| -> Option<f64> {
            let (ty, off) = (*types.get(k)?, *offsets.get(k)?);
            ty.read(rec.get(off..)?, big_endian)
        };
        let mut points = Vec::with_capacity(count);
        let mut normals = Vec::with_capacity(if with_normals { count } else { 0 });
        let mut colors = Vec::with_capacity(if layout.colors { count } else { 0 });
        if types.get(..geometry).unwrap_or_default().iter().all(|&t| t == Scalar::F32) {
            // The common case (float coordinates, maybe among other properties): no per-value
            // type dispatch for positions and normals.
            let f = |rec: &[u8], o: usize| -> Option<f32> {
                let b: [u8; 4] = rec.get(o..o.checked_add(4)?)?.try_into().ok()?;
                Some(if big_endian { f32::from_be_bytes(b) } else { f32::from_le_bytes(b) })
            };
            let f3 = |rec: &[u8], o: &[usize]| -> Option<[f32; 3]> {
                match *o {
                    [a, b, c, ..] => Some([f(rec, a)?, f(rec, b)?, f(rec, c)?]),
                    _ => None,
                }
            };
            let normal_offsets = offsets.get(3..).unwrap_or_default();
            if !layout.colors
                && let [a, b, c, ..] = offsets[..]
                && offsets
                    .get(..geometry)
                    .unwrap_or_default()
                    .iter()
                    .all(|&o| o.checked_add(4).is_some_and(|e| e <= stride))
            {
                // Positions (and normals) only, every offset checked to lie in the record: one
                // loop without a failure path, which the compiler turns into plain loads.
                let points = read_f32_triples(data, stride, [a, b, c], big_endian);
                let normals = match *normal_offsets {
                    [a, b, c] if with_normals => Some(read_f32_triples(data, stride, [a, b, c], big_endian)),
                    _ => None,
                };
                return Ok(PointCloud { points, normals, colors: None, origin_m: [0.0; 3] });
            }
            let float = layout.colors_float;
            for (i, rec) in data.chunks_exact(stride).enumerate() {
                points.push(f3(rec, &offsets).ok_or_else(|| truncated(i, count, path))?);
                if with_normals {
                    normals.push(f3(rec, normal_offsets).ok_or_else(|| truncated(i, count, path))?);
                }
                if layout.colors {
                    let mut c: Rgb = [0; 3];
                    for (j, slot) in c.iter_mut().enumerate() {
                        let v = read_f64(rec, geometry + j).ok_or_else(|| truncated(i, count, path))?;
                        *slot = channel(v, float);
                    }
                    colors.push(c);
                }
            }
            return Ok(PointCloud {
                points,
                normals: with_normals.then_some(normals),
                colors: layout.colors.then_some(colors),
                origin_m: [0.0; 3],
            });
        }
        // Other types (double coordinates among them): read as f64, kept precise far from zero.
        let mut values = Vec::with_capacity(count);
        for (i, rec) in data.chunks_exact(stride).enumerate() {
            let mut v = [0f64; SLOTS];
            for (k, slot) in v.iter_mut().enumerate().take(layout.targets.len()) {
                *slot = read_f64(rec, k).ok_or_else(|| truncated(i, count, path))?;
            }
            values.push(v);
        }
        return Ok(assemble(&values, layout));
    }

    // Vertices with list properties: walk each one.
    if count > at_most {
        return Err(too_many(count, at_most, body.len(), path));
    }
    let mut values = Vec::with_capacity(count);
    let mut rest = body;
    for i in 0..count {
        let mut offsets = [usize::MAX; SLOTS];
        let len = walk_instance(rest, &vertex.props, big_endian, |p, off| {
            for (k, &t) in layout.targets.iter().enumerate() {
                if t == p
                    && let Some(o) = offsets.get_mut(k)
                {
                    *o = off;
                }
            }
        })
        .ok_or_else(|| truncated(i, count, path))?;
        let mut v = [0f64; SLOTS];
        for ((slot, &ty), &off) in v.iter_mut().zip(&types).zip(&offsets) {
            *slot = rest
                .get(off..)
                .and_then(|b| ty.read(b, big_endian))
                .ok_or_else(|| truncated(i, count, path))?;
        }
        values.push(v);
        rest = rest.get(len..).ok_or_else(|| truncated(i, count, path))?;
    }
    Ok(assemble(&values, layout))
}

// ---------------------------------------------------------------------------------------------
// Ascii bodies
// ---------------------------------------------------------------------------------------------

/// Whitespace-separated tokens of an ascii body, with their 1-based line numbers in the file.
struct Tokens<'a> {
    data: &'a [u8],
    pos: usize,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn next_token(&mut self) -> Option<(&'a [u8], usize)> {
        while let Some(&c) = self.data.get(self.pos) {
            if !c.is_ascii_whitespace() {
                break;
            }
            if c == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        while let Some(&c) = self.data.get(self.pos) {
            if c.is_ascii_whitespace() {
                break;
            }
            self.pos += 1;
        }
        if start == self.pos { None } else { Some((self.data.get(start..self.pos)?, self.line)) }
    }

    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    /// The line of the next token, without consuming it (`None` at the end).
    fn next_line(&self) -> Option<usize> {
        let mut line = self.line;
        for &c in self.data.get(self.pos..)? {
            if !c.is_ascii_whitespace() {
                return Some(line);
            }
            if c == b'\n' {
                line += 1;
            }
        }
        None
    }
}

/// The ascii PLY rule that one element instance fills one line: the instance that started on
/// `start` must end there, and the next one must start on a later line. Reading values across
/// line breaks would turn one extra or missing value into a silent shift of every later vertex.
fn check_instance_line(
    tokens: &Tokens<'_>,
    start: usize,
    element: &str,
    index: usize,
    path: &Path,
) -> Result<()> {
    if tokens.line != start {
        return Err(Error::format(
            path,
            format!(
                "PLY line {start}: {element} {index} has too few values on its line (one {element} per line, with every property)"
            ),
        ));
    }
    if tokens.next_line() == Some(start) {
        return Err(Error::format(
            path,
            format!(
                "PLY line {start}: {element} {index} has more values than its properties (one {element} per line)"
            ),
        ));
    }
    Ok(())
}

/// A token for an error message: lossy UTF-8, at most 40 characters.
pub(super) fn show_token(tok: &[u8]) -> String {
    let s = String::from_utf8_lossy(tok);
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.into_owned()
    }
}

fn parse_num<T: std::str::FromStr>(tok: &[u8]) -> Option<T> {
    std::str::from_utf8(tok).ok()?.parse().ok()
}

fn read_ascii(
    body: &[u8],
    line_count: usize,
    before: &[Element],
    vertex: &Element,
    layout: &VertexLayout,
    path: &Path,
) -> Result<PointCloud> {
    let mut tokens = Tokens { data: body, pos: 0, line: line_count + 1 };
    let list_len = |tokens: &mut Tokens<'_>, what: &str, name: &str| -> Result<Option<usize>> {
        let Some((tok, line)) = tokens.next_token() else { return Ok(None) };
        parse_num::<usize>(tok).map(Some).ok_or_else(|| {
            Error::format(
                path,
                format!(
                    "PLY line {line}: expected a list length for {what} property `{name}`, found `{}`",
                    show_token(tok)
                ),
            )
        })
    };

    for e in before {
        let ends = |i: usize| {
            Error::format(
                path,
                format!("PLY body ends inside element `{}` ({i} of {} read)", e.name, e.count),
            )
        };
        if e.props.is_empty() {
            continue; // nothing to read, however large the count
        }
        // Each instance takes at least one token: this loop ends within `body.len()` tokens.
        for i in 0..e.count {
            let start = tokens.next_line().ok_or_else(|| ends(i))?;
            for (name, p) in &e.props {
                match p {
                    Prop::Scalar(_) => {
                        tokens.next_token().ok_or_else(|| ends(i))?;
                    }
                    Prop::List(..) => {
                        let n = list_len(&mut tokens, "element", name)?.ok_or_else(|| ends(i))?;
                        for _ in 0..n {
                            tokens.next_token().ok_or_else(|| ends(i))?;
                        }
                    }
                }
            }
            check_instance_line(&tokens, start, &e.name, i, path)?;
        }
    }

    let count = vertex.count;
    // Every value is at least one byte followed by a separator (but the very last).
    let at_most = (tokens.remaining() + 1) / (2 * vertex.props.len().max(1));
    if count > tokens.remaining() {
        return Err(Error::format(
            path,
            format!("PLY header declares {count} vertices but the body holds at most {at_most}"),
        ));
    }
    let mut slot_of = vec![usize::MAX; vertex.props.len()];
    for (k, &t) in layout.targets.iter().enumerate() {
        if let Some(s) = slot_of.get_mut(t) {
            *s = k;
        }
    }
    // A moderately short body is read up to where it ends, for an exact message.
    let mut values = Vec::with_capacity(count.min(at_most));
    for i in 0..count {
        let mut v = [0f64; SLOTS];
        let start = tokens.next_line().ok_or_else(|| truncated(i, count, path))?;
        for ((name, p), &slot) in vertex.props.iter().zip(&slot_of) {
            match p {
                Prop::Scalar(_) => {
                    let (tok, line) = tokens.next_token().ok_or_else(|| truncated(i, count, path))?;
                    let bad = || {
                        Error::format(
                            path,
                            format!(
                                "PLY line {line}: expected a number for vertex property `{name}`, found `{}`",
                                show_token(tok)
                            ),
                        )
                    };
                    if let Some(s) = v.get_mut(slot) {
                        *s = parse_num::<f64>(tok).ok_or_else(bad)?;
                    } else {
                        parse_num::<f64>(tok).ok_or_else(bad)?;
                    }
                }
                Prop::List(..) => {
                    let n =
                        list_len(&mut tokens, "vertex", name)?.ok_or_else(|| truncated(i, count, path))?;
                    for _ in 0..n {
                        tokens.next_token().ok_or_else(|| truncated(i, count, path))?;
                    }
                }
            }
        }
        check_instance_line(&tokens, start, "vertex", i, path)?;
        values.push(v);
    }
    Ok(assemble(&values, layout))
}

// ---------------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------------

/// Encodes a cloud as a binary little-endian PLY: `float x y z` (`double`, with the origin added
/// back, for a cloud stored relative to a non-zero origin), plus `float nx ny nz` if the cloud has
/// normals and `uchar red green blue` if it has colours.
///
/// # Errors
/// [`Error::InvalidInput`] if the cloud has normals or colours but not one per point.
pub fn encode_ply(cloud: &PointCloud) -> Result<Vec<u8>> {
    super::check_attributes(cloud, "PLY")?;
    let normals = cloud.normals.as_deref();
    let colors = cloud.colors.as_deref();
    // Positions relative to a non-zero origin are written as doubles, origin added back.
    let far = cloud.origin_m != [0.0; 3];
    let ty = if far { "double" } else { "float" };
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by dfc\nelement vertex {}\n\
         property {ty} x\nproperty {ty} y\nproperty {ty} z\n",
        cloud.points.len()
    );
    if normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if colors.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    header.push_str("end_header\n");
    let per_vertex = if far { 24 } else { 12 }
        + if normals.is_some() { 12 } else { 0 }
        + if colors.is_some() { 3 } else { 0 };
    let mut out = Vec::with_capacity(header.len() + per_vertex * cloud.points.len());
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
        if let Some(n) = normals.and_then(|n| n.get(i)) {
            for c in n {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if let Some(c) = colors.and_then(|c| c.get(i)) {
            out.extend_from_slice(c);
        }
    }
    Ok(out)
}

/// Writes a cloud as a binary little-endian PLY file (see [`encode_ply`]), which [`parse_ply`]
/// reads back exactly.
///
/// # Errors
/// [`Error::InvalidInput`] if the cloud has normals or colours but not one per point; [`Error::Io`] if the
/// file cannot be written.
pub fn write_ply(path: &Path, cloud: &PointCloud) -> Result<()> {
    let bytes = encode_ply(cloud)?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use std::time::{Duration, Instant};

    use super::*;

    fn p() -> &'static Path {
        Path::new("test.ply")
    }

    fn err_msg(bytes: &[u8]) -> String {
        match parse_ply(bytes, p()) {
            Err(Error::Format { message, .. }) => message,
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    fn sample_cloud(n: usize) -> PointCloud {
        let points = (0..n).map(|i| [i as f32 * 0.5, -(i as f32) / 3.0, 1e-3 * i as f32]).collect();
        PointCloud::new(points)
    }

    #[test]
    fn round_trip_without_normals() {
        let cloud = sample_cloud(100);
        let bytes = encode_ply(&cloud).unwrap();
        assert_eq!(parse_ply(&bytes, p()).unwrap(), cloud);
    }

    #[test]
    fn round_trip_with_normals_through_a_file() {
        let mut cloud = sample_cloud(50);
        cloud.normals = Some((0..50).map(|i| [0.0, (i as f32).sin(), (i as f32).cos()]).collect());
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("c.ply");
        write_ply(&file, &cloud).unwrap();
        let back = parse_ply(&std::fs::read(&file).unwrap(), &file).unwrap();
        assert_eq!(back, cloud);
    }

    #[test]
    fn write_rejects_mismatched_normals() {
        let mut cloud = sample_cloud(3);
        cloud.normals = Some(vec![[0.0; 3]]);
        assert!(matches!(encode_ply(&cloud), Err(Error::InvalidInput(_))));
    }

    #[test]
    fn ascii_with_normals_colours_and_faces() {
        let text = "ply\r\nformat ascii 1.0\r\ncomment hi\r\nelement vertex 3\r\n\
                    property float x\r\nproperty float y\r\nproperty double z\r\n\
                    property uchar red\r\nproperty float nx\r\nproperty float ny\r\nproperty float nz\r\n\
                    element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
                    1 2 3 255 0 0 1\r\n-1.5 2e3 .25 0 1 0 0\r\n\r\n0 0 0 7 0 1 0\r\n3 0 1 2\r\n";
        let c = parse_ply(text.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [-1.5, 2000.0, 0.25], [0.0, 0.0, 0.0]]);
        assert_eq!(c.normals.unwrap(), vec![[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    }

    #[test]
    fn partial_normals_are_ignored() {
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                    property float z\nproperty float nx\nend_header\n1 2 3 4\n";
        let c = parse_ply(text.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0]]);
        assert!(c.normals.is_none());
    }

    #[test]
    fn ascii_text_instead_of_number_names_the_line() {
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                    property float z\nend_header\n1 2 3\n4 five 6\n";
        let m = err_msg(text.as_bytes());
        assert!(m.contains("line 9") && m.contains("`y`") && m.contains("five"), "{m}");
    }

    #[test]
    fn ascii_vertices_are_one_per_line() {
        let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                    property float z\nend_header\n";
        // One value too many on line 9: every later vertex would shift by a coordinate.
        let m = err_msg(format!("{head}1 2 3\n4 5 6 7\n8 9 10\n").as_bytes());
        assert!(m.contains("line 9") && m.contains("more values"), "{m}");
        // One value missing on line 8, made up for by a stray one later.
        let m = err_msg(format!("{head}1 2\n3 4 5\n6 7 8 9\n").as_bytes());
        assert!(m.contains("line 8") && m.contains("too few"), "{m}");
        // Blank lines, trailing spaces and CRLF stay fine.
        let c =
            parse_ply(format!("{head}1 2 3  \r\n\n4 5 6\r\n7 8 9").as_bytes(), Path::new("t.ply")).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]);
    }

    #[test]
    fn ascii_face_before_vertex_and_truncation() {
        let text = "ply\nformat ascii 1.0\nelement face 2\nproperty list uchar int vertex_indices\n\
                    element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n\
                    3 0 1 2\n4 0 1 2 3\n1 2 3\n4 5 6\n";
        let c = parse_ply(text.as_bytes(), p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        let cut = &text.as_bytes()[..text.len() - 4];
        let m = err_msg(cut);
        assert!(m.contains("ends after 1 of 2 vertices"), "{m}");
    }

    /// Big-endian, double coordinates, a uchar colour, a face element after the vertices.
    #[test]
    fn big_endian_doubles_colour_and_trailing_faces() {
        let mut b = b"ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\n\
                      property uchar red\nproperty double y\nproperty double z\n\
                      element face 1\nproperty list uchar int vertex_indices\nend_header\n"
            .to_vec();
        for (v, red) in [([1.25f64, -2.5, 3.0e10], 200u8), ([0.1, 0.2, 0.3], 7)] {
            b.extend_from_slice(&v[0].to_be_bytes());
            b.push(red);
            b.extend_from_slice(&v[1].to_be_bytes());
            b.extend_from_slice(&v[2].to_be_bytes());
        }
        b.push(3);
        for i in [0i32, 1, 0] {
            b.extend_from_slice(&i.to_be_bytes());
        }
        let c = parse_ply(&b, p()).unwrap();
        // Doubles far from zero: kept relative to an origin (the first point in whole metres);
        // across 3e10 m, f32 keeps the second point to f32's spacing there (2 km).
        assert_eq!(c.origin_m, [1.0, -3.0, 3.0e10]);
        assert_close(&world(&c), &[[1.25, -2.5, 3.0e10], [0.1, 0.2, 0.3]], 2048.0);
        assert!(c.normals.is_none());
    }

    /// Big-endian floats among other properties, with normals, in both the all-float fast path
    /// and the mixed-type path.
    #[test]
    fn big_endian_floats_with_normals() {
        for normal_type in ["float", "double"] {
            let mut b = format!(
                "ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty uchar alpha\n\
                 property float z\nproperty float y\nproperty float x\nproperty {normal_type} nx\n\
                 property {normal_type} ny\nproperty {normal_type} nz\nend_header\n"
            )
            .into_bytes();
            for (q, n) in [([1f32, 2.0, 3.0], [0f32, 0.0, 1.0]), ([-4.0, 5.5, 6.0], [0.6, 0.8, 0.0])] {
                b.push(9);
                for c in [q[2], q[1], q[0]] {
                    b.extend_from_slice(&c.to_be_bytes());
                }
                for c in n {
                    if normal_type == "float" {
                        b.extend_from_slice(&c.to_be_bytes());
                    } else {
                        b.extend_from_slice(&f64::from(c).to_be_bytes());
                    }
                }
            }
            let c = parse_ply(&b, p()).unwrap();
            assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 6.0]]);
            assert_eq!(c.normals.unwrap(), vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]]);
        }
    }

    /// A binary face element with list properties before the vertices; integer coordinates.
    #[test]
    fn binary_face_before_vertex() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement face 2\n\
                      property list uchar int vertex_indices\nproperty uint8 flags\n\
                      property list int16 float32 uv\n\
                      element vertex 2\nproperty int16 x\nproperty float32 y\nproperty int32 z\n\
                      end_header\n"
            .to_vec();
        // face 0: 3 indices, flags, 2 uvs
        b.push(3);
        for i in [0i32, 1, 2] {
            b.extend_from_slice(&i.to_le_bytes());
        }
        b.push(9);
        b.extend_from_slice(&2i16.to_le_bytes());
        b.extend_from_slice(&0.5f32.to_le_bytes());
        b.extend_from_slice(&0.25f32.to_le_bytes());
        // face 1: no indices, flags, no uvs
        b.push(0);
        b.push(1);
        b.extend_from_slice(&0i16.to_le_bytes());
        for (x, y, z) in [(-3i16, 1.5f32, 70000i32), (4, -0.5, -1)] {
            b.extend_from_slice(&x.to_le_bytes());
            b.extend_from_slice(&y.to_le_bytes());
            b.extend_from_slice(&z.to_le_bytes());
        }
        let c = parse_ply(&b, p()).unwrap();
        assert_close(&world(&c), &[[-3.0, 1.5, 70000.0], [4.0, -0.5, -1.0]], 0.0);
    }

    /// The points in the cloud's own coordinates (origin added back).
    fn world(c: &PointCloud) -> Vec<[f64; 3]> {
        c.coordinates_m().collect()
    }

    fn assert_close(got: &[[f64; 3]], want: &[[f64; 3]], tolerance: f64) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((0..3).all(|k| (g[k] - w[k]).abs() <= tolerance), "{got:?} != {want:?}");
        }
    }

    #[test]
    fn binary_vertex_with_a_list_property() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\n\
                      property list uchar float extra\nproperty float y\nproperty float z\nend_header\n"
            .to_vec();
        for (v, n) in [([1f32, 2.0, 3.0], 2u8), ([4.0, 5.0, 6.0], 0)] {
            b.extend_from_slice(&v[0].to_le_bytes());
            b.push(n);
            for _ in 0..n {
                b.extend_from_slice(&9f32.to_le_bytes());
            }
            b.extend_from_slice(&v[1].to_le_bytes());
            b.extend_from_slice(&v[2].to_le_bytes());
        }
        let c = parse_ply(&b, p()).unwrap();
        assert_eq!(c.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        let m = err_msg(&b[..b.len() - 1]);
        assert!(m.contains("ends after 1 of 2 vertices"), "{m}");
    }

    #[test]
    fn nan_is_kept() {
        let cloud = PointCloud::new(vec![[f32::NAN, 0.0, 1.0]]);
        let back = parse_ply(&encode_ply(&cloud).unwrap(), p()).unwrap();
        assert!(back.points[0][0].is_nan());
    }

    #[test]
    fn truncated_header() {
        let full = encode_ply(&sample_cloud(2)).unwrap();
        let m = err_msg(&full[..40]);
        assert!(m.contains("end_header"), "{m}");
        assert!(err_msg(b"").contains("empty"));
        assert!(err_msg(b"ply\n").contains("end_header"));
    }

    #[test]
    fn not_a_ply_and_garbage_headers() {
        assert!(err_msg(b"solid cube\nfacet normal 0 0 1\n").contains("not a PLY"));
        assert!(err_msg(&[0x93, 0xff, 0x00, 0x10, b'\n']).contains("not a PLY"));
        // Issue 14, item 8: in our words (the line, what was expected, what was found), never
        // ply-rs's parser state.
        for (header, want) in [
            (
                &b"ply\nformat ascii 1.0\nelement vertex 1\nbogus line\nend_header\n1 2 3\n"[..],
                "PLY header line 4: `bogus` is not a header keyword",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x y\nend_header\n",
                "PLY header line 4: expected `property <type> <name>` or `property list <count type> \
                 <item type> <name>`, found `property float x y`",
            ),
            (
                b"ply\nformat ascii 1.0\nelemnt vertex 2\nend_header\n",
                "line 3: `elemnt` is not a header keyword",
            ),
            (
                b"ply\nformat ascii 1.0\nelement vertex -2\nend_header\n",
                "line 3: expected `element <name> <count>`",
            ),
            (
                b"ply\nformat ascii\nend_header\n",
                "line 2: expected `format ascii|binary_little_endian|binary_big_endian 1.0`",
            ),
            (
                b"ply\nformat ascii 1.0\nproperty floot x\nend_header\n",
                "line 3: expected `property <type> <name>`",
            ),
            (b"ply\nformat ascii 1.0\nend_header 2\n", "line 3: expected `end_header`"),
            (b"ply\nelement vertex 1\nproperty float x\nend_header\n1\n", "invalid PLY header ("),
            (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n1\n", "invalid PLY header ("),
        ] {
            let m = err_msg(header);
            assert!(m.contains(want), "expected `{want}` in: {m}");
            assert!(!m.contains("ParseError") && !m.contains("LineCol"), "{m}");
        }
    }

    #[test]
    fn huge_numbers_in_header_do_not_panic() {
        let m = err_msg(
            b"ply\nformat ascii 1.0\nelement vertex 99999999999999999999999\nproperty float x\nend_header\n",
        );
        assert!(m.contains("too large"), "{m}");
        let m = err_msg(b"ply\nformat ascii 1.99999999999999999999999\nend_header\n");
        assert!(m.contains("too large"), "{m}");
    }

    #[test]
    fn repeated_names_are_rejected() {
        let m = err_msg(
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n\
              property float x\nproperty float y\nproperty float z\nend_header\n",
        );
        assert!(m.contains("repeats"), "{m}");
        let m = err_msg(
            b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n\
              property float y\nproperty float z\nelement vertex 1\nproperty float q\nend_header\n",
        );
        assert!(m.contains("repeats"), "{m}");
    }

    #[test]
    fn truncated_binary_body() {
        let full = encode_ply(&sample_cloud(1000)).unwrap();
        let m = err_msg(&full[..full.len() - 12 * 877 - 5]);
        assert!(m.contains("PLY body ends after 122 of 1000 vertices"), "{m}");
    }

    #[test]
    fn absurd_vertex_count_fails_fast() {
        let start = Instant::now();
        for enc in ["binary_little_endian", "binary_big_endian", "ascii"] {
            let text = format!(
                "ply\nformat {enc} 1.0\nelement vertex 4000000000\nproperty float x\n\
                 property float y\nproperty float z\nend_header\n0 0 0 1 1 1 2 2 2\n"
            );
            let m = err_msg(text.as_bytes());
            assert!(m.contains("declares 4000000000 vertices but the body holds at most"), "{m}");
        }
        // A huge element of zero-size instances before the vertices, and a huge face list.
        let text = b"ply\nformat binary_little_endian 1.0\nelement nothing 18446744073709551615\n\
                    element face 4000000000\nproperty list uint int idx\n\
                    element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n\
                    \xff\xff\xff\xff\x00\x00";
        let m = err_msg(text);
        assert!(m.contains("ends inside element `face`"), "{m}");
        let text = "ply\nformat ascii 1.0\nelement nothing 18446744073709551615\n\
                    element face 4000000000\nproperty list uint int idx\n\
                    element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n\
                    4000000000 1 2\n";
        let m = err_msg(text.as_bytes());
        assert!(m.contains("ends inside element `face`"), "{m}");
        assert!(start.elapsed() < Duration::from_secs(1));
    }

    #[test]
    fn missing_coordinate_property() {
        let m = err_msg(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float y\nproperty float z\nend_header\n1 2\n",
        );
        assert!(m.contains("no `x` property"), "{m}");
        let m = err_msg(b"ply\nformat ascii 1.0\nelement point 1\nproperty float x\nend_header\n1\n");
        assert!(m.contains("no `vertex` element"), "{m}");
        let m = err_msg(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\nproperty float y\n\
              property float z\nend_header\n1 1 2 3\n",
        );
        assert!(m.contains("is a list"), "{m}");
    }

    #[test]
    fn float_list_length_is_rejected() {
        let m = err_msg(
            b"ply\nformat binary_little_endian 1.0\nelement face 1\nproperty list float int i\n\
              element vertex 0\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        );
        assert!(m.contains("non-integer length"), "{m}");
    }

    #[test]
    fn negative_list_length_is_rejected() {
        let mut b = b"ply\nformat binary_little_endian 1.0\nelement face 1\nproperty list char int i\n\
                      element vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
            .to_vec();
        b.push(0xff); // -1
        b.extend_from_slice(&[0; 12]);
        assert!(err_msg(&b).contains("ends inside element `face`"));
    }

    #[test]
    fn empty_vertex_element_and_no_trailing_newline() {
        let c = parse_ply(
            b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
              property float z\nend_header",
            p(),
        )
        .unwrap();
        assert!(c.is_empty());
    }

    mod fuzz {
        use proptest::prelude::*;

        use super::*;

        fn valid_files() -> Vec<Vec<u8>> {
            let mut cloud = sample_cloud(5);
            let plain = encode_ply(&cloud).unwrap();
            cloud.normals = Some(vec![[0.0, 0.0, 1.0]; 5]);
            let normals = encode_ply(&cloud).unwrap();
            let ascii = b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n\
                          element vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                          end_header\n3 0 1 2\n1 2 3\n4 5 6\n"
                .to_vec();
            let lists = b"ply\nformat binary_big_endian 1.0\nelement face 1\nproperty list uchar int v\n\
                          element vertex 1\nproperty float x\nproperty list uchar uchar l\n\
                          property float y\nproperty float z\nend_header\n\x01\x00\x00\x00\x02\
                          \x00\x00\x00\x00\x01\x05\x00\x00\x00\x00\x00\x00\x00\x00"
                .to_vec();
            vec![plain, normals, ascii, lists]
        }

        /// Header lines that ply-rs mostly accepts, with counts up to 22 digits.
        const HEADER_LINE: &str = "element (vertex|face|e) [0-9]{1,22}|\
            property (float|uchar|int|double|char|list uchar int|list int float|list float int) \
            (x|y|z|nx|ny|nz|v)|comment [a-z ]*|format ascii [0-9]{1,22}\\.0";

        proptest! {
            #[test]
            fn never_panics_on_mutations(
                which in 0usize..4,
                edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 0..8),
                cut in any::<usize>(),
            ) {
                let mut b = valid_files().swap_remove(which);
                for (i, v) in edits {
                    let n = b.len();
                    b[i % n] = v;
                }
                let n = b.len();
                b.truncate(cut % (n + 1));
                let _ = parse_ply(&b, p());
            }

            #[test]
            fn never_panics_on_random_headers(
                enc in "(ascii|binary_little_endian|binary_big_endian)",
                lines in proptest::collection::vec(HEADER_LINE, 0..10),
                body in proptest::collection::vec(any::<u8>(), 0..64),
            ) {
                let mut b = format!("ply\nformat {enc} 1.0\n").into_bytes();
                for l in lines {
                    b.extend_from_slice(l.as_bytes());
                    b.push(b'\n');
                }
                b.extend_from_slice(b"end_header\n");
                b.extend_from_slice(&body);
                let _ = parse_ply(&b, p());
            }
        }
    }
}
