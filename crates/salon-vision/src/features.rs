//! A backbone's output: a C × h × w feature image and its stride in input pixels.

/// Per-pixel features, channel-major: `data[c · h · w + y · w + x]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureImage {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    /// Input pixels per feature pixel along x and y (a resizing backbone need not be integral or square).
    pub stride: [f64; 2],
    pub data: Vec<f32>,
}

impl FeatureImage {
    /// The feature vector of one feature pixel.
    pub fn at(&self, x: usize, y: usize) -> Vec<f32> {
        (0..self.channels).map(|c| self.data[c * self.height * self.width + y * self.width + x]).collect()
    }

    /// Bilinear sample at continuous feature-pixel coordinates (pixel centres at integers),
    /// clamped at the borders.
    pub fn sample(&self, u: f64, v: f64, out: &mut [f32]) {
        let (w, h) = (self.width, self.height);
        let u = u.clamp(0.0, (w - 1) as f64);
        let v = v.clamp(0.0, (h - 1) as f64);
        let (x0, y0) = (u.floor() as usize, v.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
        for (c, o) in out.iter_mut().enumerate() {
            let plane = &self.data[c * h * w..(c + 1) * h * w];
            let top = plane[y0 * w + x0] * (1.0 - fx) + plane[y0 * w + x1] * fx;
            let bottom = plane[y1 * w + x0] * (1.0 - fx) + plane[y1 * w + x1] * fx;
            *o = top * (1.0 - fy) + bottom * fy;
        }
    }

    /// All feature vectors, pixel-major (`h · w × C`), for the codebook.
    pub fn pixels(&self) -> Vec<f32> {
        let n = self.height * self.width;
        let mut out = vec![0.0; n * self.channels];
        for c in 0..self.channels {
            for i in 0..n {
                out[i * self.channels + c] = self.data[c * n + i];
            }
        }
        out
    }
}
