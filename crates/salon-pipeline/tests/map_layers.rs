//! Adding a map layer is a change in one place: a layer added to the maps reaches the GridMap
//! message, the pictures and the planner's map without a line elsewhere (docs/design.md,
//! "where to make a change").

use salon_core::maps::{layer, CoreLayers, LayerValues, Maps};
use salon_io::Value;
use salon_pipeline::picture::figure::layer_figure;
use salon_pipeline::replay::gridmap_layers;

fn maps_with_a_new_layer() -> Maps {
    let n = 3 * 2;
    let core = CoreLayers {
        cost: vec![0.2; n],
        speed_mps: vec![3.0; n],
        ood: vec![false; n],
        // Cell [1, 1] (index 4) holds a tall obstacle.
        obstacle: (0..n).map(|i| i == 4).collect(),
        known: vec![true; n],
    };
    let mut maps = Maps::new([3, 2], 0.5, [10.0, 20.0], core).unwrap();
    maps.add_layer("relief_m", LayerValues::Scalar((0..n).map(|i| i as f32 * 0.01).collect())).unwrap();
    maps
}

#[test]
fn a_new_layer_reaches_the_grid_map_message_by_name() {
    let maps = maps_with_a_new_layer();
    let layers = gridmap_layers(&maps);
    let names: Vec<&str> = layers.iter().map(|(n, _)| *n).collect();
    assert_eq!(names, [layer::COST, layer::SPEED, layer::OOD, layer::OBSTACLE, layer::KNOWN, "relief_m"]);
    // Masks as 0 / 1; the new layer's values as they were.
    assert_eq!(layers[3].1[..], [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    assert_eq!(layers[5].1[5], 5.0 * 0.01f32);
    let grid = salon_io::messages::GridLayers {
        stamp_ns: 1,
        frame: "odom",
        size: maps.size,
        resolution_m: maps.resolution_m,
        origin_m: maps.origin_m,
        z_m: 0.0,
        layers: layers.iter().map(|(n, v)| (*n, v.as_ref())).collect(),
    };
    let message = salon_io::messages::grid_map_value(&grid).unwrap();
    let Some(Value::List(written)) = message.field("layers") else { panic!("no layers in {message:?}") };
    let written: Vec<&str> =
        written.iter().filter_map(|v| if let Value::Str(s) = v { Some(s.as_str()) } else { None }).collect();
    assert_eq!(written, names);
}

#[test]
fn a_new_layer_has_a_picture_and_the_planner_reads_the_maps_as_before() {
    let maps = maps_with_a_new_layer();
    let figure = layer_figure(&maps, "relief_m", 6.0, "relief", None).expect("a figure of the new layer");
    assert!(figure.width > 0 && figure.height > 0);
    assert!(layer_figure(&maps, "no_such_layer", 6.0, "-", None).is_none());
    let outside = salon_nav::nav_map::CellValue::flat(0.5, 3.0);
    let nav = salon_nav::nav_map::NavMap::from_maps(&maps, &[0.2; 6], [2.0, 6.0], 0.95, outside).unwrap();
    assert!(nav.value_at(10.75, 20.75).lethal, "the obstacle layer is lethal for the planner");
    assert!(!nav.value_at(10.25, 20.25).lethal);
}
