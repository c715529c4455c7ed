//! Prints the size of a cloud and an ASCII top view (x right, y up): `inspect FILE.ply [AXES]`.
#![allow(missing_docs, clippy::unwrap_used)]
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let c = dfc_core::io::read_cloud(&args[1]).unwrap();
    let (lo, hi) = c.bounds().unwrap();
    println!("{} points, min {lo:?}, max {hi:?}", c.len());
    let (a, b) = match args.get(2).map(String::as_str) {
        Some("xz") => (0, 2),
        Some("yz") => (1, 2),
        _ => (0, 1),
    };
    let (w, h) = (100usize, 40usize);
    let mut grid = vec![0u32; w * h];
    for p in &c.points {
        let i = (((p[a] - lo[a]) / (hi[a] - lo[a] + 1e-9)) * (w as f32 - 1.0)) as usize;
        let j = (((p[b] - lo[b]) / (hi[b] - lo[b] + 1e-9)) * (h as f32 - 1.0)) as usize;
        grid[(h - 1 - j) * w + i] += 1;
    }
    let max = *grid.iter().max().unwrap() as f32;
    let ramp = b" .:-=+*#%@";
    for r in 0..h {
        let line: String = (0..w)
            .map(|i| {
                let v = grid[r * w + i] as f32;
                if v == 0.0 { ' ' } else { ramp[(1.0 + (v / max).sqrt() * 8.99) as usize] as char }
            })
            .collect();
        println!("{line}");
    }
}
