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
    /// `[class][speed index]`.
    table: Vec<Vec<f64>>,
}

impl SimTruth {
    pub fn new(world: &World, vehicle: &VehicleConfig, roughness: &RoughnessConfig) -> SimTruth {
        let speed_step = vehicle.max_speed_mps / 40.0;
        let table = (0..world.config.classes.len())
            .map(|c| {
                (0..=41)
                    .map(|i| salon_sim::sim::expected_roughness(world, vehicle, c, i as f64 * speed_step, roughness))
                    .collect()
            })
            .collect();
        SimTruth { speed_step, table }
    }

    /// The truth about `world` (the one the table was built from), for the judge.
    pub fn on<'a>(&'a self, world: &'a World) -> WorldTruth<'a> {
        WorldTruth { truth: self, world }
    }

    pub fn class_roughness(&self, class: usize, speed_mps: f64) -> f64 {
        let row = &self.table[class];
        let u = (speed_mps.max(0.0) / self.speed_step).min((row.len() - 1) as f64);
        let i = (u.floor() as usize).min(row.len() - 2);
        let f = u - i as f64;
        row[i] + (row[i + 1] - row[i]) * f
    }

    /// The fastest tabulated speed at which a class stays within `r_max`.
    pub fn class_speed_limit(&self, class: usize, r_max: f64) -> f64 {
        let row = &self.table[class];
        let mut best = 0.0;
        for (i, &r) in row.iter().enumerate().take(41) {
            if r <= r_max {
                best = i as f64 * self.speed_step;
            } else {
                break;
            }
        }
        best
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
        self.truth.class_roughness(self.world.class_at(x, y), speed_mps)
    }
}
