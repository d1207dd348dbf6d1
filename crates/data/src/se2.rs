//! Planar poses `[x, y, yaw]`, defined once: angle wrapping, a pose
//! followed by a body-frame increment, and one pose in another's frame
//! (what a transition stores, and what a k-step rollout adds back up).

use std::f64::consts::PI;

/// `angle` in [-pi, pi).
pub fn wrap_angle(angle: f64) -> f64 {
    (angle + PI).rem_euclid(2.0 * PI) - PI
}

/// `pose` followed by `d`, an increment `[dx, dy, dyaw]` in `pose`'s body frame.
pub fn compose(pose: [f64; 3], d: [f64; 3]) -> [f64; 3] {
    let (s, c) = pose[2].sin_cos();
    [pose[0] + c * d[0] - s * d[1], pose[1] + s * d[0] + c * d[1], wrap_angle(pose[2] + d[2])]
}

/// `b` seen from `a`: the body-frame increment that [`compose`] adds to `a`
/// to reach `b`.
pub fn relative(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let (sin, cos) = a[2].sin_cos();
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    [cos * dx + sin * dy, -sin * dx + cos * dy, wrap_angle(b[2] - a[2])]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_into_one_turn() {
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(wrap_angle(0.25), 0.25);
    }

    #[test]
    fn relative_undoes_compose() {
        let a = [1.0, -2.0, 2.9];
        let d = [0.3, -0.1, 0.6];
        let b = compose(a, d);
        let back = relative(a, b);
        for (x, y) in back.iter().zip(d) {
            assert!((x - y).abs() < 1e-12, "{back:?} != {d:?}");
        }
        // Facing +y, a step forward moves +y in the world.
        let up = compose([0.0, 0.0, PI / 2.0], [1.0, 0.0, 0.0]);
        assert!(up[0].abs() < 1e-12 && (up[1] - 1.0).abs() < 1e-12, "{up:?}");
    }
}
