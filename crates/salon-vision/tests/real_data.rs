//! The built-in backbone and the projection on real data (`../shared/data/real`) and on the simulator.

use salon_core::bev::{BevMap, FusionConfig, MapConfig};
use salon_core::camera::Pinhole;
use salon_core::codebook::KMeansConfig;
use salon_core::image::RgbImage;
use salon_core::transform::Rigid;
use salon_io::image::read_png;
use salon_vision::backbone::{Backbone, FeatureImage};
use salon_vision::builtin::{BuiltinBackbone, BuiltinConfig};
use salon_vision::camera::{project_points, ProjectionConfig};

/// A row-major 4 × 4 matrix (here the projective `lidar2img`) applied to a point: its first three rows.
fn apply_rows(m: &[[f64; 4]; 4], p: [f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3])
}
use salon_vision::labels::{check_codebook, click_descriptor, fit_codebook};
mod common;
use common::real;

fn matrix(text: &str, name: &str) -> [[f64; 4]; 4] {
    let line = text.lines().find(|l| l.starts_with(&format!("{name}:"))).unwrap_or_else(|| panic!("no {name}"));
    let v: Vec<f64> = line.split_whitespace().skip(1).map(|x| x.parse().unwrap()).collect();
    std::array::from_fn(|r| std::array::from_fn(|c| v[r * 4 + c]))
}

/// How well the features separate the classes: a 5-nearest-neighbour vote on
/// z-scored features, trained on a checkerboard of 8 × 8 blocks of feature pixels
/// and tested on the other blocks (blocks, not pixels, so that a test pixel's
/// immediate neighbours are not in the training set).
fn separability(f: &FeatureImage, label: impl Fn(usize, usize) -> Option<usize>, classes: usize) -> (f64, usize) {
    let c = f.channels;
    let n = f.width * f.height;
    let stats: Vec<(f64, f64)> = (0..c)
        .map(|ch| {
            let plane = &f.data[ch * n..(ch + 1) * n];
            let mean = plane.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
            let var = plane.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
            (mean, var.sqrt().max(1e-9))
        })
        .collect();
    let z =
        |v: Vec<f32>| -> Vec<f32> { v.iter().zip(&stats).map(|(&x, (m, s))| ((x as f64 - m) / s) as f32).collect() };
    let (mut train, mut test) = (vec![], vec![]);
    for y in 0..f.height {
        for x in 0..f.width {
            let Some(l) = label(x, y) else { continue };
            let v = z(f.at(x, y));
            if (x / 8 + y / 8) % 2 == 0 {
                train.push((l, v))
            } else {
                test.push((l, v))
            }
        }
    }
    let mut confusion = vec![vec![0usize; classes]; classes];
    for (l, v) in &test {
        let mut best: Vec<(f32, usize)> =
            train.iter().map(|(tl, tv)| (tv.iter().zip(v).map(|(a, b)| (a - b) * (a - b)).sum::<f32>(), *tl)).collect();
        best.select_nth_unstable_by(4, |a, b| a.0.total_cmp(&b.0));
        let mut votes = vec![0usize; classes];
        for (_, k) in &best[..5] {
            votes[*k] += 1;
        }
        let vote = (0..classes).max_by_key(|&k| (votes[k], std::cmp::Reverse(k))).unwrap_or(0);
        confusion[*l][vote] += 1;
    }
    eprintln!("confusion (rows: truth): {confusion:?}");
    let correct: usize = (0..classes).map(|k| confusion[k][k]).sum();
    (correct as f64 / test.len() as f64, test.len())
}

#[test]
fn builtin_features_separate_the_freiburg_forest_classes() {
    let (Some(img), Some(pred)) = (
        real("images/freiburg_forest_adapnetpp/forest2.png"),
        real("images/freiburg_forest_adapnetpp/forest2_pred_v2.png"),
    ) else {
        return;
    };
    let image = read_png(&img).unwrap();
    let labels = read_png(&pred).unwrap();
    let palette = [[170, 170, 170], [0, 255, 0], [102, 102, 51], [0, 120, 255]]; // trail, grass, vegetation, sky
                                                                                 // The 768 × 384 frame at full resolution, and as the default reads it: shrunk by 2 to fit
                                                                                 // `max_width_px` (640), each feature pixel then 8 input pixels wide.
    for (max_width_px, shape, stride) in [(0, (192, 96, 27), 4.0), (640, (96, 48, 27), 8.0)] {
        let backbone = BuiltinBackbone::new(BuiltinConfig { max_width_px, ..BuiltinConfig::default() }).unwrap();
        let f = backbone.features(&image).unwrap();
        assert_eq!((f.width, f.height, f.channels), shape);
        assert_eq!(f.stride, [stride; 2]);
        let s = f.stride[0] as usize;
        let (accuracy, n) =
            separability(&f, |x, y| palette.iter().position(|p| *p == labels.pixel(x * s + s / 2, y * s + s / 2)), 4);
        eprintln!("Freiburg forest2, max_width_px {max_width_px}: 5-NN accuracy {accuracy:.3} on {n} feature pixels");
        assert!(accuracy > 0.85, "max_width_px {max_width_px}: accuracy {accuracy}");
    }
}

#[test]
fn builtin_features_separate_the_simulator_terrain_classes() {
    use salon_core::transform::Rigid;
    use salon_sim::camera::{render_with_classes, CameraConfig, SKY_CLASS};
    use salon_sim::world::{World, WorldConfig};
    let mut cfg = WorldConfig::offroad();
    cfg.size_m = 120.0;
    cfg.course_radius_m = 20.0;
    let world = World::generate(cfg, 4).unwrap();
    let cam = CameraConfig { width: 320, height: 240, ..CameraConfig::default() };
    let backbone = BuiltinBackbone::new(BuiltinConfig::default()).unwrap();
    let classes = world.config.classes.len();
    let (mut total, mut weight) = (0.0, 0.0);
    for (i, yaw) in [0.0f64, 1.5, 3.0, 4.5].iter().enumerate() {
        let c = world.course[i * 3 % world.course.len()];
        let pose = Rigid::from_ypr(*yaw, 0.0, 0.0, [c[0], c[1], world.ground_height(c[0], c[1]) + 0.6])
            .compose(&cam.robot_from_camera());
        let (image, class) = render_with_classes(&world, &cam, &pose, i as u64);
        let rgb = RgbImage::new(image.width, image.height, image.rgb).unwrap();
        let f = backbone.features(&rgb).unwrap();
        let s = f.stride[0] as usize;
        // Only ground within ~25 m (rows in the lower half), where cells are larger than a feature pixel.
        let (acc, n) = separability(
            &f,
            |x, y| {
                let k = class[(y * s + s / 2) * image.width + x * s + s / 2];
                (k != SKY_CLASS && y * s > image.height / 2).then_some(k as usize)
            },
            classes,
        );
        total += acc * n as f64;
        weight += n as f64;
    }
    let accuracy = total / weight;
    eprintln!("simulator offroad: 5-NN accuracy {accuracy:.3} over {weight} feature pixels");
    assert!(accuracy > 0.8, "accuracy {accuracy}");
}

#[test]
fn kitti_points_project_where_the_calibration_says_and_lift_into_a_bev_grid() {
    let Some(dir) = real("kitti_frame_000008") else { return };
    let calib = std::fs::read_to_string(dir.join("000008_calib_from_pkl.txt")).unwrap();
    let p2 = matrix(&calib, "CAM2_cam2img");
    let lidar2cam = matrix(&calib, "CAM2_lidar2cam");
    let lidar2img = matrix(&calib, "CAM2_lidar2img");
    let bytes = std::fs::read(dir.join("000008.bin")).unwrap();
    let points = salon_vision::labels::parse_points(&bytes, 4, "000008.bin").unwrap();
    assert_eq!(points.len(), 17_238);
    let image = read_png(&dir.join("000008.png")).unwrap();
    // P2 = K [I | t]: fold t = K⁻¹ · p₄ into the extrinsics so that the pinhole model is exact.
    let (fx, fy, cx, cy) = (p2[0][0], p2[1][1], p2[0][2], p2[1][2]);
    let tz = p2[2][3];
    let t = [(p2[0][3] - cx * tz) / fx, (p2[1][3] - cy * tz) / fy, tz];
    let mut rows = lidar2cam;
    for r in 0..3 {
        rows[r][3] += t[r];
    }
    let camera_from_lidar = Rigid::from_rows(&rows, "CAM2_lidar2cam").unwrap();
    let k = Pinhole { fx, fy, cx, cy, width: image.width, height: image.height };
    let mut inside = 0;
    for p in &points {
        let c = camera_from_lidar.apply(*p);
        let Some(uv) = k.project(c) else { continue };
        let h = apply_rows(&lidar2img, *p);
        if h[2] <= 0.0 {
            continue;
        }
        let reference = [h[0] / h[2], h[1] / h[2]];
        if !(reference[0] >= 0.0
            && reference[1] >= 0.0
            && reference[0] < image.width as f64
            && reference[1] < image.height as f64)
        {
            continue;
        }
        inside += 1;
        let err = (uv[0] - reference[0]).hypot(uv[1] - reference[1]);
        assert!(err < 0.5, "point {p:?}: {uv:?} vs calibration {reference:?}");
    }
    assert!(inside > 15_000, "{inside} points in the image");

    // Features onto the points, descriptors through a codebook, into a BEV map (lidar frame as the world).
    let backbone = BuiltinBackbone::new(BuiltinConfig::default()).unwrap();
    let (features, kf) = backbone.features_with_intrinsics(&image, &k).unwrap();
    let projected = project_points(&points, &camera_from_lidar, &kf, &features, &ProjectionConfig::default()).unwrap();
    assert!(projected.indices.len() > 10_000, "only {} points took a feature", projected.indices.len());
    let without_test = project_points(
        &points,
        &camera_from_lidar,
        &kf,
        &features,
        &ProjectionConfig { depth_test: false, ..Default::default() },
    )
    .unwrap();
    assert!(without_test.indices.len() >= projected.indices.len());
    let codebook =
        fit_codebook(std::slice::from_ref(&image), &backbone, 4000, &KMeansConfig { k: 8, ..Default::default() })
            .unwrap();
    check_codebook(&codebook, &backbone).unwrap();
    let descriptors = codebook.descriptors(&projected.features).unwrap();
    let kept: Vec<[f64; 3]> = projected.indices.iter().map(|&i| points[i]).collect();
    let mut bev =
        BevMap::new(&MapConfig { resolution_m: 0.5, length_m: 100.0 }, &FusionConfig::default(), 8, [0.0, 0.0])
            .unwrap();
    let used = bev.fuse(0.0, &kept, &descriptors, 0.0).unwrap();
    let (cells, d) = bev.known_cells();
    eprintln!(
        "KITTI: {inside} points in the image, {} with features, {used} in the map, {} known cells",
        projected.indices.len(),
        cells.len()
    );
    assert!(cells.len() > 500 && d.iter().all(|v| v.is_finite() && *v >= 0.0));
    // A click on the road in front of the car gives a descriptor of the codebook's length.
    let label = click_descriptor(&image, &backbone, &codebook, [620, 340], 6).unwrap();
    assert_eq!(label.len(), 8);
    assert!(click_descriptor(&image, &backbone, &codebook, [5000, 1], 6).is_err());
    let other = BuiltinBackbone::new(BuiltinConfig { stride: 8, ..Default::default() }).unwrap();
    assert!(check_codebook(&codebook, &other).is_err());
}
