//! The planner's vehicle models, in `f32`: a kinematic bicycle (Ackermann), a
//! skid-steer (unicycle) base and an omnidirectional base, each with
//! first-order actuator lags and an acceleration limit, as the simulator has.

use crate::error::{config_error, positive, Result};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionKind {
    /// Control: speed and steering angle.
    Ackermann,
    /// Control: speed and yaw rate.
    SkidSteer,
    /// Control: forward speed, yaw rate and sideways speed.
    Omnidirectional,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionModel {
    pub kind: MotionKind,
    /// Ackermann: axle distance (m).
    pub wheelbase_m: f64,
    /// Ackermann: steering limit (rad).
    pub max_steer_rad: f64,
    /// Skid-steer and omnidirectional: yaw-rate limit (rad/s).
    pub max_yaw_rate_rps: f64,
    pub max_speed_mps: f64,
    /// Reversing speed limit (m/s); 0 forbids reversing.
    #[serde(default)]
    pub max_reverse_mps: f64,
    /// Omnidirectional: sideways speed limit (m/s).
    pub max_lateral_mps: f64,
    pub max_accel_mps2: f64,
    pub speed_lag_s: f64,
    pub steer_lag_s: f64,
}

impl MotionModel {
    pub fn validate(&self) -> Result<()> {
        positive("motion.max_speed_mps", self.max_speed_mps)?;
        positive("motion.max_accel_mps2", self.max_accel_mps2)?;
        positive("motion.speed_lag_s", self.speed_lag_s)?;
        positive("motion.steer_lag_s", self.steer_lag_s)?;
        crate::error::non_negative("motion.max_reverse_mps", self.max_reverse_mps)?;
        match self.kind {
            MotionKind::Ackermann => {
                positive("motion.wheelbase_m", self.wheelbase_m)?;
                positive("motion.max_steer_rad", self.max_steer_rad)?;
                if self.max_steer_rad >= 1.5 {
                    return Err(config_error(
                        "motion.max_steer_rad",
                        "must be below 1.5 rad (tan grows without bound)",
                    ));
                }
            }
            MotionKind::SkidSteer | MotionKind::Omnidirectional => {
                positive("motion.max_yaw_rate_rps", self.max_yaw_rate_rps)?
            }
        }
        if self.kind == MotionKind::Omnidirectional {
            positive("motion.max_lateral_mps", self.max_lateral_mps)?;
        }
        Ok(())
    }

    /// Limits of the three control channels: (min, max) of speed, steer (or yaw rate), lateral.
    pub fn control_bounds(&self) -> [[f32; 2]; 3] {
        let steer = match self.kind {
            MotionKind::Ackermann => self.max_steer_rad,
            _ => self.max_yaw_rate_rps,
        } as f32;
        let lateral = if self.kind == MotionKind::Omnidirectional { self.max_lateral_mps as f32 } else { 0.0 };
        [[-self.max_reverse_mps as f32, self.max_speed_mps as f32], [-steer, steer], [-lateral, lateral]]
    }

    /// Advances `state` by `dt` under `u` (clamped to the limits), with the planner's own arithmetic.
    pub fn step(&self, state: &mut PlannerState, u: &Control, dt: f64) {
        let bounds = self.control_bounds();
        let u: Control = std::array::from_fn(|c| u[c].max(bounds[c][0]).min(bounds[c][1]));
        let mut lanes = Lanes::<1>::splat(state);
        StepConstants::new(self, dt as f32).step(&mut lanes, &u);
        *state = lanes.lane(0);
    }

    /// Number of control channels in use.
    pub fn channels(&self) -> usize {
        if self.kind == MotionKind::Omnidirectional {
            3
        } else {
            2
        }
    }
}

/// The planner's state of the vehicle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlannerState {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    /// Forward speed actuator (m/s).
    pub speed: f32,
    /// Steering angle (Ackermann) or yaw-rate actuator.
    pub steer: f32,
    /// Sideways speed actuator (omnidirectional).
    pub lateral: f32,
}

/// One command: speed, steer (angle or yaw rate), lateral speed.
pub type Control = [f32; 3];

/// Rollouts stepped together: the state of `N` samples, one array per variable, so the
/// arithmetic of a step runs on all of them at once (vectorised) and one sample's dependency
/// chain does not stall the next.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Lanes<const N: usize> {
    pub x: [f32; N],
    pub y: [f32; N],
    pub yaw: [f32; N],
    pub speed: [f32; N],
    pub steer: [f32; N],
    pub lateral: [f32; N],
    /// sin and cos of `yaw`.
    pub sn: [f32; N],
    pub cs: [f32; N],
}

impl<const N: usize> Lanes<N> {
    pub(crate) fn splat(s: &PlannerState) -> Lanes<N> {
        let (sn, cs) = s.yaw.sin_cos();
        Lanes {
            x: [s.x; N],
            y: [s.y; N],
            yaw: [s.yaw; N],
            speed: [s.speed; N],
            steer: [s.steer; N],
            lateral: [s.lateral; N],
            sn: [sn; N],
            cs: [cs; N],
        }
    }

    pub(crate) fn lane(&self, l: usize) -> PlannerState {
        PlannerState {
            x: self.x[l],
            y: self.y[l],
            yaw: self.yaw[l],
            speed: self.speed[l],
            steer: self.steer[l],
            lateral: self.lateral[l],
        }
    }
}

/// Precomputed per-step constants of a model, so the rollout's inner loop does no division
/// and no data-dependent branch.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepConstants {
    kind: MotionKind,
    speed_gain: f32,
    steer_gain: f32,
    max_dv: f32,
    inv_wheelbase: f32,
    dt: f32,
    /// The steering limit is within the range of [`tan_series`].
    small_steer: bool,
    /// The largest turn per step is within the range of [`rotate_series`].
    small_turns: bool,
}

impl StepConstants {
    pub(crate) fn new(model: &MotionModel, dt: f32) -> StepConstants {
        let max_turn = match model.kind {
            MotionKind::Ackermann => model.max_speed_mps * model.max_steer_rad.tan() / model.wheelbase_m,
            MotionKind::SkidSteer | MotionKind::Omnidirectional => model.max_yaw_rate_rps,
        } * dt as f64;
        StepConstants {
            kind: model.kind,
            speed_gain: (dt / model.speed_lag_s as f32).min(1.0),
            steer_gain: (dt / model.steer_lag_s as f32).min(1.0),
            max_dv: model.max_accel_mps2 as f32 * dt,
            inv_wheelbase: if model.wheelbase_m > 0.0 { 1.0 / model.wheelbase_m as f32 } else { 0.0 },
            dt,
            small_steer: model.max_steer_rad <= 0.6,
            small_turns: max_turn <= 0.3,
        }
    }

    /// One step of `N` rollouts under their controls `u[channel][lane]`.
    #[inline]
    pub(crate) fn step_lanes<const N: usize>(&self, s: &mut Lanes<N>, u: &[[f32; N]; 3]) {
        let mut yaw_rate = [0.0f32; N];
        for l in 0..N {
            s.speed[l] += ((u[0][l] - s.speed[l]) * self.speed_gain).clamp(-self.max_dv, self.max_dv);
            s.steer[l] += (u[1][l] - s.steer[l]) * self.steer_gain;
        }
        match self.kind {
            MotionKind::Ackermann if self.small_steer => {
                for l in 0..N {
                    yaw_rate[l] = s.speed[l] * tan_series(s.steer[l]) * self.inv_wheelbase;
                }
            }
            MotionKind::Ackermann => {
                for l in 0..N {
                    yaw_rate[l] = s.speed[l] * s.steer[l].tan() * self.inv_wheelbase;
                }
            }
            MotionKind::SkidSteer => yaw_rate = s.steer,
            MotionKind::Omnidirectional => {
                yaw_rate = s.steer;
                for l in 0..N {
                    s.lateral[l] += (u[2][l] - s.lateral[l]) * self.speed_gain;
                }
            }
        }
        for l in 0..N {
            let (sn, cs) = (s.sn[l], s.cs[l]);
            s.x[l] += (cs * s.speed[l] - sn * s.lateral[l]) * self.dt;
            s.y[l] += (sn * s.speed[l] + cs * s.lateral[l]) * self.dt;
            let turn = yaw_rate[l] * self.dt;
            s.yaw[l] += turn;
            if self.small_turns {
                (s.sn[l], s.cs[l]) = rotate_series((sn, cs), turn);
            }
        }
        if !self.small_turns {
            for l in 0..N {
                (s.sn[l], s.cs[l]) = s.yaw[l].sin_cos();
            }
        }
    }

    /// One step of one rollout (the same arithmetic as [`Self::step_lanes`]).
    pub(crate) fn step(&self, s: &mut Lanes<1>, u: &Control) {
        self.step_lanes(s, &[[u[0]], [u[1]], [u[2]]]);
    }
}

/// `tan x` by its Taylor series to x¹¹: within 1e-5 for |x| ≤ 0.6 rad.
#[inline]
pub(crate) fn tan_series(x: f32) -> f32 {
    let x2 = x * x;
    let tail = 62.0 / 2835.0 + x2 * (1382.0 / 155_925.0 + x2 * (21_844.0 / 6_081_075.0));
    x * (1.0 + x2 * (1.0 / 3.0 + x2 * (2.0 / 15.0 + x2 * (17.0 / 315.0 + x2 * tail))))
}

/// `(sin, cos)` of an angle advanced by a small `turn`, without calling `sin_cos`: Taylor terms
/// to the fifth order, within 2e-5 of the exact values for |turn| ≤ 0.3 rad.
#[inline]
pub(crate) fn rotate_series((sn, cs): (f32, f32), turn: f32) -> (f32, f32) {
    let t2 = turn * turn;
    let st = turn * (1.0 - t2 * (1.0 / 6.0) * (1.0 - t2 * (1.0 / 20.0)));
    let ct = 1.0 - t2 * 0.5 * (1.0 - t2 * (1.0 / 12.0));
    (sn * ct + cs * st, cs * ct - sn * st)
}

#[cfg(test)]
mod rotation_tests {
    #[test]
    fn small_rotations_match_sin_cos() {
        let mut trig = (0.3f32.sin(), 0.3f32.cos());
        let mut angle = 0.3f32;
        for k in 0..75 {
            let turn = 0.3 * ((k as f32) * 0.7).sin();
            trig = super::rotate_series(trig, turn);
            angle += turn;
        }
        assert!((trig.0 - angle.sin()).abs() < 2e-4 && (trig.1 - angle.cos()).abs() < 2e-4, "{trig:?} {angle}");
        for x in [-0.6f32, -0.31, 0.0, 0.2, 0.45, 0.6] {
            assert!((super::tan_series(x) - x.tan()).abs() < 1e-5, "tan {x}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn atv() -> MotionModel {
        MotionModel {
            kind: MotionKind::Ackermann,
            wheelbase_m: 2.0,
            max_steer_rad: 0.5,
            max_yaw_rate_rps: 1.5,
            max_speed_mps: 10.0,
            max_reverse_mps: 0.0,
            max_lateral_mps: 0.0,
            max_accel_mps2: 3.0,
            speed_lag_s: 0.5,
            steer_lag_s: 0.2,
        }
    }

    #[test]
    fn bicycle_reaches_the_steady_turn_rate() {
        let k = StepConstants::new(&atv(), 0.01);
        let mut s = Lanes::<1>::splat(&PlannerState::default());
        let mut last_yaw = 0.0;
        for _ in 0..3000 {
            last_yaw = s.yaw[0];
            k.step(&mut s, &[4.0, 0.3, 0.0]);
        }
        // Steady state: yaw rate = v · tan δ / L; the sine and cosine follow the yaw.
        let rate = (s.yaw[0] - last_yaw) / 0.01;
        assert!((rate - 4.0 * 0.3f32.tan() / 2.0).abs() < 1e-3, "{rate}");
        assert!((s.speed[0] - 4.0).abs() < 1e-4);
        assert!((s.sn[0] - s.yaw[0].sin()).abs() < 1e-3 && (s.cs[0] - s.yaw[0].cos()).abs() < 1e-3);
    }

    #[test]
    fn acceleration_is_limited() {
        let k = StepConstants::new(&atv(), 0.1);
        let mut s = Lanes::<1>::splat(&PlannerState::default());
        k.step(&mut s, &[10.0, 0.0, 0.0]);
        assert!((s.speed[0] - 0.3).abs() < 1e-6, "{}", s.speed[0]);
        let mut bad = atv();
        bad.max_steer_rad = 1.6;
        assert!(bad.validate().unwrap_err().to_string().contains("motion.max_steer_rad"));
    }
}
