//! `salon._salon`: the Rust side of the Python package `salon` (`python/salon/__init__.py` is
//! the side users call). Arrays cross as little-endian bytes (numpy's `tobytes()` and
//! `frombuffer`), so the bindings need no numpy at build time and copy each array once.
//! Every error is a `ValueError` carrying salon's own message.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use salon_core::codebook::{Codebook as CoreCodebook, KMeansConfig, KMeansMetric};
use salon_core::roughness::{roughness_series, RoughnessModel, Sample, Signal};
use salon_core::{ImuSample, Label, LayerValues, Odometry, Salon};
use std::path::PathBuf;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// anyhow errors with their whole chain of causes.
fn chain_error(e: anyhow::Error) -> PyErr {
    PyValueError::new_err(format!("{e:#}"))
}

fn floats<const N: usize, T>(bytes: &[u8], what: &str, from: fn([u8; N]) -> T) -> PyResult<Vec<T>> {
    if !bytes.len().is_multiple_of(N) {
        return Err(value_error(format!("{what}: {} bytes are not a whole number of {N}-byte values", bytes.len())));
    }
    Ok(bytes.chunks_exact(N).map(|c| from(c.try_into().expect("chunks of N bytes"))).collect())
}

fn f64s(bytes: &[u8], what: &str) -> PyResult<Vec<f64>> {
    floats(bytes, what, f64::from_le_bytes)
}

fn f32s(bytes: &[u8], what: &str) -> PyResult<Vec<f32>> {
    floats(bytes, what, f32::from_le_bytes)
}

fn i64s(bytes: &[u8], what: &str) -> PyResult<Vec<i64>> {
    floats(bytes, what, i64::from_le_bytes)
}

fn f32_bytes<'py>(py: Python<'py>, values: &[f32]) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    PyBytes::new(py, &bytes)
}

fn f64_bytes<'py>(py: Python<'py>, values: &[f64]) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    PyBytes::new(py, &bytes)
}

fn flag_bytes<'py>(py: Python<'py>, values: &[bool]) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = values.iter().map(|&b| b as u8).collect();
    PyBytes::new(py, &bytes)
}

/// The engine: odometry, IMU and described points in; costmap, speedmap, OOD and known masks out.
#[pyclass(module = "salon._salon", name = "Engine")]
struct Engine {
    inner: Salon,
}

#[pymethods]
impl Engine {
    /// A fresh engine for descriptors of `k` entries, with the defaults or a configuration file's
    /// text (the format `salon config` prints; sections left out keep their defaults).
    #[new]
    #[pyo3(signature = (k, config_toml = None))]
    fn new(k: usize, config_toml: Option<&str>) -> PyResult<Engine> {
        let config = match config_toml {
            Some(text) => salon_pipeline::config_file::parse(text, "config_toml").map_err(chain_error)?,
            None => salon_core::SalonConfig::default(),
        };
        Ok(Engine { inner: Salon::new(config, k).map_err(value_error)? })
    }

    /// The configuration in use, as TOML.
    fn config_toml(&self) -> PyResult<String> {
        toml::to_string(self.inner.config()).map_err(value_error)
    }

    #[getter]
    fn k(&self) -> usize {
        self.inner.bev().descriptor_len()
    }

    #[getter]
    fn buffer_rows(&self) -> usize {
        self.inner.buffer().data_count()
    }

    #[getter]
    fn label_rows(&self) -> usize {
        self.inner.buffer().label_count()
    }

    #[getter]
    fn alpha_s(&self) -> f64 {
        self.inner.alpha_s()
    }

    /// Odometry: position (m) and orientation (w, x, y, z) in the odometry frame, linear and
    /// angular velocity in the robot's frame.
    fn push_odometry(
        &mut self,
        stamp_ns: i64,
        position_m: [f64; 3],
        orientation_wxyz: [f64; 4],
        linear_velocity_mps: [f64; 3],
        angular_velocity_rps: [f64; 3],
    ) -> PyResult<()> {
        let odometry =
            Odometry { stamp_ns, position_m, orientation: orientation_wxyz, linear_velocity_mps, angular_velocity_rps };
        self.inner.push_odometry(odometry).map_err(value_error)
    }

    /// One IMU sample in the robot's frame (m/s², rad/s).
    fn push_imu(&mut self, stamp_ns: i64, accel_mps2: [f64; 3], gyro_rps: [f64; 3]) -> PyResult<()> {
        self.inner.push_imu(ImuSample { stamp_ns, accel_mps2, gyro_rps }).map_err(value_error)
    }

    /// One scan: points in the odometry frame (float64, n × 3) and their descriptors (float32,
    /// n × k), as bytes. Returns the number of points fused.
    fn push_points(&mut self, stamp_ns: i64, points: &[u8], descriptors: &[u8]) -> PyResult<usize> {
        let xyz = f64s(points, "points")?;
        if !xyz.len().is_multiple_of(3) {
            return Err(value_error(format!("points: {} values are not n × 3", xyz.len())));
        }
        let points: Vec<[f64; 3]> = xyz.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
        let descriptors = f32s(descriptors, "descriptors")?;
        self.inner.push_points(stamp_ns, &points, &descriptors).map_err(value_error)
    }

    /// A label: this look costs `cost` at every speed (1.0: lethal), for good.
    fn add_label(&mut self, name: String, descriptor: Vec<f32>, cost: f64) -> PyResult<()> {
        self.inner.add_label(&Label { name, descriptor, cost }).map_err(value_error)
    }

    /// Learns from what came in up to `stamp_ns` and predicts the maps (the costmap at
    /// `cost_speed_mps`, else at the current speed). A dict of metadata and byte arrays.
    #[pyo3(signature = (stamp_ns, cost_speed_mps = None))]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        stamp_ns: i64,
        cost_speed_mps: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let update = self.inner.update_at(stamp_ns, cost_speed_mps).map_err(value_error)?;
        let m = &update.maps;
        let d = PyDict::new(py);
        d.set_item("size", (m.size[0], m.size[1]))?;
        d.set_item("resolution_m", m.resolution_m)?;
        d.set_item("origin_m", (m.origin_m[0], m.origin_m[1]))?;
        // Every layer the engine made, by name: a new layer reaches Python with no change here.
        let layers = PyDict::new(py);
        for layer in m.layers() {
            let value = match &layer.values {
                LayerValues::Scalar(v) => ("<f4", f32_bytes(py, v)),
                LayerValues::Mask(v) => ("mask", flag_bytes(py, v)),
            };
            layers.set_item(&layer.name, value)?;
        }
        d.set_item("layers", layers)?;
        d.set_item("alpha_s", m.alpha_s)?;
        d.set_item("cost_speed_mps", m.cost_speed_mps)?;
        d.set_item("buffer_rows", update.buffer_rows)?;
        d.set_item("label_rows", update.label_rows)?;
        d.set_item("refitted", update.stats.refitted)?;
        let roughness: Vec<(i64, i64, f64)> =
            update.roughness.iter().map(|r| (r.start_ns, r.end_ns, r.roughness)).collect();
        d.set_item("roughness", roughness)?;
        Ok(d)
    }

    /// What the model makes of descriptors that are not cells (float32, n × k): the cost of each
    /// as a known cell (None while there is no model) and whether each is out of distribution.
    fn describe<'py>(
        &self,
        py: Python<'py>,
        descriptors: &[u8],
        speed_mps: f64,
    ) -> PyResult<(Option<Bound<'py, PyBytes>>, Bound<'py, PyBytes>)> {
        let d = self.inner.describe_descriptors(&f32s(descriptors, "descriptors")?, speed_mps).map_err(value_error)?;
        Ok((d.cost.map(|c| f32_bytes(py, &c)), flag_bytes(py, &d.ood)))
    }
}

/// k-means centres over features; descriptors are the distances to them.
#[pyclass(module = "salon._salon", name = "Codebook")]
struct Codebook {
    inner: CoreCodebook,
}

#[pymethods]
impl Codebook {
    /// k-means on features (float32, n × dim, as bytes).
    #[staticmethod]
    #[pyo3(signature = (features, dim, k, seed = 0, cosine = false, metadata = "python"))]
    fn fit(features: &[u8], dim: usize, k: usize, seed: u64, cosine: bool, metadata: &str) -> PyResult<Codebook> {
        let config = KMeansConfig {
            k,
            seed,
            metric: if cosine { KMeansMetric::Cosine } else { KMeansMetric::Euclidean },
            normalise_features: cosine,
            ..KMeansConfig::default()
        };
        let points = f32s(features, "features")?;
        Ok(Codebook { inner: CoreCodebook::fit(&points, dim, &config, metadata).map_err(value_error)? })
    }

    /// A codebook file's bytes (`salon codebook fit` writes them).
    #[staticmethod]
    fn from_bytes(bytes: &[u8]) -> PyResult<Codebook> {
        Ok(Codebook { inner: CoreCodebook::from_bytes(bytes).map_err(value_error)? })
    }

    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    /// Descriptors (float32, n × k) of features (float32, n × dim).
    fn descriptors<'py>(&self, py: Python<'py>, features: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let d = self.inner.descriptors(&f32s(features, "features")?).map_err(value_error)?;
        Ok(f32_bytes(py, &d))
    }

    #[getter]
    fn k(&self) -> usize {
        self.inner.k
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim
    }

    #[getter]
    fn metadata(&self) -> String {
        self.inner.metadata.clone()
    }

    #[getter]
    fn inertia(&self) -> f64 {
        self.inner.inertia
    }

    /// The centres (float32, k × dim).
    #[getter]
    fn centres<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        f32_bytes(py, &self.inner.centres)
    }
}

/// Roughness of recorded signals: `streams` is a list of (signal name, stamps as int64 ns bytes,
/// values as float64 bytes); the names are ax, ay, az, wx, wy, wz, shock. Returns the windows'
/// end stamps (int64 bytes) and roughness (float64 bytes), and the number skipped for gaps.
#[pyfunction]
#[pyo3(signature = (streams, config_toml = None, imu_rate_hz = None, shock_rate_hz = None))]
fn roughness<'py>(
    py: Python<'py>,
    streams: Vec<(String, Vec<u8>, Vec<u8>)>,
    config_toml: Option<&str>,
    imu_rate_hz: Option<f64>,
    shock_rate_hz: Option<f64>,
) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyBytes>, usize)> {
    let mut config = match config_toml {
        Some(text) => salon_pipeline::config_file::parse(text, "config_toml").map_err(chain_error)?.roughness,
        None => salon_core::SalonConfig::default().roughness,
    };
    if let Some(r) = imu_rate_hz {
        config.imu_rate_hz = r;
    }
    if let Some(r) = shock_rate_hz {
        config.shock_rate_hz = r;
    }
    let mut parsed = vec![];
    for (name, stamps, values) in &streams {
        let signal = Signal::from_name(name)
            .ok_or_else(|| value_error(format!("unknown signal `{name}` (ax, ay, az, wx, wy, wz, shock)")))?;
        let (stamps, values) = (i64s(stamps, name)?, f64s(values, name)?);
        if stamps.len() != values.len() {
            return Err(value_error(format!("`{name}`: {} stamps but {} values", stamps.len(), values.len())));
        }
        let samples = stamps.iter().zip(&values).map(|(&stamp_ns, &value)| Sample { stamp_ns, value }).collect();
        parsed.push((signal, samples));
    }
    let model = RoughnessModel::new(config).map_err(value_error)?;
    let (series, skipped) = roughness_series(&model, &parsed).map_err(value_error)?;
    let ends: Vec<u8> = series.iter().flat_map(|s| s.end_ns.to_le_bytes()).collect();
    let values: Vec<f64> = series.iter().map(|s| s.roughness).collect();
    Ok((PyBytes::new(py, &ends), f64_bytes(py, &values), skipped))
}

/// Drives the simulator's figure-8 and writes a recording folder (`recording.mcap`, PNG frames,
/// CSVs, calibration), as `salon sim` does; returns what it wrote, in words.
#[pyfunction]
#[pyo3(signature = (out, world = "offroad", robot = None, seed = 0, duration_s = 60.0, speed_mps = None, camera_every = 10, classes = false))]
#[allow(clippy::too_many_arguments)]
fn simulate(
    out: PathBuf,
    world: &str,
    robot: Option<String>,
    seed: u64,
    duration_s: f64,
    speed_mps: Option<f64>,
    camera_every: usize,
    classes: bool,
) -> PyResult<String> {
    let run = salon_pipeline::sim_recording::SimRun {
        world: world.to_string(),
        robot,
        seed,
        duration: duration_s,
        speed: speed_mps,
        camera_every,
        classes,
        out,
    };
    salon_pipeline::sim_recording::simulate(&run).map_err(chain_error)
}

/// `salon replay`: a recording (ROS 1 bag, MCAP, rosbag2 folder) through the pipeline with a
/// robot profile; writes `out/maps.mcap`, `out/snapshots/`, `out/summary.md` and returns the
/// report as a dict.
#[pyfunction]
fn replay<'py>(py: Python<'py>, bag: PathBuf, profile: PathBuf, out: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let profile = salon_pipeline::profile::Profile::load(&profile).map_err(value_error)?;
    let report = salon_pipeline::replay::replay(&bag, &profile, &out, &mut |_, _| {}).map_err(chain_error)?;
    let d = PyDict::new(py);
    d.set_item("summary", &report.text)?;
    d.set_item("messages_read", report.messages_read)?;
    d.set_item("messages_used", report.messages_used)?;
    d.set_item("map_updates", report.map_updates)?;
    d.set_item("buffer_rows", report.buffer_rows)?;
    d.set_item("points_fused", report.points_fused)?;
    d.set_item("recording_s", report.recording_s)?;
    d.set_item("wall_s", report.wall_s)?;
    d.set_item("dropped", report.dropped.into_iter().collect::<Vec<_>>())?;
    d.set_item("faults", report.faults.into_iter().collect::<Vec<_>>())?;
    d.set_item("frames_skipped", report.frames_skipped)?;
    d.set_item("stopped", report.stopped)?;
    d.set_item("roughness", f64_bytes(py, &report.roughness))?;
    Ok(d)
}

/// Feature pixels of a recording's camera frames, through the profile's backbone: a frame at
/// least `every_s` after the one before, at most `max_frames`, `pixels_per_frame` seeded pixels
/// of each. Returns (float32 bytes, dim, frames, backbone id).
#[pyfunction]
fn sample_features<'py>(
    py: Python<'py>,
    bag: PathBuf,
    profile: PathBuf,
    every_s: f64,
    max_frames: usize,
    pixels_per_frame: usize,
    seed: u64,
) -> PyResult<(Bound<'py, PyBytes>, usize, usize, String)> {
    use salon_pipeline::feature_sample::{sample_features, SampleSettings};
    let profile = salon_pipeline::profile::Profile::load(&profile).map_err(value_error)?;
    let settings = SampleSettings { every_s, max_frames, pixels_per_frame, seed };
    let sample = py.detach(|| sample_features(&bag, &profile, &settings)).map_err(chain_error)?;
    Ok((f32_bytes(py, &sample.features), sample.dim, sample.frames, sample.backbone))
}

/// `salon bench nav` on one thread: the (seed, method, R_max) runs of `seeds` one after
/// another, into `out` (`laps.csv`, `interventions.csv`, `table.md`, `rivals.md`, path
/// pictures). With no seeds it only trains the rivals (or reads them back from `cache_dir`, by
/// default [`default_cache_dir`]).
/// Returns `table.md`'s text and the training cache files the rivals came from.
#[pyfunction]
#[pyo3(signature = (out, world = "offroad", robot = None, seeds = vec![], laps = 5, methods = "all", r_max = vec![], offline_worlds = 10, offline_seconds = 1000.0, nav_config = None, cache_dir = None))]
#[allow(clippy::too_many_arguments)]
fn bench_nav(
    py: Python<'_>,
    out: PathBuf,
    world: &str,
    robot: Option<String>,
    seeds: Vec<u64>,
    laps: usize,
    methods: &str,
    r_max: Vec<f64>,
    offline_worlds: usize,
    offline_seconds: f64,
    nav_config: Option<PathBuf>,
    cache_dir: Option<PathBuf>,
) -> PyResult<(String, Vec<PathBuf>)> {
    use salon_eval::bench_nav::{run, NavBenchArgs};
    let methods = salon_eval::methods::Method::parse_list(methods).map_err(value_error)?;
    // As `salon bench nav --backbone builtin`: the robot profile's `[vision.builtin]` settings.
    let vision = salon_pipeline::robots::for_world(world, robot.as_deref()).map_err(value_error)?.vision;
    let backbone = salon_vision::spec::BackboneSpec::from_name("builtin", &vision.builtin, &vision.dinov2, None)
        .map_err(value_error)?;
    let bench = py
        .detach(|| {
            run(NavBenchArgs {
                world,
                robot: robot.as_deref(),
                seeds,
                laps,
                methods,
                offline_worlds,
                offline_seconds,
                r_max,
                nav_config: nav_config.as_deref(),
                backbone: &backbone,
                out: &out,
                cache_dir: cache_dir.or_else(salon_eval::training_cache::TrainingCache::default_dir),
                jobs: 1,
            })
        })
        .map_err(chain_error)?;
    Ok((bench.text, bench.training_files))
}

/// The methods `bench_nav` knows, in the benchmark's order: (name, trained beforehand).
#[pyfunction]
fn nav_methods() -> Vec<(&'static str, bool)> {
    salon_eval::methods::Method::ALL
        .iter()
        .map(|m| (m.name(), m.needs().offline_training || m.needs().rival_training))
        .collect()
}

/// Where `salon bench nav` keeps trained rivals when not told: `$SALON_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/salon/training`, else `~/.cache/salon/training`.
#[pyfunction]
fn default_cache_dir() -> Option<PathBuf> {
    salon_eval::training_cache::TrainingCache::default_dir()
}

/// The full default engine configuration as TOML (what `salon config` prints).
#[pyfunction]
fn default_config_toml() -> PyResult<String> {
    salon_pipeline::config_file::default_toml().map_err(chain_error)
}

#[pymodule]
fn _salon(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Engine>()?;
    m.add_class::<Codebook>()?;
    m.add_function(wrap_pyfunction!(roughness, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(replay, m)?)?;
    m.add_function(wrap_pyfunction!(sample_features, m)?)?;
    m.add_function(wrap_pyfunction!(bench_nav, m)?)?;
    m.add_function(wrap_pyfunction!(nav_methods, m)?)?;
    m.add_function(wrap_pyfunction!(default_cache_dir, m)?)?;
    m.add_function(wrap_pyfunction!(default_config_toml, m)?)?;
    Ok(())
}
