//! An analytic skid-steer vehicle whose traction is friction-limited.
//!
//! Body-frame velocities (vx, vy, wz) chase the command (v, w) through
//! first-order motor responses; the ground can only supply `mu g` of
//! longitudinal and lateral acceleration and a yaw acceleration
//! proportional to it, so on ice the same command yields slow speed-up,
//! long braking, weak turning and lateral drift. Integrated with RK4 in
//! substeps; the pose follows from the body velocities.

use serde::{Deserialize, Serialize};

const G: f64 = 9.81;

/// Parameters of [`SkidSteer`]; the default is roughly a Clearpath Jackal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SkidParams {
    /// Motor time constants (s) for speed and yaw rate.
    pub tau_v: f64,
    /// Yaw-rate motor time constant (s).
    pub tau_w: f64,
    /// Yaw acceleration available per unit of friction (rad/s^2 per mu):
    /// skid-steer turning needs the wheels to slide sideways.
    pub yaw_authority: f64,
    /// Lateral damping rate (1/s per mu) of sideways slip.
    pub lateral_damping: f64,
    /// Command limits.
    pub max_speed: f64,
    /// Largest yaw-rate command (rad/s); larger ones are clamped.
    pub max_yaw_rate: f64,
    /// Integration substep (s).
    pub substep: f64,
}

impl Default for SkidParams {
    /// Roughly a Clearpath Jackal.
    fn default() -> Self {
        SkidParams {
            tau_v: 0.25,
            tau_w: 0.15,
            yaw_authority: 12.0,
            lateral_damping: 8.0,
            max_speed: 2.0,
            max_yaw_rate: 2.0,
            substep: 0.005,
        }
    }
}

/// World pose and body-frame velocity.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Position along the world x axis (m).
    pub x: f64,
    /// Position along the world y axis (m).
    pub y: f64,
    /// Heading (rad), counter-clockwise from the world x axis;
    /// [`SkidSteer::step`] wraps it to `[-pi, pi)`.
    pub yaw: f64,
    /// Forward velocity (m/s) in the body frame.
    pub vx: f64,
    /// Lateral velocity (m/s) in the body frame, positive to the left: the
    /// sideways slip.
    pub vy: f64,
    /// Yaw rate (rad/s), counter-clockwise positive.
    pub wz: f64,
}

/// The analytic skid-steer plant: advances a [`VehicleState`] with a command
/// (v, w) held and the friction coefficient under the robot.
#[derive(Clone, Debug, PartialEq)]
pub struct SkidSteer {
    /// The vehicle's time constants, authority and limits.
    pub params: SkidParams,
}

fn clamp_abs(v: f64, limit: f64) -> f64 {
    v.clamp(-limit, limit)
}

impl SkidSteer {
    /// A plant with `params`.
    pub fn new(params: SkidParams) -> Self {
        SkidSteer { params }
    }

    /// The command as the wheels apply it (limits enforced).
    pub fn applied(&self, v: f64, w: f64) -> (f64, f64) {
        let p = &self.params;
        let v = if v.is_finite() { clamp_abs(v, p.max_speed) } else { 0.0 };
        let w = if w.is_finite() { clamp_abs(w, p.max_yaw_rate) } else { 0.0 };
        (v, w)
    }

    fn derivative(&self, s: &[f64; 6], v: f64, w: f64, mu: f64) -> [f64; 6] {
        let p = &self.params;
        let [_, _, yaw, vx, vy, wz] = *s;
        let traction = mu * G;
        let ax = clamp_abs((v - vx) / p.tau_v, traction);
        let ay = clamp_abs(-p.lateral_damping * mu * vy, traction);
        let aw = clamp_abs((w - wz) / p.tau_w, p.yaw_authority * mu);
        let (sin, cos) = yaw.sin_cos();
        // Body-frame acceleration: a - w x v.
        [vx * cos - vy * sin, vx * sin + vy * cos, wz, ax + wz * vy, ay - wz * vx, aw]
    }

    /// Advances `state` by `dt` with command (v, w) held and friction `mu`.
    pub fn step(&self, state: &VehicleState, v: f64, w: f64, mu: f64, dt: f64) -> VehicleState {
        let (v, w) = self.applied(v, w);
        let mut s = [state.x, state.y, state.yaw, state.vx, state.vy, state.wz];
        let steps = (dt / self.params.substep).ceil().max(1.0) as usize;
        let h = dt / steps as f64;
        for _ in 0..steps {
            let k1 = self.derivative(&s, v, w, mu);
            let k2 = self.derivative(&add(&s, &k1, h / 2.0), v, w, mu);
            let k3 = self.derivative(&add(&s, &k2, h / 2.0), v, w, mu);
            let k4 = self.derivative(&add(&s, &k3, h), v, w, mu);
            for i in 0..6 {
                s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        let yaw = (s[2] + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
        VehicleState { x: s[0], y: s[1], yaw, vx: s[3], vy: s[4], wz: s[5] }
    }
}

fn add(s: &[f64; 6], d: &[f64; 6], h: f64) -> [f64; 6] {
    std::array::from_fn(|i| s[i] + h * d[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drive(mu: f64, v: f64, w: f64, seconds: f64) -> VehicleState {
        let plant = SkidSteer::new(SkidParams::default());
        let mut s = VehicleState::default();
        for _ in 0..(seconds / 0.1) as usize {
            s = plant.step(&s, v, w, mu, 0.1);
        }
        s
    }

    #[test]
    fn grass_reaches_the_command_and_ice_lags() {
        let grass = drive(0.9, 1.0, 0.0, 1.0);
        let ice = drive(0.08, 1.0, 0.0, 1.0);
        assert!((grass.vx - 1.0).abs() < 0.05, "grass vx {}", grass.vx);
        // mu g = 0.78 m/s^2 on ice: after 1 s at most ~0.78 m/s.
        assert!(ice.vx < 0.8 && ice.vx > 0.5, "ice vx {}", ice.vx);
        assert!(ice.x < grass.x);
    }

    #[test]
    fn turning_on_ice_is_weaker() {
        let grass = drive(0.9, 0.5, 1.0, 0.5);
        let ice = drive(0.08, 0.5, 1.0, 0.5);
        assert!(grass.wz > 0.9, "grass wz {}", grass.wz);
        assert!(ice.wz < 0.6, "ice wz {}", ice.wz);
    }

    #[test]
    fn non_finite_commands_stop_the_motors() {
        let plant = SkidSteer::new(SkidParams::default());
        assert_eq!(plant.applied(f64::NAN, f64::INFINITY), (0.0, 0.0));
        assert_eq!(plant.applied(5.0, -5.0), (2.0, -2.0));
    }
}
