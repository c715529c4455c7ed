//! Pictures of a registration, drawn without a GUI or a GPU: the source and the target before
//! and after alignment, in three orthographic views, as a PNG.
//!
//! The picture is a grid of six square panels: the upper row *before* (both clouds as given, in
//! their own coordinates, with the inlier correspondences as lines from each source point to its
//! target point: the motion the solver found, piece by piece), the lower row *after* (the source
//! moved by `target_from_source`). The columns are the views along the axes: **top** (looking
//! down the z axis: x right, y up), **front** (looking along +y: x right, z up) and **side**
//! (looking along -x: y right, z up). Above them a title line and a legend.
//!
//! 1. **Projection**: each point's two screen coordinates and its depth towards the viewer, in
//!    f64 (coordinates far from zero keep their precision); each panel is fitted to what it
//!    shows (both clouds, and the lines in the upper row) with one scale for both axes, and a
//!    scale bar says how long a round number of metres is.
//! 2. **Splats**: every point is a `2 r + 1` pixel square (`point_radius_px`) in its cloud's
//!    colour ([`SOURCE_RGB`] amber, [`TARGET_RGB`] blue), behind a depth buffer (the nearest
//!    point wins a pixel; a tie keeps the earlier one, and the source is drawn first), shaded in
//!    [`SHADES`] steps from dark (far) to full colour (near), so that the views read as shapes.
//!    Where the clouds are aligned, their surfaces coincide and the two colours interleave; where
//!    they are not, each shows apart.
//! 3. **Lines**: up to `max_lines` inlier correspondences (an even subsample, in their order),
//!    one pixel wide, [`LINE_RGB`] green, over the points of the upper row.
//! 4. **Encoding**: the image holds palette indices (a few colours), written as an 8-bit indexed
//!    PNG by the `png` crate (82 KB for the demo pair's picture), the same bytes for the same
//!    input (no threads share a panel, nothing depends on the thread count).
//!
//! # Examples
//! ```
//! use dfc_core::render::{RenderOptions, render};
//! use dfc_core::{PointCloud, Transform};
//!
//! let target = PointCloud::new((0..400).map(|i| [(i % 20) as f32 * 0.05, (i / 20) as f32 * 0.05, 0.0]).collect());
//! let truth = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.3, [0.2, 0.1, 0.0]);
//! let source = PointCloud::new(target.points.iter().map(|p| truth.inverse().apply(*p)).collect());
//! let picture = render(&source, &target, &truth, &[], &RenderOptions::default()).unwrap();
//! let (width, height) = dfc_core::render::image_size(&RenderOptions::default());
//! assert_eq!((picture.width_px, picture.height_px), (width, height));
//! let png = picture.encode_png().unwrap();
//! assert_eq!(&png[1..4], b"PNG");
//! ```

mod font;
mod raster;

use std::path::Path;

use rayon::prelude::*;

use crate::cloud::PointCloud;
use crate::error::{Error, Result};
use crate::geometry::Transform;
use crate::pipeline::Registration;
pub use raster::Rect;
use raster::{Canvas, DepthCanvas, text_height, text_width};

/// An sRGB colour.
pub type Rgb = [u8; 3];

/// The source's colour (amber), at full brightness: its nearest points.
pub const SOURCE_RGB: Rgb = [235, 150, 20];
/// The target's colour (blue), at full brightness.
pub const TARGET_RGB: Rgb = [25, 110, 220];
/// The correspondence lines' colour (green).
pub const LINE_RGB: Rgb = [20, 170, 60];
/// The background.
pub const BACKGROUND_RGB: Rgb = [255, 255, 255];
/// Panel frames.
const FRAME_RGB: Rgb = [190, 190, 190];
/// Text and scale bars.
const TEXT_RGB: Rgb = [35, 35, 35];
/// Depth shades per cloud colour.
pub const SHADES: usize = 8;
/// The darkest shade (the farthest points), as a fraction of the full colour.
const DARKEST: f64 = 0.45;

const BACKGROUND: u8 = 0;
const FRAME: u8 = 1;
const TEXT: u8 = 2;
const LINE: u8 = 3;
const SOURCE: u8 = 4;
const TARGET: u8 = SOURCE + SHADES as u8;
/// Colours in the palette.
const PALETTE_LEN: usize = 4 + 2 * SHADES;

/// Blank border around the picture, pixels.
const MARGIN: u32 = 12;
/// Between panels, and between the rows, pixels.
const GAP: u32 = 16;
/// Font scale of the title, the legend and the captions.
const TEXT_SCALE: u32 = 2;
/// A text line's height, pixels: the glyphs (descenders included) and the space below them.
const LINE_HEIGHT: u32 = font::GLYPH_HEIGHT * TEXT_SCALE + 6;
/// The height of a capital letter, pixels (the legend's swatches).
const CAP_HEIGHT: u32 = 7 * TEXT_SCALE;
/// Blank space between a panel's edge and what it shows, pixels (plus the splat radius).
const PAD: u32 = 10;

/// The three orthographic views, the panel columns left to right.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// Looking down the z axis: x right, y up.
    Top,
    /// Looking along +y: x right, z up.
    Front,
    /// Looking along -x: y right, z up.
    Side,
}

impl View {
    /// The columns, left to right.
    pub const ALL: [Self; 3] = [Self::Top, Self::Front, Self::Side];

    /// Screen right, screen up, and depth towards the viewer, of a point.
    fn project(self, p: [f64; 3]) -> [f64; 3] {
        match self {
            Self::Top => [p[0], p[1], p[2]],
            Self::Front => [p[0], p[2], -p[1]],
            Self::Side => [p[1], p[2], p[0]],
        }
    }

    fn caption(self) -> &'static str {
        match self {
            Self::Top => "top: x right, y up",
            Self::Front => "front: x right, z up",
            Self::Side => "side: y right, z up",
        }
    }
}

/// A correspondence drawn as a line: a source point (in the source's coordinates) and the target
/// point it matches (in the target's), metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// The source end, in the source cloud's coordinates.
    pub source_m: [f64; 3],
    /// The target end, in the target cloud's coordinates.
    pub target_m: [f64; 3],
}

/// How the picture is drawn.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RenderOptions {
    /// Side of each of the six square panels, pixels (64 to 4096). Default 400: the whole picture
    /// is then 1256 x 936.
    pub panel_px: u32,
    /// Radius of a point's square splat, pixels (0: one pixel; at most 16). Default 1 (3 x 3).
    pub point_radius_px: u32,
    /// The most correspondence lines drawn: more are thinned to an even subsample. Default 200.
    pub max_lines: usize,
    /// The line of text above the legend (the files and the result, say); empty: none.
    pub title: String,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self { panel_px: 400, point_radius_px: 1, max_lines: 200, title: String::new() }
    }
}

impl RenderOptions {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] naming the option.
    pub fn validate(&self) -> Result<()> {
        if !(64..=4096).contains(&self.panel_px) {
            return Err(Error::InvalidInput(format!(
                "the panel size must be 64 to 4096 pixels, got {}",
                self.panel_px
            )));
        }
        if self.point_radius_px > 16 {
            return Err(Error::InvalidInput(format!(
                "the point radius must be at most 16 pixels, got {}",
                self.point_radius_px
            )));
        }
        Ok(())
    }
}

/// Where everything is in a picture drawn with some [`RenderOptions`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// The picture's width, pixels.
    pub width_px: u32,
    /// The picture's height, pixels.
    pub height_px: u32,
    /// The panels: `panels[0]` the upper row (before alignment), `panels[1]` the lower (after),
    /// each in the order of [`View::ALL`].
    pub panels: [[Rect; 3]; 2],
}

/// The layout of a picture drawn with `options` (it depends on `panel_px` alone).
#[must_use]
pub fn layout(options: &RenderOptions) -> Layout {
    let p = options.panel_px;
    let header = 2 * LINE_HEIGHT; // the title and the legend
    let row_top = |row: u32| MARGIN + header + row * (LINE_HEIGHT + p + GAP) + LINE_HEIGHT;
    let panel =
        |row: u32, col: u32| Rect { x: MARGIN + col * (p + GAP), y: row_top(row), width: p, height: p };
    Layout {
        width_px: 2 * MARGIN + 3 * p + 2 * GAP,
        height_px: row_top(1) + p + MARGIN,
        panels: [0, 1].map(|row| [0, 1, 2].map(|col| panel(row, col))),
    }
}

/// The size `(width, height)` of a picture drawn with `options`, pixels.
#[must_use]
pub fn image_size(options: &RenderOptions) -> (u32, u32) {
    let l = layout(options);
    (l.width_px, l.height_px)
}

/// A rendered picture: one palette index per pixel, row-major (see [`Picture::palette`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Picture {
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// Palette indices, `height_px` rows of `width_px`.
    pub pixels: Vec<u8>,
}

impl Picture {
    /// The colours the indices stand for.
    #[must_use]
    pub fn palette() -> Vec<Rgb> {
        let mut p = vec![BACKGROUND_RGB, FRAME_RGB, TEXT_RGB, LINE_RGB];
        for base in [SOURCE_RGB, TARGET_RGB] {
            for level in 0..SHADES {
                let f = DARKEST + (1.0 - DARKEST) * level as f64 / (SHADES - 1) as f64;
                p.push(base.map(|c| (f64::from(c) * f).round() as u8));
            }
        }
        debug_assert_eq!(p.len(), PALETTE_LEN);
        p
    }

    /// The colour of the pixel (`x`, `y`).
    ///
    /// # Panics
    /// If the pixel lies outside the picture.
    #[must_use]
    pub fn rgb_at(&self, x: u32, y: u32) -> Rgb {
        assert!(x < self.width_px && y < self.height_px, "pixel ({x}, {y}) outside the picture");
        Self::palette()[usize::from(self.pixels[(y * self.width_px + x) as usize])]
    }

    /// The picture as RGB bytes, row-major (`3 * width_px * height_px`).
    #[must_use]
    pub fn to_rgb(&self) -> Vec<u8> {
        let palette = Self::palette();
        self.pixels.iter().flat_map(|&i| palette[usize::from(i)]).collect()
    }

    /// The picture as an 8-bit indexed PNG.
    ///
    /// # Errors
    /// [`Error::InvalidInput`] if the encoder refuses the image (it cannot: the size is checked).
    pub fn encode_png(&self) -> Result<Vec<u8>> {
        let fail =
            |e: png::EncodingError| Error::InvalidInput(format!("cannot encode the picture as PNG: {e}"));
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, self.width_px, self.height_px);
        encoder.set_color(png::ColorType::Indexed);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_palette(Self::palette().concat());
        encoder.set_compression(png::Compression::High);
        let mut writer = encoder.write_header().map_err(fail)?;
        writer.write_image_data(&self.pixels).map_err(fail)?;
        writer.finish().map_err(fail)?;
        Ok(bytes)
    }

    /// Writes the picture to `path` as a PNG (the name must end in `.png`).
    ///
    /// # Errors
    /// [`Error::InvalidInput`] for another extension; [`Error::Io`] if the file cannot be written.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        check_png_path(path)?;
        let bytes = self.encode_png()?;
        std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
    }
}

/// Checks that `path` names a PNG file (its extension `.png`, any case): pictures are PNG only.
///
/// # Errors
/// [`Error::InvalidInput`] naming the file.
pub fn check_png_path(path: &Path) -> Result<()> {
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")) {
        Ok(())
    } else {
        Err(Error::InvalidInput(format!(
            "pictures are written as PNG: give a file name ending in .png: {}",
            path.display()
        )))
    }
}

/// The inlier correspondences of `registration` (those within the inlier threshold under the
/// solver's transform), as lines in the clouds' own coordinates.
#[must_use]
pub fn inlier_lines(registration: &Registration) -> Vec<Line> {
    let o = registration.origin_m;
    let own = |p: [f32; 3]| [f64::from(p[0]) + o[0], f64::from(p[1]) + o[1], f64::from(p[2]) + o[2]];
    let c = &registration.correspondences;
    registration
        .inlier_mask
        .iter()
        .zip(c.source.iter().zip(&c.target))
        .filter(|(inlier, _)| **inlier)
        .map(|(_, (s, t))| Line { source_m: own(*s), target_m: own(*t) })
        .collect()
}

/// A registration's result in words, for a picture's title: the method, whether it is verified,
/// the inliers (`sc2, verified, 512/3000 inliers`).
#[must_use]
pub fn registration_summary(r: &Registration) -> String {
    format!(
        "{}, {}, {}/{} inliers",
        r.method.name(),
        if r.verified { "verified" } else { "NOT verified" },
        r.num_inliers,
        r.num_correspondences
    )
}

/// [`render`] of a registration's result: `target_from_source` and its inlier correspondences
/// ([`inlier_lines`]); `source` and `target` are the clouds it registered (or the same clouds
/// before downsampling).
///
/// # Errors
/// As [`render`].
pub fn render_registration(
    source: &PointCloud,
    target: &PointCloud,
    registration: &Registration,
    options: &RenderOptions,
) -> Result<Picture> {
    render(source, target, &registration.target_from_source, &inlier_lines(registration), options)
}

/// Draws `source` and `target` before and after `target_from_source` moves the source, with
/// `lines` (correspondences, see [`Line`]) in the upper row; the module documentation describes
/// the picture.
///
/// # Errors
/// [`Error::InvalidInput`] for an empty cloud, a non-finite coordinate, a non-finite line end or
/// transform, or options out of range ([`RenderOptions::validate`]).
pub fn render(
    source: &PointCloud,
    target: &PointCloud,
    target_from_source: &Transform,
    lines: &[Line],
    options: &RenderOptions,
) -> Result<Picture> {
    options.validate()?;
    source.validate("source")?;
    target.validate("target")?;
    let t = target_from_source;
    if !t.rotation.iter().flatten().chain(&t.translation).all(|v| v.is_finite()) {
        return Err(Error::InvalidInput("the transform to draw has a non-finite entry".into()));
    }
    if let Some(i) = lines.iter().position(|l| !l.source_m.iter().chain(&l.target_m).all(|v| v.is_finite())) {
        return Err(Error::InvalidInput(format!("correspondence line {i} has a non-finite end")));
    }
    // Everything relative to the target's origin (zero but far from zero): f64 differences of
    // nearby coordinates, exact where the clouds share their origin.
    let reference = target.origin_m;
    let relative = |c: &PointCloud| -> Vec<[f64; 3]> {
        let d = [0, 1, 2].map(|k| c.origin_m[k] - reference[k]);
        c.points.iter().map(|p| [0, 1, 2].map(|k| f64::from(p[k]) + d[k])).collect()
    };
    let before = relative(source);
    let moved = t.relative_to(reference);
    let after: Vec<[f64; 3]> = before.iter().map(|&p| moved.apply_f64(p)).collect();
    let target_m = relative(target);
    let drawn: Vec<Line> = thin(lines, options.max_lines)
        .into_iter()
        .map(|l| Line {
            source_m: [0, 1, 2].map(|k| l.source_m[k] - reference[k]),
            target_m: [0, 1, 2].map(|k| l.target_m[k] - reference[k]),
        })
        .collect();

    let lay = layout(options);
    let jobs: Vec<(usize, usize)> = (0..2).flat_map(|row| (0..3).map(move |col| (row, col))).collect();
    let panels: Vec<Canvas> = jobs
        .par_iter()
        .map(|&(row, col)| {
            let source = if row == 0 { &before } else { &after };
            let lines = if row == 0 { drawn.as_slice() } else { &[] };
            draw_panel(View::ALL[col], source, &target_m, lines, options)
        })
        .collect();

    let mut canvas = Canvas::new(lay.width_px, lay.height_px, BACKGROUND);
    let right = lay.width_px - MARGIN;
    canvas.text(MARGIN, MARGIN, &options.title, TEXT_SCALE, right, TEXT);
    legend(&mut canvas, MARGIN + LINE_HEIGHT, right, drawn.len(), lines.len());
    for (&(row, col), panel) in jobs.iter().zip(&panels) {
        let r = lay.panels[row][col];
        let caption = format!("{}: {}", if row == 0 { "before" } else { "after" }, View::ALL[col].caption());
        canvas.text(r.x, r.y - LINE_HEIGHT + 2, &caption, TEXT_SCALE, r.x + r.width, TEXT);
        canvas.blit(panel, r);
        canvas.frame(r, FRAME);
    }
    Ok(Picture { width_px: canvas.width, height_px: canvas.height, pixels: canvas.pixels })
}

/// At most `max` of `lines`, evenly spread over them, in their order.
fn thin(lines: &[Line], max: usize) -> Vec<Line> {
    let n = lines.len();
    if n <= max {
        return lines.to_vec();
    }
    (0..max).map(|i| lines[i * n / max]).collect()
}

/// The legend line: a swatch and a name per colour.
fn legend(canvas: &mut Canvas, y: u32, right: u32, drawn: usize, lines: usize) {
    let h = CAP_HEIGHT;
    let mut x = MARGIN;
    let mut entry = |canvas: &mut Canvas, colour: u8, swatch_height: u32, text: &str| {
        if x + h >= right {
            return;
        }
        canvas.fill(Rect { x, y: y + (h - swatch_height) / 2, width: h, height: swatch_height }, colour);
        x += h + 8;
        canvas.text(x, y, text, TEXT_SCALE, right, TEXT);
        x += text_width(text.chars().count(), TEXT_SCALE) + 24;
    };
    entry(canvas, SOURCE + SHADES as u8 - 1, h, "source");
    entry(canvas, TARGET + SHADES as u8 - 1, h, "target");
    if lines > 0 {
        let what = if drawn == lines {
            format!("inlier correspondences ({lines})")
        } else {
            format!("inlier correspondences ({drawn} of {lines})")
        };
        entry(canvas, LINE, 2, &what);
    }
}

/// Screen placement of one panel: metres to pixels.
struct Frame {
    mid: [f64; 2],
    centre_px: [f64; 2],
    px_per_m: f64,
    depth_min: f64,
    depth_range: f64,
}

impl Frame {
    /// The frame that fits `points` (already projected) into a `size` pixel square, `pad` pixels
    /// from its edges.
    fn fit(points: impl Iterator<Item = [f64; 3]>, size: u32, pad: u32) -> Self {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let inner = f64::from(size.saturating_sub(2 * pad).max(1));
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        Self {
            mid: [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])],
            centre_px: [0.5 * f64::from(size), 0.5 * f64::from(size)],
            px_per_m: if extent > 0.0 { inner / extent } else { 1.0 },
            depth_min: lo[2],
            depth_range: hi[2] - lo[2],
        }
    }

    /// Pixel column and row of a projected point.
    fn pixel(&self, p: [f64; 3]) -> (i64, i64) {
        let x = self.centre_px[0] + (p[0] - self.mid[0]) * self.px_per_m;
        let y = self.centre_px[1] - (p[1] - self.mid[1]) * self.px_per_m;
        (x.floor() as i64, y.floor() as i64)
    }

    /// The depth of a projected point above the farthest one (larger: nearer the viewer), and its
    /// shade level (0 the farthest eighth of the depth range).
    fn depth(&self, p: [f64; 3]) -> (f32, u8) {
        let d = p[2] - self.depth_min;
        let t = if self.depth_range > 0.0 { d / self.depth_range } else { 1.0 };
        let level = ((t * SHADES as f64).floor() as usize).min(SHADES - 1);
        (d as f32, level as u8)
    }
}

/// One panel: the clouds in `view`, `lines` over them, a scale bar.
fn draw_panel(
    view: View,
    source: &[[f64; 3]],
    target: &[[f64; 3]],
    lines: &[Line],
    options: &RenderOptions,
) -> Canvas {
    let size = options.panel_px;
    let radius = options.point_radius_px;
    let ends = lines.iter().flat_map(|l| [l.source_m, l.target_m]);
    let frame = Frame::fit(
        source.iter().chain(target).copied().chain(ends).map(|p| view.project(p)),
        size,
        PAD + radius,
    );
    let mut panel = DepthCanvas::new(size, size, BACKGROUND);
    for (points, base) in [(source, SOURCE), (target, TARGET)] {
        for &p in points {
            let q = view.project(p);
            let (x, y) = frame.pixel(q);
            let (depth, level) = frame.depth(q);
            panel.splat(x, y, i64::from(radius), depth, base + level);
        }
    }
    let mut canvas = panel.canvas;
    for l in lines {
        canvas.line(frame.pixel(view.project(l.source_m)), frame.pixel(view.project(l.target_m)), LINE);
    }
    scale_bar(&mut canvas, frame.px_per_m, size);
    canvas
}

/// A bar of a round length (1, 2 or 5 times a power of ten metres) at most a quarter of the panel
/// wide, with its length written above it, in the bottom-left corner.
fn scale_bar(canvas: &mut Canvas, px_per_m: f64, size: u32) {
    let most_m = 0.25 * f64::from(size) / px_per_m;
    if !(most_m.is_finite() && most_m > 0.0) {
        return;
    }
    let mut k = most_m.log10().floor() as i32;
    if 10f64.powi(k) > most_m {
        k -= 1; // log10's rounding just below a power of ten
    }
    let m = [5_u32, 2, 1].into_iter().find(|&m| f64::from(m) * 10f64.powi(k) <= most_m).unwrap_or(1);
    let length_px = (f64::from(m) * 10f64.powi(k) * px_per_m).round() as i64;
    let (x0, y) = (i64::from(PAD), i64::from(size) - i64::from(PAD));
    let bar = |c: &mut Canvas, dy: i64| c.line((x0, y + dy), (x0 + length_px, y + dy), TEXT);
    bar(canvas, 0);
    bar(canvas, -1);
    for x in [x0, x0 + length_px] {
        canvas.line((x, y - 4), (x, y), TEXT);
    }
    let label = length_label(m, k);
    let top = y - 6 - i64::from(text_height(TEXT_SCALE));
    canvas.text(PAD, top.max(0) as u32, &label, TEXT_SCALE, size, TEXT);
}

/// `m x 10^k` metres in words: km, m, cm or mm, without rounding noise.
fn length_label(m: u32, k: i32) -> String {
    let (unit, shift) = match k {
        3.. => ("km", 3),
        0..=2 => ("m", 0),
        -2..=-1 => ("cm", -2),
        _ => ("mm", -3),
    };
    let e = k - shift;
    let value = if e > 9 {
        return format!("{m}e{k} m"); // only a transform that throws the source far away
    } else if e >= 0 {
        (u64::from(m) * 10_u64.pow(e.unsigned_abs())).to_string()
    } else {
        let digits = e.unsigned_abs() as usize;
        format!("0.{}{m}", "0".repeat(digits - 1))
    };
    format!("{value} {unit}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1 m square grid in the plane z = 0, 2 cm apart.
    fn plate() -> PointCloud {
        PointCloud::new(
            (0..2500).map(|i| [(i % 50) as f32 * 0.02, (i / 50) as f32 * 0.02, 0.0]).collect::<Vec<_>>(),
        )
    }

    fn count(p: &Picture, r: Rect, colour_base: u8) -> usize {
        let mut n = 0;
        for y in r.y..r.y + r.height {
            for x in r.x..r.x + r.width {
                let c = p.pixels[(y * p.width_px + x) as usize];
                n += usize::from((colour_base..colour_base + SHADES as u8).contains(&c));
            }
        }
        n
    }

    #[test]
    fn layout_fits_its_panels_and_the_documented_size() {
        let o = RenderOptions::default();
        let l = layout(&o);
        assert_eq!((l.width_px, l.height_px), (1256, 936), "the size RenderOptions documents");
        for row in &l.panels {
            for r in row {
                assert!(r.x + r.width + MARGIN <= l.width_px && r.y + r.height + MARGIN <= l.height_px);
            }
        }
        assert!(l.panels[0][0].y + l.panels[0][0].height < l.panels[1][0].y - LINE_HEIGHT);
        assert!(l.panels[0][0].x + l.panels[0][0].width < l.panels[0][1].x);
    }

    #[test]
    fn the_same_input_gives_the_same_bytes() {
        let target = plate();
        let t = Transform::from_axis_angle([0.3, 0.2, 1.0], 0.4, [0.3, -0.1, 0.05]);
        let source = PointCloud::new(target.points.iter().map(|p| t.inverse().apply(*p)).collect());
        let lines = [Line { source_m: [0.0; 3], target_m: [1.0, 1.0, 0.0] }];
        let o = RenderOptions { title: "a plate".into(), ..RenderOptions::default() };
        let a = render(&source, &target, &t, &lines, &o).unwrap().encode_png().unwrap();
        let b = render(&source, &target, &t, &lines, &o).unwrap().encode_png().unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn points_land_where_the_view_puts_them() {
        // One point each: the source at x = 0, the target at x = 1 m, both at y = z = 0. Top and
        // front views: source left, target right, on one row; side view (y right): one place.
        let source = PointCloud::new(vec![[0.0, 0.0, 0.0]]);
        let target = PointCloud::new(vec![[1.0, 0.0, 0.0]]);
        let o = RenderOptions { point_radius_px: 0, ..RenderOptions::default() };
        let p = render(&source, &target, &Transform::IDENTITY, &[], &o).unwrap();
        let lay = layout(&o);
        let find = |r: Rect, base: u8| -> Vec<(u32, u32)> {
            let mut v = Vec::new();
            for y in r.y..r.y + r.height {
                for x in r.x..r.x + r.width {
                    let c = p.pixels[(y * p.width_px + x) as usize];
                    if (base..base + SHADES as u8).contains(&c) {
                        v.push((x - r.x, y - r.y));
                    }
                }
            }
            v
        };
        let inner = o.panel_px - 2 * PAD;
        for col in [0, 1] {
            let r = lay.panels[0][col];
            let (s, t) = (find(r, SOURCE), find(r, TARGET));
            assert_eq!((s.len(), t.len()), (1, 1), "view {col}");
            assert_eq!(s[0].1, t[0].1, "the same row");
            assert_eq!(t[0].0 - s[0].0, inner, "1 m apart, fitted to the inner width");
        }
        // Side view: the target lies nearer (x larger), so it hides the source.
        let r = lay.panels[0][2];
        assert_eq!((find(r, SOURCE).len(), find(r, TARGET).len()), (0, 1));
    }

    #[test]
    fn alignment_brings_the_colours_together() {
        let target = plate();
        let t = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.5, [0.6, 0.2, 0.0]);
        let source = PointCloud::new(target.points.iter().map(|p| t.inverse().apply(*p)).collect());
        let o = RenderOptions::default();
        let p = render(&source, &target, &t, &[], &o).unwrap();
        let lay = layout(&o);
        // Top view: after alignment the source covers the target's pixels (drawn first, at
        // the same depth: it wins the ties), before, both show.
        let (before, after) = (lay.panels[0][0], lay.panels[1][0]);
        assert!(count(&p, before, SOURCE) > 1000 && count(&p, before, TARGET) > 1000);
        assert!(count(&p, after, TARGET) < count(&p, before, TARGET) / 5);
    }

    #[test]
    fn lines_are_drawn_in_the_upper_row_only() {
        let target = plate();
        let source = PointCloud::new(target.points.iter().map(|p| [p[0] + 2.0, p[1], p[2]]).collect());
        let t = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.0, [-2.0, 0.0, 0.0]);
        let lines: Vec<Line> = (0..500)
            .map(|i| {
                let s = source.points[i * 5];
                let s = [f64::from(s[0]), f64::from(s[1]), f64::from(s[2])];
                Line { source_m: s, target_m: [s[0] - 2.0, s[1], s[2]] }
            })
            .collect();
        let o = RenderOptions { max_lines: 50, ..RenderOptions::default() };
        let p = render(&source, &target, &t, &lines, &o).unwrap();
        let lay = layout(&o);
        let green = |r: Rect| {
            let mut n = 0;
            for y in r.y..r.y + r.height {
                for x in r.x..r.x + r.width {
                    n += usize::from(p.pixels[(y * p.width_px + x) as usize] == LINE);
                }
            }
            n
        };
        assert!(green(lay.panels[0][0]) > 50 * 100, "50 lines over a gap of 1 m");
        assert_eq!(green(lay.panels[1][0]), 0);
        assert_eq!(thin(&lines, 50).len(), 50);
        assert_eq!(thin(&lines, 50)[1], lines[10]);
    }

    #[test]
    fn png_round_trips_and_bad_input_is_refused() {
        let target = plate();
        let p = render(&target, &target, &Transform::IDENTITY, &[], &RenderOptions::default()).unwrap();
        let png = p.encode_png().unwrap();
        let mut decoder = png::Decoder::new(std::io::Cursor::new(png));
        decoder.set_transformations(png::Transformations::EXPAND);
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (p.width_px, p.height_px));
        assert_eq!(&buf[..info.buffer_size()], p.to_rgb().as_slice());

        let o = RenderOptions::default();
        let empty = PointCloud::new(Vec::new());
        assert!(render(&empty, &target, &Transform::IDENTITY, &[], &o).is_err());
        let nan = PointCloud::new(vec![[f32::NAN, 0.0, 0.0]]);
        assert!(render(&target, &nan, &Transform::IDENTITY, &[], &o).is_err());
        let bad_line = [Line { source_m: [f64::INFINITY, 0.0, 0.0], target_m: [0.0; 3] }];
        assert!(render(&target, &target, &Transform::IDENTITY, &bad_line, &o).is_err());
        let small = RenderOptions { panel_px: 10, ..RenderOptions::default() };
        assert!(render(&target, &target, &Transform::IDENTITY, &[], &small).is_err());
        let e = check_png_path(Path::new("out/picture.jpg")).unwrap_err().to_string();
        assert!(e.contains("picture.jpg") && e.contains(".png"), "{e}");
        assert!(check_png_path(Path::new("a/B.PNG")).is_ok());
    }

    #[test]
    fn far_from_zero_clouds_keep_their_shape() {
        // The plate at a northing of 5,000 km: the same picture as at zero.
        let near = plate();
        let far_pts: Vec<[f64; 3]> =
            near.coordinates_m().map(|p| [p[0] + 500_000.0, p[1] + 5_000_000.0, p[2] + 300.0]).collect();
        let far = PointCloud::from_f64(&far_pts, None);
        let o = RenderOptions::default();
        let a = render(&near, &near, &Transform::IDENTITY, &[], &o).unwrap();
        let b = render(&far, &far, &Transform::IDENTITY, &[], &o).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn scale_bar_labels_are_round() {
        assert_eq!(length_label(5, -1), "50 cm");
        assert_eq!(length_label(1, 0), "1 m");
        assert_eq!(length_label(2, 1), "20 m");
        assert_eq!(length_label(5, 3), "5 km");
        assert_eq!(length_label(2, -3), "2 mm");
        assert_eq!(length_label(5, -4), "0.5 mm");
        assert_eq!(length_label(2, 20), "2e20 m");
    }
}
