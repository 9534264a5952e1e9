//! A map layer as a figure a newcomer can read: the map (north up, x to the right), a title, a
//! colour bar with its unit and values, a scale bar in metres, a legend of the cells that are
//! not on the colour bar, and, where known, the robot's footprint, its heading and the path
//! the planner means to drive.

use super::text::{text_width, GLYPH_H};
use super::{colour, Canvas};
use salon_core::maps::{layer, LayerValues};
use salon_core::Maps;

const BACKGROUND: [u8; 3] = [245, 245, 245];
const INK: [u8; 3] = [20, 20, 20];
pub const UNKNOWN: [u8; 3] = [90, 90, 90];
pub const OUT_OF_DISTRIBUTION: [u8; 3] = [255, 0, 255];
const ROBOT: [u8; 3] = [255, 255, 255];
const PATH: [u8; 3] = [0, 200, 255];
/// Font pixels per text pixel: 12 × 18 pixel characters.
const TEXT_SCALE: usize = 2;
const MARGIN: usize = 12;
/// The map's longer side is drawn about this many pixels long.
const MAP_PIXELS: usize = 420;

/// What the colours mean: 0 is `cold`, `max` is `hot`, in `unit`.
pub struct Ramp {
    pub cold: [f64; 3],
    pub hot: [f64; 3],
    pub max: f64,
    /// A short unit above the colour bar (`m/s`, `cost`).
    pub unit: String,
}

impl Ramp {
    /// The costmap's: roughness-derived cost from 0 to 1, dark blue to yellow.
    pub fn cost() -> Ramp {
        Ramp { cold: super::COST_COLD, hot: super::COST_HOT, max: 1.0, unit: "cost".into() }
    }
    /// The speedmap's: 0 to `max_mps`, red to green.
    pub fn speed(max_mps: f64) -> Ramp {
        Ramp { cold: super::SPEED_SLOW, hot: super::SPEED_FAST, max: max_mps, unit: "m/s".into() }
    }
}

impl Ramp {
    /// The ramp a layer is drawn on, by its name: the costmap's and the speedmap's own (up to
    /// `max_speed_mps`), 0 to 1 for a mask, 0 to the largest finite value for any other layer.
    /// None for a layer the maps do not have.
    pub fn for_layer(maps: &Maps, name: &str, max_speed_mps: f64) -> Option<Ramp> {
        let values = &maps.layer(name)?.values;
        Some(match (name, values) {
            (layer::COST, _) => Ramp::cost(),
            (layer::SPEED, _) => Ramp::speed(max_speed_mps),
            (_, LayerValues::Mask(_)) => Ramp { max: 1.0, unit: name.into(), ..Ramp::cost() },
            (_, LayerValues::Scalar(v)) => {
                let max = v.iter().filter(|x| x.is_finite()).fold(0.0f32, |m, &x| m.max(x));
                Ramp { max: if max > 0.0 { max as f64 } else { 1.0 }, unit: name.into(), ..Ramp::cost() }
            }
        })
    }
}

/// A figure of any layer of the maps, by its name, on [`Ramp::for_layer`]: how a new layer gets
/// its picture with no code of its own. None for a layer the maps do not have.
pub fn layer_figure(
    maps: &Maps,
    name: &str,
    max_speed_mps: f64,
    title: &str,
    robot: Option<&RobotMark>,
) -> Option<Canvas> {
    let ramp = Ramp::for_layer(maps, name, max_speed_mps)?;
    let values = maps.layer(name)?.values.as_f32();
    Some(map_figure(maps, &values, &ramp, title, robot))
}

/// The colour of cell `idx` of `maps` with value `values[idx]` on `ramp`: None for a cell never
/// seen, magenta for one out of distribution. Every picture of a map colours its cells so.
pub fn cell_colour(maps: &Maps, values: &[f32], idx: usize, ramp: &Ramp) -> Option<[u8; 3]> {
    if !maps.known()[idx] {
        None
    } else if maps.ood()[idx] {
        Some(OUT_OF_DISTRIBUTION)
    } else {
        Some(colour(values[idx] as f64 / ramp.max, ramp.cold, ramp.hot))
    }
}

/// The robot on the map, in the maps' frame: where it is, which way it faces, its footprint
/// (body frame: x forward from, x forward to, y right-to-left from, to; metres) and the path the
/// planner means to drive.
pub struct RobotMark {
    pub pose: [f64; 3],
    pub footprint_m: [f64; 4],
    pub path: Vec<[f64; 2]>,
}

/// A "nice" length for a scale bar about `target_m` long: 1, 2 or 5 times a power of ten.
pub fn scale_bar_m(target_m: f64) -> f64 {
    let power = 10f64.powf(target_m.max(1e-6).log10().floor());
    [5.0, 2.0, 1.0].into_iter().map(|k| k * power).find(|&l| l <= target_m).unwrap_or(power)
}

/// A colour bar's value label: as few decimals as the step needs to be written exactly (at
/// most 3).
fn tick_label(value: f64, step: f64) -> String {
    let decimals = (0..3)
        .find(|&d| {
            let scaled = step * 10f64.powi(d as i32);
            (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0)
        })
        .unwrap_or(3);
    format!("{value:.decimals$}")
}

/// The figure of `values` (one per cell of `maps`, drawn on `ramp`), titled `title`.
pub fn map_figure(maps: &Maps, values: &[f32], ramp: &Ramp, title: &str, robot: Option<&RobotMark>) -> Canvas {
    let [nx, ny] = maps.size;
    let cell_px = (MAP_PIXELS / nx.max(ny).max(1)).max(1);
    let (map_w, map_h) = (nx * cell_px, ny * cell_px);
    let line_h = GLYPH_H * TEXT_SCALE;
    let bar_w = 22;
    let ticks = 5;
    let step = ramp.max / (ticks - 1) as f64;
    let labels: Vec<String> = (0..ticks).map(|k| tick_label(k as f64 * step, step)).collect();
    let label_w = labels.iter().chain([&ramp.unit]).map(|l| text_width(l, TEXT_SCALE)).max().unwrap_or(0);
    let map_x = MARGIN;
    // Above the map: the title, the colour bar's unit, and room for half its top label.
    let unit_y = MARGIN + line_h + 8;
    let map_y = unit_y + line_h + line_h / 2 + 4;
    let bar_x = map_x + map_w + 2 * MARGIN;
    let width = (bar_x + bar_w + MARGIN + label_w + MARGIN).max(text_width(title, TEXT_SCALE) + 2 * MARGIN);
    // Below the map: the scale bar, then the legend, wrapped to the figure's width.
    let mut legend: Vec<(&str, [u8; 3])> = vec![("unknown", UNKNOWN), ("out of distribution", OUT_OF_DISTRIBUTION)];
    if robot.is_some() {
        legend.extend([("robot, heading", ROBOT), ("planned path", PATH)]);
    }
    let swatch = line_h - 4;
    let item_w = |name: &str| swatch + 8 + text_width(name, TEXT_SCALE) + 2 * MARGIN;
    let mut rows: Vec<Vec<(&str, [u8; 3])>> = vec![];
    let mut used = 0;
    for item in legend {
        if rows.is_empty() || (used + item_w(item.0) > width - 2 * MARGIN && used > 0) {
            rows.push(vec![]);
            used = 0;
        }
        used += item_w(item.0);
        if let Some(row) = rows.last_mut() {
            row.push(item);
        }
    }
    let scale_y = map_y + map_h + MARGIN;
    let legend_y = scale_y + line_h + MARGIN;
    let height = legend_y + rows.len() * (line_h + 6) + MARGIN;
    let mut canvas = Canvas::new(width, height);
    canvas.fill_rect(0, 0, width as i64, height as i64, BACKGROUND);
    canvas.text(MARGIN as i64, MARGIN as i64, title, TEXT_SCALE, INK);

    // The map, row 0 of the grid at the bottom.
    canvas.fill_rect(map_x as i64 - 1, map_y as i64 - 1, map_w as i64 + 2, map_h as i64 + 2, INK);
    for j in 0..ny {
        for i in 0..nx {
            let c = cell_colour(maps, values, j * nx + i, ramp).unwrap_or(UNKNOWN);
            let (x, y) = (map_x + i * cell_px, map_y + (ny - 1 - j) * cell_px);
            canvas.fill_rect(x as i64, y as i64, cell_px as i64, cell_px as i64, c);
        }
    }
    let to_pixel = |p: [f64; 2]| -> [f64; 2] {
        let (u, v) = ((p[0] - maps.origin_m[0]) / maps.resolution_m, (p[1] - maps.origin_m[1]) / maps.resolution_m);
        [map_x as f64 + u * cell_px as f64, map_y as f64 + (ny as f64 - v) * cell_px as f64]
    };
    if let Some(robot) = robot {
        for pair in robot.path.windows(2) {
            canvas.line(to_pixel(pair[0]), to_pixel(pair[1]), 3.0, PATH);
        }
        let [x, y, yaw] = robot.pose;
        let (c, s) = (yaw.cos(), yaw.sin());
        let body = |bx: f64, by: f64| to_pixel([x + c * bx - s * by, y + s * bx + c * by]);
        let [x0, x1, y0, y1] = robot.footprint_m;
        let corners = [body(x0, y0), body(x1, y0), body(x1, y1), body(x0, y1)];
        let reach = (x1 - x0).max(y1 - y0);
        for (width, colour) in [(5.0, INK), (2.5, ROBOT)] {
            for k in 0..4 {
                canvas.line(corners[k], corners[(k + 1) % 4], width, colour);
            }
            canvas.line(body(0.0, 0.0), body(x1 + reach, 0.0), width, colour);
        }
    }

    // The colour bar: `max` at the top, 0 at the bottom, a tick and a value at each quarter.
    canvas.text(bar_x as i64, unit_y as i64, &ramp.unit, TEXT_SCALE, INK);
    for row in 0..map_h {
        let t = 1.0 - row as f64 / (map_h.max(2) - 1) as f64;
        canvas.fill_rect(bar_x as i64, (map_y + row) as i64, bar_w as i64, 1, colour(t, ramp.cold, ramp.hot));
    }
    for (k, label) in labels.iter().enumerate() {
        let y = map_y as f64 + (map_h.max(2) - 1) as f64 * (1.0 - k as f64 / (ticks - 1) as f64);
        // The tick inside the bar's right edge, so that it does not read as a minus sign.
        canvas.fill_rect((bar_x + bar_w - 7) as i64, y.round() as i64 - 1, 7, 2, INK);
        let text_y = (y - line_h as f64 / 2.0).round().clamp(0.0, (height - line_h) as f64) as i64;
        canvas.text((bar_x + bar_w + 8) as i64, text_y, label, TEXT_SCALE, INK);
    }

    // The scale bar: a nice length near a fifth of the map's width.
    let length_m = scale_bar_m(nx as f64 * maps.resolution_m / 5.0);
    let bar_px = (length_m / maps.resolution_m * cell_px as f64).round() as i64;
    let (sx, sy) = (map_x as i64, (scale_y + line_h / 2) as i64);
    canvas.fill_rect(sx, sy - 2, bar_px, 4, INK);
    canvas.fill_rect(sx, sy - 8, 3, 16, INK);
    canvas.fill_rect(sx + bar_px - 3, sy - 8, 3, 16, INK);
    let scale_text = format!("{} m", tick_label(length_m, length_m));
    canvas.text(sx + bar_px + 12, scale_y as i64, &scale_text, TEXT_SCALE, INK);

    for (r, row) in rows.iter().enumerate() {
        let mut x = MARGIN;
        let y = legend_y + r * (line_h + 6);
        for (name, c) in row {
            canvas.fill_rect(x as i64, y as i64, swatch as i64, swatch as i64, INK);
            canvas.fill_rect(x as i64 + 2, y as i64 + 2, swatch as i64 - 4, swatch as i64 - 4, *c);
            canvas.text((x + swatch + 8) as i64, y as i64, name, TEXT_SCALE, INK);
            x += item_w(name);
        }
    }
    canvas
}

#[cfg(test)]
mod tests {
    use super::*;

    fn maps(nx: usize, ny: usize) -> Maps {
        let n = nx * ny;
        {
            let mut maps = Maps::new(
                [nx, ny],
                0.5,
                [-10.0, -10.0],
                salon_core::maps::CoreLayers {
                    cost: (0..n).map(|i| (i % nx) as f32 / nx as f32).collect(),
                    speed_mps: vec![1.0; n],
                    ood: (0..n).map(|i| i == 0).collect(),
                    obstacle: vec![false; n],
                    known: (0..n).map(|i| i != 1).collect(),
                },
            )
            .unwrap();
            maps.alpha_s = 0.5;
            maps.cost_speed_mps = 1.0;
            maps
        }
    }

    #[test]
    fn scale_bars_are_nice_lengths() {
        assert_eq!(scale_bar_m(10.0), 10.0);
        assert_eq!(scale_bar_m(9.9), 5.0);
        assert_eq!(scale_bar_m(24.0), 20.0);
        assert_eq!(scale_bar_m(0.7), 0.5);
        assert_eq!(tick_label(0.25, 0.25), "0.25");
        // Ticks every 1.5: 0.0, 1.5, … 6.0, all with the one decimal the step needs.
        assert_eq!(tick_label(6.0, 1.5), "6.0");
        assert_eq!(tick_label(3.0, 1.0), "3");
    }

    #[test]
    fn the_map_cells_the_bar_and_the_robot_are_where_they_belong() {
        let m = maps(40, 40);
        let ramp = Ramp { cold: [0.0, 0.0, 0.0], hot: [1.0, 1.0, 1.0], max: 1.0, unit: "cost".into() };
        // The robot at the grid's centre facing +x, a 2 m by 1 m footprint, a path to the north.
        let robot = RobotMark {
            pose: [0.0, 0.0, 0.0],
            footprint_m: [-1.0, 1.0, -0.5, 0.5],
            path: vec![[0.0, 0.0], [0.0, 8.0]],
        };
        let figure = map_figure(&m, m.cost(), &ramp, "cost", Some(&robot));
        let at = |x: usize, y: usize| -> [u8; 3] {
            let i = (y * figure.width + x) * 3;
            [figure.rgb[i], figure.rgb[i + 1], figure.rgb[i + 2]]
        };
        // 40 cells of 420 / 40 = 10 pixels; cell [0, 0] is the bottom-left one (OOD: magenta),
        // cell [1, 0] beside it is unknown (grey).
        let line_h = GLYPH_H * TEXT_SCALE;
        let (map_x, map_y, cell) = (MARGIN, MARGIN + line_h + 8 + line_h + line_h / 2 + 4, 10);
        let bottom = map_y + 39 * cell + 5;
        assert_eq!(at(map_x + 5, bottom), OUT_OF_DISTRIBUTION);
        assert_eq!(at(map_x + cell + 5, bottom), UNKNOWN);
        // Cell [30, 0]: cost 0.75 on a black-to-white ramp.
        assert_eq!(at(map_x + 30 * cell + 5, bottom), [191, 191, 191]);
        // The path (cyan) runs north from the centre, pixel (map centre, 4 m up = 80 px).
        assert_eq!(at(map_x + 200, map_y + 200 - 80), PATH);
        // The footprint's front edge, 1 m = 20 px ahead of the centre, at its side 0.4 m off.
        assert_eq!(at(map_x + 200 + 20, map_y + 200 - 8), ROBOT);
        // The colour bar: white at its top, black at its bottom.
        let bar_x = map_x + 400 + 2 * MARGIN + 5;
        assert_eq!(at(bar_x, map_y), [255, 255, 255]);
        assert_eq!(at(bar_x, map_y + 399), [0, 0, 0]);
    }
}
