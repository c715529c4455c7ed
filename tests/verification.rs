//! `verified` must not be fooled by scenes that support two poses equally: a room that looks the
//! same turned by 180 degrees aligns with full fitness either way, so no answer can be trusted.

use dfc_core::config::Method;
use dfc_core::{Config, Correspondences, PointCloud, Preset, Registrar, Transform};

/// A 6 m x 4 m x 2.5 m room centred on the origin, symmetric under a half turn about the z
/// axis: wavy floor and walls (cosines of even order in x, y), and two identical boxes placed
/// symmetrically. Points on a 2.5 cm grid.
fn symmetric_room() -> Vec<[f32; 3]> {
    let h = 0.025f32;
    let wave = |a: f32, b: f32| 0.04 * (2.1 * a).cos() * (1.7 * b).cos() + 0.03 * (3.3 * a * b).cos();
    let mut pts = Vec::new();
    let steps = |lo: f32, hi: f32| ((hi - lo) / h).round() as i32;
    // Floor z = 0 and ceiling z = 2.5.
    for i in 0..=steps(-3.0, 3.0) {
        for j in 0..=steps(-2.0, 2.0) {
            let (x, y) = (-3.0 + i as f32 * h, -2.0 + j as f32 * h);
            pts.push([x, y, wave(x, y)]);
        }
    }
    // Walls x = +-3 and y = +-2; the half turn maps each wall onto its opposite.
    for k in 0..=steps(0.0, 2.5) {
        let z = k as f32 * h;
        for j in 0..=steps(-2.0, 2.0) {
            let y = -2.0 + j as f32 * h;
            let d = wave(y, z);
            pts.push([3.0 + d, y, z]);
            pts.push([-3.0 - d, -y, z]);
        }
        for i in 0..=steps(-3.0, 3.0) {
            let x = -3.0 + i as f32 * h;
            let d = wave(x, z);
            pts.push([x, 2.0 + d, z]);
            pts.push([-x, -2.0 - d, z]);
        }
    }
    // Two boxes, 0.8 x 0.5 x 0.7 m, at (+-1.5, +-0.8): their tops and sides.
    for sign in [1.0f32, -1.0] {
        let (cx, cy) = (1.5 * sign, 0.8 * sign);
        for i in 0..=steps(0.0, 0.8) {
            for j in 0..=steps(0.0, 0.5) {
                let (u, v) = (-0.4 + i as f32 * h, -0.25 + j as f32 * h);
                pts.push([cx + sign * u, cy + sign * v, 0.7]);
            }
        }
        for k in 0..=steps(0.0, 0.7) {
            let z = k as f32 * h;
            for i in 0..=steps(0.0, 0.8) {
                let u = -0.4 + i as f32 * h;
                pts.push([cx + sign * u, cy + sign * 0.25, z]);
                pts.push([cx + sign * u, cy - sign * 0.25, z]);
            }
            for j in 0..=steps(0.0, 0.5) {
                let v = -0.25 + j as f32 * h;
                pts.push([cx + sign * 0.4, cy + sign * v, z]);
                pts.push([cx - sign * 0.4, cy + sign * v, z]);
            }
        }
    }
    pts
}

fn config(method: Method) -> Config {
    let mut c = Config::preset(Preset::Indoor);
    c.solver.method = method;
    c
}

#[test]
fn a_symmetric_room_is_not_verified() {
    let target = symmetric_room();
    let truth = Transform::from_axis_angle([0.3, -0.2, 1.0], 0.7, [0.4, 1.1, -0.3]);
    let source: Vec<[f32; 3]> = target.iter().map(|p| truth.inverse().apply(*p)).collect();
    for method in [Method::Geometric, Method::Sc2, Method::Ransac] {
        let r = Registrar::new(config(method))
            .unwrap()
            .register(&PointCloud::new(source.clone()), &PointCloud::new(target.clone()))
            .unwrap();
        // Both the truth and the truth turned by a half turn explain every point.
        assert!(r.fitness > 0.5, "{method:?}: fitness {}", r.fitness);
        assert!(
            !r.verified,
            "{method:?}: a symmetric room came back verified ({} inliers, runner-up {})",
            r.num_inliers, r.runner_up_inliers
        );
        assert!(r.reason.as_deref().is_some_and(|w| w.contains("ambiguous")), "{method:?}: {:?}", r.reason);
    }
}

/// `n` correspondences on a room-sized box: `a` follow `first`, `b` follow `second`, the rest
/// pair random points.
fn two_pose_correspondences(
    n: usize,
    a: usize,
    b: usize,
    first: &Transform,
    second: &Transform,
) -> Correspondences {
    let mut state = 12345u64;
    let mut rnd = move || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((state >> 40) as f32) / (1u64 << 24) as f32
    };
    let mut src = Vec::with_capacity(n);
    let mut tgt = Vec::with_capacity(n);
    for i in 0..n {
        let x = [rnd() * 6.0 - 3.0, rnd() * 4.0 - 2.0, rnd() * 2.5];
        let y = if i < a {
            first.apply(x)
        } else if i < a + b {
            second.apply(x)
        } else {
            first.apply([rnd() * 6.0 - 3.0, rnd() * 4.0 - 2.0, rnd() * 2.5])
        };
        src.push(x);
        tgt.push(y);
    }
    Correspondences::from_points(src, tgt).unwrap()
}

#[test]
fn two_equally_supported_poses_are_ambiguous_one_is_not() {
    let truth = Transform::from_axis_angle([0.1, 0.2, 1.0], 0.9, [0.5, -0.4, 0.2]);
    let half_turn = Transform::from_axis_angle([0.0, 0.0, 1.0], std::f64::consts::PI, [0.0, 0.0, 0.0]);
    let twin = truth * half_turn;
    for method in [Method::Geometric, Method::Sc2, Method::Ransac] {
        let registrar = Registrar::new(config(method)).unwrap();
        let one = registrar
            .register_correspondences(two_pose_correspondences(3000, 150, 0, &truth, &twin), 0.1)
            .unwrap();
        assert!(one.verified, "{method:?}: one clear pose: {:?}", one.reason);
        let two = registrar
            .register_correspondences(two_pose_correspondences(3000, 150, 140, &truth, &twin), 0.1)
            .unwrap();
        assert!(!two.verified, "{method:?}: two poses with 150 and 140 inliers came back verified");
        assert!(
            two.reason.as_deref().is_some_and(|w| w.contains("ambiguous")),
            "{method:?}: {:?}",
            two.reason
        );
    }
}

/// RANSAC keeps one hypothesis, so only the second opinion (sc2's hypotheses on the same
/// correspondences) can show it the second pose.
#[test]
fn ransac_sees_the_second_pose_only_through_the_second_opinion() {
    let truth = Transform::from_axis_angle([0.1, 0.2, 1.0], 0.9, [0.5, -0.4, 0.2]);
    let half_turn = Transform::from_axis_angle([0.0, 0.0, 1.0], std::f64::consts::PI, [0.0, 0.0, 0.0]);
    let corr = two_pose_correspondences(3000, 150, 140, &truth, &(truth * half_turn));
    let mut without = config(Method::Ransac);
    without.verify.second_opinion = false;
    let alone = Registrar::new(without).unwrap().register_correspondences(corr.clone(), 0.1).unwrap();
    assert!(alone.verified && alone.runner_up_inliers == 0, "{:?} {}", alone.reason, alone.runner_up_inliers);
    let with = Registrar::new(config(Method::Ransac)).unwrap().register_correspondences(corr, 0.1).unwrap();
    assert!(with.runner_up_inliers >= 130, "runner-up {}", with.runner_up_inliers);
    assert!(!with.verified, "two poses with 150 and 140 inliers came back verified");
}

#[test]
fn the_wide_search_runs_only_when_the_first_answer_is_not_clear() {
    let truth = Transform::from_axis_angle([0.1, 0.2, 1.0], 0.9, [0.5, -0.4, 0.2]);
    let half_turn = Transform::from_axis_angle([0.0, 0.0, 1.0], std::f64::consts::PI, [0.0, 0.0, 0.0]);
    let twin = truth * half_turn;
    let clear = two_pose_correspondences(3000, 150, 0, &truth, &twin);
    let ambiguous = two_pose_correspondences(3000, 150, 140, &truth, &twin);
    let registrar = Registrar::new(config(Method::Sc2)).unwrap();
    let one = registrar.solve_correspondences(&clear, 0.1).unwrap();
    assert!(one.verified && !one.wide_search, "clear: {:?}", one.reason);
    let two = registrar.solve_correspondences(&ambiguous, 0.1).unwrap();
    // The wider search finds the same two poses: still refused.
    assert!(two.wide_search && !two.verified, "ambiguous: {:?}", two.reason);
    let mut off = config(Method::Sc2);
    off.solver.sc2.wide_search = false;
    let first = Registrar::new(off).unwrap().solve_correspondences(&ambiguous, 0.1).unwrap();
    assert!(!first.wide_search && !first.verified, "wide search off: {:?}", first.reason);
    // Other methods never search twice.
    let g =
        Registrar::new(config(Method::Geometric)).unwrap().solve_correspondences(&ambiguous, 0.1).unwrap();
    assert!(!g.wide_search);
}
