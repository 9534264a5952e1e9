//! Times GP prediction at the reference's sizes: `cargo run --release -p salon-core --example gp_timing`.
use salon_core::gp::{ExactGp, GpConfig, Hyperparameters};
use salon_core::rng::SeededRng;
use std::time::Instant;

fn main() {
    let d = 9;
    let mut rng = SeededRng::new(0);
    for (n, m) in [(416usize, 10_000usize), (416, 62_500)] {
        let x: Vec<f64> = (0..n * d).map(|_| rng.normal()).collect();
        let y: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        let xt: Vec<f64> = (0..m * d).map(|_| rng.normal()).collect();
        let cfg = GpConfig::default();
        let h = Hyperparameters::from_config(&cfg, d).unwrap();
        let t = Instant::now();
        let gp = ExactGp::fit(&x, &y, d, h, &cfg).unwrap();
        let fit = t.elapsed();
        let t = Instant::now();
        let (mean, _) = gp.predict(&xt).unwrap();
        let predict = t.elapsed();
        println!(
            "n = {n}, cells = {m}: fit {:.1} ms, predict mean+variance {:.1} ms ({:.2} µs/cell) [{}]",
            fit.as_secs_f64() * 1e3,
            predict.as_secs_f64() * 1e3,
            predict.as_secs_f64() * 1e6 / m as f64,
            mean.len()
        );
    }
}
