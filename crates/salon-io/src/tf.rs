//! A transform buffer like tf2's: static transforms for good, dynamic ones over a
//! bounded history, looked up between any two frames of the tree at any time by
//! interpolating each edge (linear for translation, normalised-linear for rotation).

use crate::messages::StampedTransform;
use salon_core::pose::{rotate, Quaternion};
use salon_core::transform::Rigid;
use std::collections::HashMap;

/// One edge's transform `parent_from_child` as TF carries it, a translation and a unit
/// quaternion, in which form it is interpolated and chained; lookups hand out [`Rigid`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pose {
    pub translation: [f64; 3],
    pub rotation: Quaternion,
}

fn multiply(a: &Quaternion, b: &Quaternion) -> Quaternion {
    let [w1, x1, y1, z1] = *a;
    let [w2, x2, y2, z2] = *b;
    [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]
}

impl Pose {
    const IDENTITY: Pose = Pose { translation: [0.0; 3], rotation: [1.0, 0.0, 0.0, 0.0] };

    fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = rotate(&self.rotation, p);
        [r[0] + self.translation[0], r[1] + self.translation[1], r[2] + self.translation[2]]
    }

    /// `self ∘ other`: `a_from_b ∘ b_from_c = a_from_c`.
    fn compose(&self, other: &Pose) -> Pose {
        Pose { translation: self.apply(other.translation), rotation: multiply(&self.rotation, &other.rotation) }
    }

    fn inverse(&self) -> Pose {
        let [w, x, y, z] = self.rotation;
        let q = [w, -x, -y, -z];
        let t = rotate(&q, self.translation);
        Pose { translation: [-t[0], -t[1], -t[2]], rotation: q }
    }

    fn rigid(&self) -> Rigid {
        Rigid::from_quaternion(&self.rotation, self.translation)
    }

    fn interpolate(a: &Pose, b: &Pose, t: f64) -> Pose {
        let lerp = |x: f64, y: f64| x + t * (y - x);
        let dot: f64 = a.rotation.iter().zip(&b.rotation).map(|(x, y)| x * y).sum();
        let s = if dot < 0.0 { -1.0 } else { 1.0 };
        let q: [f64; 4] = std::array::from_fn(|k| lerp(a.rotation[k], s * b.rotation[k]));
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        Pose {
            translation: [
                lerp(a.translation[0], b.translation[0]),
                lerp(a.translation[1], b.translation[1]),
                lerp(a.translation[2], b.translation[2]),
            ],
            rotation: [q[0] / n, q[1] / n, q[2] / n, q[3] / n],
        }
    }
}

/// Why a lookup failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LookupError {
    /// No chain of transforms joins the two frames.
    NotConnected { from: String, to: String },
    /// The chain exists, but an edge has no sample near the time.
    OutOfRange { parent: String, child: String },
}

impl std::fmt::Display for LookupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LookupError::NotConnected { from, to } => write!(f, "no transform joins `{from}` to `{to}`"),
            LookupError::OutOfRange { parent, child } => {
                write!(f, "no `{parent}` → `{child}` transform near that time")
            }
        }
    }
}

struct Edge {
    parent: String,
    is_static: bool,
    /// (stamp, parent_from_child), in time order.
    samples: Vec<(i64, Pose)>,
}

pub struct TransformBuffer {
    edges: HashMap<String, Edge>,
    history_ns: i64,
    /// A lookup may use the nearest sample this far outside the recorded span.
    tolerance_ns: i64,
}

impl TransformBuffer {
    pub fn new(history_s: f64, tolerance_s: f64) -> TransformBuffer {
        TransformBuffer {
            edges: HashMap::new(),
            history_ns: (history_s * 1e9) as i64,
            tolerance_ns: (tolerance_s * 1e9) as i64,
        }
    }

    pub fn insert(&mut self, t: &StampedTransform, is_static: bool) {
        let rigid = Pose { translation: t.translation, rotation: t.rotation };
        let edge = self.edges.entry(t.child.clone()).or_insert_with(|| Edge {
            parent: t.parent.clone(),
            is_static,
            samples: vec![],
        });
        edge.parent = t.parent.clone();
        edge.is_static = is_static;
        if is_static {
            edge.samples = vec![(t.stamp_ns, rigid)];
            return;
        }
        // A stamp older than the edge's history (a clock reset, a recording played again from
        // its start): the history starts again from it. Kept, the old stamps would outlive the
        // window and each pass's samples would pile up beside the last's.
        if edge.samples.last().is_some_and(|&(newest, _)| t.stamp_ns < newest - self.history_ns) {
            edge.samples.clear();
        }
        let at = edge.samples.partition_point(|(s, _)| *s <= t.stamp_ns);
        edge.samples.insert(at, (t.stamp_ns, rigid));
        let newest = edge.samples.last().map_or(t.stamp_ns, |s| s.0);
        let keep_from = edge.samples.partition_point(|(s, _)| *s < newest - self.history_ns);
        edge.samples.drain(..keep_from.min(edge.samples.len().saturating_sub(2)));
    }

    pub fn has_frame(&self, frame: &str) -> bool {
        self.edges.contains_key(frame) || self.edges.values().any(|e| e.parent == frame)
    }

    fn edge_at(&self, child: &str, stamp_ns: i64) -> Result<Pose, LookupError> {
        let e = &self.edges[child];
        let out_of_range = || LookupError::OutOfRange { parent: e.parent.clone(), child: child.to_string() };
        if e.is_static {
            return Ok(e.samples[0].1);
        }
        let at = e.samples.partition_point(|(s, _)| *s <= stamp_ns);
        match (at.checked_sub(1).map(|i| e.samples[i]), e.samples.get(at)) {
            (Some((s0, a)), Some(&(s1, b))) => {
                Ok(if s1 == s0 { a } else { Pose::interpolate(&a, &b, (stamp_ns - s0) as f64 / (s1 - s0) as f64) })
            }
            (Some((s0, a)), None) if stamp_ns - s0 <= self.tolerance_ns => Ok(a),
            (None, Some(&(s1, b))) if s1 - stamp_ns <= self.tolerance_ns => Ok(b),
            _ => Err(out_of_range()),
        }
    }

    /// The chain from `frame` up to its root, as child frames.
    fn ancestry(&self, frame: &str) -> Vec<String> {
        let mut chain = vec![frame.to_string()];
        let mut current = frame;
        while let Some(e) = self.edges.get(current) {
            if chain.contains(&e.parent) || chain.len() > 64 {
                break; // a loop in the tree; stop rather than spin
            }
            chain.push(e.parent.clone());
            current = &e.parent;
        }
        chain
    }

    /// `target_from_source` at `stamp_ns`.
    pub fn lookup(&self, target: &str, source: &str, stamp_ns: i64) -> Result<Rigid, LookupError> {
        if target == source {
            return Ok(Rigid::IDENTITY);
        }
        let up_source = self.ancestry(source);
        let up_target = self.ancestry(target);
        let Some(common) = up_source.iter().find(|f| up_target.contains(f)) else {
            return Err(LookupError::NotConnected { from: source.into(), to: target.into() });
        };
        // common_from_frame along a chain.
        let to_common = |chain: &[String]| -> Result<Pose, LookupError> {
            let mut t = Pose::IDENTITY;
            for child in chain.iter().take_while(|f| *f != common) {
                t = self.edge_at(child, stamp_ns)?.compose(&t);
            }
            Ok(t)
        };
        Ok(to_common(&up_target)?.inverse().compose(&to_common(&up_source)?).rigid())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tf(parent: &str, child: &str, stamp_ns: i64, t: [f64; 3], yaw: f64) -> StampedTransform {
        StampedTransform {
            stamp_ns,
            parent: parent.into(),
            child: child.into(),
            translation: t,
            rotation: salon_core::pose::quaternion_from_yaw(yaw),
        }
    }

    #[test]
    fn chains_compose_and_interpolate() {
        let mut buf = TransformBuffer::new(10.0, 0.05);
        buf.insert(&tf("base", "camera", 0, [1.0, 0.0, 0.5], std::f64::consts::FRAC_PI_2), true);
        buf.insert(&tf("odom", "base", 0, [0.0, 0.0, 0.0], 0.0), false);
        buf.insert(&tf("odom", "base", 1_000_000_000, [2.0, 0.0, 0.0], 0.0), false);
        // Half-way the base is at x = 1; a point 1 m ahead of the camera (its +x, rotated to base +y).
        let odom_from_camera = buf.lookup("odom", "camera", 500_000_000).unwrap();
        let p = odom_from_camera.apply([1.0, 0.0, 0.0]);
        for (a, b) in p.iter().zip([2.0, 1.0, 0.5]) {
            assert!((a - b).abs() < 1e-12, "{p:?}");
        }
        // The inverse lookup undoes it.
        let back = buf.lookup("camera", "odom", 500_000_000).unwrap().apply(p);
        assert!((back[0] - 1.0).abs() < 1e-12 && back[1].abs() < 1e-12 && back[2].abs() < 1e-12);
        assert!(matches!(buf.lookup("odom", "base", 3_000_000_000), Err(LookupError::OutOfRange { .. })));
        assert!(matches!(buf.lookup("odom", "lidar", 0), Err(LookupError::NotConnected { .. })));
    }

    #[test]
    fn a_clock_reset_starts_the_history_again() {
        let mut buf = TransformBuffer::new(10.0, 0.05);
        let s = 1_000_000_000i64;
        // A recording of 20 s at 1 Hz, played twice: its stamps start again from 0.
        for _pass in 0..2 {
            for i in 0..=20 {
                buf.insert(&tf("odom", "base", i * s, [i as f64, 0.0, 0.0], 0.0), false);
            }
        }
        // The second pass's history only: 10 s of it (plus the sample at its edge), not both passes'.
        let kept = &buf.edges["base"].samples;
        assert_eq!(kept.len(), 11, "{kept:?}");
        assert!((buf.lookup("odom", "base", 15 * s).unwrap().apply([0.0; 3])[0] - 15.0).abs() < 1e-12);
        // Early in the second pass, its own samples answer (the first pass's late ones are gone).
        let mut buf = TransformBuffer::new(10.0, 0.05);
        for i in 0..=20 {
            buf.insert(&tf("odom", "base", i * s, [i as f64, 0.0, 0.0], 0.0), false);
        }
        for i in 0..=3 {
            buf.insert(&tf("odom", "base", i * s, [100.0 + i as f64, 0.0, 0.0], 0.0), false);
        }
        assert!((buf.lookup("odom", "base", 2 * s).unwrap().apply([0.0; 3])[0] - 102.0).abs() < 1e-12);
    }
}
