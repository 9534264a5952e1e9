"""`python -m salon.fleet` on a local Ray of 2 CPUs, started once for the whole test run.

Expectations are independent of the fleet code: every output is compared with what the same work
gives done by hand, one item after another (`salon.replay` per recording, `salon.sample_features`
merged in manifest order and fitted with `salon.Codebook.fit`, the `salon bench nav` command), and
the interval table with Student's t quantiles from a printed table. Without Ray (the `fleet`
extra) or the salon command these tests skip, except in CI (CI=true), where they fail."""

import csv
import io
import os
import subprocess

import numpy as np
import pytest

import salon
from salon import fleet

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
PROFILE = os.path.join(REPO, "profiles", "atv.toml")
IN_CI = os.environ.get("CI") == "true"


def need(condition, why):
    if not condition:
        if IN_CI:
            pytest.fail(why)
        pytest.skip(why)


@pytest.fixture(scope="session")
def ray_cluster():
    try:
        import ray
    except ImportError:
        need(False, "Ray is not installed (pip install \"./python[fleet]\")")
    started_s = fleet.start_ray(num_cpus=2)
    print(f"Ray started in {started_s:.1f} s")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="session")
def recordings(tmp_path_factory):
    """Three short simulated recordings (two labelled `trail`, one `meadow`) and a cut file."""
    root = tmp_path_factory.mktemp("fleet_recordings")
    for seed in (1, 2, 3):
        salon.simulate(root / f"sim{seed}", duration_s=6.0, seed=seed, camera_every=5)
    whole = (root / "sim1" / "recording.mcap").read_bytes()
    (root / "cut.mcap").write_bytes(whole[:4000])
    manifest = root / "manifest.csv"
    # One row names its own profile (a manifest of several robots); the others take --profile.
    manifest.write_text("# three simulated drives and a file cut short\npath,label,profile\n"
                        f"sim1/recording.mcap,trail,\nsim2/recording.mcap,meadow,{PROFILE}\n"
                        "sim3/recording.mcap,trail,\ncut.mcap,trail,\n")
    return root, manifest


def salon_command():
    path = os.environ.get("SALON_BIN", os.path.join(REPO, "target", "release", "salon"))
    need(os.path.exists(path), f"the salon command is not at {path} (cargo build --release)")
    return path


def without_wall_clock(summary):
    return [line for line in summary.splitlines() if "wall" not in line.lower()]


def read_csv(path):
    return list(csv.DictReader(io.StringIO(path.read_text())))


def test_replay_fans_out_and_writes_what_replay_by_hand_writes(ray_cluster, recordings, tmp_path):
    root, manifest = recordings
    out = tmp_path / "fleet"
    assert fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(out)]) == 2
    rows = {r["name"]: r for r in read_csv(out / "fleet.csv")}
    assert list(rows) == ["sim1-recording", "sim2-recording", "sim3-recording", "cut"]
    # The cut file failed twice, named with its error; the others are all there.
    assert rows["cut"]["status"] == "failed" and rows["cut"]["attempts"] == "2"
    assert rows["sim2-recording"]["profile"] == rows["sim1-recording"]["profile"] == PROFILE
    assert "cut.mcap" in rows["cut"]["error"] and "cut" in (out / "fleet.md").read_text().split("Not replayed")[1]
    pooled = {"trail": [], "meadow": []}
    for seed in (1, 2, 3):
        name = f"sim{seed}-recording"
        by_hand = tmp_path / f"by_hand{seed}"
        report = salon.replay(root / f"sim{seed}" / "recording.mcap", PROFILE, by_hand)
        fleet_dir = out / name
        # Byte for byte: the maps, every snapshot, and the summary but for its wall-clock figures.
        assert (fleet_dir / "maps.mcap").read_bytes() == (by_hand / "maps.mcap").read_bytes()
        snapshots = sorted(p.name for p in (by_hand / "snapshots").iterdir())
        assert snapshots and sorted(p.name for p in (fleet_dir / "snapshots").iterdir()) == snapshots
        for s in snapshots:
            assert (fleet_dir / "snapshots" / s).read_bytes() == (by_hand / "snapshots" / s).read_bytes()
        assert without_wall_clock((fleet_dir / "summary.md").read_text()) == without_wall_clock(report["summary"])
        assert sorted(p.name for p in fleet_dir.iterdir()) == sorted(p.name for p in by_hand.iterdir())
        row = rows[name]
        values = np.frombuffer(report["roughness"], dtype="<f8")
        assert row["status"] == "ok" and row["attempts"] == "1"
        assert int(row["messages_read"]) == report["messages_read"] and int(row["map_updates"]) == report["map_updates"]
        assert int(row["roughness_windows"]) == len(values) > 10
        assert float(row["roughness_p95"]) == pytest.approx(np.quantile(values, 0.95), abs=5e-5)
        pooled[row["label"]].extend(values)
    # Roughness per label pools the windows of the label's recordings.
    md = (out / "fleet.md").read_text()
    trail = np.asarray(pooled["trail"])
    assert f"| trail | 2 | {len(trail)} | {trail.mean():.4f} | {np.median(trail):.4f} |" in md, md


def test_one_entry_at_a_time_then_merged_gives_the_same_table(ray_cluster, recordings, tmp_path):
    """The Slurm way: `--only N` per array task, then `--merge`."""
    root, manifest = recordings
    ray_out, slurm_out = tmp_path / "ray", tmp_path / "slurm"
    fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(ray_out)])
    for index in range(4):
        fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(slurm_out),
                    "--only", str(index)])
    assert fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(slurm_out),
                       "--merge"]) == 2
    drop_wall = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert drop_wall(read_csv(slurm_out / "fleet.csv")) == drop_wall(read_csv(ray_out / "fleet.csv"))
    # --resume runs only what did not succeed: the cut file (which fails again); the others are
    # left as they were, their rows too.
    written = lambda: {p.name: p.stat().st_mtime_ns for p in (ray_out / "rows").iterdir()}
    before = written()
    maps_written = (ray_out / "sim1-recording" / "maps.mcap").stat().st_mtime_ns
    assert fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(ray_out),
                       "--resume"]) == 2
    after = written()
    assert [n for n in sorted(before) if before[n] != after[n]] == ["cut.json"]
    assert (ray_out / "sim1-recording" / "maps.mcap").stat().st_mtime_ns == maps_written
    assert (slurm_out / "sim2-recording" / "maps.mcap").read_bytes() == (ray_out / "sim2-recording" / "maps.mcap").read_bytes()
    with pytest.raises(SystemExit, match="entries 0 to 3"):
        fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(slurm_out),
                    "--only", "4"])


def test_the_codebook_is_the_same_whatever_the_workers(ray_cluster, recordings, tmp_path):
    root, manifest = recordings
    on_ray, here = tmp_path / "ray.bin", tmp_path / "here.bin"
    args = ["codebook", "--manifest", str(manifest), "--profile", PROFILE, "--k", "6", "--seed", "4",
            "--pixels-per-frame", "50"]
    fleet.main(args + ["--out", str(on_ray)])
    fleet.main(args + ["--out", str(here), "--here"])
    assert on_ray.read_bytes() == here.read_bytes()
    # By hand: each recording's sample with its seed, merged in manifest order, k-means over it.
    samples, frames = [], 0
    for index, entry in enumerate(fleet.read_manifest(manifest)):
        features, used, backbone = salon.sample_features(entry.path, PROFILE, pixels_per_frame=50,
                                                         seed=fleet.recording_seed(4, index))
        # A frame a second of each 6 s drive; the cut file ends before its first frame.
        assert used == (0 if entry.name == "cut" else 6), (entry.name, used)
        samples.append(features)
        frames += used
    merged = np.concatenate(samples)
    assert merged.shape == (50 * frames, salon.Codebook.load(on_ray).dim)
    by_hand = salon.Codebook.fit(merged, 6, seed=4, metadata=backbone)
    assert salon.Codebook.load(on_ray).centres.tobytes() == by_hand.centres.tobytes()
    # A replay takes the fleet's codebook.
    profile = tmp_path / "with_codebook.toml"
    text = open(PROFILE).read().replace('codebook_file = ""', f'codebook_file = "{on_ray}"', 1)
    assert str(on_ray) in text
    profile.write_text(text)
    report = salon.replay(root / "sim2" / "recording.mcap", profile, tmp_path / "replayed")
    assert report["points_fused"] > 0


def test_bench_nav_tasks_give_the_serial_commands_laps(ray_cluster, tmp_path):
    command = salon_command()
    # Small MPPI, one lap, two seeds, a trained rival and two R_max: 8 short runs each way.
    nav = tmp_path / "nav.toml"
    nav.write_text("[mppi]\nsamples = 128\n")
    common = ["--seeds", "1,2", "--methods", "semantic,oracle", "--laps", "1", "--r-max", "0.2,0.4",
              "--offline-worlds", "1", "--offline-seconds", "15", "--nav-config", str(nav)]
    serial, fanned = tmp_path / "serial", tmp_path / "fanned"
    subprocess.run([command, "bench", "nav", *common, "--cache", str(tmp_path / "cache_serial"), "--out", str(serial)],
                   check=True, capture_output=True)
    assert fleet.main(["bench-nav", *common, "--cache", str(tmp_path / "cache_fleet"), "--out", str(fanned)]) == 0
    for name in ["laps.csv", "interventions.csv", "rivals.md"]:
        assert (fanned / name).read_bytes() == (serial / name).read_bytes(), name
    laps = read_csv(serial / "laps.csv")
    assert [(r["seed"], r["method"], r["r_max"]) for r in laps] == [
        (s, m, r) for s in ("1", "2") for m in ("semantic", "oracle") for r in ("0.2", "0.4")]
    pictures = sorted(p.name for p in serial.glob("path_seed*.png"))
    assert len(pictures) == 8 and sorted(p.name for p in fanned.glob("path_seed*.png")) == pictures
    for p in pictures:
        assert (fanned / p).read_bytes() == (serial / p).read_bytes(), p
    # The rivals were trained once, by the training task, into the cache the runs read.
    assert len(list((tmp_path / "cache_fleet").iterdir())) == 1


def test_a_codebook_pickles_as_its_file_and_an_engine_says_why_it_does_not(tmp_path):
    import pickle

    rng = np.random.default_rng(3)
    features = np.concatenate([rng.normal(c, 0.1, size=(50, 4)) for c in (0.0, 5.0)]).astype(np.float32)
    codebook = salon.Codebook.fit(features, 2, seed=1)
    copy = pickle.loads(pickle.dumps(codebook))
    codebook.save(tmp_path / "cb.bin")
    assert copy.to_bytes() == (tmp_path / "cb.bin").read_bytes()
    assert np.array_equal(copy.descriptors(features), codebook.descriptors(features))
    with pytest.raises(TypeError, match="does not travel between processes"):
        pickle.dumps(salon.Engine(k=2))


def test_student_t_quantiles_match_the_printed_table():
    # Two-sided 95 % (p = 0.975) and 90 % (p = 0.95) critical values of Student's t.
    for dof, t975, t95 in [(1, 12.706, 6.314), (2, 4.303, 2.920), (4, 2.776, 2.132), (19, 2.093, 1.729),
                           (49, 2.010, 1.677), (100, 1.984, 1.660)]:
        assert fleet.student_t_quantile(0.975, dof) == pytest.approx(t975, abs=1e-3)
        assert fleet.student_t_quantile(0.95, dof) == pytest.approx(t95, abs=1e-3)


def test_the_interval_table_is_the_mean_over_seeds_and_its_t_interval():
    header = "seed,method,r_max,lap,interventions,undesirable,mean_speed_mps,mean_roughness,over_budget_share,duration_s,sweep_alarms\n"
    rows = []
    speeds = {1: [9.0, 4.0, 6.0], 2: [9.0, 5.0, 5.0], 3: [9.0, 7.0, 7.0]}  # lap 1 is left out
    for seed, laps in speeds.items():
        for lap, v in enumerate(laps, start=1):
            rows.append(f"{seed},salon,0.2,{lap},{lap - 1},0,{v},0.1,0.05,100.0,1\n")
    text = fleet.interval_table(header + "".join(rows))
    per_seed = np.array([5.0, 5.0, 7.0])
    half = 4.303 * per_seed.std(ddof=1) / np.sqrt(3)
    line = next(l for l in text.splitlines() if l.startswith("| salon |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[:3] == ["salon", "0.2", "3"]
    assert cells[5] == f"{per_seed.mean():.2f} ± {half:.2f}"  # avg speed
    assert cells[3] == "1.50 ± 0.00" and cells[7] == "5.0 ± 0.0"  # interventions (1, 2 per lap), over budget in %
    # Paired by seed: a second method 1, 2 and 3 m/s faster on seeds 1, 2, 3 (laps 2 to 3).
    faster = [f"{seed},oracle,0.2,{lap},0,0,{v + seed},0.1,0.05,100.0,1\n"
              for seed, laps in speeds.items() for lap, v in enumerate(laps, start=1)]
    paired = fleet.interval_table(header + "".join(rows + faster))
    line = next(l for l in paired.splitlines() if l.startswith("| oracle − salon |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    half = 4.303 * np.std([1.0, 2.0, 3.0], ddof=1) / np.sqrt(3)
    assert cells[:3] == ["oracle − salon", "0.2", "3"]
    # 2 ± 2.48 m/s does not exclude 0; 1.5 fewer interventions on every seed does (± 0).
    assert cells[5] == f"+2.00 ± {half:.2f}" and abs(2.0) < half, cells
    assert cells[3] == "-1.50 ± 0.00 \\*", cells
    # Seeds 2 and 3 only: 5 and 7 m/s, t(0.975, 1) = 12.706.
    line = next(l for l in fleet.interval_table(header + "".join(rows), seeds=[2, 3]).splitlines() if l.startswith("| salon"))
    assert f"| 6.00 ± {12.706 * np.std([5.0, 7.0], ddof=1) / np.sqrt(2):.2f} |" in line, line


def test_a_bad_manifest_is_a_clear_error_naming_its_row(tmp_path):
    cases = {"path\nsim1/recording.mcap\nsim1/recording.mcap\n": "rows 2 and 3 both write",
             "file\nx.mcap\n": "must name a `path` column",
             "path,label\nx.mcap,trail,extra\n": "row 2 has 3 fields",
             "path,colour\nx.mcap,red\n": "unknown column",
             "# nothing\n": "lists no recording"}
    for text, said in cases.items():
        manifest = tmp_path / "m.csv"
        manifest.write_text(text)
        with pytest.raises(ValueError, match=said):
            fleet.read_manifest(manifest)
    assert fleet.main(["replay", "--manifest", str(manifest), "--profile", PROFILE, "--out", str(tmp_path / "o")]) == 1
    # A row without a profile, and no --profile: refused by name before anything runs.
    manifest.write_text("path,profile\na.mcap,atv.toml\nb.mcap,\n")
    assert fleet.main(["replay", "--manifest", str(manifest), "--out", str(tmp_path / "o")]) == 1
    assert not (tmp_path / "o" / "rows").exists()
    with pytest.raises(ValueError, match="b: the manifest gives no profile"):
        fleet.replay_fleet(manifest, None, tmp_path / "o")
    assert fleet.parse_seeds("3..5") == [3, 4, 5] and fleet.parse_seeds("1,7") == [1, 7]
    assert [fleet.rust_float(x) for x in (0.2, 1.0, 0.00001, 12.5)] == ["0.2", "1", "0.00001", "12.5"]
