//! `dfc register --render` and `dfc eval --render-dir`: the pictures' size, that alignment shows
//! in them, and their errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use dfc_core::render::{Rect, RenderOptions, image_size, layout};

fn dfc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dfc")).args(args).output().unwrap()
}

fn data(rel: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(rel).display().to_string()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A PNG file as (width, height, RGB bytes).
fn decode(path: &Path) -> (u32, u32, Vec<u8>) {
    let mut decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// What a pixel shows, by hue: the source is amber (red above blue), the target blue (blue above
/// red and green) at every depth shade; the rest (background, frames, text, green lines) neither.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Px {
    Source,
    Target,
    Other,
}

fn classify(rgb: &[u8]) -> Px {
    let (r, g, b) = (i32::from(rgb[0]), i32::from(rgb[1]), i32::from(rgb[2]));
    if r > b + 60 && r > g {
        Px::Source
    } else if b > r + 60 && b > g {
        Px::Target
    } else {
        Px::Other
    }
}

/// Per panel: source pixels, target pixels, and the overlap: of the 4 x 4 pixel cells that show
/// either cloud, the fraction that show both.
#[derive(Debug)]
struct PanelStats {
    source_px: usize,
    target_px: usize,
    overlap: f64,
}

fn panel_stats(width: u32, rgb: &[u8], r: Rect) -> PanelStats {
    const CELL: u32 = 4;
    let (cols, rows) = (r.width.div_ceil(CELL), r.height.div_ceil(CELL));
    let mut cells = vec![(false, false); (cols * rows) as usize];
    let (mut source_px, mut target_px) = (0, 0);
    for y in r.y..r.y + r.height {
        for x in r.x..r.x + r.width {
            let i = ((y * width + x) * 3) as usize;
            let cell = &mut cells[((y - r.y) / CELL * cols + (x - r.x) / CELL) as usize];
            match classify(&rgb[i..i + 3]) {
                Px::Source => (source_px, cell.0) = (source_px + 1, true),
                Px::Target => (target_px, cell.1) = (target_px + 1, true),
                Px::Other => {}
            }
        }
    }
    let either = cells.iter().filter(|c| c.0 || c.1).count();
    let both = cells.iter().filter(|c| c.0 && c.1).count();
    PanelStats { source_px, target_px, overlap: both as f64 / either.max(1) as f64 }
}

#[test]
fn register_render_shows_the_demo_pair_aligned() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo.png");
    let (s, t, gt) = (data("demo/cloud_bin_1.ply"), data("demo/cloud_bin_0.ply"), data("demo/gt.txt"));
    let o = dfc(&["register", &s, &t, "--preset", "indoor", "--gt", &gt, "--render", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (width, height, rgb) = decode(&out);
    let options = RenderOptions::default();
    assert_eq!((width, height), image_size(&options));
    assert_eq!((width, height), (1256, 936), "the size RenderOptions documents");

    let lay = layout(&options);
    for (col, view) in ["top", "front", "side"].iter().enumerate() {
        let before = panel_stats(width, &rgb, lay.panels[0][col]);
        let after = panel_stats(width, &rgb, lay.panels[1][col]);
        eprintln!("{view}: before {before:?}, after {after:?}");
        for s in [&before, &after] {
            assert!(s.source_px > 5000 && s.target_px > 5000, "{view}: both clouds show: {s:?}");
        }
        // The demo pair is 4.4 degrees and 17 cm apart: after alignment the two surfaces
        // coincide and their colours interleave over much of the overlap (measured: 1.8 to 2.2
        // times as many mixed cells as before, in each view).
        assert!(
            after.overlap > 1.5 * before.overlap && after.overlap > before.overlap + 0.15,
            "{view}: the clouds overlap more after alignment: before {before:?}, after {after:?}"
        );
    }
    // The inlier correspondences: green lines in the upper row, none in the lower.
    let green = |r: Rect| {
        let mut n = 0;
        for y in r.y..r.y + r.height {
            for x in r.x..r.x + r.width {
                let i = ((y * width + x) * 3) as usize;
                let (r, g, b) = (i32::from(rgb[i]), i32::from(rgb[i + 1]), i32::from(rgb[i + 2]));
                n += usize::from(g > r + 60 && g > b + 60);
            }
        }
        n
    };
    assert!(green(lay.panels[0][0]) > 500, "lines in the upper row");
    assert_eq!(green(lay.panels[1][0]), 0, "no lines in the lower row");

    // The same bytes again, whatever the thread count.
    let again = dir.path().join("again.png");
    let o = dfc(&[
        "register",
        &s,
        &t,
        "--preset",
        "indoor",
        "--gt",
        &gt,
        "--threads",
        "1",
        "--render",
        again.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&again).unwrap(), "the picture is deterministic");
}

#[test]
fn render_paths_that_cannot_be_written_exit_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let (s, t) = (data("demo/cloud_bin_1.ply"), data("demo/cloud_bin_0.ply"));
    let jpg = dir.path().join("result.jpg");
    let o = dfc(&["register", &s, &t, "--render", jpg.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("result.jpg") && stderr(&o).contains(".png"), "{}", stderr(&o));
    assert!(!jpg.exists());
    let missing = dir.path().join("no/such/folder/result.png");
    let o = dfc(&["register", &s, &t, "--preset", "indoor", "--render", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("result.png") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
}

#[test]
fn eval_render_dir_writes_one_picture_per_pair_and_method() {
    let dir = tempfile::tempdir().unwrap();
    let pictures = dir.path().join("pictures");
    let o = dfc(&[
        "eval",
        &data("demo/pairs.tsv"),
        "--methods",
        "geometric,ransac",
        "--render-dir",
        pictures.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(&pictures)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into())
        .collect();
    names.sort();
    assert_eq!(names, ["redkitchen_0_1_geometric.png", "redkitchen_0_1_ransac.png"]);
    for n in &names {
        let (w, h, _) = decode(&pictures.join(n));
        assert_eq!((w, h), image_size(&RenderOptions::default()));
    }
    // A folder that cannot be made: exit 2 naming it, before any pair runs.
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let o = dfc(&["eval", &data("demo/pairs.tsv"), "--render-dir", file.join("sub").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("a_file"), "{}", stderr(&o));
}

/// The command of the README's picture, from the repository root, `docs/demo_pair.png` its output.
const README_COMMAND: &str = "dfc register tests/data/demo/cloud_bin_1.ply tests/data/demo/cloud_bin_0.ply --preset indoor --gt tests/data/demo/gt.txt --render docs/demo_pair.png";

#[test]
fn the_readme_picture_is_what_its_command_draws() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(readme.contains("![") && readme.contains("(docs/demo_pair.png)"), "the README shows the picture");
    assert!(readme.contains(README_COMMAND), "the README gives the command next to the picture");
    let committed = root.join("docs/demo_pair.png");
    let bytes = std::fs::metadata(&committed).unwrap().len();
    assert!(bytes < 300_000, "docs/demo_pair.png is {bytes} bytes: keep the README picture small");

    // The command again (the arguments after `dfc`, the output in a temporary folder).
    let dir = tempfile::tempdir().unwrap();
    let fresh = dir.path().join("demo_pair.png");
    let mut args: Vec<String> = README_COMMAND.split(' ').skip(1).map(String::from).collect();
    for a in &mut args {
        if a.starts_with("tests/") {
            *a = root.join(&*a).display().to_string();
        } else if a == "docs/demo_pair.png" {
            *a = fresh.display().to_string();
        }
    }
    let o = dfc(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (w, h, committed_rgb) = decode(&committed);
    let (fw, fh, fresh_rgb) = decode(&fresh);
    assert_eq!((w, h), (fw, fh));
    assert_eq!((w, h), image_size(&RenderOptions::default()));
    // The same picture (bytes on this machine; a few pixels allowed where another CPU's libm
    // moves a point across a pixel edge).
    let differ = committed_rgb.chunks_exact(3).zip(fresh_rgb.chunks_exact(3)).filter(|(a, b)| a != b).count();
    assert!(
        differ * 1000 < (w * h) as usize,
        "{differ} pixels differ: regenerate docs/demo_pair.png with its command"
    );

    // What the picture is for: the clouds overlap more after alignment than before, in each view.
    let lay = layout(&RenderOptions::default());
    for (col, view) in ["top", "front", "side"].iter().enumerate() {
        let before = panel_stats(w, &committed_rgb, lay.panels[0][col]);
        let after = panel_stats(w, &committed_rgb, lay.panels[1][col]);
        assert!(after.overlap > 1.5 * before.overlap, "{view}: before {before:?}, after {after:?}");
    }
}
