//! The Lie group SE(3) of rigid transforms: the exponential and logarithm maps and the adjoint,
//! with twists ordered `[omega; v]` (rotation first, then translation, as `Open3D`'s pose
//! graph and its information matrices order them).

use super::Transform;

/// A twist `[omega_x, omega_y, omega_z, v_x, v_y, v_z]`.
pub type Twist = [f64; 6];

fn skew(w: [f64; 3]) -> [[f64; 3]; 3] {
    [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for r in 0..3 {
        for k in 0..3 {
            c[r][k] = a[r][0] * b[0][k] + a[r][1] * b[1][k] + a[r][2] * b[2][k];
        }
    }
    c
}

fn mat_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

/// `I + a K + b K^2` for `K = skew(w)`.
fn series(w: [f64; 3], a: f64, b: f64) -> [[f64; 3]; 3] {
    let k = skew(w);
    let k2 = mat_mul(&k, &k);
    let mut m = [[0.0; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            m[r][c] = f64::from(u8::from(r == c)) + a * k[r][c] + b * k2[r][c];
        }
    }
    m
}

/// The coefficients `(sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3)` of a rotation by `t`,
/// by Taylor series near zero.
fn coefficients(theta: f64) -> (f64, f64, f64) {
    let t2 = theta * theta;
    if theta < 1e-4 {
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / t2, (theta - theta.sin()) / (t2 * theta))
    }
}

/// The exponential map: the transform a twist generates in unit time.
#[must_use]
pub fn exp(xi: &Twist) -> Transform {
    let w = [xi[0], xi[1], xi[2]];
    let v = [xi[3], xi[4], xi[5]];
    let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    let (a, b, c) = coefficients(theta);
    let rotation = series(w, a, b);
    let jac = series(w, b, c);
    Transform { rotation, translation: mat_vec(&jac, v) }
}

/// The logarithm map, the inverse of [`exp`] for rotations below 180 degrees (at 180 degrees,
/// one of the two axes).
#[must_use]
pub fn log(t: &Transform) -> Twist {
    let r = &t.rotation;
    let cos = ((r[0][0] + r[1][1] + r[2][2] - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = cos.acos();
    let w = if theta < 1e-4 {
        // sin t / t -> 1: w = vee(R - R^T) / 2.
        [(r[2][1] - r[1][2]) * 0.5, (r[0][2] - r[2][0]) * 0.5, (r[1][0] - r[0][1]) * 0.5]
    } else if std::f64::consts::PI - theta < 1e-3 {
        // Near 180 degrees R = 2 a a^T - I (+ small antisymmetric part): take the axis from the
        // largest diagonal entry, its sign from the antisymmetric part.
        let d = [r[0][0], r[1][1], r[2][2]];
        let k = if d[0] >= d[1] && d[0] >= d[2] {
            0
        } else if d[1] >= d[2] {
            1
        } else {
            2
        };
        let mut a = [0.0; 3];
        a[k] = ((d[k] + 1.0) * 0.5).max(0.0).sqrt();
        for j in 0..3 {
            if j != k {
                a[j] = (r[j][k] + r[k][j]) / (4.0 * a[k]);
            }
        }
        let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let vee = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
        let sign = if a[0] * vee[0] + a[1] * vee[1] + a[2] * vee[2] < 0.0 { -1.0 } else { 1.0 };
        a.map(|x| sign * theta * x / norm)
    } else {
        let s = theta / (2.0 * theta.sin());
        [(r[2][1] - r[1][2]) * s, (r[0][2] - r[2][0]) * s, (r[1][0] - r[0][1]) * s]
    };
    let theta = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    // V^-1 = I - K / 2 + (1 / t^2) (1 - (t sin t) / (2 (1 - cos t))) K^2.
    let c = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / (theta * theta)
    };
    let v = mat_vec(&series(w, -0.5, c), t.translation);
    [w[0], w[1], w[2], v[0], v[1], v[2]]
}

/// The adjoint of `t`: `log(t exp(xi) t^-1) = adjoint(t) xi`, i.e. `[[R, 0], [[t]x R, R]]`.
#[must_use]
pub fn adjoint(t: &Transform) -> [[f64; 6]; 6] {
    let r = &t.rotation;
    let tr = mat_mul(&skew(t.translation), r);
    let mut a = [[0.0; 6]; 6];
    for i in 0..3 {
        for j in 0..3 {
            a[i][j] = r[i][j];
            a[i + 3][j + 3] = r[i][j];
            a[i + 3][j] = tr[i][j];
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Transform, b: &Transform, tol: f64) -> bool {
        (0..3).all(|r| {
            (0..3).all(|c| (a.rotation[r][c] - b.rotation[r][c]).abs() < tol)
                && (a.translation[r] - b.translation[r]).abs() < tol
        })
    }

    #[test]
    fn exp_inverts_log() {
        for (axis, angle) in [
            ([0.3, -1.0, 0.2], 0.7),
            ([1.0, 0.0, 0.0], 1e-7),
            ([0.0, 0.0, 1.0], 3.1),
            ([1.0, 1.0, 0.0], std::f64::consts::PI - 1e-6),
            ([0.2, 0.1, -0.9], 2.0),
        ] {
            let t = Transform::from_axis_angle(axis, angle, [0.4, -1.2, 2.5]);
            let back = exp(&log(&t));
            assert!(close(&t, &back, 1e-6), "{t:?} -> {back:?}");
        }
    }

    #[test]
    fn adjoint_moves_twists_between_frames() {
        let t = Transform::from_axis_angle([0.1, 0.8, -0.3], 1.1, [0.5, 0.2, -0.7]);
        let xi = [0.01, -0.02, 0.015, 0.03, 0.01, -0.02];
        let lhs = t * exp(&xi) * t.inverse();
        let a = adjoint(&t);
        let mut y = [0.0; 6];
        for i in 0..6 {
            y[i] = (0..6).map(|j| a[i][j] * xi[j]).sum();
        }
        assert!(close(&lhs, &exp(&y), 1e-12));
    }
}
