//! Eigen-decomposition of symmetric 3x3 matrices (cyclic Jacobi, f64).
//!
//! Normals and degeneracy checks need thousands of tiny decompositions; a dedicated 3x3 Jacobi is
//! both exact to machine precision and an order of magnitude faster than a general solver.

/// Eigenvalues in ascending order and the matching unit eigenvectors (`vectors[k]` belongs to
/// `values[k]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SymEigen3 {
    /// Eigenvalues, ascending.
    pub values: [f64; 3],
    /// Unit eigenvectors, one per eigenvalue.
    pub vectors: [[f64; 3]; 3],
}

/// Decomposes the symmetric matrix `a` (only its upper triangle is read).
#[must_use]
pub fn sym_eigen3(a: &[[f64; 3]; 3]) -> SymEigen3 {
    let mut m = [[a[0][0], a[0][1], a[0][2]], [a[0][1], a[1][1], a[1][2]], [a[0][2], a[1][2], a[2][2]]];
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let scale = m.iter().flatten().fold(0.0f64, |s, x| s.max(x.abs()));
    if scale > 0.0 {
        for _sweep in 0..32 {
            let off = m[0][1].abs() + m[0][2].abs() + m[1][2].abs();
            if off <= scale * 1e-15 {
                break;
            }
            for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
                if m[p][q].abs() <= scale * 1e-300 {
                    continue;
                }
                let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                // m <- J^T m J, with J the rotation in the (p, q) plane.
                for k in 0..3 {
                    let mkp = m[k][p];
                    let mkq = m[k][q];
                    m[k][p] = c * mkp - s * mkq;
                    m[k][q] = s * mkp + c * mkq;
                }
                for k in 0..3 {
                    let mpk = m[p][k];
                    let mqk = m[q][k];
                    m[p][k] = c * mpk - s * mqk;
                    m[q][k] = s * mpk + c * mqk;
                }
                for row in &mut v {
                    let vp = row[p];
                    let vq = row[q];
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| m[i][i].total_cmp(&m[j][j]));
    let values = order.map(|k| m[k][k]);
    let vectors = order.map(|k| [v[0][k], v[1][k], v[2][k]]);
    SymEigen3 { values, vectors }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconstructs_matrix() {
        let a = [[4.0, 1.0, -2.0], [1.0, 3.0, 0.5], [-2.0, 0.5, 1.0]];
        let e = sym_eigen3(&a);
        assert!(e.values[0] <= e.values[1] && e.values[1] <= e.values[2]);
        for i in 0..3 {
            for j in 0..3 {
                let mut s = 0.0;
                for k in 0..3 {
                    s += e.values[k] * e.vectors[k][i] * e.vectors[k][j];
                }
                assert!((s - a[i][j]).abs() < 1e-12, "{i}{j}: {s} vs {}", a[i][j]);
            }
        }
    }

    #[test]
    fn diagonal_and_zero() {
        let e = sym_eigen3(&[[0.0; 3]; 3]);
        assert_eq!(e.values, [0.0; 3]);
        let e = sym_eigen3(&[[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        assert_eq!(e.values, [1.0, 2.0, 3.0]);
        assert_eq!(e.vectors[0], [0.0, 1.0, 0.0]);
    }
}
