//! The network's 6-D kNN graph built in Rust (kiddo), for models exported with a `knn_index`
//! input: O(N log N) instead of the in-graph N x N `TopK`.
//!
//! Row i: i itself, then its `k - 1` nearest other correspondences by Euclidean distance of the
//! raw (x, y) rows in metres, nearest first. The network centres each side and divides by tau;
//! neither changes the order of 6-D distances, so the raw rows give the same graph (up to
//! rounding at near ties).

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

/// `k` neighbour indices per row (row-major `N x k`, int64 as ONNX wants), `None` if `k == 0` or
/// `k > rows.len()`.
#[must_use]
pub fn knn_graph(rows: &[[f32; 6]], k: usize) -> Option<Vec<i64>> {
    let n = rows.len();
    let kk = std::num::NonZeroUsize::new(k)?;
    if k > n {
        return None;
    }
    let mut out = vec![0i64; n * k];
    match ImmutableKdTree::<f32, 6>::new_from_slice(rows) {
        Ok(tree) => out.par_chunks_mut(k).enumerate().for_each(|(i, row)| {
            let res = tree.query(&rows[i]).nearest_n::<SquaredEuclidean<f32>>(kk).execute();
            fill_row(i, res.iter().map(|r| r.item as usize), row);
        }),
        // kiddo refuses inputs with very many identical rows: exact brute force instead.
        Err(_) => out.par_chunks_mut(k).enumerate().for_each(|(i, row)| {
            let mut d: Vec<(f32, usize)> = rows
                .iter()
                .enumerate()
                .map(|(j, r)| (r.iter().zip(&rows[i]).map(|(a, b)| (a - b) * (a - b)).sum(), j))
                .collect();
            d.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            d.truncate(k);
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            fill_row(i, d.into_iter().map(|x| x.1), row);
        }),
    }
    Some(out)
}

/// Row i: i first, then the candidates in order without i, cut to the row's length.
fn fill_row(i: usize, candidates: impl Iterator<Item = usize>, row: &mut [i64]) {
    row[0] = i as i64;
    let mut at = 1;
    for j in candidates {
        if at == row.len() {
            break;
        }
        if j != i {
            row[at] = j as i64;
            at += 1;
        }
    }
    // Only with duplicate rows can i be missing from its own k nearest; then the k-th is dropped.
    debug_assert_eq!(at, row.len());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force() {
        let mut s = 12345u64;
        let mut r = || {
            s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((s >> 33) as f32 / (1u64 << 31) as f32) * 4.0 - 2.0
        };
        let rows: Vec<[f32; 6]> = (0..700).map(|_| [r(), r(), r(), r(), r(), r()]).collect();
        let g = knn_graph(&rows, 16).unwrap();
        for i in 0..rows.len() {
            let mut d: Vec<(f32, usize)> = rows
                .iter()
                .enumerate()
                .filter(|&(j, _)| j != i)
                .map(|(j, q)| (q.iter().zip(&rows[i]).map(|(a, b)| (a - b) * (a - b)).sum(), j))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0));
            let want: Vec<i64> =
                std::iter::once(i as i64).chain(d.iter().take(15).map(|x| x.1 as i64)).collect();
            assert_eq!(&g[i * 16..(i + 1) * 16], &want[..], "row {i}");
        }
        assert!(knn_graph(&rows[..10], 16).is_none());
    }
}
