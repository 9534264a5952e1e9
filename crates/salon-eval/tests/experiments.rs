//! The experiments in-process: the closed loop's baselines against the truth, Table II's
//! buffers, how fast the ranking becomes right, the other robots, and the open-loop drive.

use salon_eval::closed_loop::{self, LoopConfig, Observer, RunResult, Scene, Trained};
use salon_eval::methods::Method;
use salon_pipeline::describe::Describer;
use salon_pipeline::profile::Profile;
use salon_pipeline::robots::for_world;
use salon_pipeline::sim_source::prior_describer;
use salon_vision::spec::BackboneSpec;

/// One run of `method` in the scene that `config` and `robot` make.
fn run_once(
    config: &LoopConfig,
    robot: &Profile,
    method: Method,
    describer: Option<&Describer>,
    trained: &Trained,
) -> anyhow::Result<RunResult> {
    let scene = Scene::new(config, robot)?;
    closed_loop::run(scene, config, robot, method, describer, trained, &mut Observer::default())
}

#[test]
fn the_oracle_drives_smoother_than_the_geometric_baseline() {
    // The geometric baseline trained (its thresholds searched) on one short drive of another world.
    let config = LoopConfig::default().for_run("offroad", 1, 1);
    let atv = for_world("offroad", None).unwrap();
    let describer = prior_describer("offroad", config.prior_seed, &atv, &BackboneSpec::default()).unwrap();
    let rivals = salon_eval::rivals::train_rivals(&config, &atv, &describer, 1, 60.0).unwrap();
    let trained = Trained { offline: None, rivals: Some(rivals) };
    let lap = |method: Method| {
        let run = run_once(&config, &atv, method, Some(&describer), &trained).unwrap();
        assert!(run.finished, "{} did not finish its lap", method.name());
        run.laps[0]
    };
    let (oracle, geometry) = (lap(Method::Oracle), lap(Method::Geometry));
    // The oracle plans on the true roughness: below the tolerated R_max, and below the geometric
    // baseline's, which sees height, not vibration.
    assert!(
        oracle.mean_roughness < atv.salon.maps.r_max && oracle.mean_roughness < geometry.mean_roughness,
        "oracle {} vs geometry {}",
        oracle.mean_roughness,
        geometry.mean_roughness
    );
    assert!(oracle.mean_speed_mps > 1.0, "the oracle crawled at {} m/s", oracle.mean_speed_mps);
}

#[test]
fn the_learned_methods_need_their_inputs() {
    let config = LoopConfig::default().for_run("offroad", 1, 1);
    let none = Trained::default();
    let e = closed_loop::check_inputs(&[Method::Oracle, Method::Salon], None, &none).unwrap_err().to_string();
    assert!(e.contains("salon"), "{e}");
    let atv = for_world("offroad", None).unwrap();
    assert!(run_once(&config, &atv, Method::Salon, None, &none).is_err());
    // The rivals refuse to run untrained.
    let e = run_once(&config, &atv, Method::Geometry, None, &none).err().unwrap();
    assert!(e.to_string().contains("training"), "{e}");
    // A robot without a planner model cannot be driven.
    let no_planner = salon_pipeline::profile::Profile { planner: None, ..atv.clone() };
    let Err(e) = run_once(&config, &no_planner, Method::Oracle, None, &none) else {
        panic!("a robot without [planner] was driven")
    };
    assert!(e.to_string().contains("[planner]"), "{e}");
    let e = Method::parse_list("oracle,teleport").unwrap_err().to_string();
    assert!(e.contains("teleport"), "{e}");
    assert_eq!(Method::parse_list("all").unwrap().len(), 5);
}

/// The last column of the Markdown rows that mention `marker`.
fn last_column(text: &str, marker: &str) -> Vec<f64> {
    text.lines()
        .filter(|l| l.starts_with("| ") && l.contains(marker))
        .map(|l| l.trim_end_matches('|').rsplit('|').next().unwrap().trim().parse().unwrap())
        .collect()
}

#[test]
fn the_balanced_buffer_keeps_more_diverse_experience_than_fifo() {
    let text = salon_eval::learning_bench::bench_buffer(40.0, 30, &BackboneSpec::default()).unwrap();
    let ratios = last_column(&text, "windows");
    assert_eq!(ratios.len(), 3, "{text}");
    assert!(ratios.iter().filter(|&&r| r > 1.0).count() >= 2, "balanced / FIFO: {ratios:?}\n{text}");
}

/// On the honest world (look-alike pairs that only driving tells apart, roughness varying within
/// a class) the ranking is no longer right within seconds (τ ≥ 0.8 is issue 16's goal); what holds
/// is that the learned costs correlate with the truth (τ ≥ 0.4) within half a minute.
#[test]
fn the_cost_ranking_correlates_with_the_truth_within_half_a_minute() {
    let text =
        salon_eval::learning_bench::bench_adapt("offroad", &[1], 30.0, 0.4, 2.0, 10, &BackboneSpec::default()).unwrap();
    let row = text.lines().find(|l| l.starts_with("| 1 |")).unwrap_or_else(|| panic!("{text}"));
    // "12.5 s (3.0 s)": first met, and how long it then held.
    let first = row.split('|').nth(2).unwrap().trim();
    let seconds: f64 = first.split(" s").next().unwrap().parse().unwrap_or_else(|_| panic!("never right: {row}"));
    assert!(seconds < 30.0, "{row}");
}

#[test]
fn the_wheelchair_and_the_quadruped_learn_with_the_same_engine() {
    for world in ["urban", "park"] {
        let mut config = LoopConfig::default().for_run(world, 0, 1);
        config.max_total_s = 20.0;
        let robot = for_world(world, None).unwrap();
        let describer = prior_describer(world, config.prior_seed, &robot, &BackboneSpec::default()).unwrap();
        let run = run_once(&config, &robot, Method::Salon, Some(&describer), &Trained::default()).unwrap();
        assert!(run.buffer_rows > 5, "{world}: only {} experience rows after 20 s", run.buffer_rows);
    }
}

/// Mean learned cost of a class from the drive's summary table (its fourth column).
fn cost(summary: &str, class: &str) -> Option<f64> {
    let line = summary.lines().find(|l| l.starts_with(&format!("| {class} |")))?;
    line.split('|').nth(4)?.trim().parse().ok()
}

/// `experience.csv`: one row per window offered, its class where the robot was; the roughness the
/// IMU gave on the rough gravel far above the trail's, as the simulator's truth has it.
fn experience_file_matches_the_truth(path: &std::path::Path) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no `{name}`"));
    let (class, measured, truth, descriptor) =
        (column("class"), column("roughness"), column("true_roughness"), column("descriptor"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.len() > 200, "{} windows offered in 40 s", rows.len());
    let mean = |name: &str, col: usize| {
        let v: Vec<f64> = rows.iter().filter(|r| r[class] == name).map(|r| r[col].parse::<f64>().unwrap()).collect();
        assert!(v.len() >= 5, "{} windows on {name}", v.len());
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(mean("rough_gravel", truth) > 10.0 * mean("trail", truth));
    assert!(mean("rough_gravel", measured) > 10.0 * mean("trail", measured));
    // The descriptor is the k distances to the codebook's centres.
    assert!(rows.iter().all(|r| r[descriptor].split(' ').count() == 8), "{:?}", rows[0]);
}

#[test]
fn driving_the_figure_eight_teaches_the_costmap_what_is_rough() {
    let backbone = BackboneSpec::default();
    let out = std::env::temp_dir().join(format!("salon-drive-experience-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let drive = salon_eval::open_loop::Drive {
        world: "offroad",
        robot: None,
        seed: 0,
        duration: 40.0,
        speed: None,
        k: None,
        maps_every: 20.0,
        out: Some(&out),
        backbone: &backbone,
        min_driven_s: 2.0,
        lethal_reach_m: 20.0,
    };
    let report = salon_eval::open_loop::drive(&drive).unwrap();
    let summary = report.text.clone();
    experience_file_matches_the_truth(&out.join("experience.csv"));
    std::fs::remove_dir_all(&out).unwrap();
    let rows: usize = summary
        .lines()
        .find(|l| l.contains("experience rows"))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{summary}"));
    assert!(rows > 100, "only {rows} experience rows");
    let (trail, gravel) = (cost(&summary, "trail").unwrap(), cost(&summary, "rough_gravel").unwrap());
    // Rough gravel shares its look with packed gravel (3× smoother), so its learned cost is pulled
    // down towards its twin's; it is still well above the trail's. (Since costs below zero are
    // written as zero, deviation #29, the trail's mean is 0.065 where the GP's negative values made
    // it 0.047, and the ratio 3.0 where it was 4.1: hence 2.5.)
    assert!(gravel > trail + 0.1 && gravel > 2.5 * trail, "rough gravel {gravel} vs trail {trail}");
    // The table and the report agree, and the truth ranks rough gravel above the trail.
    let of = |name: &str| report.classes.iter().find(|c| c.name == name).unwrap();
    assert_eq!((of("trail").cost * 1e3).round(), (trail * 1e3).round());
    assert!(of("rough_gravel").truth > 10.0 * of("trail").truth);
    assert!(of("trail").gp_mean.is_some() && of("trail").driven_s > 5.0, "{:?}", of("trail"));
    assert!(of("trail").relief_m.is_some_and(|r| r >= 0.0), "{:?}", of("trail"));
    // One JSON line per class and one for the drive.
    let json = report.json_lines();
    assert_eq!(json.lines().count(), report.classes.len() + 1);
    let last: serde_json::Value = serde_json::from_str(json.lines().last().unwrap()).unwrap();
    assert!(last["drive"].as_bool().unwrap() && last["false_lethal"]["cells"].as_u64().unwrap() > 0, "{last}");
}
