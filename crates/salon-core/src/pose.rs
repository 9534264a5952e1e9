//! Robot poses over time: a bounded history with interpolation, so that a
//! roughness window is paired with the cells the tyres were on *during* that
//! window (the reference pairs the latest value with the current cells).

use crate::error::{CoreError, Result};

/// Unit quaternion `[w, x, y, z]` rotating body vectors into the world.
pub type Quaternion = [f64; 4];

pub fn quaternion_from_yaw(yaw: f64) -> Quaternion {
    [(0.5 * yaw).cos(), 0.0, 0.0, (0.5 * yaw).sin()]
}

pub fn rotate(q: &Quaternion, v: [f64; 3]) -> [f64; 3] {
    let [w, x, y, z] = *q;
    // v' = v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)
    let u = [x, y, z];
    let cross =
        |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let t = cross(u, v);
    let t = [2.0 * t[0], 2.0 * t[1], 2.0 * t[2]];
    let c = cross(u, t);
    [v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2]]
}

pub fn yaw_of(q: &Quaternion) -> f64 {
    let [w, x, y, z] = *q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn normalise(q: Quaternion) -> Quaternion {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// Normalised linear interpolation along the shorter arc (accurate for the
/// small rotations between consecutive odometry messages).
fn nlerp(a: &Quaternion, b: &Quaternion, t: f64) -> Quaternion {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    let sign = if dot < 0.0 { -1.0 } else { 1.0 };
    normalise([
        a[0] + t * (sign * b[0] - a[0]),
        a[1] + t * (sign * b[1] - a[1]),
        a[2] + t * (sign * b[2] - a[2]),
        a[3] + t * (sign * b[3] - a[3]),
    ])
}

/// One odometry sample: `world_from_robot` and the body-frame twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    pub stamp_ns: i64,
    pub position_m: [f64; 3],
    pub orientation: Quaternion,
    /// Linear velocity in the robot frame (m/s), as in nav_msgs/Odometry.
    pub linear_velocity_mps: [f64; 3],
    pub angular_velocity_rps: [f64; 3],
}

impl Odometry {
    /// Planar speed ‖(vx, vy)‖, as the reference uses.
    pub fn speed_mps(&self) -> f64 {
        self.linear_velocity_mps[0].hypot(self.linear_velocity_mps[1])
    }
    /// A body-frame point in the world.
    pub fn transform(&self, point_in_robot: [f64; 3]) -> [f64; 3] {
        let r = rotate(&self.orientation, point_in_robot);
        [r[0] + self.position_m[0], r[1] + self.position_m[1], r[2] + self.position_m[2]]
    }
}

/// Time-ordered odometry of the last `span_ns`.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    poses: Vec<Odometry>,
    span_ns: i64,
    max_gap_ns: i64,
}

impl PoseHistory {
    /// Keeps `span_s` of history; interpolation across a gap longer than `max_gap_s` is refused.
    pub fn new(span_s: f64, max_gap_s: f64) -> Result<PoseHistory> {
        crate::error::check_positive("engine.pose_history_s", span_s)?;
        crate::error::check_positive("engine.max_pose_gap_s", max_gap_s)?;
        Ok(PoseHistory { poses: vec![], span_ns: (span_s * 1e9) as i64, max_gap_ns: (max_gap_s * 1e9) as i64 })
    }

    pub fn push(&mut self, odom: Odometry) -> Result<()> {
        crate::error::check_finite(
            "odometry",
            odom.position_m
                .iter()
                .chain(&odom.orientation)
                .chain(&odom.linear_velocity_mps)
                .chain(&odom.angular_velocity_rps)
                .copied(),
        )?;
        let norm = odom.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(norm > 0.5 && norm < 1.5) {
            return Err(CoreError::config("odometry.orientation", format!("quaternion norm {norm} is not close to 1")));
        }
        if let Some(last) = self.poses.last() {
            if odom.stamp_ns < last.stamp_ns {
                return Err(CoreError::TimeBackwards {
                    what: "odometry".into(),
                    previous_ns: last.stamp_ns,
                    stamp_ns: odom.stamp_ns,
                });
            }
        }
        self.poses.push(Odometry { orientation: normalise(odom.orientation), ..odom });
        let cutoff = odom.stamp_ns - self.span_ns;
        let stale = self.poses.partition_point(|p| p.stamp_ns < cutoff);
        // Keep one pose before the cutoff so times just inside the span still interpolate.
        if stale > 1 && stale * 2 > self.poses.len() {
            self.poses.drain(..stale - 1);
        }
        Ok(())
    }

    pub fn latest(&self) -> Option<&Odometry> {
        self.poses.last()
    }

    /// The pose at `stamp_ns`, interpolated between the neighbouring samples;
    /// `None` outside the history or across a gap longer than the limit.
    pub fn at(&self, stamp_ns: i64) -> Option<Odometry> {
        let first = self.poses.first()?;
        let last = self.poses.last()?;
        if stamp_ns < first.stamp_ns || stamp_ns > last.stamp_ns {
            return None;
        }
        let i = self.poses.partition_point(|p| p.stamp_ns <= stamp_ns);
        if i == self.poses.len() {
            return Some(*last);
        }
        let (a, b) = (&self.poses[i - 1], &self.poses[i]);
        if b.stamp_ns - a.stamp_ns > self.max_gap_ns {
            return None;
        }
        let t = if b.stamp_ns == a.stamp_ns {
            0.0
        } else {
            (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64
        };
        let lerp3 =
            |x: [f64; 3], y: [f64; 3]| [x[0] + t * (y[0] - x[0]), x[1] + t * (y[1] - x[1]), x[2] + t * (y[2] - x[2])];
        Some(Odometry {
            stamp_ns,
            position_m: lerp3(a.position_m, b.position_m),
            orientation: nlerp(&a.orientation, &b.orientation, t),
            linear_velocity_mps: lerp3(a.linear_velocity_mps, b.linear_velocity_mps),
            angular_velocity_rps: lerp3(a.angular_velocity_rps, b.angular_velocity_rps),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odom(t_s: f64, x: f64, yaw: f64) -> Odometry {
        Odometry {
            stamp_ns: (t_s * 1e9) as i64,
            position_m: [x, 0.0, 0.0],
            orientation: quaternion_from_yaw(yaw),
            linear_velocity_mps: [x, 0.0, 0.0],
            angular_velocity_rps: [0.0; 3],
        }
    }

    #[test]
    fn rotation_and_yaw_agree() {
        let q = quaternion_from_yaw(std::f64::consts::FRAC_PI_2);
        let v = rotate(&q, [1.0, 0.0, 0.0]);
        assert!((v[0]).abs() < 1e-12 && (v[1] - 1.0).abs() < 1e-12);
        assert!((yaw_of(&q) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let o = Odometry { position_m: [1.0, 2.0, 3.0], ..odom(0.0, 0.0, std::f64::consts::PI) };
        let p = o.transform([0.59, 0.72, -1.85]);
        assert!((p[0] - 0.41).abs() < 1e-12 && (p[1] - 1.28).abs() < 1e-12 && (p[2] - 1.15).abs() < 1e-12);
    }

    #[test]
    fn interpolates_between_samples_and_refuses_outside() {
        let mut h = PoseHistory::new(10.0, 1.0).unwrap();
        h.push(odom(1.0, 0.0, 0.0)).unwrap();
        h.push(odom(1.5, 1.0, 0.2)).unwrap();
        let p = h.at(1_250_000_000).unwrap();
        assert!((p.position_m[0] - 0.5).abs() < 1e-12);
        assert!((yaw_of(&p.orientation) - 0.1).abs() < 1e-3);
        assert!(h.at(0).is_none() && h.at(2_000_000_000).is_none());
        h.push(odom(5.0, 2.0, 0.2)).unwrap();
        assert!(h.at(3_000_000_000).is_none(), "interpolated across a 3.5 s gap");
        assert!(h.push(odom(4.0, 0.0, 0.0)).is_err());
        assert!(h.push(Odometry { position_m: [f64::NAN, 0.0, 0.0], ..odom(6.0, 0.0, 0.0) }).is_err());
        assert_eq!(h.latest().unwrap().stamp_ns, 5_000_000_000);
    }

    #[test]
    fn history_stays_bounded() {
        let mut h = PoseHistory::new(1.0, 1.0).unwrap();
        for i in 0..10_000 {
            h.push(odom(i as f64 * 0.01, 0.0, 0.0)).unwrap();
        }
        assert!(h.poses.len() < 250, "{}", h.poses.len());
        assert!(h.at(((10_000 - 1) as f64 * 0.01 * 1e9) as i64 - 900_000_000).is_some());
    }
}
