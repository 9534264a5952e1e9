"""The Python bindings, end to end: `pip install ./python`, then `python3 -m pytest python/tests`.

Expectations are independent of the bindings: behaviour the toy world implies (rough costs more,
the clicked tree is lethal, the unfamiliar object out of distribution), analytic values (the band
power of a sine, k-means on separated clusters, distances computed with numpy), and the `salon`
command's own output on the same inputs (bit for bit). The command is found at $SALON_BIN, else at
target/release/salon; tests that need it skip without it, except in CI (CI=true)."""

import os
import subprocess
import sys

import numpy as np
import pytest

import salon

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, os.path.join(REPO, "python", "examples"))
import ros2_node  # noqa: E402
import two_terrains as world  # noqa: E402


def salon_command():
    path = os.environ.get("SALON_BIN", os.path.join(REPO, "target", "release", "salon"))
    if not os.path.exists(path):
        if os.environ.get("CI") == "true":
            pytest.fail(f"the salon command is not at {path} (build it: cargo build --release)")
        pytest.skip(f"the salon command is not at {path}")
    return path


def learned(seconds=60.0):
    engine = salon.Engine(k=3, config_toml=world.CONFIG)
    engine.add_label("tree", world.TREE, cost=1.0)
    return engine, world.drive(engine, seconds)


def test_the_engine_learns_the_toy_world_from_numpy_arrays():
    engine, maps = learned()
    assert maps.cost.shape == maps.speed_mps.shape == maps.known.shape == (60, 60)
    assert maps.cost.dtype == np.float32 and maps.known.dtype == bool
    # Every layer the engine makes arrives by name, the core ones first.
    assert list(maps.layers) == ["cost", "speed", "ood", "obstacle", "known", "top_z", "bottom_z", "scan_relief"]
    assert maps.layers["speed"] is maps.speed_mps and maps.layers["top_z"].dtype == np.float32
    cost = lambda x, y: float(maps.cost[maps.cell_of(x, y)])
    speed = lambda x, y: float(maps.speed_mps[maps.cell_of(x, y)])
    # Rough ground (8x the vibration) costs more and must be driven slower than smooth ground.
    assert cost(20.0, 0.0) > cost(0.0, 0.0) + 0.3, (cost(20.0, 0.0), cost(0.0, 0.0))
    assert speed(20.0, 0.0) < speed(0.0, 0.0)
    # The clicked tree (never driven on) is lethal; the unfamiliar object is out of distribution.
    assert cost(15.0, -7.0) > 0.9
    assert maps.ood[maps.cell_of(5.0, 7.0)] and not maps.ood[maps.cell_of(0.0, 0.0)]
    # Only what the scans covered is known: x in [-10, 30), y in [-10, 10) (the map's west edge
    # follows the robot, so check inside).
    assert maps.known[maps.cell_of(0.0, 0.0)] and not maps.known[maps.cell_of(0.0, 15.0)]
    assert engine.buffer_rows == maps.buffer_rows > 100 and engine.label_rows == maps.label_rows > 0
    # Descriptors that are not cells get the costs their cells get.
    c, ood = engine.describe(np.stack([world.SMOOTH, world.ROUGH, world.FOREIGN]), maps.cost_speed_mps)
    assert c[0] == pytest.approx(cost(0.0, 0.0), abs=1e-6) and c[1] == pytest.approx(cost(20.0, 0.0), abs=1e-6)
    assert list(ood) == [False, False, True]


def test_the_same_inputs_give_the_same_maps_bit_for_bit():
    _, a = learned(20.0)
    _, b = learned(20.0)
    assert a.cost.tobytes() == b.cost.tobytes() and a.speed_mps.tobytes() == b.speed_mps.tobytes()


def test_bad_input_is_a_clear_error_and_loses_nothing():
    engine, maps = learned(20.0)
    rows = engine.buffer_rows
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        engine.push_points(0, np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(ValueError, match="4 points but 3 descriptors"):
        engine.push_points(0, np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        engine.push_imu(30_000_000_000, [np.nan, 0.0, 9.8], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="descriptor"):
        engine.add_label("short", [1.0, 2.0], 1.0)
    with pytest.raises(ValueError, match="config_toml"):
        salon.Engine(k=3, config_toml="[map]\nresolution_m = -1.0\n")
    with pytest.raises(ValueError, match="unknown"):
        salon.Engine(k=3, config_toml="[nonsense]\n")
    assert engine.buffer_rows == rows


def test_roughness_of_a_sine_is_its_band_power():
    # One 1 s Hann-windowed segment (100 samples at 100 Hz, bins 1 Hz apart) of a 10 Hz sine of
    # amplitude A: the one-sided density is A^2/3 at 10 Hz and A^2/12 at 9 and 11 Hz (they sum to
    # the sine's power, A^2/2). Simpson's rule over the 2-30 Hz bins weights them 2/3, 4/3 and 4/3
    # (10 Hz lies an even number of bins from 2 Hz): 4/9 A^2. Over the scale 0.5: 8/9 A^2 = 0.08
    # for A = 0.3. A 45 Hz sine lies outside the band: 0.
    t = np.arange(0.0, 5.0, 0.01)
    for frequency, expected in [(10.0, 8.0 / 9.0 * 0.3**2), (45.0, 0.0)]:
        az = 9.81 + 0.3 * np.sin(2 * np.pi * frequency * t)
        ends, values = salon.roughness(t, config_toml=world.CONFIG, az=az)
        assert len(values) > 30 and ends[0] >= 1.0 - 1e-9
        assert np.allclose(np.diff(ends), 0.1)
        assert np.allclose(values, expected, rtol=1e-9, atol=1e-9), (frequency, values[:3])
    with pytest.raises(ValueError, match="unknown signal"):
        salon.roughness(t, speed=t)


def test_roughness_matches_the_command_bit_for_bit():
    command = salon_command()
    imu = os.path.join(REPO, "samples", "imu", "borealtc_snow_00_first30s.csv")
    config = os.path.join(REPO, "profiles", "roughness", "husky_borealtc.toml")
    out = subprocess.run([command, "roughness", "--imu", imu, "--config", config], check=True,
                         capture_output=True, text=True).stdout
    expected = np.array([[float(v) for v in line.split(",")] for line in out.splitlines()[1:]])
    data = np.genfromtxt(imu, delimiter=",", names=True)
    # The command measures the IMU rate from the stamps (the median interval); so do we.
    stamps = np.round(data["time"] * 1e9).astype(np.int64)
    rate = 1e9 / np.sort(np.diff(stamps)[np.diff(stamps) > 0])[len(stamps[1:]) // 2]
    signals = {name: data[name] for name in ["ax", "ay", "az", "wx", "wy", "wz"]}
    with open(config) as f:
        ends, values = salon.roughness(data["time"], config_toml=f.read(), imu_rate_hz=rate, **signals)
    assert len(values) == len(expected) > 200
    assert np.array_equal(np.round(ends, 9), expected[:, 0])
    assert np.array_equal(values, expected[:, 1])


def test_a_codebook_finds_separated_clusters_and_describes_with_their_distances(tmp_path):
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0.0, 0.0, 0.0], [10.0, 0.0, 0.0, 0.0], [0.0, 10.0, 5.0, 0.0]])
    features = np.concatenate([c + 0.1 * rng.normal(size=(300, 4)) for c in centres]).astype(np.float32)
    codebook = salon.Codebook.fit(features, k=3, seed=1)
    found = codebook.centres[np.lexsort(codebook.centres.T[::-1])]
    truth = centres[np.lexsort(centres.T[::-1])]
    assert np.allclose(found, truth, atol=0.05)
    probe = rng.normal(size=(5, 4)).astype(np.float32) * 5
    # A descriptor is the L1 distances to the centres (as the reference computes them).
    expected = np.abs(probe[:, None, :] - codebook.centres[None, :, :]).sum(axis=2)
    assert np.allclose(codebook.descriptors(probe), expected, rtol=1e-5, atol=1e-5)
    path = tmp_path / "codebook.bin"
    codebook.save(path)
    again = salon.Codebook.load(path)
    assert (again.k, again.dim, again.metadata) == (3, 4, "python")
    assert np.array_equal(again.centres, codebook.centres)
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        codebook.descriptors(np.zeros((2, 3)))
    (tmp_path / "bad.bin").write_bytes(b"not a codebook")
    with pytest.raises(ValueError):
        salon.Codebook.load(tmp_path / "bad.bin")


def test_simulate_and_replay_write_what_the_command_writes(tmp_path):
    command = salon_command()
    said = salon.simulate(tmp_path / "py_sim", duration_s=10.0, seed=2, camera_every=1000)
    assert "camera frames" in said and (tmp_path / "py_sim" / "recording.mcap").exists()
    subprocess.run([command, "sim", "--duration", "10", "--seed", "2", "--camera-every", "1000",
                    "--out", str(tmp_path / "cli_sim")], check=True, capture_output=True)
    py_bag, cli_bag = tmp_path / "py_sim" / "recording.mcap", tmp_path / "cli_sim" / "recording.mcap"
    assert py_bag.read_bytes() == cli_bag.read_bytes()
    profile = os.path.join(REPO, "profiles", "atv.toml")
    report = salon.replay(py_bag, profile, tmp_path / "py_replay")
    assert report["map_updates"] > 5 and report["buffer_rows"] > 0 and report["points_fused"] > 0
    assert report["recording_s"] == pytest.approx(10.0, abs=0.2)
    subprocess.run([command, "replay", "--bag", str(cli_bag), "--profile", profile, "--out",
                    str(tmp_path / "cli_replay"), "--quiet"], check=True, capture_output=True)
    assert (tmp_path / "py_replay" / "maps.mcap").read_bytes() == (tmp_path / "cli_replay" / "maps.mcap").read_bytes()
    with pytest.raises(ValueError, match="nothing could be done|not"):
        salon.replay(tmp_path / "missing.mcap", profile, tmp_path / "bad_replay")


def test_a_tall_trunk_is_lethal_whatever_it_looks_like():
    engine = salon.Engine(k=3, config_toml=world.CONFIG)
    # Flat ground every 0.25 m over 6 m x 6 m, and a trunk rising to 3 m at (1.1, 1.1); every
    # point looks the same, so only its height can tell.
    ground = [[x, y, 0.0] for x in np.arange(-3.0, 3.0, 0.25) for y in np.arange(-3.0, 3.0, 0.25)]
    trunk = [[1.1, 1.1, z] for z in np.arange(0.0, 3.01, 0.5)]
    points = np.array(ground + trunk)
    engine.push_points(0, points, np.tile(world.SMOOTH, (len(points), 1)))
    maps = engine.update(0)
    cell = maps.cell_of(1.1, 1.1)
    assert maps.obstacle[cell] and maps.cost[cell] == pytest.approx(1.0)
    assert maps.obstacle.sum() == 1 and not maps.obstacle[maps.cell_of(-1.0, -1.0)]


def test_the_node_example_converts_maps_as_salon_replay_does():
    # 0.125 -> 12.5 rounds away from zero, as Rust does (numpy's round would give 12).
    maps = salon.Maps(cost=np.array([[0.0, 0.5], [0.125, 2.0], [-1.0, 0.3]], dtype=np.float32),
                      speed_mps=np.zeros((3, 2), np.float32), ood=np.zeros((3, 2), bool),
                      known=np.array([[True, True], [True, True], [True, False]]), resolution_m=0.5,
                      origin_m=(0.0, 0.0), alpha_s=0.5, cost_speed_mps=1.0, buffer_rows=0, label_rows=0,
                      refitted=False)
    assert ros2_node.occupancy_data(maps) == [0, 50, 13, 100, 0, -1]
    assert maps.extent() == (0.0, 1.0, 0.0, 1.5)
    assert maps.cell_of(0.6, 1.2) == (2, 1) and maps.cell_of(-0.1, 0.0) is None
    # A PointCloud2 of 16-byte points (x, y, z, intensity as float32) and a ROS quaternion.
    from types import SimpleNamespace as Message
    xyz = np.array([[1.0, 2.0, 3.0], [-4.5, 0.25, 1e3]])
    rows = np.concatenate([xyz, [[7.0], [8.0]]], axis=1).astype("<f4")
    fields = [Message(name=n, offset=4 * i) for i, n in enumerate(["x", "y", "z", "intensity"])]
    cloud = Message(fields=fields, point_step=16, data=rows.tobytes())
    assert np.array_equal(ros2_node.xyz_of_cloud(cloud), xyz)
    assert ros2_node.wxyz(Message(x=0.1, y=0.2, z=0.3, w=0.9)) == [0.9, 0.1, 0.2, 0.3]


def test_the_plot_example_draws_both_maps(tmp_path):
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        if os.environ.get("CI") == "true":
            pytest.fail("matplotlib is not installed (pip install matplotlib)")
        pytest.skip("matplotlib is not installed")
    out = tmp_path / "maps.png"
    subprocess.run([sys.executable, os.path.join(REPO, "python", "examples", "plot_maps.py"), "--out", str(out),
                    "--seconds", "30"], check=True, capture_output=True)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
