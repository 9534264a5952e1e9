//! The one rigid transform every crate uses, named `a_from_b` where it is held: `p_a =
//! R p_b + t`, a rotation matrix and a translation. Quaternions (`[w, x, y, z]`, as ROS
//! and odometry carry them) convert in and out.

use crate::pose::Quaternion;

pub type Vec3 = [f64; 3];

/// A rigid transform `a_from_b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Rows of the rotation matrix.
    pub rotation: [[f64; 3]; 3],
    pub translation: Vec3,
}

impl Rigid {
    pub const IDENTITY: Rigid =
        Rigid { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation: [0.0; 3] };

    /// A pure translation.
    pub fn from_translation(translation: Vec3) -> Rigid {
        Rigid { translation, ..Rigid::IDENTITY }
    }

    /// The rotation of a unit quaternion `[w, x, y, z]`, then `translation`.
    pub fn from_quaternion(q: &Quaternion, translation: Vec3) -> Rigid {
        let [w, x, y, z] = *q;
        Rigid {
            rotation: [
                [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
                [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
                [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
            ],
            translation,
        }
    }

    /// From the row-major 4 × 4 homogeneous matrix files carry (`calib.toml`); refuses a
    /// last row other than [0, 0, 0, 1] and values that are not finite.
    pub fn from_rows(rows: &[[f64; 4]; 4], what: &str) -> crate::Result<Rigid> {
        if rows[3] != [0.0, 0.0, 0.0, 1.0] || !rows.iter().flatten().all(|v| v.is_finite()) {
            return Err(crate::CoreError::config(what, "needs finite values and a last row of [0, 0, 0, 1]"));
        }
        Ok(Rigid {
            rotation: std::array::from_fn(|i| [rows[i][0], rows[i][1], rows[i][2]]),
            translation: [rows[0][3], rows[1][3], rows[2][3]],
        })
    }

    /// `Rz(yaw) · Ry(pitch) · Rx(roll)` with translation `t` (pitch positive nose down).
    pub fn from_ypr(yaw: f64, pitch: f64, roll: f64, t: Vec3) -> Rigid {
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sr, cr) = roll.sin_cos();
        Rigid {
            rotation: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            translation: t,
        }
    }

    pub fn apply(&self, p: Vec3) -> Vec3 {
        let (r, t) = (&self.rotation, &self.translation);
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2],
        ]
    }

    pub fn rotate(&self, v: Vec3) -> Vec3 {
        let r = &self.rotation;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }

    pub fn inverse(&self) -> Rigid {
        let r = &self.rotation;
        let rt = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
        let t = self.translation;
        let inv_t = [
            -(rt[0][0] * t[0] + rt[0][1] * t[1] + rt[0][2] * t[2]),
            -(rt[1][0] * t[0] + rt[1][1] * t[1] + rt[1][2] * t[2]),
            -(rt[2][0] * t[0] + rt[2][1] * t[1] + rt[2][2] * t[2]),
        ];
        Rigid { rotation: rt, translation: inv_t }
    }

    /// `self ∘ other` (apply `other` first): `a_from_b ∘ b_from_c = a_from_c`.
    pub fn compose(&self, other: &Rigid) -> Rigid {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.rotation[i][k] * other.rotation[k][j]).sum();
            }
        }
        Rigid { rotation: r, translation: self.apply(other.translation) }
    }

    /// The row-major 4 × 4 homogeneous matrix.
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        let (r, t) = (&self.rotation, self.translation);
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// Unit quaternion `[w, x, y, z]` of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        let m = &self.rotation;
        let trace = m[0][0] + m[1][1] + m[2][2];
        let q = if trace > 0.0 {
            let s = (trace + 1.0).sqrt() * 2.0;
            [0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s]
        } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
            let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
            [(m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s]
        } else if m[1][1] > m[2][2] {
            let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
            [(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s]
        } else {
            let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
            [(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s]
        };
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_compose_and_quaternions_agree() {
        let f = Rigid::from_ypr(0.7, -0.2, 0.1, [1.0, 2.0, 3.0]);
        let p = [0.3, -1.2, 2.2];
        let back = f.inverse().apply(f.apply(p));
        assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-12));
        let q = f.quaternion();
        // The quaternion rotates as the matrix does, and converts back to the same matrix.
        let (rotated, direct) = (crate::pose::rotate(&q, p), f.rotate(p));
        assert!((0..3).all(|i| (rotated[i] - direct[i]).abs() < 1e-12));
        let again = Rigid::from_quaternion(&q, f.translation);
        assert!((0..3).all(|i| (0..3).all(|j| (again.rotation[i][j] - f.rotation[i][j]).abs() < 1e-12)));
        let g = Rigid::from_ypr(-0.3, 0.0, 0.4, [0.0, 1.0, 0.0]);
        let (both, stepwise) = (f.compose(&g).apply(p), f.apply(g.apply(p)));
        assert!((0..3).all(|i| (both[i] - stepwise[i]).abs() < 1e-12));
        // A quarter turn about z takes x to y.
        let quarter = Rigid::from_quaternion(&[0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()], [0.0; 3]);
        let y = quarter.apply([1.0, 0.0, 0.0]);
        assert!((y[0]).abs() < 1e-12 && (y[1] - 1.0).abs() < 1e-12);
        // The 4 × 4 rows round-trip; a matrix that is not rigid's shape is refused.
        assert_eq!(Rigid::from_rows(&f.to_rows(), "t").unwrap(), f);
        let mut rows = f.to_rows();
        rows[3][0] = 1.0;
        assert!(Rigid::from_rows(&rows, "t").unwrap_err().to_string().contains("last row"));
    }
}
