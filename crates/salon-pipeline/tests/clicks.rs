//! The clicks made before driving: on a prior run's frame, at the middle of a clearly visible
//! blob of the class, one per class the robot's paper clicks.

use salon_pipeline::robots::for_world;
use salon_pipeline::sim_source::{click_on_image, click_pixel, prior_clicks, prior_describer, MIN_CLICK_PIXELS};
use salon_vision::spec::BackboneSpec;

#[test]
fn the_click_lands_in_the_middle_of_the_largest_clear_blob() {
    let (w, h) = (40, 30);
    let mut classes = vec![0u8; w * h];
    // A 3 × 40 sliver (120 pixels, but never 7 × 7 of it) and a 9 × 9 square centred at (30, 20).
    for y in 0..3 {
        classes[y * w..y * w + w].fill(5);
    }
    for y in 16..25 {
        classes[y * w + 26..y * w + 35].fill(5);
    }
    assert_eq!(click_pixel(&classes, w, 5), Some([30, 20]));
    // Too few pixels of the class: no click.
    let mut few = vec![0u8; w * h];
    few[10 * w..10 * w + MIN_CLICK_PIXELS - 1].fill(5);
    assert_eq!(click_pixel(&few, w, 5), None);
}

#[test]
fn each_robot_clicks_what_the_paper_clicks_on_a_prior_world() {
    let spec = BackboneSpec::default();
    for (world, expected) in [("offroad", vec!["tree"]), ("park", vec!["tree", "wall"])] {
        let robot = for_world(world, None).unwrap();
        let describer = prior_describer(world, 1000, &robot, &spec).unwrap();
        let labels = prior_clicks(world, 1000, &robot, &describer).unwrap();
        let names: Vec<&str> = labels.iter().map(|l| l.name.as_str()).collect();
        assert_eq!(names, expected, "{world}");
        for label in &labels {
            assert_eq!(label.descriptor.len(), describer.k());
            assert!(label.descriptor.iter().all(|d| d.is_finite()) && label.cost == 1.0);
        }
        // A click on another seed's frames differs: the click depends on the prior world.
        let other = prior_clicks(world, 1001, &robot, &describer).unwrap();
        assert_ne!(other[0].descriptor, labels[0].descriptor, "{world}: the prior seed changed nothing");
    }
    // A class the world lacks is refused by name.
    let mut robot = for_world("offroad", None).unwrap();
    robot.sim.as_mut().unwrap().click_classes = vec!["unicorn".into()];
    let describer = prior_describer("offroad", 1000, &robot, &spec).unwrap();
    let e = prior_clicks("offroad", 1000, &robot, &describer).unwrap_err().to_string();
    assert!(e.contains("unicorn"), "{e}");
    // A person's click outside the image is refused, naming the pixel.
    let image = salon_core::image::RgbImage { width: 8, height: 6, rgb: vec![100; 8 * 6 * 3] };
    let e = click_on_image(&describer, &image, [8, 2], "tree").unwrap_err().to_string();
    assert!(e.contains("outside"), "{e}");
}
