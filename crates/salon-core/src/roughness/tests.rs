use super::fit::{fit, FitConfig};
use super::*;
use crate::rng::SeededRng;

fn stream(rate: f64, seconds: f64, f: impl Fn(f64) -> f64) -> Vec<Sample> {
    let n = (rate * seconds) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / rate;
            Sample { stamp_ns: (t * 1e9).round() as i64, value: f(t) }
        })
        .collect()
}

fn mean_abs_config(weight: f64, offset: f64, scale: f64) -> RoughnessConfig {
    RoughnessConfig {
        terms: vec![Term {
            signal: Signal::Az,
            kind: TermKind::MeanAbs,
            weight,
            f_min_hz: 0.0,
            f_max_hz: f64::INFINITY,
            last_s: 0.0,
        }],
        offset,
        scale,
        ..RoughnessConfig::vertical_only(0.0, 50.0, 1.0)
    }
}

#[test]
fn weighted_sum_offset_scale_and_clip_follow_the_formula() {
    let model = RoughnessModel::new(mean_abs_config(2.0, 0.5, 4.0)).unwrap();
    let mut w = WindowSamples::default();
    w.set(Signal::Az, vec![3.0; 100]);
    // clip((2 · 3 − 0.5) / 4, 0, 1) = 1
    assert_eq!(model.roughness(&w).unwrap(), 1.0);
    w.set(Signal::Az, vec![-1.0; 100]);
    assert!((model.roughness(&w).unwrap() - 0.375).abs() < 1e-12);
    w.set(Signal::Az, vec![0.1; 100]);
    assert_eq!(model.roughness(&w).unwrap(), 0.0);
}

#[test]
fn post_clip_terms_are_added_after_the_clip_as_in_the_reference() {
    let mut c = mean_abs_config(10.0, 0.0, 1.0);
    c.post_clip_terms = vec![Term {
        signal: Signal::Shock,
        kind: TermKind::MeanAbsDiff,
        weight: 1.0,
        f_min_hz: 0.0,
        f_max_hz: f64::INFINITY,
        last_s: 0.6,
    }];
    let model = RoughnessModel::new(c).unwrap();
    let mut w = WindowSamples::default();
    w.set(Signal::Az, vec![1.0; 100]);
    // Shock alternating 0, 0.5: mean |diff| over the last 30 samples = 0.5.
    w.set(Signal::Shock, (0..50).map(|i| if i % 2 == 0 { 0.0 } else { 0.5 }).collect());
    assert!((model.roughness(&w).unwrap() - 1.5).abs() < 1e-12);
}

#[test]
fn normalisation_is_min_max_then_centre() {
    let mut c = mean_abs_config(1.0, 0.0, 1.0);
    c.normalise.insert(Signal::Az, Normalisation { min: 2.0, max: 6.0, centre: 0.5 });
    let model = RoughnessModel::new(c).unwrap();
    let mut w = WindowSamples::default();
    // (5 − 2) / 4 − 0.5 = 0.25
    w.set(Signal::Az, vec![5.0; 100]);
    assert!((model.roughness(&w).unwrap() - 0.25).abs() < 1e-12);
}

#[test]
fn roughness_grows_with_vibration_and_ignores_out_of_band_motion() {
    let c = RoughnessConfig::vertical_only(2.0, 30.0, 1.0);
    let model = RoughnessModel::new(c.clone()).unwrap();
    let mut last = -1.0;
    for amp in [0.0, 0.05, 0.1, 0.2] {
        let az = stream(100.0, 3.0, |t| 9.81 + amp * (std::f64::consts::TAU * 12.0 * t).sin());
        let (series, skipped) = roughness_series(&model, &[(Signal::Az, az)]).unwrap();
        assert_eq!(skipped, 0);
        let r = series[series.len() / 2].roughness;
        assert!(r > last, "amplitude {amp}: {r} not above {last}");
        last = r;
    }
    let slow = stream(100.0, 3.0, |t| 9.81 + 0.2 * (std::f64::consts::TAU * 0.3 * t).sin());
    let (series, _) = roughness_series(&model, &[(Signal::Az, slow)]).unwrap();
    assert!(series.iter().all(|s| s.roughness < 0.1 * last), "0.3 Hz motion leaked into the 2–30 Hz band");
}

#[test]
fn the_reference_atv_parameters_are_reproduced() {
    let c = RoughnessConfig::reference_atv();
    assert!((c.scale - 0.0528488).abs() < 1e-6);
    assert_eq!(c.window_samples(Signal::Az), 100);
    assert_eq!(c.window_samples(Signal::Shock), 50);
    let model = RoughnessModel::new(c).unwrap();
    // A resting vehicle: constant gravity, pad-level shock. The band powers vanish
    // (constant detrend); the roll term is 0.1 · |norm(0) − 0.5| and the result clips at 0.
    let mut w = WindowSamples::default();
    for s in [Signal::Ax, Signal::Ay, Signal::Wy, Signal::Wz] {
        w.set(s, vec![0.0; 100]);
    }
    w.set(Signal::Az, vec![9.81; 100]);
    w.set(Signal::Wx, vec![0.0; 100]);
    w.set(Signal::Shock, vec![6.0; 50]);
    let roll = 0.1 * ((0.0 + 0.55541) / (0.58823 + 0.55541) - 0.5f64).abs();
    let expected = ((roll - 0.002474401263335543) / 0.0528488).clamp(0.0, 1.0);
    assert!((model.roughness(&w).unwrap() - expected).abs() < 1e-6);
}

#[test]
fn gaps_are_skipped_and_bad_streams_refused() {
    let c = RoughnessConfig::vertical_only(2.0, 30.0, 1.0);
    let model = RoughnessModel::new(c.clone()).unwrap();
    let mut az = stream(100.0, 4.0, |t| 9.81 + 0.1 * (40.0 * t).sin());
    az.drain(150..200); // half a second missing
    let (series, skipped) = roughness_series(&model, &[(Signal::Az, az.clone())]).unwrap();
    assert!(skipped >= 10, "{skipped}");
    assert!(!series.is_empty());
    let mut backwards = az.clone();
    backwards.swap(10, 11);
    assert!(matches!(roughness_series(&model, &[(Signal::Az, backwards)]), Err(CoreError::TimeBackwards { .. })));
    let mut nan = az.clone();
    nan[5].value = f64::NAN;
    assert!(matches!(roughness_series(&model, &[(Signal::Az, nan)]), Err(CoreError::NonFinite { .. })));
    assert!(matches!(roughness_series(&model, &[(Signal::Az, az[..50].to_vec())]), Err(CoreError::TooShort { .. })));
    assert!(matches!(roughness_series(&model, &[(Signal::Ax, az)]), Err(CoreError::Empty(_))));
    let mut bad = c.clone();
    bad.terms[0].f_min_hz = 40.0;
    bad.terms[0].f_max_hz = 10.0;
    assert!(matches!(RoughnessModel::new(bad), Err(CoreError::Config { .. })));
}

#[test]
fn streaming_history_refuses_out_of_order_samples_and_keeps_what_it_had() {
    let c = RoughnessConfig::vertical_only(2.0, 30.0, 1.0);
    let mut h = SampleHistory::new(&c);
    for s in stream(100.0, 1.5, |t| t) {
        h.push(Signal::Az, s).unwrap();
    }
    let before = h.window(&c, 1_490_000_000).unwrap();
    assert!(h.push(Signal::Az, Sample { stamp_ns: 0, value: 1.0 }).is_err());
    assert!(h.push(Signal::Az, Sample { stamp_ns: 2_000_000_000, value: f64::NAN }).is_err());
    assert_eq!(h.window(&c, 1_490_000_000).unwrap().get(Signal::Az), before.get(Signal::Az));
}

#[test]
fn fitting_recovers_parameters_that_explain_the_labels() {
    // Ground truth: roughness is the 10–20 Hz band power of az, weight 3.
    let truth = RoughnessConfig {
        terms: vec![Term::band(Signal::Az, 3.0, 10.0, 20.0)],
        ..RoughnessConfig::vertical_only(0.0, 50.0, 1.0)
    };
    let model = RoughnessModel::new(truth.clone()).unwrap();
    let mut rng = SeededRng::new(4);
    let mut windows = vec![];
    let mut labels = vec![];
    for _ in 0..60 {
        let (a_in, a_out) = (0.5 * rng.uniform(), 0.5 * rng.uniform());
        let (f_in, f_out) = (11.0 + 8.0 * rng.uniform(), 25.0 + 20.0 * rng.uniform());
        let x: Vec<f64> = (0..100)
            .map(|i| {
                let t = i as f64 / 100.0;
                a_in * (std::f64::consts::TAU * f_in * t).sin()
                    + a_out * (std::f64::consts::TAU * f_out * t).sin()
                    + 0.01 * rng.normal()
            })
            .collect();
        let mut w = WindowSamples::default();
        w.set(Signal::Az, x);
        labels.push(model.roughness(&w).unwrap());
        windows.push(w);
    }
    // Start from the wrong band and weight.
    let start = RoughnessConfig { terms: vec![Term::band(Signal::Az, 1.0, 2.0, 45.0)], ..truth.clone() };
    let result = fit(&start, &windows, &labels, &FitConfig::default()).unwrap();
    assert!(result.initial_l1_error > 2.0, "{}", result.initial_l1_error);
    assert!(
        result.l1_error < 0.05 * result.initial_l1_error,
        "fitted {} from {}",
        result.l1_error,
        result.initial_l1_error
    );
    let t = &result.config.terms[0];
    // Bins below 10 Hz hold almost no power in this data, so a lower edge a little under 10 explains it as well.
    assert!(
        t.f_min_hz > 6.0 && t.f_min_hz <= 11.0 && t.f_max_hz >= 19.0 && t.f_max_hz < 26.0,
        "band [{}, {}]",
        t.f_min_hz,
        t.f_max_hz
    );
    assert!(fit(&start, &windows, &labels[..3], &FitConfig::default()).is_err());
    let mut bad = labels.clone();
    bad[0] = 1.5;
    assert!(fit(&start, &windows, &bad, &FitConfig::default()).is_err());
}
