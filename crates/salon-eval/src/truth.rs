//! What the simulator knows and the methods do not: the true roughness of every class at
//! every speed, for the judge and the oracle.

use salon_core::roughness::RoughnessConfig;
use salon_nav::metrics::GroundTruth;
use salon_sim::vehicle::VehicleConfig;
use salon_sim::world::World;

/// The simulator's ground truth for the judge and the oracle: true roughness per class,
/// tabulated over speed, with the roughness signal the robot's profile measures (its
/// `salon.roughness`, the IMU's band power, which is also what the judge averages). It holds no
/// reference to the world, so it is built once per world; [`SimTruth::on`] pairs it with one.
pub struct SimTruth {
    speed_step: f64,
    /// `[class][speed index]`: the weighted band power where the roughness field is 1.
    table: Vec<Vec<f64>>,
    roughness: RoughnessConfig,
}

impl SimTruth {
    pub fn new(world: &World, vehicle: &VehicleConfig, roughness: &RoughnessConfig) -> SimTruth {
        let speed_step = vehicle.max_speed_mps / 40.0;
        let table = (0..world.config.classes.len())
            .map(|c| {
                (0..=41)
                    .map(|i| {
                        salon_sim::sim::expected_weighted_band_power(
                            world,
                            vehicle,
                            c,
                            i as f64 * speed_step,
                            roughness,
                        )
                    })
                    .collect()
            })
            .collect();
        SimTruth { speed_step, table, roughness: roughness.clone() }
    }

    /// For the training cache: the table, its speed step first.
    pub(crate) fn encode(&self, e: &mut crate::training_cache::Encoder) {
        e.f64(self.speed_step);
        e.usize(self.table.len());
        self.table.iter().for_each(|row| e.f64s(row));
    }

    /// What [`SimTruth::encode`] wrote, with the robot's roughness signal (part of the cache key).
    pub(crate) fn decode(
        d: &mut crate::training_cache::Decoder,
        roughness: &RoughnessConfig,
    ) -> anyhow::Result<SimTruth> {
        let speed_step = d.f64()?;
        let rows = d.count(8)?;
        let table = (0..rows).map(|_| d.f64s()).collect::<anyhow::Result<Vec<_>>>()?;
        anyhow::ensure!(table.iter().all(|r| r.len() >= 2), "a truth table row of fewer than two speeds");
        Ok(SimTruth { speed_step, table, roughness: roughness.clone() })
    }

    /// The truth about `world` (the one the table was built from), for the judge.
    pub fn on<'a>(&'a self, world: &'a World) -> WorldTruth<'a> {
        WorldTruth { truth: self, world }
    }

    /// The weighted band power of a class at a speed where the roughness field is 1 (linear
    /// between tabulated speeds).
    fn band_power(&self, class: usize, speed_mps: f64) -> f64 {
        let row = &self.table[class];
        let u = (speed_mps.max(0.0) / self.speed_step).min((row.len() - 1) as f64);
        let i = (u.floor() as usize).min(row.len() - 2);
        let f = u - i as f64;
        row[i] + (row[i + 1] - row[i]) * f
    }

    /// True roughness of a class at a speed where the roughness field's factor is `factor`.
    pub fn roughness_with_factor(&self, class: usize, factor: f64, speed_mps: f64) -> f64 {
        salon_sim::sim::roughness_of_band_power(factor * factor * self.band_power(class, speed_mps), &self.roughness)
    }

    /// True roughness of a class at a speed where the roughness field is 1 (the class's median).
    pub fn class_roughness(&self, class: usize, speed_mps: f64) -> f64 {
        self.roughness_with_factor(class, 1.0, speed_mps)
    }

    /// The fastest tabulated speed at which a class stays within `r_max` where the roughness
    /// field's factor is `factor`.
    pub fn speed_limit_with_factor(&self, class: usize, factor: f64, r_max: f64) -> f64 {
        let mut best = 0.0;
        for i in 0..=40 {
            let speed = i as f64 * self.speed_step;
            if self.roughness_with_factor(class, factor, speed) <= r_max {
                best = speed;
            } else {
                break;
            }
        }
        best
    }

    /// The fastest speed at which a class stays within `r_max` where the roughness field's factor
    /// is `factor`, exactly as the judge measures it: the truth is linear in speed between
    /// tabulated speeds (band power interpolated linearly, then scaled), so the first crossing of
    /// `r_max` is found by linear interpolation. The top tabulated speed when it never crosses;
    /// 0 when even standing still is over.
    pub fn exact_speed_limit(&self, class: usize, factor: f64, r_max: f64) -> f64 {
        let mut previous = (0.0, self.roughness_with_factor(class, factor, 0.0));
        if previous.1 > r_max {
            return 0.0;
        }
        for i in 1..=40 {
            let speed = i as f64 * self.speed_step;
            let r = self.roughness_with_factor(class, factor, speed);
            if r > r_max {
                let (v0, r0) = previous;
                return v0 + (speed - v0) * ((r_max - r0) / (r - r0)).clamp(0.0, 1.0);
            }
            previous = (speed, r);
        }
        previous.0
    }

    /// [`speed_limit_with_factor`](Self::speed_limit_with_factor) where the field is 1.
    pub fn class_speed_limit(&self, class: usize, r_max: f64) -> f64 {
        self.speed_limit_with_factor(class, 1.0, r_max)
    }
}

/// [`SimTruth`] with its world: what the judge asks of a point.
pub struct WorldTruth<'a> {
    truth: &'a SimTruth,
    world: &'a World,
}

impl GroundTruth for WorldTruth<'_> {
    fn is_lethal(&self, x: f64, y: f64) -> bool {
        self.world.is_lethal_at(x, y)
    }
    fn roughness(&self, x: f64, y: f64, speed_mps: f64) -> f64 {
        self.truth.roughness_with_factor(self.world.class_at(x, y), self.world.roughness_factor(x, y), speed_mps)
    }
}

#[cfg(test)]
mod tests {
    use super::SimTruth;

    #[test]
    fn the_exact_speed_limit_is_where_the_judges_truth_reaches_r_max() {
        let robot = salon_pipeline::robots::for_world("offroad", None).unwrap();
        let (world, vehicle, _) = salon_pipeline::scenario::scenario("offroad", &robot, 1).unwrap();
        let truth = SimTruth::new(&world, &vehicle, &robot.salon.roughness);
        let top = 40.0 * truth.speed_step;
        let mut crossings = 0;
        for class in 0..world.config.classes.len() {
            for factor in [0.7, 1.0, 1.6] {
                for r_max in [0.05, 0.2, 0.4] {
                    let v = truth.exact_speed_limit(class, factor, r_max);
                    let at = truth.roughness_with_factor(class, factor, v);
                    if v == 0.0 {
                        // Over R_max even standing still.
                        assert!(at > r_max);
                        continue;
                    }
                    assert!(at <= r_max + 1e-9, "class {class} factor {factor}: {at} at {v} m/s");
                    if v < top {
                        // A crossing: the truth is at R_max there and above it just past, and the
                        // tabulated limit is the table speed at or below it.
                        crossings += 1;
                        assert!((at - r_max).abs() < 1e-9, "class {class}: {at} at {v}");
                        assert!(truth.roughness_with_factor(class, factor, v + 0.01) > r_max);
                        let tabulated = truth.speed_limit_with_factor(class, factor, r_max);
                        assert!(tabulated <= v && v - tabulated < truth.speed_step + 1e-12, "{tabulated} {v}");
                    }
                }
            }
        }
        assert!(crossings >= 6, "only {crossings} limits below top speed: the test checks too little");
    }
}
