//! Rigid transforms in f64, named `a_from_b` by the frames they connect.

use serde::{Deserialize, Serialize};

use crate::cloud::Point;

/// A rigid transform `p_a = R * p_b + t`, stored in f64.
///
/// Compose as `a_from_c = a_from_b * b_from_c`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Rotation, row-major, orthonormal with determinant +1.
    pub rotation: [[f64; 3]; 3],
    /// Translation in metres.
    pub translation: [f64; 3],
}

impl Default for Transform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Transform {
    /// The identity transform.
    pub const IDENTITY: Self =
        Self { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };

    /// From a 4x4 homogeneous matrix (row-major); the last row is ignored.
    #[must_use]
    pub fn from_matrix(m: &[[f64; 4]; 4]) -> Self {
        let mut rotation = [[0.0; 3]; 3];
        let mut translation = [0.0; 3];
        for r in 0..3 {
            rotation[r].copy_from_slice(&m[r][..3]);
            translation[r] = m[r][3];
        }
        Self { rotation, translation }
    }

    /// From 16 row-major numbers.
    #[must_use]
    pub fn from_row_major(v: &[f64; 16]) -> Self {
        let mut m = [[0.0; 4]; 4];
        for (r, row) in m.iter_mut().enumerate() {
            row.copy_from_slice(&v[r * 4..r * 4 + 4]);
        }
        Self::from_matrix(&m)
    }

    /// The 4x4 homogeneous matrix, row-major.
    #[must_use]
    pub fn to_matrix(&self) -> [[f64; 4]; 4] {
        let mut m = [[0.0; 4]; 4];
        for r in 0..3 {
            m[r][..3].copy_from_slice(&self.rotation[r]);
            m[r][3] = self.translation[r];
        }
        m[3][3] = 1.0;
        m
    }

    /// The same motion for coordinates measured from `origin_m` (`p' = p - origin_m`):
    /// `Tr(-o) * self * Tr(o)`, the same rotation and the translation `t + R o - o`.
    #[must_use]
    pub fn relative_to(&self, origin_m: [f64; 3]) -> Self {
        self.shifted(origin_m.map(|v| -v))
    }

    /// The inverse of [`Self::relative_to`]: a motion of coordinates measured from `origin_m`,
    /// for the coordinates themselves (`Tr(o) * self * Tr(-o)`).
    #[must_use]
    pub fn from_relative(&self, origin_m: [f64; 3]) -> Self {
        self.shifted(origin_m)
    }

    /// `Tr(o) * self * Tr(-o)`: translation `t + o - R o`.
    fn shifted(&self, o: [f64; 3]) -> Self {
        let r = self.rotation;
        let ro = [0, 1, 2].map(|i| r[i][0] * o[0] + r[i][1] * o[1] + r[i][2] * o[2]);
        Self { rotation: r, translation: [0, 1, 2].map(|i| self.translation[i] + o[i] - ro[i]) }
    }

    /// The inverse transform (`b_from_a` for `a_from_b`).
    #[must_use]
    pub fn inverse(&self) -> Self {
        let r = &self.rotation;
        let mut rt = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                rt[i][j] = r[j][i];
            }
        }
        let t = self.translation;
        let mut ti = [0.0; 3];
        for i in 0..3 {
            ti[i] = -(rt[i][0] * t[0] + rt[i][1] * t[1] + rt[i][2] * t[2]);
        }
        Self { rotation: rt, translation: ti }
    }

    /// Applies the transform to a point given in f64.
    #[inline]
    #[must_use]
    pub fn apply_f64(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    /// Applies the transform to an f32 point.
    #[inline]
    #[must_use]
    pub fn apply(&self, p: Point) -> Point {
        let q = self.apply_f64([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
        [q[0] as f32, q[1] as f32, q[2] as f32]
    }

    /// Rotates a direction (a normal) without translating it.
    #[inline]
    #[must_use]
    pub fn rotate(&self, n: Point) -> Point {
        let r = &self.rotation;
        let n = [f64::from(n[0]), f64::from(n[1]), f64::from(n[2])];
        let mut out = [0.0f32; 3];
        for (i, o) in out.iter_mut().enumerate() {
            *o = (r[i][0] * n[0] + r[i][1] * n[1] + r[i][2] * n[2]) as f32;
        }
        out
    }

    /// The transform as a 3x4 block in f32, for fast inner loops.
    #[must_use]
    pub fn to_f32(&self) -> [[f32; 4]; 3] {
        let mut m = [[0.0f32; 4]; 3];
        for r in 0..3 {
            for c in 0..3 {
                m[r][c] = self.rotation[r][c] as f32;
            }
            m[r][3] = self.translation[r] as f32;
        }
        m
    }

    /// Rotation angle in radians (the geodesic distance from the identity).
    #[must_use]
    pub fn angle_rad(&self) -> f64 {
        let r = &self.rotation;
        let c = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
        c.acos()
    }

    /// Rotation from an axis (any non-zero length) and an angle in radians (Rodrigues).
    #[must_use]
    pub fn from_axis_angle(axis: [f64; 3], angle_rad: f64, translation: [f64; 3]) -> Self {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        if n == 0.0 {
            return Self { rotation: Self::IDENTITY.rotation, translation };
        }
        let (x, y, z) = (axis[0] / n, axis[1] / n, axis[2] / n);
        let (s, c) = angle_rad.sin_cos();
        let v = 1.0 - c;
        let rotation = [
            [c + x * x * v, x * y * v - z * s, x * z * v + y * s],
            [y * x * v + z * s, c + y * y * v, y * z * v - x * s],
            [z * x * v - y * s, z * y * v + x * s, c + z * z * v],
        ];
        Self { rotation, translation }
    }
}

impl std::ops::Mul for Transform {
    type Output = Self;

    /// `a_from_c = a_from_b * b_from_c`.
    fn mul(self, rhs: Self) -> Self {
        let a = &self.rotation;
        let b = &rhs.rotation;
        let mut rotation = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                rotation[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            }
        }
        let translation = self.apply_f64(rhs.translation);
        Self { rotation, translation }
    }
}

/// Squared Euclidean distance between two f32 points.
#[inline]
#[must_use]
pub fn dist2(a: Point, b: Point) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Applies a 3x4 f32 transform (see [`Transform::to_f32`]).
#[inline]
#[must_use]
pub fn apply_f32(m: &[[f32; 4]; 3], p: Point) -> Point {
    [
        m[0][0] * p[0] + m[0][1] * p[1] + m[0][2] * p[2] + m[0][3],
        m[1][0] * p[0] + m[1][1] * p[1] + m[1][2] * p[2] + m[1][3],
        m[2][0] * p[0] + m[2][1] * p[1] + m[2][2] * p[2] + m[2][3],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_composes_to_identity() {
        let t = Transform::from_axis_angle([1.0, 2.0, -0.5], 1.1, [0.3, -2.0, 5.0]);
        let i = t * t.inverse();
        for r in 0..3 {
            for c in 0..3 {
                let e = if r == c { 1.0 } else { 0.0 };
                assert!((i.rotation[r][c] - e).abs() < 1e-12);
            }
            assert!(i.translation[r].abs() < 1e-12);
        }
        assert!((t.angle_rad() - 1.1).abs() < 1e-12);
    }

    #[test]
    fn matrix_round_trip() {
        let t = Transform::from_axis_angle([0.0, 0.0, 1.0], 0.5, [1.0, 2.0, 3.0]);
        assert_eq!(Transform::from_matrix(&t.to_matrix()), t);
    }
}
