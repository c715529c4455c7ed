//! Pairwise spatial compatibility of correspondences (length consistency, as in spectral
//! matching, Leordeanu & Hebert 2005): a rigid motion preserves distances, so two inliers
//! `(x_i, y_i)`, `(x_j, y_j)` satisfy `||x_i - x_j|| = ||y_i - y_j||` up to noise.
//!
//! `c_ij = max(0, 1 - d_ij^2 / sigma^2)` with `d_ij = | ||x_i - x_j|| - ||y_i - y_j|| |`.
//! Stored as structure-of-arrays so the inner loops vectorise.

use rayon::prelude::*;

use crate::cloud::Correspondences;

/// Correspondences as six coordinate arrays, for vectorised pair loops.
#[derive(Debug, Clone)]
pub struct SoaCorrespondences {
    /// Source coordinates.
    pub sx: Vec<f32>,
    /// Source coordinates.
    pub sy: Vec<f32>,
    /// Source coordinates.
    pub sz: Vec<f32>,
    /// Target coordinates.
    pub tx: Vec<f32>,
    /// Target coordinates.
    pub ty: Vec<f32>,
    /// Target coordinates.
    pub tz: Vec<f32>,
}

impl SoaCorrespondences {
    /// Splits the correspondences into coordinate arrays.
    #[must_use]
    pub fn new(c: &Correspondences) -> Self {
        Self {
            sx: c.source.iter().map(|p| p[0]).collect(),
            sy: c.source.iter().map(|p| p[1]).collect(),
            sz: c.source.iter().map(|p| p[2]).collect(),
            tx: c.target.iter().map(|p| p[0]).collect(),
            ty: c.target.iter().map(|p| p[1]).collect(),
            tz: c.target.iter().map(|p| p[2]).collect(),
        }
    }

    /// Number of correspondences.
    #[must_use]
    pub fn len(&self) -> usize {
        self.sx.len()
    }

    /// Whether there are none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.sx.is_empty()
    }

    /// Writes `c_ij` for all `j` into `out` (length `len()`), `inv_sigma2 = 1 / sigma^2`.
    ///
    /// Uses `(a - b)^2 = a^2 + b^2 - 2 sqrt(a^2 b^2)`: one square root per pair instead of two.
    #[inline]
    pub fn row(&self, i: usize, inv_sigma2: f32, out: &mut [f32]) {
        let (px, py, pz) = (self.sx[i], self.sy[i], self.sz[i]);
        let (qx, qy, qz) = (self.tx[i], self.ty[i], self.tz[i]);
        let n = self.len();
        let (sx, sy, sz) = (&self.sx[..n], &self.sy[..n], &self.sz[..n]);
        let (tx, ty, tz) = (&self.tx[..n], &self.ty[..n], &self.tz[..n]);
        for j in 0..n {
            let dx = sx[j] - px;
            let dy = sy[j] - py;
            let dz = sz[j] - pz;
            let ex = tx[j] - qx;
            let ey = ty[j] - qy;
            let ez = tz[j] - qz;
            let a2 = dx * dx + dy * dy + dz * dz;
            let b2 = ex * ex + ey * ey + ez * ez;
            let d2 = (a2 + b2 - 2.0 * (a2 * b2).sqrt()).max(0.0);
            out[j] = (1.0 - d2 * inv_sigma2).max(0.0);
        }
    }

    /// `c_ij` for one pair.
    #[inline]
    #[must_use]
    pub fn pair(&self, i: usize, j: usize, inv_sigma2: f32) -> f32 {
        let dx = self.sx[j] - self.sx[i];
        let dy = self.sy[j] - self.sy[i];
        let dz = self.sz[j] - self.sz[i];
        let ex = self.tx[j] - self.tx[i];
        let ey = self.ty[j] - self.ty[i];
        let ez = self.tz[j] - self.tz[i];
        let a = (dx * dx + dy * dy + dz * dz).sqrt();
        let b = (ex * ex + ey * ey + ez * ez).sqrt();
        let d = a - b;
        (1.0 - d * d * inv_sigma2).max(0.0)
    }

    /// The compatibility degree of every correspondence, `s_i = sum_j c_ij` (j != i): one power
    /// iteration of spectral matching from the uniform vector. Rayon-parallel over rows; each row
    /// is summed in a fixed order, so the result does not depend on the thread count.
    #[must_use]
    pub fn degrees(&self, inv_sigma2: f32) -> Vec<f32> {
        let n = self.len();
        (0..n)
            .into_par_iter()
            .map_init(
                || vec![0.0f32; n],
                |row, i| {
                    self.row(i, inv_sigma2, row);
                    // The diagonal is 1: remove it.
                    row.iter().sum::<f32>() - 1.0
                },
            )
            .collect()
    }
}
