//! `salon bench appearance`: does the simulated world give the answer away by its colours?
//!
//! A colour-only per-pixel classifier (the Bayes rule on a joint RGB histogram, the best any
//! colour-only classifier can do up to the binning) is trained on the class-id frames of one
//! world seed and tested on another's. Look-alike pairs (the world's `look_alikes`) must be
//! confused in at least a fifth of their pixels: only experience, not colour, tells them apart.

use anyhow::Result;
use salon_pipeline::robots::for_world;
use salon_pipeline::scenario::{figure_eight_follower, scenario, start_state};
use salon_sim::camera::SKY_CLASS;
use salon_sim::sim::{SensorEvent, Simulator};
use serde::Serialize;
use std::fmt::Write;

/// What the bench runs; every field is a command-line option with this default.
#[derive(Debug, Clone)]
pub struct AppearanceArgs {
    pub world: String,
    pub train_seed: u64,
    pub test_seed: u64,
    /// Frames per seed, one every `every_s` seconds of driving the course.
    pub frames: usize,
    pub every_s: f64,
    /// Histogram bins per colour channel.
    pub bins: usize,
}

impl Default for AppearanceArgs {
    fn default() -> Self {
        AppearanceArgs { world: "offroad".into(), train_seed: 1, test_seed: 2, frames: 60, every_s: 1.0, bins: 32 }
    }
}

/// The class names, the confusion matrix (`[true][predicted]`, pixel counts; sky left out) and
/// each look-alike pair's confusion.
#[derive(Debug, Clone)]
pub struct AppearanceResult {
    pub classes: Vec<String>,
    pub confusion: Vec<Vec<u64>>,
    pub pairs: Vec<PairConfusion>,
}

#[derive(Debug, Clone, Serialize)]
pub struct PairConfusion {
    pub pair: [String; 2],
    /// Test pixels of the two classes.
    pub pixels: u64,
    /// Share of them labelled as the other class of the pair.
    pub confused: f64,
}

/// Class-id frames of one world seed: the robot follows the course at 40 % of its top speed and
/// a frame is kept every `every_s` seconds.
pub fn frames_with_classes(world: &str, seed: u64, frames: usize, every_s: f64) -> Result<Vec<(Vec<u8>, Vec<u8>)>> {
    anyhow::ensure!(frames > 0 && every_s > 0.0, "need at least one frame and a positive interval");
    let robot = for_world(world, None)?;
    let (world, vehicle, sensors) = scenario(world, &robot, seed)?;
    let speed = 0.4 * vehicle.max_speed_mps;
    let (_, mut follower) = figure_eight_follower(&world, (2.0 * vehicle.wheelbase_m).max(3.0 * speed * 0.8), speed)?;
    let start = start_state(&world);
    let mut sim = Simulator::new(world, vehicle, sensors, start, seed)?;
    let every = ((every_s * sim.sensors.camera.rate_hz).round() as usize).max(1);
    let (mut seen, mut out) = (0usize, vec![]);
    while out.len() < frames {
        let command = follower.command(&sim.state, &sim.vehicle);
        for event in sim.advance(&command) {
            if let SensorEvent::CameraDue { .. } = event {
                if seen % every == 0 && out.len() < frames {
                    let (image, classes) = sim.render_camera_with_classes();
                    out.push((image.rgb, classes));
                }
                seen += 1;
            }
        }
    }
    Ok(out)
}

fn bin_of(rgb: &[u8], bins: usize) -> usize {
    let q = |v: u8| v as usize * bins / 256;
    (q(rgb[0]) * bins + q(rgb[1])) * bins + q(rgb[2])
}

/// Trains on one seed's frames, tests on the other's.
pub fn run(args: &AppearanceArgs) -> Result<AppearanceResult> {
    anyhow::ensure!((2..=64).contains(&args.bins), "--bins must lie in 2..=64");
    anyhow::ensure!(args.train_seed != args.test_seed, "train and test on different world seeds");
    let config = salon_pipeline::scenario::world_config(&args.world)?;
    let classes: Vec<String> = config.classes.iter().map(|c| c.name.clone()).collect();
    let n = classes.len();
    let cube = args.bins * args.bins * args.bins;
    let mut counts = vec![vec![0u32; cube]; n];
    let mut totals = vec![0u64; n];
    for (rgb, ids) in frames_with_classes(&args.world, args.train_seed, args.frames, args.every_s)? {
        for (pixel, &id) in rgb.chunks_exact(3).zip(&ids) {
            if id != SKY_CLASS && (id as usize) < n {
                counts[id as usize][bin_of(pixel, args.bins)] += 1;
                totals[id as usize] += 1;
            }
        }
    }
    let all: u64 = totals.iter().sum();
    anyhow::ensure!(all > 0, "the training frames saw no ground");
    // Bayes rule per bin: the class with the most training pixels there (the prior smooths empty
    // bins towards the commonest class).
    let predict: Vec<u8> = (0..cube)
        .map(|b| {
            let score = |c: usize| counts[c][b] as f64 + totals[c] as f64 / all as f64;
            (0..n).fold(0, |best, c| if score(c) > score(best) { c } else { best }) as u8
        })
        .collect();
    let mut confusion = vec![vec![0u64; n]; n];
    for (rgb, ids) in frames_with_classes(&args.world, args.test_seed, args.frames, args.every_s)? {
        for (pixel, &id) in rgb.chunks_exact(3).zip(&ids) {
            if id != SKY_CLASS && (id as usize) < n {
                confusion[id as usize][predict[bin_of(pixel, args.bins)] as usize] += 1;
            }
        }
    }
    let pairs = config
        .look_alikes
        .iter()
        .map(|pair| {
            let a = classes.iter().position(|c| *c == pair[0]).unwrap_or(0);
            let b = classes.iter().position(|c| *c == pair[1]).unwrap_or(0);
            let pixels: u64 = confusion[a].iter().sum::<u64>() + confusion[b].iter().sum::<u64>();
            let confused = (confusion[a][b] + confusion[b][a]) as f64 / pixels.max(1) as f64;
            PairConfusion { pair: pair.clone(), pixels, confused }
        })
        .collect();
    Ok(AppearanceResult { classes, confusion, pairs })
}

impl AppearanceResult {
    /// Share of class `a`'s test pixels labelled `b` (0 when `a` was not seen).
    pub fn rate(&self, a: &str, b: &str) -> f64 {
        let (Some(i), Some(j)) = (self.classes.iter().position(|c| c == a), self.classes.iter().position(|c| c == b))
        else {
            return 0.0;
        };
        self.confusion[i][j] as f64 / self.confusion[i].iter().sum::<u64>().max(1) as f64
    }

    /// The report: the confusion matrix in per cent of each true class's pixels, the accuracy,
    /// and each pair's confusion; with `json`, one JSON object per pair instead.
    pub fn report(&self, args: &AppearanceArgs, json: bool) -> String {
        let mut out = String::new();
        if json {
            for p in &self.pairs {
                let line = serde_json::json!({
                    "world": args.world, "train_seed": args.train_seed, "test_seed": args.test_seed,
                    "pair": p.pair, "pixels": p.pixels, "confused": p.confused,
                });
                let _ = writeln!(out, "{line}");
            }
            return out;
        }
        let _ = writeln!(
            out,
            "# Colour-only classifier, {} world: trained on seed {}, tested on seed {} ({} frames each, {} bins per channel)\n",
            args.world, args.train_seed, args.test_seed, args.frames, args.bins
        );
        let seen: Vec<usize> = (0..self.classes.len()).filter(|&i| self.confusion[i].iter().sum::<u64>() > 0).collect();
        let _ = write!(out, "| true \\ predicted (%) | pixels |");
        for &j in &seen {
            let _ = write!(out, " {} |", self.classes[j]);
        }
        let _ = write!(out, "\n|---|---:|");
        for _ in &seen {
            let _ = write!(out, "---:|");
        }
        out.push('\n');
        let (mut right, mut total) = (0u64, 0u64);
        for &i in &seen {
            let row_total: u64 = self.confusion[i].iter().sum();
            right += self.confusion[i][i];
            total += row_total;
            let _ = write!(out, "| {} | {row_total} |", self.classes[i]);
            for &j in &seen {
                let _ = write!(out, " {:.1} |", 100.0 * self.confusion[i][j] as f64 / row_total as f64);
            }
            out.push('\n');
        }
        let _ = writeln!(out, "\nPixel accuracy {:.1} %.\n", 100.0 * right as f64 / total.max(1) as f64);
        for p in &self.pairs {
            let _ = writeln!(
                out,
                "Look-alike pair {} / {}: {:.1} % of their {} pixels labelled as the other (goal ≥ 20 %).",
                p.pair[0],
                p.pair[1],
                100.0 * p.confused,
                p.pixels
            );
        }
        out
    }
}
