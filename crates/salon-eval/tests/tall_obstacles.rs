//! Which lethal objects SALON's maps make lethal, against the simulator's truth: the click
//! alone (the paper) and with the tall-obstacle mask (`maps.obstacle_step_m`, docs/deviations.md
//! #28). An open-loop drive of the offroad figure-8 (world seed 11, not a Table III seed), maps
//! every second; from 20 s on, every 10 s, each object with at least two known cells within its
//! radius + 0.5 m counts as found when one of them is lethal (OOD or a cost of at least the
//! planner's 0.95). Free cells flagged lethal are counted too, apart from those within 1 m of a
//! truly lethal point (the trunk's own edge).
//!
//! `cargo test --release -p salon-eval --test tall_obstacles -- --nocapture` prints the counts
//! that `docs/benchmarks.md` quotes.

use salon_core::Salon;
use salon_eval::closed_loop::LoopConfig;
use salon_pipeline::robots::{engine_config, for_world};
use salon_pipeline::sim_source::{open_loop_drive, prior_clicks, prior_describer, OpenLoopDrive};
use salon_vision::spec::BackboneSpec;
use std::collections::BTreeMap;

const SEED: u64 = 11;

#[derive(Default, Debug)]
struct Found {
    /// Per object class: (object sightings, found lethal).
    objects: BTreeMap<String, (usize, usize)>,
    free_cells: usize,
    /// Free cells flagged lethal more than 1 m from any truly lethal point.
    false_alarms: usize,
}

fn found(obstacle_step_m: f64) -> Found {
    let robot = for_world("offroad", None).unwrap();
    let vision = prior_describer("offroad", SEED + 1000, &robot, &BackboneSpec::default()).unwrap();
    let clicks = prior_clicks("offroad", SEED + 1000, &robot, &vision).unwrap();
    let mut config = engine_config(&robot, vision.residual_max);
    config.maps.obstacle_step_m = obstacle_step_m;
    let mut salon = Salon::new(config, vision.k()).unwrap();
    let drive = OpenLoopDrive {
        world: "offroad",
        robot: &robot,
        seed: SEED,
        duration_s: 120.0,
        speed_fraction: &|_| 0.4,
        vision_every_scans: 2,
        update_every_scans: 10,
        clicks: &clicks,
    };
    let lethal_cost = LoopConfig::default().lethal_cost as f32;
    let mut next_look_s = 20.0;
    let mut out = Found::default();
    open_loop_drive(&drive, &vision, &mut salon, &mut |t, update, sim| {
        if t < next_look_s {
            return Ok(());
        }
        next_look_s += 10.0;
        let m = &update.maps;
        let lethal = |idx: usize| m.masked_lethal(idx) || m.cost()[idx] >= lethal_cost;
        let world_from_odometry = sim.world_from_odometry();
        let odometry_from_world = world_from_odometry.inverse();
        let centre = |i: usize, j: usize| {
            [m.origin_m[0] + (i as f64 + 0.5) * m.resolution_m, m.origin_m[1] + (j as f64 + 0.5) * m.resolution_m]
        };
        let world = &sim.world;
        for o in &world.objects {
            let radius = 0.5 * o.size_m[0].max(o.size_m[1]) + 0.5;
            let c = odometry_from_world.apply([o.centre_m[0], o.centre_m[1], 0.0]);
            let (mut known, mut hit) = (0, false);
            for j in 0..m.size[1] {
                for i in 0..m.size[0] {
                    let p = centre(i, j);
                    let idx = j * m.size[0] + i;
                    if m.known()[idx] && (p[0] - c[0]).hypot(p[1] - c[1]) <= radius {
                        known += 1;
                        hit |= lethal(idx);
                    }
                }
            }
            if known >= 2 {
                let e = out.objects.entry(world.config.classes[o.class].name.clone()).or_default();
                e.0 += 1;
                e.1 += hit as usize;
            }
        }
        let truly_lethal = |x: f64, y: f64| world.config.classes[world.class_at(x, y)].lethal;
        for j in 0..m.size[1] {
            for i in 0..m.size[0] {
                let idx = j * m.size[0] + i;
                let o = centre(i, j);
                let p = world_from_odometry.apply([o[0], o[1], 0.0]);
                if !m.known()[idx] || truly_lethal(p[0], p[1]) {
                    continue;
                }
                out.free_cells += 1;
                let near_lethal = (0..16).any(|a| {
                    let t = a as f64 * std::f64::consts::PI / 8.0;
                    [0.5, 1.0].iter().any(|r| truly_lethal(p[0] + r * t.cos(), p[1] + r * t.sin()))
                });
                if lethal(idx) && !near_lethal {
                    out.false_alarms += 1;
                }
            }
        }
        Ok(())
    })
    .unwrap();
    out
}

#[test]
fn the_tall_obstacle_mask_finds_the_trees_the_click_misses() {
    let (click, mask) = (found(0.0), found(2.0));
    for (name, f) in [("click alone (the paper)", &click), ("click and tall-obstacle mask", &mask)] {
        eprintln!("{name}: {:?}; free cells {}, false alarms {}", f.objects, f.free_cells, f.false_alarms);
    }
    let share = |f: &Found| {
        let (n, hit) = f.objects["tree"];
        hit as f64 / n as f64
    };
    // The trees are this world's most common lethal object, and the click alone finds about half.
    assert!(click.objects["tree"].0 >= 30, "{click:?}");
    assert!(
        share(&mask) >= 0.75 && share(&mask) >= share(&click) + 0.2,
        "{:.2} against {:.2}",
        share(&mask),
        share(&click)
    );
    // What the mask adds away from the objects stays under 1 % of the free cells.
    assert!(
        (mask.false_alarms as f64) < (click.false_alarms as f64) + 0.01 * mask.free_cells as f64,
        "{mask:?} against {click:?}"
    );
}
