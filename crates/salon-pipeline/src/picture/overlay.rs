//! The costmap on the camera's image, as the paper's figures show it: every known cell's patch of
//! ground, projected through the camera, tinted with its cost; out-of-distribution cells
//! magenta. Cells are painted far to near, so that a near cell covers what lies behind it.

use super::figure::{cell_colour, Ramp};
use salon_core::camera::Pinhole;
use salon_core::image::RgbImage;
use salon_core::Maps;

/// How much of a tinted pixel is the map's colour (the rest is the image's).
pub const TINT: f64 = 0.5;

/// `image` with `values` (one per cell of `maps`, on `ramp`) drawn onto the ground it sees.
/// `to_camera` takes a point of the maps' frame (x, y) to the camera's optical frame (x right,
/// y down, z forward), at the height of the ground there.
pub fn camera_overlay(
    image: &RgbImage,
    camera: &Pinhole,
    maps: &Maps,
    values: &[f32],
    ramp: &Ramp,
    to_camera: &dyn Fn([f64; 2]) -> [f64; 3],
) -> RgbImage {
    let mut out = image.clone();
    let [nx, ny] = maps.size;
    let res = maps.resolution_m;
    // Each known cell's four corners in the image, and its depth, for the cells wholly in front.
    let mut quads: Vec<(f64, [[f64; 2]; 4], [u8; 3])> = vec![];
    for j in 0..ny {
        for i in 0..nx {
            let Some(c) = cell_colour(maps, values, j * nx + i, ramp) else { continue };
            let (x0, y0) = (maps.origin_m[0] + i as f64 * res, maps.origin_m[1] + j as f64 * res);
            let corners = [[x0, y0], [x0 + res, y0], [x0 + res, y0 + res], [x0, y0 + res]].map(to_camera);
            if corners.iter().any(|c| c[2] < 0.1) {
                continue;
            }
            let Some(pixels) = corners.iter().map(|&c| camera.project(c)).collect::<Option<Vec<_>>>() else {
                continue;
            };
            let depth = corners.iter().map(|c| c[2]).sum::<f64>() / 4.0;
            quads.push((depth, [pixels[0], pixels[1], pixels[2], pixels[3]], c));
        }
    }
    quads.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (w, h) = (out.width as i64, out.height as i64);
    for (_, quad, c) in &quads {
        let lo = |k: usize| quad.iter().map(|p| p[k]).fold(f64::INFINITY, f64::min).floor().max(0.0) as i64;
        let hi = |k: usize, limit: i64| {
            (quad.iter().map(|p| p[k]).fold(f64::NEG_INFINITY, f64::max).ceil() as i64).min(limit - 1)
        };
        for v in lo(1)..=hi(1, h) {
            for u in lo(0)..=hi(0, w) {
                if !inside(quad, [u as f64, v as f64]) {
                    continue;
                }
                let p = ((v * w + u) * 3) as usize;
                for k in 0..3 {
                    out.rgb[p + k] = ((1.0 - TINT) * out.rgb[p + k] as f64 + TINT * c[k] as f64).round() as u8;
                }
            }
        }
    }
    out
}

/// Whether `p` lies in the convex quadrilateral `quad` (either winding).
fn inside(quad: &[[f64; 2]; 4], p: [f64; 2]) -> bool {
    let mut sign = 0.0;
    for k in 0..4 {
        let (a, b) = (quad[k], quad[(k + 1) % 4]);
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        if cross != 0.0 {
            if sign != 0.0 && cross.signum() != sign {
                return false;
            }
            sign = cross.signum();
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_lands_where_the_camera_sees_it() {
        // A camera 2 m above flat ground looking straight down (optical z = world -z, x = x,
        // y = -y): the 1 m cell from (0, 0) to (1, 1) at 2 m depth, with f = 100 px and the
        // centre at (50, 50), covers pixels 50..100 in u and 0..50 in v.
        let camera = Pinhole { fx: 100.0, fy: 100.0, cx: 50.0, cy: 50.0, width: 100, height: 100 };
        let maps = {
            let mut maps = Maps::new(
                [1, 1],
                1.0,
                [0.0, 0.0],
                salon_core::maps::CoreLayers {
                    cost: vec![1.0],
                    speed_mps: vec![1.0],
                    ood: vec![false],
                    obstacle: vec![false],
                    known: vec![true],
                },
            )
            .unwrap();
            maps.alpha_s = 0.5;
            maps.cost_speed_mps = 1.0;
            maps
        };
        let image = RgbImage { width: 100, height: 100, rgb: vec![0; 100 * 100 * 3] };
        let ramp = Ramp { cold: [0.0; 3], hot: [1.0; 3], max: 1.0, unit: "cost".into() };
        let drawn = camera_overlay(&image, &camera, &maps, maps.cost(), &ramp, &|p| [p[0], -p[1], 2.0]);
        let at = |u: usize, v: usize| drawn.rgb[(v * 100 + u) * 3];
        // Half of white over black inside, untouched outside.
        assert_eq!(at(75, 25), 128);
        assert_eq!(at(25, 25), 0);
        assert_eq!(at(75, 75), 0);
        // A cell behind the camera is not drawn.
        let behind = camera_overlay(&image, &camera, &maps, maps.cost(), &ramp, &|p| [p[0], -p[1], -2.0]);
        assert!(behind.rgb.iter().all(|&b| b == 0));
    }
}
