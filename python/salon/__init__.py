"""salon in Python: the SALON engine, roughness, codebooks, the simulator and replay.

The engine learns online where and how fast a robot can go: feed it odometry, IMU and lidar points
with their descriptors (the L1 distances to a codebook's k centres), call `update`, and read the costmap and
speedmap as numpy arrays. Everything runs in salon's Rust code; this module converts arrays.

    import numpy as np, salon
    engine = salon.Engine(k=8)
    engine.push_odometry(t_ns, position, orientation_wxyz, linear_velocity, angular_velocity)
    engine.push_imu(t_ns, accel, gyro)
    engine.push_points(t_ns, points_xyz, descriptors)        # (n, 3) float64, (n, k) float32
    maps = engine.update(t_ns)
    maps.cost, maps.speed_mps                                # (ny, nx) float32; row 0 is the south edge

Arrays are indexed [row, column] = [y, x] in the odometry frame: cell (j, i) covers
x in origin_m[0] + i * resolution_m (+ one cell), y likewise with j.
"""

from dataclasses import dataclass, field

import numpy as np

from . import _salon

__all__ = ["Engine", "Maps", "Codebook", "roughness", "simulate", "replay", "sample_features", "bench_nav",
           "default_config_toml"]


def _f64(array, what, columns=None):
    a = np.ascontiguousarray(array, dtype="<f8")
    if columns is not None and (a.ndim != 2 or a.shape[1] != columns):
        raise ValueError(f"{what} must be an (n, {columns}) array, not of shape {a.shape}")
    return a


def _f32(array, what, columns=None):
    a = np.ascontiguousarray(array, dtype="<f4")
    if columns is not None and (a.ndim != 2 or a.shape[1] != columns):
        raise ValueError(f"{what} must be an (n, {columns}) array, not of shape {a.shape}")
    return a


@dataclass
class Maps:
    """One map update. Layers are (ny, nx) arrays, row j = y, column i = x, row 0 the south edge."""

    cost: np.ndarray
    speed_mps: np.ndarray
    ood: np.ndarray
    known: np.ndarray
    resolution_m: float
    origin_m: tuple
    alpha_s: float
    cost_speed_mps: float
    buffer_rows: int
    label_rows: int
    refitted: bool
    roughness: list = field(default_factory=list)
    # Cells lethal for a tall obstacle (`maps.obstacle_step_m`); None when not given.
    obstacle: np.ndarray = None
    # Every layer the engine made, by name (cost, speed, ood, obstacle, known, top_z, bottom_z, and
    # whatever is added later), each (ny, nx): float32, or bool for a mask.
    layers: dict = field(default_factory=dict)

    def extent(self):
        """(x_min, x_max, y_min, y_max) of the maps in metres, for matplotlib's `imshow(extent=...)`."""
        ny, nx = self.cost.shape
        x0, y0 = self.origin_m
        return (x0, x0 + nx * self.resolution_m, y0, y0 + ny * self.resolution_m)

    def cell_of(self, x, y):
        """The (row, column) of the cell holding (x, y), or None outside the maps."""
        ny, nx = self.cost.shape
        i = int(np.floor((x - self.origin_m[0]) / self.resolution_m))
        j = int(np.floor((y - self.origin_m[1]) / self.resolution_m))
        return (j, i) if 0 <= i < nx and 0 <= j < ny else None


class Engine:
    """The SALON engine (salon_core::Salon)."""

    def __init__(self, k, config_toml=None):
        """An engine for descriptors of `k` entries. `config_toml`: a configuration file's text (what
        `salon config` prints; sections left out keep their defaults)."""
        self._engine = _salon.Engine(k, config_toml)

    def __reduce__(self):
        raise TypeError("a salon.Engine holds a live engine (buffer, models, maps) and does not travel between "
                        "processes: send its inputs (a recording's path, arrays) and build the engine where it runs")

    @property
    def k(self):
        return self._engine.k

    @property
    def buffer_rows(self):
        """Rows of experience (labels not counted)."""
        return self._engine.buffer_rows

    @property
    def label_rows(self):
        return self._engine.label_rows

    @property
    def alpha_s(self):
        return self._engine.alpha_s

    def config_toml(self):
        return self._engine.config_toml()

    def push_odometry(self, stamp_ns, position_m, orientation_wxyz, linear_velocity_mps, angular_velocity_rps):
        """Pose in the odometry frame, orientation as a (w, x, y, z) quaternion (ROS messages hold
        x, y, z, w), velocities in the robot's frame."""
        self._engine.push_odometry(int(stamp_ns), [float(v) for v in position_m],
                                   [float(v) for v in orientation_wxyz],
                                   [float(v) for v in linear_velocity_mps],
                                   [float(v) for v in angular_velocity_rps])

    def push_imu(self, stamp_ns, accel_mps2, gyro_rps):
        """One IMU sample in the robot's frame."""
        self._engine.push_imu(int(stamp_ns), [float(v) for v in accel_mps2], [float(v) for v in gyro_rps])

    def push_points(self, stamp_ns, points_xyz, descriptors):
        """One scan: (n, 3) points in the odometry frame and their (n, k) descriptors. Returns the
        number of points fused."""
        p = _f64(points_xyz, "points_xyz", 3)
        d = _f32(descriptors, "descriptors", self.k)
        if len(p) != len(d):
            raise ValueError(f"{len(p)} points but {len(d)} descriptors")
        return self._engine.push_points(int(stamp_ns), p.tobytes(), d.tobytes())

    def add_label(self, name, descriptor, cost=1.0):
        """This look costs `cost` at every speed (1.0: lethal), for good: a click on a tree."""
        self._engine.add_label(str(name), [float(v) for v in np.ravel(descriptor)], float(cost))

    def update(self, stamp_ns, cost_speed_mps=None):
        """Learns from what came in up to `stamp_ns` and returns the maps (costmap at
        `cost_speed_mps`, else at the current speed)."""
        u = self._engine.update(int(stamp_ns), cost_speed_mps)
        nx, ny = u["size"]
        def layer(kind, raw):
            values = np.frombuffer(raw, dtype="<f4") if kind == "<f4" else np.frombuffer(raw, np.uint8).astype(bool)
            return values.reshape(ny, nx)

        layers = {name: layer(kind, raw) for name, (kind, raw) in u["layers"].items()}
        return Maps(
            cost=layers["cost"],
            speed_mps=layers["speed"],
            ood=layers["ood"],
            obstacle=layers["obstacle"],
            known=layers["known"],
            layers=layers,
            resolution_m=u["resolution_m"],
            origin_m=tuple(u["origin_m"]),
            alpha_s=u["alpha_s"],
            cost_speed_mps=u["cost_speed_mps"],
            buffer_rows=u["buffer_rows"],
            label_rows=u["label_rows"],
            refitted=u["refitted"],
            roughness=u["roughness"],
        )

    def describe(self, descriptors, speed_mps):
        """What the model makes of (n, k) descriptors that are not cells: (cost, ood), the cost of
        each as a known cell at `speed_mps` (None while there is no model) and whether each is out
        of distribution."""
        d = _f32(descriptors, "descriptors", self.k)
        cost, ood = self._engine.describe(d.tobytes(), float(speed_mps))
        cost = None if cost is None else np.frombuffer(cost, dtype="<f4")
        return cost, np.frombuffer(ood, dtype=np.uint8).astype(bool)


class Codebook:
    """k-means centres over features; a descriptor is the k L1 distances to them."""

    def __init__(self, inner):
        self._codebook = inner

    @staticmethod
    def fit(features, k, seed=0, cosine=False, metadata="python"):
        """k-means on (n, dim) features."""
        f = _f32(features, "features")
        if f.ndim != 2:
            raise ValueError(f"features must be an (n, dim) array, not of shape {f.shape}")
        return Codebook(_salon.Codebook.fit(f.tobytes(), f.shape[1], int(k), int(seed), bool(cosine), metadata))

    @staticmethod
    def load(path):
        """A codebook file (`salon codebook fit --out FILE`, or a served labeler's codebook.bin)."""
        with open(path, "rb") as f:
            return Codebook(_salon.Codebook.from_bytes(f.read()))

    def save(self, path):
        with open(path, "wb") as f:
            f.write(self._codebook.to_bytes())

    @staticmethod
    def from_bytes(data):
        """A codebook from the bytes of a codebook file (what `save` writes)."""
        return Codebook(_salon.Codebook.from_bytes(bytes(data)))

    def to_bytes(self):
        return bytes(self._codebook.to_bytes())

    def __reduce__(self):
        # Pickled as its file's bytes, so it can travel to other processes (a Ray task, multiprocessing).
        return (Codebook.from_bytes, (self.to_bytes(),))

    @property
    def k(self):
        return self._codebook.k

    @property
    def dim(self):
        return self._codebook.dim

    @property
    def metadata(self):
        return self._codebook.metadata

    @property
    def inertia(self):
        return self._codebook.inertia

    @property
    def centres(self):
        return np.frombuffer(self._codebook.centres, dtype="<f4").reshape(self.k, self.dim)

    def descriptors(self, features):
        """(n, k) descriptors of (n, dim) features."""
        f = _f32(features, "features", self.dim)
        return np.frombuffer(self._codebook.descriptors(f.tobytes()), dtype="<f4").reshape(-1, self.k)


def roughness(time_s, config_toml=None, imu_rate_hz=None, shock_rate_hz=None, **signals):
    """Roughness of recorded signals, one value per window (`salon roughness`). `time_s`: the
    samples' times (s); `signals`: any of ax, ay, az, wx, wy, wz, shock as arrays of the same length
    (NaN where a signal has no sample). Returns (window end times in s, roughness values)."""
    t = np.asarray(time_s, dtype=np.float64)
    stamps = np.round(t * 1e9).astype("<i8")
    streams = []
    for name, values in signals.items():
        v = np.asarray(values, dtype=np.float64)
        if v.shape != t.shape:
            raise ValueError(f"`{name}` has shape {v.shape}, time {t.shape}")
        have = ~np.isnan(v)
        streams.append((name, stamps[have].tobytes(), np.ascontiguousarray(v[have], dtype="<f8").tobytes()))
    ends, values, _skipped = _salon.roughness(streams, config_toml, imu_rate_hz, shock_rate_hz)
    return np.frombuffer(ends, dtype="<i8") * 1e-9, np.frombuffer(values, dtype="<f8")


def simulate(out, world="offroad", robot=None, seed=0, duration_s=60.0, speed_mps=None, camera_every=10,
             classes=False):
    """Drives the simulator and writes a recording folder (`salon sim`): `out/recording.mcap`,
    PNG frames, CSVs and calibration. Returns what it wrote, in words."""
    return _salon.simulate(str(out), world, robot, int(seed), float(duration_s), speed_mps, int(camera_every),
                           bool(classes))


def replay(bag, profile, out):
    """`salon replay`: a recording through the pipeline with a robot profile; writes
    `out/maps.mcap`, `out/snapshots/` and `out/summary.md`, and returns the report as a dict."""
    return _salon.replay(str(bag), str(profile), str(out))


def sample_features(bag, profile, pixels_per_frame=200, seed=0, every_s=1.0, max_frames=1000):
    """Feature pixels of a recording's camera frames through the profile's backbone: a frame at
    least `every_s` after the one before (at most `max_frames`), `pixels_per_frame` seeded pixels of
    each. Returns (features as an (n, dim) float32 array, frames used, the backbone's id), what
    `Codebook.fit(features, k, metadata=backbone)` takes."""
    raw, dim, frames, backbone = _salon.sample_features(str(bag), str(profile), float(every_s), int(max_frames),
                                                        int(pixels_per_frame), int(seed))
    return np.frombuffer(raw, dtype="<f4").reshape(-1, dim), frames, backbone


def bench_nav(out, seeds, world="offroad", robot=None, laps=5, methods="all", r_max=(), offline_worlds=10,
              offline_seconds=1000.0, nav_config=None, cache_dir=None):
    """`salon bench nav` on one thread (the paper's Table III on the simulator): writes `out/laps.csv`,
    `interventions.csv`, `table.md`, `rivals.md` and the path pictures; returns table.md's text. With
    no seeds it only trains the rivals into the training cache (`cache_dir`, default salon's own)."""
    text, _files = _salon.bench_nav(str(out), world=world, robot=robot, seeds=[int(s) for s in seeds], laps=int(laps),
                                    methods=methods, r_max=[float(r) for r in r_max],
                                    offline_worlds=int(offline_worlds), offline_seconds=float(offline_seconds),
                                    nav_config=None if nav_config is None else str(nav_config),
                                    cache_dir=None if cache_dir is None else str(cache_dir))
    return text


def default_config_toml():
    """The full default configuration as TOML (`salon config`)."""
    return _salon.default_config_toml()
