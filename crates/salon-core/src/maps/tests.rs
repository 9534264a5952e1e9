use super::*;
use crate::bev::BevMap;

fn mask(rows: &[&str]) -> (Vec<bool>, [usize; 2]) {
    // rows[0] is the top (largest j)
    let ny = rows.len();
    let nx = rows[0].len();
    let mut m = vec![false; nx * ny];
    for (r, line) in rows.iter().enumerate() {
        for (i, ch) in line.chars().enumerate() {
            m[(ny - 1 - r) * nx + i] = ch == '#';
        }
    }
    (m, [nx, ny])
}

#[test]
fn opening_removes_specks_and_keeps_blobs_in_place() {
    let (m, size) = mask(&["........", ".###....", ".###..#.", ".###....", "........"]);
    let eroded = morphology(&m, size, 3, true);
    let opened = morphology(&eroded, size, 3, false);
    // The 3 × 3 blob survives exactly where it was (no shift); the speck is gone.
    assert_eq!(opened, mask(&["........", ".###....", ".###....", ".###....", "........"]).0);
}

/// The window by its definition: every in-map cell of the square around each cell.
fn brute_window<T: Copy>(size: [usize; 2], r: usize, cell: [usize; 2], get: impl Fn(usize) -> T) -> Vec<T> {
    let [nx, ny] = size;
    let mut out = vec![];
    for y in cell[1].saturating_sub(r)..=(cell[1] + r).min(ny - 1) {
        for x in cell[0].saturating_sub(r)..=(cell[0] + r).min(nx - 1) {
            out.push(get(y * nx + x));
        }
    }
    out
}

#[test]
fn the_separable_passes_match_the_windows_by_definition() {
    let mut rng = crate::rng::SeededRng::new(3);
    for (size, kernel) in [([17, 9], 3), ([5, 23], 5), ([1, 6], 3), ([12, 12], 7)] {
        let cells = size[0] * size[1];
        let mask: Vec<bool> = (0..cells).map(|_| rng.uniform() < 0.6).collect();
        let values: Vec<f32> = (0..cells).map(|_| rng.uniform() as f32).collect();
        let known: Vec<bool> = (0..cells).map(|_| rng.uniform() < 0.7).collect();
        let (eroded, dilated) = (morphology(&mask, size, kernel, true), morphology(&mask, size, kernel, false));
        let pooled = maxpool_known(&values, &known, size);
        for j in 0..size[1] {
            for i in 0..size[0] {
                let idx = j * size[0] + i;
                let window = brute_window(size, kernel / 2, [i, j], |c| mask[c]);
                assert_eq!(eroded[idx], window.iter().all(|&v| v), "erosion at {i},{j}");
                assert_eq!(dilated[idx], window.iter().any(|&v| v), "dilation at {i},{j}");
                let near = brute_window(size, 1, [i, j], |c| (known[c], values[c]));
                let expected = if known[idx] {
                    near.iter().filter(|(k, _)| *k).map(|&(_, v)| v).fold(f32::NEG_INFINITY, f32::max)
                } else {
                    values[idx]
                };
                assert_eq!(pooled[idx], expected, "max-pool at {i},{j}");
            }
        }
    }
}

#[test]
fn maxpool_ignores_unknown_cells() {
    let size = [3, 1];
    let v = [1.0, 2.0, 9.0];
    let known = [true, true, false];
    assert_eq!(maxpool_known(&v, &known, size), vec![2.0, 2.0, 9.0]);
}

#[test]
fn ood_uses_the_normalised_minimum_distance() {
    let size = [3, 3];
    // All cells far (min distance 25 / 26 > 0.85) except none: the whole block is OOD.
    let d: Vec<f32> = (0..9).flat_map(|_| [25.0f32, 30.0]).collect();
    let known = vec![true; 9];
    let m = ood_mask(&d, 2, &known, size, &OodConfig::default());
    assert!(m.iter().all(|&x| x));
    let near: Vec<f32> = (0..9).flat_map(|_| [10.0f32, 30.0]).collect();
    assert!(ood_mask(&near, 2, &known, size, &OodConfig::default()).iter().all(|&x| !x));
}

#[test]
fn a_post_is_an_obstacle_and_a_bank_of_grass_is_not() {
    let lethal = |m: &[bool]| m.iter().enumerate().filter(|(_, &x)| x).map(|(i, _)| i).collect::<Vec<_>>();
    // 5 × 3 cells on flat ground (bottom 0): a 3 m post in the middle, a 1.2 m bank of tall
    // grass on the left, a 2.5 m point in an unknown cell on the right.
    let size = [5, 3];
    let mut top = vec![0.1f32; 15];
    let bottom = vec![0.0f32; 15];
    let mut known = vec![true; 15];
    top[7] = 3.0;
    top[5] = 1.2;
    top[9] = 2.5;
    known[9] = false;
    assert_eq!(lethal(&obstacle_mask(&top, &bottom, &known, size, 2.0, 1)), vec![7]);
    // The ground is the lowest point around: a cell on a 2.5 m shelf is not an obstacle
    // against itself alone, but is against its neighbours' lower ground.
    let shelf_bottom: Vec<f32> = (0..15).map(|i| if i == 2 { 2.5 } else { 0.0 }).collect();
    let shelf_top: Vec<f32> = (0..15).map(|i| if i == 2 { 2.6 } else { 0.1 }).collect();
    assert!(lethal(&obstacle_mask(&shelf_top, &shelf_bottom, &known, size, 2.0, 0)).is_empty());
    assert_eq!(lethal(&obstacle_mask(&shelf_top, &shelf_bottom, &known, size, 2.0, 1)), vec![2]);
    // A step of 0 turns the mask off (the paper).
    assert!(lethal(&obstacle_mask(&top, &bottom, &known, size, 0.0, 1)).is_empty());
}

#[test]
fn a_rock_on_open_ground_is_a_small_obstacle_and_a_patch_of_tall_grass_is_not() {
    // 60 × 30 cells of 0.2 m on flat ground: a 1 m rock 1.2 m across at (1.5 m, 3 m), and a
    // 1.2 m patch of tall grass 4 m wide at x 6..10 m; a 0.2 m tussock at (4 m, 1 m).
    let (nx, ny, res) = (60usize, 30usize, 0.2);
    let centre = |i: usize, j: usize| [(i as f64 + 0.5) * res, (j as f64 + 0.5) * res];
    let mut top = vec![0.05f32; nx * ny];
    let bottom = vec![0.0f32; nx * ny];
    let known = vec![true; nx * ny];
    for j in 0..ny {
        for i in 0..nx {
            let [x, y] = centre(i, j);
            if (x - 1.5).hypot(y - 3.0) <= 0.6 {
                top[j * nx + i] = 1.0;
            }
            if (6.0..10.0).contains(&x) {
                top[j * nx + i] = 1.2;
            }
            if (x - 4.0).hypot(y - 1.0) <= 0.3 {
                top[j * nx + i] = 0.2;
            }
        }
    }
    let small = |top: &[f32], known: &[bool], step_m: f64| {
        let config = MapsConfig { small_obstacle_step_m: step_m, ..MapsConfig::default() };
        small_obstacle_mask(top, &bottom, known, [nx, ny], res, &config)
    };
    let mask = small(&top, &known, 0.3);
    let lethal: Vec<[f64; 2]> = (0..nx * ny).filter(|&idx| mask[idx]).map(|idx| centre(idx % nx, idx / nx)).collect();
    // The rock's cells and only they: none of the patch (its ring is patch), nor its edges (half
    // their ring is patch), nor the tussock (below the step).
    assert!(!lethal.is_empty());
    assert!(lethal.iter().all(|p| (p[0] - 1.5).hypot(p[1] - 3.0) <= 0.6 + 1e-9), "{lethal:?}");
    let rock_cells = (0..nx * ny).filter(|&idx| top[idx] == 1.0).count();
    assert_eq!(lethal.len(), rock_cells, "every cell of the rock");
    // The tall-obstacle step (2 m) sees neither; a step of 0 turns the small mask off.
    assert!(obstacle_mask(&top, &bottom, &known, [nx, ny], 2.0, 1).iter().all(|&x| !x));
    assert!(small(&top, &known, 0.0).iter().all(|&x| !x));
    // Seen alone, with its ring unknown, the rock is not judged.
    let only_rock: Vec<bool> = (0..nx * ny).map(|idx| top[idx] == 1.0).collect();
    assert!(small(&top, &only_rock, 0.3).iter().all(|&x| !x));
}

#[test]
fn the_maps_make_a_tall_obstacle_lethal_unless_turned_off() {
    use crate::bev::{FusionConfig, MapConfig};
    let map = MapConfig { resolution_m: 1.0, length_m: 5.0 };
    let mut bev = BevMap::new(&map, &FusionConfig::default(), 2, [0.0, 0.0]).unwrap();
    // Ground points in every cell, and a trunk 4 m tall in the cell at (0.5, 0.5).
    let mut points = vec![];
    for j in -2..3 {
        for i in -2..3 {
            points.push([i as f64 + 0.5, j as f64 + 0.5, 0.0]);
        }
    }
    points.extend([[0.5, 0.5, 1.0], [0.5, 0.5, 4.0]]);
    let descriptors = vec![5.0f32; points.len() * 2];
    bev.fuse(0.0, &points, &descriptors, 0.0).unwrap();
    let config = MapsConfig::default();
    let maps = predict_maps(&bev, None, 1.0, 0.0, &config, &OodConfig::default()).unwrap();
    let trunk = maps.index(maps.cell_of([0.5, 0.5]).unwrap());
    assert_eq!(maps.obstacle().iter().filter(|&&x| x).count(), 1);
    assert!(maps.obstacle()[trunk] && maps.cost()[trunk] == config.lethal_cost as f32);
    let off = MapsConfig { obstacle_step_m: 0.0, ..config.clone() };
    let maps = predict_maps(&bev, None, 1.0, 0.0, &off, &OodConfig::default()).unwrap();
    assert!(!maps.obstacle()[trunk] && maps.cost()[trunk] == off.unknown_cost as f32);
    // The lidar's heights are layers too: the trunk's top and the ground under it.
    let names: Vec<&str> = maps.layers().iter().map(|l| l.name.as_str()).collect();
    assert_eq!(names, layer::ALL);
    assert_eq!((maps.scalar(layer::TOP_Z).unwrap()[trunk], maps.scalar(layer::BOTTOM_Z).unwrap()[trunk]), (4.0, 0.0));
}

#[test]
fn a_layer_is_added_once_and_at_the_grid_s_size() {
    let core = CoreLayers {
        cost: vec![0.1; 4],
        speed_mps: vec![2.0; 4],
        ood: vec![false; 4],
        obstacle: vec![false; 4],
        known: vec![true; 4],
    };
    let wrong = CoreLayers { known: vec![true; 3], ..core.clone() };
    assert!(Maps::new([2, 2], 0.5, [0.0, 0.0], wrong).unwrap_err().to_string().contains("`known` has 3 cells"));
    let mut maps = Maps::new([2, 2], 0.5, [0.0, 0.0], core).unwrap();
    maps.add_layer("slope", LayerValues::Scalar(vec![0.0, 0.1, 0.2, 0.3])).unwrap();
    assert_eq!(maps.scalar("slope"), Some(&[0.0, 0.1, 0.2, 0.3][..]));
    assert!(maps.add_layer("slope", LayerValues::Scalar(vec![0.0; 4])).is_err(), "a name is taken once");
    assert!(maps.add_layer("short", LayerValues::Mask(vec![true; 3])).is_err(), "the grid's size or nothing");
    assert_eq!(maps.layers().len(), 6, "a refused layer leaves the maps as they were");
    assert_eq!(maps.cell_centre_m([1, 0]), [0.75, 0.25]);
}

#[test]
fn negative_costs_are_written_as_zero_unless_asked_to_keep_them() {
    let clamped = MapsConfig::default();
    assert_eq!((clamped.written_cost(-0.3), clamped.written_cost(0.4)), (0.0, 0.4));
    let kept = MapsConfig { clamp_negative_cost: false, ..MapsConfig::default() };
    assert_eq!(kept.written_cost(-0.3), -0.3);
}
