//! The rasteriser: an image of palette indices, square point splats behind a depth buffer,
//! one-pixel lines and bitmap text. Integer pixel arithmetic after one rounding per point, drawn
//! in a fixed order: the same input gives the same pixels on every machine.

use super::font::{ADVANCE, GLYPH_HEIGHT, GLYPH_WIDTH, glyph};

/// A rectangle of pixels: `x`, `y` its top-left corner (y grows downwards).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// Left edge, pixels.
    pub x: u32,
    /// Top edge, pixels.
    pub y: u32,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

impl Rect {
    /// Whether the pixel (`x`, `y`) lies inside.
    #[must_use]
    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x && y >= self.y && x < self.x + self.width && y < self.y + self.height
    }
}

/// An image of palette indices, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Canvas {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl Canvas {
    pub fn new(width: u32, height: u32, background: u8) -> Self {
        Self { width, height, pixels: vec![background; width as usize * height as usize] }
    }

    /// Sets one pixel; outside the canvas, nothing.
    pub fn set(&mut self, x: i64, y: i64, colour: u8) {
        if x >= 0 && y >= 0 && x < i64::from(self.width) && y < i64::from(self.height) {
            self.pixels[y as usize * self.width as usize + x as usize] = colour;
        }
    }

    pub fn fill(&mut self, r: Rect, colour: u8) {
        for y in r.y..r.y + r.height {
            for x in r.x..r.x + r.width {
                self.set(i64::from(x), i64::from(y), colour);
            }
        }
    }

    /// The one-pixel frame just outside `r`.
    pub fn frame(&mut self, r: Rect, colour: u8) {
        let (x0, y0) = (i64::from(r.x) - 1, i64::from(r.y) - 1);
        let (x1, y1) = (i64::from(r.x + r.width), i64::from(r.y + r.height));
        for x in x0..=x1 {
            self.set(x, y0, colour);
            self.set(x, y1, colour);
        }
        for y in y0..=y1 {
            self.set(x0, y, colour);
            self.set(x1, y, colour);
        }
    }

    /// Copies `src` (a canvas of `r`'s size) into `r`.
    pub fn blit(&mut self, src: &Self, r: Rect) {
        for y in 0..src.height.min(r.height) {
            let from = (y * src.width) as usize;
            let to = ((r.y + y) * self.width + r.x) as usize;
            let n = src.width.min(r.width) as usize;
            self.pixels[to..to + n].copy_from_slice(&src.pixels[from..from + n]);
        }
    }

    /// A line from (`x0`, `y0`) to (`x1`, `y1`) inclusive (Bresenham), clipped to the canvas.
    pub fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), colour: u8) {
        // Endpoints far outside would make the walk long: both ends are clamped to a margin
        // around the canvas along the line first.
        let Some(((x0, y0), (x1, y1))) = clip(self.width, self.height, (x0, y0), (x1, y1)) else {
            return;
        };
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            self.set(x, y, colour);
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// `text` with its top-left corner at (`x`, `y`), each font pixel a `scale` x `scale` square;
    /// characters that would pass `max_x` are left out, the last shown one replaced by `~`
    /// when something is cut.
    pub fn text(&mut self, x: u32, y: u32, text: &str, scale: u32, max_x: u32, colour: u8) {
        let advance = ADVANCE * scale;
        let fits = (max_x.saturating_sub(x) + scale) / advance; // the last blank column may overhang
        let chars: Vec<char> = text.chars().collect();
        let cut = chars.len() > fits as usize;
        for (i, &c) in chars.iter().take(fits as usize).enumerate() {
            let c = if cut && i + 1 == fits as usize { '~' } else { c };
            let rows = glyph(c);
            let left = x + i as u32 * advance;
            for (gy, row) in rows.iter().enumerate() {
                for gx in 0..GLYPH_WIDTH {
                    if row >> (GLYPH_WIDTH - 1 - gx) & 1 == 1 {
                        let px = left + gx * scale;
                        let py = y + gy as u32 * scale;
                        self.fill(Rect { x: px, y: py, width: scale, height: scale }, colour);
                    }
                }
            }
        }
    }
}

/// Height of a line of text at `scale`, pixels.
pub(crate) fn text_height(scale: u32) -> u32 {
    GLYPH_HEIGHT * scale
}

/// Width of `n` characters at `scale`, pixels (without the trailing blank column).
pub(crate) fn text_width(n: usize, scale: u32) -> u32 {
    if n == 0 { 0 } else { (n as u32 * ADVANCE - 1) * scale }
}

/// The segment clipped to the rectangle `[0, w) x [0, h)` (Liang-Barsky, then rounded); `None`
/// when it misses it.
fn clip(w: u32, h: u32, (x0, y0): (i64, i64), (x1, y1): (i64, i64)) -> Option<((i64, i64), (i64, i64))> {
    let (fx0, fy0) = (x0 as f64, y0 as f64);
    let (dx, dy) = ((x1 - x0) as f64, (y1 - y0) as f64);
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    let (xmax, ymax) = (f64::from(w) - 1.0, f64::from(h) - 1.0);
    for (p, q) in [(-dx, fx0), (dx, xmax - fx0), (-dy, fy0), (dy, ymax - fy0)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| ((fx0 + t * dx).round() as i64, (fy0 + t * dy).round() as i64);
    Some((at(t0), at(t1)))
}

/// A panel being drawn: its own canvas and a depth buffer (larger depth is nearer the viewer).
pub(crate) struct DepthCanvas {
    pub canvas: Canvas,
    depth: Vec<f32>,
}

impl DepthCanvas {
    pub fn new(width: u32, height: u32, background: u8) -> Self {
        Self {
            canvas: Canvas::new(width, height, background),
            depth: vec![f32::NEG_INFINITY; width as usize * height as usize],
        }
    }

    /// A square splat of side `2 radius + 1` centred on (`x`, `y`): each of its pixels takes
    /// `colour` where `depth` is nearer than what the pixel holds (a tie keeps the earlier point).
    pub fn splat(&mut self, x: i64, y: i64, radius: i64, depth: f32, colour: u8) {
        let (w, h) = (i64::from(self.canvas.width), i64::from(self.canvas.height));
        for py in (y - radius).max(0)..=(y + radius).min(h - 1) {
            for px in (x - radius).max(0)..=(x + radius).min(w - 1) {
                let i = (py * w + px) as usize;
                if depth > self.depth[i] {
                    self.depth[i] = depth;
                    self.canvas.pixels[i] = colour;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(c: &Canvas, colour: u8) -> usize {
        c.pixels.iter().map(|&p| usize::from(p == colour)).sum()
    }

    #[test]
    fn nearer_splats_win_and_ties_keep_the_first() {
        let mut d = DepthCanvas::new(10, 10, 0);
        d.splat(5, 5, 1, 1.0, 1);
        d.splat(5, 5, 1, 0.5, 2); // farther: hidden
        assert_eq!(count(&d.canvas, 1), 9);
        assert_eq!(count(&d.canvas, 2), 0);
        d.splat(6, 5, 1, 1.0, 3); // a tie: the earlier point stays
        assert_eq!(count(&d.canvas, 3), 3);
        d.splat(6, 5, 0, 2.0, 4); // nearer
        assert_eq!(d.canvas.pixels[5 * 10 + 6], 4);
        // Clipped at the edges, no panic.
        d.splat(0, 9, 2, 5.0, 5);
        assert_eq!(count(&d.canvas, 5), 9);
    }

    #[test]
    fn lines_are_continuous_and_clipped() {
        let mut c = Canvas::new(20, 10, 0);
        c.line((0, 0), (19, 9), 1);
        assert_eq!(count(&c, 1), 20, "one pixel per column of a shallow line");
        assert_eq!(c.pixels[0], 1);
        assert_eq!(c.pixels[9 * 20 + 19], 1);
        let mut c = Canvas::new(20, 10, 0);
        c.line((-1_000_000, 5), (1_000_000, 5), 1);
        assert_eq!(count(&c, 1), 20, "a far-reaching line is clipped, not walked");
        c.line((-5, -5), (-1, -9), 2);
        assert_eq!(count(&c, 2), 0);
    }

    #[test]
    fn text_is_cut_to_its_width() {
        let mut c = Canvas::new(60, 10, 0);
        c.text(0, 0, "I", 1, 60, 1);
        assert_eq!(count(&c, 1), 3 + 5 + 3, "the glyph of I: 3 + 5 x 1 + 3 pixels");
        let mut c = Canvas::new(60, 10, 0);
        c.text(0, 0, "IIIIIIIIIIIIIIIIIIII", 1, 30, 1);
        assert!(c.pixels.iter().enumerate().all(|(i, &p)| p == 0 || i % 60 < 30));
    }
}
