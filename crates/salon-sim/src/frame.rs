//! Rigid transforms `a_from_b`: a rotation matrix and a translation.

pub type Vec3 = [f64; 3];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Rows of the rotation matrix.
    pub r: [[f64; 3]; 3],
    pub t: Vec3,
}

impl Frame {
    pub const IDENTITY: Frame = Frame { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], t: [0.0; 3] };

    /// `Rz(yaw) · Ry(pitch) · Rx(roll)` with translation `t` (pitch positive nose down).
    pub fn from_ypr(yaw: f64, pitch: f64, roll: f64, t: Vec3) -> Frame {
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        let (sr, cr) = roll.sin_cos();
        Frame {
            r: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            t,
        }
    }

    pub fn apply(&self, p: Vec3) -> Vec3 {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    pub fn rotate(&self, v: Vec3) -> Vec3 {
        let r = &self.r;
        [
            r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
        ]
    }

    pub fn inverse(&self) -> Frame {
        let r = &self.r;
        let rt = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
        let t = self.t;
        let inv_t = [
            -(rt[0][0] * t[0] + rt[0][1] * t[1] + rt[0][2] * t[2]),
            -(rt[1][0] * t[0] + rt[1][1] * t[1] + rt[1][2] * t[2]),
            -(rt[2][0] * t[0] + rt[2][1] * t[1] + rt[2][2] * t[2]),
        ];
        Frame { r: rt, t: inv_t }
    }

    /// `self ∘ other` (apply `other` first).
    pub fn compose(&self, other: &Frame) -> Frame {
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
        }
        Frame { r, t: self.apply(other.t) }
    }

    /// The row-major 4 × 4 homogeneous matrix.
    pub fn to_rows(&self) -> [[f64; 4]; 4] {
        let (r, t) = (&self.r, self.t);
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// Unit quaternion `[w, x, y, z]` of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        let m = &self.r;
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
    fn inverse_compose_and_quaternion_agree_with_salon_core() {
        let f = Frame::from_ypr(0.7, -0.2, 0.1, [1.0, 2.0, 3.0]);
        let p = [0.3, -1.2, 2.2];
        let back = f.inverse().apply(f.apply(p));
        assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-12));
        let q = f.quaternion();
        let rotated = salon_core::pose::rotate(&q, p);
        let direct = f.rotate(p);
        assert!((0..3).all(|i| (rotated[i] - direct[i]).abs() < 1e-12));
        let g = Frame::from_ypr(-0.3, 0.0, 0.4, [0.0, 1.0, 0.0]);
        let both = f.compose(&g).apply(p);
        let stepwise = f.apply(g.apply(p));
        assert!((0..3).all(|i| (both[i] - stepwise[i]).abs() < 1e-12));
    }
}
