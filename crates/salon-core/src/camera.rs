//! The one pinhole camera model every crate uses. Pixel centres sit at integer
//! coordinates (OpenCV's and ROS's `CameraInfo` convention): pixel (0, 0) covers
//! [−0.5, 0.5)², and a `width`-pixel image spans u ∈ [−0.5, width − 0.5).

use crate::error::{CoreError, Result};
use serde::{Deserialize, Serialize};

/// Intrinsics in pixels, for an image of `width × height`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pinhole {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    pub fn validate(&self) -> Result<()> {
        if !(self.fx > 0.0 && self.fy > 0.0 && self.cx.is_finite() && self.cy.is_finite()) {
            return Err(CoreError::config(
                "camera intrinsics",
                format!("need fx, fy > 0 and finite centres, got {self:?}"),
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(CoreError::config("camera intrinsics", "zero-size image"));
        }
        Ok(())
    }

    /// The same camera for an image resampled from `w × h` to `nw × nh` (area-aligned).
    pub fn rescaled(&self, w: usize, h: usize, nw: usize, nh: usize) -> Pinhole {
        let (sx, sy) = (nw as f64 / w as f64, nh as f64 / h as f64);
        Pinhole {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width: nw,
            height: nh,
        }
    }

    /// Pixel coordinates of a point in the camera's optical frame (z forward), if in front.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 1e-9).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    pub fn contains(&self, uv: [f64; 2]) -> bool {
        uv[0] >= -0.5 && uv[1] >= -0.5 && uv[0] < self.width as f64 - 0.5 && uv[1] < self.height as f64 - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rescaling_keeps_rays_on_the_same_scene_point() {
        let k = Pinhole { fx: 721.5, fy: 721.5, cx: 609.6, cy: 172.9, width: 1242, height: 375 };
        let s = k.rescaled(1242, 375, 311, 94);
        let p = [3.0, -1.0, 20.0];
        let (a, b) = (k.project(p).unwrap(), s.project(p).unwrap());
        // Area-aligned: (u + 0.5) scales with the image.
        assert!(((a[0] + 0.5) * 311.0 / 1242.0 - 0.5 - b[0]).abs() < 1e-9);
        assert!(((a[1] + 0.5) * 94.0 / 375.0 - 0.5 - b[1]).abs() < 1e-9);
        // The image's edge pixels are inside, half a pixel beyond them is not.
        assert!(k.contains([-0.5, 374.4]) && !k.contains([1241.5, 0.0]));
        assert!(Pinhole { fx: 0.0, ..k }.validate().is_err() && k.validate().is_ok());
    }
}
