//! The benchmark world does not give the answer away: look-alike classes fool a colour-only
//! classifier while driving at least 3× rougher, and a class is not one roughness.

use salon_eval::appearance_bench::{run, AppearanceArgs};
use salon_eval::truth::SimTruth;
use salon_pipeline::robots::{for_world, sim_of};
use salon_pipeline::scenario::scenario;

#[test]
fn a_colour_only_classifier_confuses_each_look_alike_pair_but_not_distinct_classes() {
    let args = AppearanceArgs { frames: 16, every_s: 2.0, ..AppearanceArgs::default() };
    let result = run(&args).unwrap();
    assert_eq!(result.pairs.len(), 2, "the offroad world names two look-alike pairs");
    for pair in &result.pairs {
        assert!(pair.pixels > 10_000, "{:?}: only {} test pixels", pair.pair, pair.pixels);
        assert!(pair.confused >= 0.2, "{:?} confused in only {:.1} % of pixels", pair.pair, 100.0 * pair.confused);
    }
    // The classifier itself works: classes that look different are told apart.
    for (a, b) in [("trail", "short_grass"), ("tall_vegetation", "packed_gravel"), ("short_grass", "rough_gravel")] {
        let confused = result.rate(a, b) + result.rate(b, a);
        assert!(confused < 0.2, "{a} / {b} confused at {confused}: the classifier fails on distinct classes");
    }
}

#[test]
fn look_alikes_drive_at_least_three_times_rougher_and_the_roughness_field_varies_within_a_class() {
    let atv = for_world("offroad", None).unwrap();
    let (world, vehicle, _) = scenario("offroad", &atv, 1).unwrap();
    let truth = SimTruth::new(&world, &vehicle, &atv.salon.roughness);
    let class = |n: &str| world.config.class_index(n).unwrap();
    assert_eq!(sim_of(&atv).unwrap().vehicle.max_speed_mps, vehicle.max_speed_mps);
    for pair in &world.config.look_alikes {
        let (smooth, rough) = (class(&pair[0]), class(&pair[1]));
        for speed in [2.0, 4.0, 6.0] {
            let (a, b) = (truth.class_roughness(smooth, speed), truth.class_roughness(rough, speed));
            assert!(b >= 3.0 * a && b > 0.0, "{pair:?} at {speed} m/s: roughness {a} against {b}");
        }
    }
    // The field: over the world, the factor on one class's roughness spans well beyond ±20 %.
    let factors: Vec<f64> = (0..40)
        .flat_map(|i| (0..40).map(move |j| (i as f64 * 5.0, j as f64 * 5.0)))
        .map(|(x, y)| world.roughness_factor(x, y))
        .collect();
    let (lo, hi) = factors.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &f| (lo.min(f), hi.max(f)));
    assert!(lo < 0.85 && hi > 1.2, "roughness factor only spans {lo}..{hi}");
    let gravel = class("rough_gravel");
    let (r_lo, r_hi) = (truth.roughness_with_factor(gravel, lo, 3.0), truth.roughness_with_factor(gravel, hi, 3.0));
    assert!(r_hi > 1.5 * r_lo, "rough gravel at 3 m/s: {r_lo} where smoothest, {r_hi} where roughest");
}
