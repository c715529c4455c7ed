//! A uniform grid for fixed-radius neighbour search: normals' and FPFH's neighbourhoods.
//!
//! With cells as wide as the radius, every point within the radius of a query lies in the 27
//! cells around the query's cell; the points are stored sorted by cell (a counting sort), so a
//! query reads 27 contiguous runs. For the few thousand points of a downsampled cloud and radii of
//! a few voxels this is several times faster than a k-d tree's `k` nearest within a radius, and
//! gives the same neighbours: the same squared distances (computed as kiddo computes them, in
//! f32, `(dx² + dy²) + dz²`), the same radius test, the `k` nearest kept, sorted by distance, ties
//! by index.
//!
//! A cloud whose bounding box would need too many cells for its radius (sparse, huge extents)
//! gets no grid ([`RadiusGrid::new`] returns `None`) and the caller uses the k-d tree.

use crate::cloud::Point;

/// The most cells a grid may have, and the most per point (beyond either, the k-d tree).
const MAX_CELLS: usize = 1 << 24;
const MAX_CELLS_PER_POINT: usize = 64;

thread_local! {
    /// The sort keys of [`RadiusGrid::knn_within`]'s candidates, one buffer per thread.
    static KEYS: std::cell::RefCell<Vec<u64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Points sorted into cells of one fixed radius.
#[derive(Debug, Clone)]
pub struct RadiusGrid {
    radius_m: f32,
    origin: [f64; 3],
    inv_cell: f64,
    dims: [usize; 3],
    /// `starts[c]..starts[c + 1]` are cell `c`'s entries of `xyz` and `ids`.
    starts: Vec<u32>,
    xyz: Vec<Point>,
    ids: Vec<u32>,
}

impl RadiusGrid {
    /// A grid for neighbours within `radius_m` of `points`, or `None` where one cannot help: no
    /// points, a radius that is not positive and finite, or too many cells for the bounding box.
    #[must_use]
    pub fn new(points: &[Point], radius_m: f32) -> Option<Self> {
        if points.is_empty() || !radius_m.is_finite() || radius_m <= 0.0 || points.len() >= u32::MAX as usize
        {
            return None;
        }
        let ((lo, hi), _) = crate::cloud::bounds_of(points);
        // A little wider than the radius, so that rounding in the cell coordinates never puts a
        // point within the radius two cells away.
        let cell = f64::from(radius_m) * 1.001;
        let mut dims = [0usize; 3];
        let mut cells = 1usize;
        for k in 0..3 {
            let extent = f64::from(hi[k]) - f64::from(lo[k]);
            if !extent.is_finite() {
                return None;
            }
            let d = (extent / cell).floor() + 1.0;
            if d > MAX_CELLS as f64 {
                return None;
            }
            dims[k] = d as usize;
            cells = cells.checked_mul(dims[k])?;
        }
        if cells > MAX_CELLS || cells > MAX_CELLS_PER_POINT.saturating_mul(points.len()).max(1 << 16) {
            return None;
        }
        let mut grid = Self {
            radius_m,
            origin: lo.map(f64::from),
            inv_cell: 1.0 / cell,
            dims,
            starts: vec![0; cells + 1],
            xyz: vec![[0.0; 3]; points.len()],
            ids: vec![0; points.len()],
        };
        let cell_of: Vec<usize> = points.iter().map(|p| grid.cell_index(grid.cell_coords(p))).collect();
        for &c in &cell_of {
            grid.starts[c + 1] += 1;
        }
        for c in 0..cells {
            grid.starts[c + 1] += grid.starts[c];
        }
        let mut next: Vec<u32> = grid.starts[..cells].to_vec();
        for (i, (&c, p)) in cell_of.iter().zip(points).enumerate() {
            let slot = next[c] as usize;
            next[c] += 1;
            grid.xyz[slot] = *p;
            grid.ids[slot] = i as u32;
        }
        Some(grid)
    }

    /// The radius the grid was built for, metres.
    #[must_use]
    pub fn radius_m(&self) -> f32 {
        self.radius_m
    }

    /// Cell coordinates of `p` (in f64, so that they are exact to far below a cell), clamped to
    /// the grid: a query outside it scans the border cells, a superset of its neighbours' cells.
    fn cell_coords(&self, p: &Point) -> [usize; 3] {
        std::array::from_fn(|k| {
            // Truncation, not `floor` (a library call on baseline x86-64): the same from 0 up, and
            // below 0 both come to cell 0 after the clamp.
            let c = (f64::from(p[k]) - self.origin[k]) * self.inv_cell;
            // `as` saturates (NaN to 0), then the clamp.
            (c as i64).clamp(0, self.dims[k] as i64 - 1) as usize
        })
    }

    fn cell_index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }

    /// The nearest of the points in the cells around `q` as `(index, squared distance)`, ties
    /// by index; `None` if those cells are empty. Whenever some point lies within the grid's
    /// radius of `q`, this is the nearest point of all (every such point is in those cells, and
    /// the squared distances are kiddo's); else it may be a farther point, or none.
    #[must_use]
    pub fn nearest_candidate(&self, q: &Point) -> Option<(u32, f32)> {
        // Distance, then index, as one integer (as in `knn_within`; a `NaN` distance orders
        // after every number): the minimum without a branch per candidate.
        let mut best = u64::MAX;
        for run in self.runs_around(q) {
            for (p, &id) in self.xyz[run.clone()].iter().zip(&self.ids[run]) {
                let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
                let d2 = (dx * dx + dy * dy) + dz * dz;
                best = best.min((u64::from(d2.to_bits()) << 32) | u64::from(id));
            }
        }
        (best != u64::MAX).then(|| (best as u32, f32::from_bits((best >> 32) as u32)))
    }

    /// The entries of the 27 cells around `q`'s cell (fewer at the grid's border) as nine
    /// ranges of `xyz` and `ids`: cells `x - 1..=x + 1` of one row are contiguous.
    fn runs_around(&self, q: &Point) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let c = self.cell_coords(q);
        let range = move |axis: usize| c[axis].saturating_sub(1)..=(c[axis] + 1).min(self.dims[axis] - 1);
        let (x0, x1) = (c[0].saturating_sub(1), (c[0] + 1).min(self.dims[0] - 1));
        range(2).flat_map(move |z| {
            range(1).map(move |y| {
                let row = (z * self.dims[1] + y) * self.dims[0];
                self.starts[row + x0] as usize..self.starts[row + x1 + 1] as usize
            })
        })
    }

    /// Up to `k` nearest points within the grid's radius of `q`, sorted by squared distance (ties
    /// by index), into `out` as `(index, squared distance)` after clearing it.
    pub fn knn_within(&self, q: &Point, k: usize, out: &mut Vec<(u32, f32)>) {
        out.clear();
        if k == 0 {
            return;
        }
        let r2 = self.radius_m * self.radius_m;
        for run in self.runs_around(q) {
            // Every candidate is written, and kept by advancing past it: no branch to
            // mispredict on the radius test.
            let kept = out.len();
            out.resize(kept + run.len(), (0, 0.0));
            let slots = &mut out[kept..];
            let mut m = 0;
            for (p, &id) in self.xyz[run.clone()].iter().zip(&self.ids[run]) {
                let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
                let d2 = (dx * dx + dy * dy) + dz * dz;
                slots[m] = (id, d2);
                m += usize::from(d2 <= r2);
            }
            out.truncate(kept + m);
        }
        // Distance, then index, as one integer: the squared distances that pass the radius test
        // are non-negative (`+0.0` at least), where the bits of an f32 order as its values.
        // Sorted as plain integers (the standard library's sorts are fastest on primitives), in
        // a buffer each thread keeps: no allocation per query.
        KEYS.with_borrow_mut(|keys| {
            keys.clear();
            keys.extend(out.iter().map(|&(id, d2)| (u64::from(d2.to_bits()) << 32) | u64::from(id)));
            if keys.len() > k {
                keys.select_nth_unstable(k - 1);
                keys.truncate(k);
            }
            keys.sort_unstable();
            out.clear();
            out.extend(keys.iter().map(|&key| (key as u32, f32::from_bits((key >> 32) as u32))));
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[Point], q: &Point, k: usize, r: f32) -> Vec<(u32, f32)> {
        let mut all: Vec<(u32, f32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let (dx, dy, dz) = (q[0] - p[0], q[1] - p[1], q[2] - p[2]);
                (i as u32, (dx * dx + dy * dy) + dz * dz)
            })
            .filter(|(_, d)| *d <= r * r)
            .collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        all.truncate(k);
        all
    }

    proptest! {
        #[test]
        fn neighbours_are_the_definition(
            pts in prop::collection::vec(prop::array::uniform3(-3.0f32..3.0), 1..400),
            q in prop::array::uniform3(-4.0f32..4.0),
            k in 1usize..60,
            r in 0.2f32..2.0,
            on_a_point in any::<bool>(),
        ) {
            let grid = RadiusGrid::new(&pts, r).expect("a 6 m box at 0.2 m or more fits");
            let q = if on_a_point { pts[0] } else { q };
            let mut got = Vec::new();
            grid.knn_within(&q, k, &mut got);
            prop_assert_eq!(got, brute(&pts, &q, k, r));
        }

        #[test]
        fn nearest_candidate_is_the_nearest_within_the_radius(
            pts in prop::collection::vec(prop::array::uniform3(-3.0f32..3.0), 1..400),
            q in prop::array::uniform3(-4.0f32..4.0),
            r in 0.2f32..2.0,
            on_a_point in any::<bool>(),
        ) {
            let grid = RadiusGrid::new(&pts, r).expect("a 6 m box at 0.2 m or more fits");
            let q = if on_a_point { pts[pts.len() / 2] } else { q };
            let want = brute(&pts, &q, 1, r).first().copied();
            let got = grid.nearest_candidate(&q).filter(|&(_, d2)| d2 <= r * r);
            prop_assert_eq!(got, want);
            if let Some((i, d2)) = grid.nearest_candidate(&q) {
                let (dx, dy, dz) = (q[0] - pts[i as usize][0], q[1] - pts[i as usize][1], q[2] - pts[i as usize][2]);
                prop_assert_eq!(d2, (dx * dx + dy * dy) + dz * dz);
            }
        }

        #[test]
        fn grid_points_tie_by_index(n in 1usize..6, k in 1usize..40) {
            // Integer lattice: many equal distances.
            let pts: Vec<Point> = (0..n * n * n)
                .map(|i| [(i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32])
                .collect();
            let grid = RadiusGrid::new(&pts, 1.5).unwrap();
            let mut got = Vec::new();
            for q in &pts {
                grid.knn_within(q, k, &mut got);
                prop_assert_eq!(&got, &brute(&pts, q, k, 1.5));
            }
        }
    }

    #[test]
    fn refuses_what_it_cannot_hold() {
        assert!(RadiusGrid::new(&[], 1.0).is_none());
        assert!(RadiusGrid::new(&[[0.0; 3]], 0.0).is_none());
        assert!(RadiusGrid::new(&[[0.0; 3]], f32::NAN).is_none());
        // Two points 1000 km apart at a 1 cm radius: far too many cells.
        assert!(RadiusGrid::new(&[[0.0; 3], [1e6, 1e6, 1e6]], 0.01).is_none());
        assert!(RadiusGrid::new(&[[0.0; 3], [f32::MAX, 0.0, f32::MIN]], 1.0).is_none());
    }
}
