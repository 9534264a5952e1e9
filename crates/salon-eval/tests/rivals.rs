//! The rivals trained on other worlds, against the simulator's ground truth: the segmenter
//! against the class-id frames of a world it never saw, the roughness lines against the
//! suspension's analytic response, and the geometry search against the hand-set defaults.

use salon_eval::closed_loop::LoopConfig;
use salon_eval::rivals::{segmenter_recall, train_rivals};
use salon_eval::truth::SimTruth;
use salon_nav::metrics::kendall_tau;
use salon_pipeline::robots::for_world;
use salon_pipeline::sim_source::prior_describer;
use salon_vision::spec::BackboneSpec;

#[test]
fn the_rivals_learn_what_their_training_worlds_show() {
    let config = LoopConfig::default().for_run("offroad", 1, 1);
    let atv = for_world("offroad", None).unwrap();
    let describer = prior_describer("offroad", config.prior_seed, &atv, &BackboneSpec::default()).unwrap();
    let rivals = train_rivals(&config, &atv, &describer, 2, 60.0).unwrap();
    let model = &rivals.semantic;
    let class = |name: &str| model.classes.iter().position(|c| c == name).unwrap();

    // The segmenter on a world seed it was not trained on, against that world's class-id frames:
    // the large terrains are recognised, far above chance (a twelfth).
    let recall = segmenter_recall(model, &describer, "offroad", 3000, 10).unwrap();
    for name in ["trail", "tall_vegetation"] {
        let (pixels, r) = recall[class(name)];
        assert!(pixels > 1000 && r > 0.5, "{name}: recall {r} over {pixels} pixels");
    }

    // The roughness measured per class rank the classes as the suspension's response does.
    let (world, vehicle, _) = salon_pipeline::scenario::scenario("offroad", &atv, 3000).unwrap();
    let truth = SimTruth::new(&world, &vehicle, &atv.salon.roughness);
    let speed = 0.5 * vehicle.max_speed_mps;
    let (mut fitted, mut true_r) = (vec![], vec![]);
    for (c, line) in model.lines.iter().enumerate() {
        if let Some([a, b]) = line {
            fitted.push(a + b * speed);
            true_r.push(truth.class_roughness(c, speed));
        }
    }
    assert!(fitted.len() >= 5, "only {} classes measured", fitted.len());
    let tau = kendall_tau(&fitted, &true_r).unwrap();
    assert!(tau >= 0.6, "measured against true roughness: τ = {tau} ({fitted:?} vs {true_r:?})");

    // The geometry search finds lethal thresholds at least as good, by its own criterion (F1 of
    // the lethal cells), as the hand-set defaults, which lie on its grid.
    let f1 = |step: f64, slope: f64| {
        let (mut tp, mut fp, mut missed) = (0.0, 0.0, 0.0);
        for s in &rivals.geometry.samples {
            let flagged = s.features[1] > step || s.features[0] > slope;
            match (s.lethal, flagged) {
                (true, true) => tp += 1.0,
                (true, false) => missed += 1.0,
                (false, true) => fp += 1.0,
                _ => {}
            }
        }
        2.0 * tp / (2.0 * tp + fp + missed)
    };
    let defaults = salon_nav::geometry::GeometryConfig::default();
    let searched = rivals.geometry.search(&defaults, 0.3, vehicle.max_speed_mps).unwrap();
    assert!(
        f1(searched.lethal_step_m, searched.lethal_slope_rad) >= f1(defaults.lethal_step_m, defaults.lethal_slope_rad),
        "searched {searched:?}"
    );
    assert_eq!(searched.max_speed_mps, vehicle.max_speed_mps);
}
