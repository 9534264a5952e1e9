//! How far the simulated odometry drifts: the ATV follows the offroad figure-8 at 6 m/s with
//! the default sensors, and the odometry's position error is printed against the distance
//! driven (docs/simulator.md compares it with a real Husky's wheel-IMU dead reckoning).
//!
//! cargo run --release -p salon-sim --example odometry_drift

use salon_sim::sim::{SensorConfig, Simulator, WaypointFollower};
use salon_sim::vehicle::{VehicleConfig, VehicleState};
use salon_sim::world::{World, WorldConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let world = World::generate(WorldConfig::offroad(), 1)?;
    let course = salon_sim::course::figure_eight([world.config.size_m / 2.0; 2], world.config.course_radius_m, 2.0);
    let heading = (course[1][1] - course[0][1]).atan2(course[1][0] - course[0][0]);
    let start = VehicleState::at(course[0][0], course[0][1], heading);
    let mut follower = WaypointFollower::new(course, 18.0, 6.0)?;
    let vehicle = VehicleConfig::atv();
    let mut sim = Simulator::new(world, vehicle.clone(), SensorConfig::default(), start, 1)?;
    let (mut distance, mut last) = (0.0, [sim.state.x, sim.state.y]);
    let mut next_report = 60.0;
    println!("seconds  distance_m  position_error_m  percent  heading_error_deg");
    for step in 1..=(300.0 * sim.sensors.imu_rate_hz) as usize {
        let command = follower.command(&sim.state, &vehicle);
        sim.advance(&command);
        distance += (sim.state.x - last[0]).hypot(sim.state.y - last[1]);
        last = [sim.state.x, sim.state.y];
        let t = step as f64 / sim.sensors.imu_rate_hz;
        if t + 1e-9 >= next_report {
            let e = sim.odometry_error();
            let error = e[0].hypot(e[1]);
            println!(
                "{t:7.0}  {distance:10.0}  {error:16.1}  {:7.1}  {:17.1}",
                100.0 * error / distance,
                e[2].to_degrees()
            );
            next_report += 60.0;
        }
    }
    Ok(())
}
