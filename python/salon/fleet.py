"""A fleet's recordings and a benchmark's seeds fanned out on Ray: `python -m salon.fleet`.

    python -m salon.fleet replay    --manifest FILE --profile P --out DIR
    python -m salon.fleet codebook  --manifest FILE --profile P --k K --out codebook.bin
    python -m salon.fleet bench-nav --seeds 1..50 --r-max 0.2,0.4 --out DIR
    python -m salon.fleet table     DIR/laps.csv [MORE.csv ...] --out table.md

Each command starts a local Ray (`--num-cpus`, default all cores) or joins a running cluster
(`--address auto`, or `ray://HOST:10001`). Ray comes with the `fleet` extra
(`pip install "./python[fleet]"`); the base package does not need it, and `--only N` runs one
entry here without Ray, as a Slurm array job does (docs/fleet.md).

What travels between processes is plain data: paths, numbers and strings into each task; a dict of
numbers, strings and bytes back (a replay's report, a feature sample as float32 bytes, a
benchmark run's CSV rows, the trained rivals' cache files as bytes). No PyO3 object crosses a
process boundary: each task calls the bindings itself, and the codebook is fitted in the driver.

A manifest is a CSV file with a header row: `path` (a recording: MCAP, ROS 1 bag or rosbag2
folder; relative to the manifest's folder), and optionally `name` (the output folder's name;
default: the path without its extension, `/` turned into `-`), `label` (a terrain or class the
whole recording is of, for roughness statistics per label) and `profile` (the robot profile of
this recording, relative to the manifest's folder; default `--profile`), so that one manifest
holds several robots. Lines starting with `#` are skipped.
"""

import argparse
import csv
import functools
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _salon

# Every tuning constant of this module, with its documented default (docs/fleet.md).
DEFAULTS = {
    # Attempts per task: a failed recording or run is tried once more before it is reported.
    "attempts": 2,
    # Threads each task's Rust code may use (RAYON_NUM_THREADS): one task per core.
    "threads_per_task": 1,
    # The codebook's sample: frames at least this far apart (s of log time), at most this many
    # from one recording, and this many seeded pixels of each.
    "every_s": 1.0,
    "max_frames": 1000,
    "pixels_per_frame": 200,
    # The interval over seeds in `bench-nav`'s and `table`'s table: two-sided, Student's t.
    "confidence": 0.95,
}


# ----------------------------------------------------------------------------- manifests


@dataclass(frozen=True)
class Entry:
    """One recording of a manifest."""

    name: str
    path: str
    label: str
    # The recording's own robot profile ('' for the command's --profile).
    profile: str = ""

    def profile_or(self, default):
        """The profile to replay this recording with, as an absolute path."""
        chosen = self.profile or default
        if not chosen:
            raise ValueError(f"{self.name}: the manifest gives no profile for it and no --profile was given")
        return os.path.abspath(chosen)


def default_name(written):
    """The output folder of a recording: its path as written, without the extension, `/` as `-`."""
    p = Path(written)
    stem = p.with_suffix("") if p.suffix in (".mcap", ".bag", ".db3") else p
    parts = [part for part in stem.parts if part not in ("/", ".", "..")]
    return "-".join(parts) or "recording"


COLUMNS = ("path", "name", "label", "profile")


def read_manifest(path):
    """The entries of a manifest file, in its order. A bad manifest is a ValueError naming its line."""
    path = Path(path)
    text = path.read_text()
    lines = [line for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: the manifest lists no recording")
    rows = list(csv.reader(lines))
    header = [h.strip() for h in rows[0]]
    if "path" not in header:
        raise ValueError(f"{path}: the header row must name a `path` column (and may name `name`, `label`, "
                         f"`profile`), not {header}")
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise ValueError(f"{path}: unknown column(s) {unknown}; a manifest has {', '.join(COLUMNS)}")
    entries, names = [], {}
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{path}: row {number} has {len(row)} fields, the header {len(header)}")
        fields = dict(zip(header, (v.strip() for v in row)))
        if not fields["path"]:
            raise ValueError(f"{path}: row {number} has an empty path")
        name = fields.get("name") or default_name(fields["path"])
        if "/" in name or name in (".", "..", "rows"):
            raise ValueError(f"{path}: row {number}: `{name}` cannot name an output folder")
        if name in names:
            raise ValueError(f"{path}: rows {names[name]} and {number} both write `{name}`; give one a `name`")
        names[name] = number
        beside = lambda p: p if not p or os.path.isabs(p) else str(path.parent / p)
        entries.append(Entry(name=name, path=beside(fields["path"]), label=fields.get("label", ""),
                             profile=beside(fields.get("profile", ""))))
    if not entries:
        raise ValueError(f"{path}: the manifest lists no recording")
    return entries


# ----------------------------------------------------------------------------- Ray


def _ray():
    try:
        import ray
    except ImportError as e:
        raise SystemExit("salon.fleet needs Ray: pip install \"./python[fleet]\" (or pip install ray), "
                         "or run one entry with --only N") from e
    return ray


def start_ray(address=None, num_cpus=None, threads_per_task=DEFAULTS["threads_per_task"]):
    """Joins the cluster at `address`, or starts a local one; returns the seconds it took (0 when
    Ray was already running in this process)."""
    ray = _ray()
    if ray.is_initialized():
        return 0.0
    t = time.perf_counter()
    env = {"env_vars": {"RAYON_NUM_THREADS": str(threads_per_task)}}
    if address:
        ray.init(address=address, runtime_env=env, logging_level="ERROR")
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, runtime_env=env, logging_level="ERROR")
    return time.perf_counter() - t


def _error_text(e):
    cause = getattr(e, "cause", None) or e
    return f"{type(cause).__name__}: {cause}".strip()


def _say(label, index, total, text):
    if label is not None:
        print(f"salon.fleet: [{index}/{total}] {label}: {text}", file=sys.stderr, flush=True)


def run_tasks(function, jobs, attempts=DEFAULTS["attempts"], labels=None):
    """`function(*job)` for every job on Ray, one CPU each; a job that raises is tried again up to
    `attempts` times in all. Returns, in the jobs' order, (result or None, error text or None,
    attempts made). With `labels` (one per job), each job's end is a line on standard error."""
    ray = _ray()
    remote = ray.remote(num_cpus=1, max_retries=0)(function)
    pending = {remote.remote(*job): (i, 1, time.perf_counter()) for i, job in enumerate(jobs)}
    done = [None] * len(jobs)
    finished = 0
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        ref = ready[0]
        i, attempt, started = pending.pop(ref)
        label = None if labels is None else labels[i]
        try:
            done[i] = (ray.get(ref), None, attempt)
            finished += 1
            _say(label, finished, len(jobs), f"done ({time.perf_counter() - started:.1f} s since it was queued)")
        except Exception as e:  # a task's own error, or its worker's death
            if attempt < attempts:
                _say(label, finished, len(jobs), f"attempt {attempt} failed ({_error_text(e)[:200]}); trying again")
                pending[remote.remote(*jobs[i])] = (i, attempt + 1, time.perf_counter())
            else:
                done[i] = (None, _error_text(e), attempt)
                finished += 1
                _say(label, finished, len(jobs), f"failed after {attempt} attempts")
    return done


def run_here(function, jobs, attempts=DEFAULTS["attempts"], labels=None):
    """As `run_tasks`, one job after another in this process (no Ray)."""
    done = []
    for i, job in enumerate(jobs):
        label = None if labels is None else labels[i]
        for attempt in range(1, attempts + 1):
            try:
                done.append((function(*job), None, attempt))
                _say(label, i + 1, len(jobs), "done")
                break
            except Exception as e:
                if attempt == attempts:
                    done.append((None, _error_text(e), attempt))
                    _say(label, i + 1, len(jobs), f"failed after {attempt} attempts")
    return done


# ----------------------------------------------------------------------------- replay

FLEET_COLUMNS = ["name", "path", "label", "profile", "status", "attempts", "duration_s", "messages_read", "messages_used",
                 "dropped", "drops_by_reason", "map_updates", "buffer_rows", "points_fused", "roughness_windows",
                 "roughness_mean", "roughness_p50", "roughness_p95", "roughness_max", "wall_s", "error"]


def replay_one(path, profile, out):
    """One recording through `salon.replay` into `out` (emptied first, so that it holds what a
    replay by hand writes and nothing older); returns the report as plain data."""
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    t = time.perf_counter()
    report = _salon.replay(str(path), str(profile), str(out))
    report["roughness"] = np.frombuffer(report["roughness"], dtype="<f8").tolist()
    report["task_wall_s"] = time.perf_counter() - t
    return report


def _fmt(value, digits):
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}f}"


def fleet_row(entry, profile, report, error, attempts):
    """A recording's line of fleet.csv (as a dict of strings) and its roughness values."""
    row = {"name": entry.name, "path": entry.path, "label": entry.label, "profile": profile, "attempts": str(attempts),
           "status": "ok" if error is None else "failed", "error": error or ""}
    values = []
    if report is not None:
        values = report["roughness"]
        dropped = dict(report["dropped"])
        row.update({
            "duration_s": _fmt(report["recording_s"], 2),
            "messages_read": str(report["messages_read"]),
            "messages_used": str(report["messages_used"]),
            "dropped": str(sum(dropped.values())),
            "drops_by_reason": "; ".join(f"{reason}: {n}" for reason, n in sorted(dropped.items())),
            "map_updates": str(report["map_updates"]),
            "buffer_rows": str(report["buffer_rows"]),
            "points_fused": str(report["points_fused"]),
            "roughness_windows": str(len(values)),
            "wall_s": _fmt(report["task_wall_s"], 2),
        })
        if values:
            v = np.asarray(values)
            row.update({"roughness_mean": _fmt(float(v.mean()), 4), "roughness_p50": _fmt(float(np.median(v)), 4),
                        "roughness_p95": _fmt(float(np.quantile(v, 0.95)), 4), "roughness_max": _fmt(float(v.max()), 4)})
    return {c: row.get(c, "") for c in FLEET_COLUMNS}, values


def _modified_ns(path):
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def write_row(out, row, values):
    rows = Path(out) / "rows"
    rows.mkdir(parents=True, exist_ok=True)
    kept = {"row": row, "roughness": values, "recording_mtime_ns": _modified_ns(row["path"]),
            "profile_mtime_ns": _modified_ns(row["profile"])}
    (rows / f"{row['name']}.json").write_text(json.dumps(kept))


def already_replayed(out, entry, profile):
    """Whether `out` holds this recording's successful replay with this profile, neither file
    changed since (what `--resume` skips)."""
    f = Path(out) / "rows" / f"{entry.name}.json"
    if not f.exists() or not (Path(out) / entry.name).is_dir():
        return False
    kept = json.loads(f.read_text())
    row = kept["row"]
    return (row["status"] == "ok" and row["path"] == entry.path and row["profile"] == profile
            and kept.get("recording_mtime_ns") == _modified_ns(entry.path)
            and kept.get("profile_mtime_ns") == _modified_ns(profile))


def merge_rows(entries, out, wall_s=None, ray_start_s=None, workers=None):
    """fleet.csv and fleet.md from the rows the recordings left in `out/rows/` (a recording that
    left none is listed as not run). Returns the Markdown text."""
    out = Path(out)
    rows, values = [], {}
    for e in entries:
        f = out / "rows" / f"{e.name}.json"
        if f.exists():
            kept = json.loads(f.read_text())
            rows.append(kept["row"])
            values[e.name] = kept["roughness"]
        else:
            row = {c: "" for c in FLEET_COLUMNS}
            row.update({"name": e.name, "path": e.path, "label": e.label, "status": "not run"})
            row["profile"] = e.profile
            rows.append(row)
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=FLEET_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    (out / "fleet.csv").write_text(text.getvalue())
    md = [f"# salon fleet replay: {len(entries)} recording(s)\n"]
    ok = [r for r in rows if r["status"] == "ok"]
    if wall_s is not None:
        md.append(f"{len(ok)} replayed in {wall_s:.1f} s wall on {workers} worker CPU(s)"
                  + (f" (Ray's start-up: {ray_start_s:.1f} s, not counted)" if ray_start_s else "") + ".\n")
    md.append("| recording | label | status | duration (s) | messages | dropped | map updates | buffer rows | "
              "roughness windows | roughness mean | p95 |")
    md.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        md.append(f"| {r['name']} | {r['label']} | {r['status']} | {r['duration_s']} | {r['messages_read']} | "
                  f"{r['dropped']} | {r['map_updates']} | {r['buffer_rows']} | {r['roughness_windows']} | "
                  f"{r['roughness_mean']} | {r['roughness_p95']} |")
    labels = sorted({r["label"] for r in ok if r["label"]})
    if labels:
        md.append("\n## Roughness per label (all windows of the label's recordings)\n")
        md.append("| label | recordings | windows | mean | p50 | p95 | max |")
        md.append("|---|---|---|---|---|---|---|")
        for label in labels:
            names = [r["name"] for r in ok if r["label"] == label]
            v = np.asarray([x for n in names for x in values.get(n, [])])
            if len(v) == 0:
                md.append(f"| {label} | {len(names)} | 0 | | | | |")
                continue
            md.append(f"| {label} | {len(names)} | {len(v)} | {v.mean():.4f} | {np.median(v):.4f} | "
                      f"{np.quantile(v, 0.95):.4f} | {v.max():.4f} |")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        md.append("\n## Not replayed\n")
        for r in failed:
            md.append(f"- **{r['name']}** ({r['path']}): {r['status']} after {r['attempts'] or 0} attempt(s): "
                      f"{r['error']}")
    text = "\n".join(md) + "\n"
    (out / "fleet.md").write_text(text)
    return text


def replay_fleet(manifest, profile, out, address=None, num_cpus=None, only=None, merge_only=False,
                 attempts=DEFAULTS["attempts"], resume=False):
    """`python -m salon.fleet replay`. Returns the number of recordings that failed."""
    entries = read_manifest(manifest)
    profiles = {e.name: e.profile_or(profile) for e in entries}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if merge_only:
        merge_rows(entries, out)
    else:
        chosen = entries if only is None else [_only(entries, only)]
        if resume:
            left = [e for e in chosen if not already_replayed(out, e, profiles[e.name])]
            print(f"salon.fleet: {len(chosen) - len(left)} recording(s) already replayed (--resume), "
                  f"{len(left)} to go", file=sys.stderr)
            chosen = left
        # Absolute paths: a worker need not start in this folder.
        jobs = [(os.path.abspath(e.path), profiles[e.name], str(out.resolve() / e.name)) for e in chosen]
        ray_start_s, workers = 0.0, 1
        if only is None:
            ray_start_s = start_ray(address, num_cpus)
            workers = int(_ray().cluster_resources().get("CPU", 1))
        t = time.perf_counter()
        results = (run_here if only is not None else run_tasks)(replay_one, jobs, attempts, [e.name for e in chosen])
        wall_s = time.perf_counter() - t
        for e, (report, error, tries) in zip(chosen, results):
            row, values = fleet_row(e, profiles[e.name], report, error, tries)
            write_row(out, row, values)
            if error:
                print(f"salon.fleet: {e.name} ({e.path}) failed after {tries} attempt(s): {error}", file=sys.stderr)
        if only is None:
            merge_rows(entries, out, wall_s, ray_start_s, workers)
    rows = [json.loads((out / "rows" / f"{e.name}.json").read_text())["row"]
            for e in entries if (out / "rows" / f"{e.name}.json").exists()]
    return sum(r["status"] != "ok" for r in rows)


def _only(entries, index):
    if not 0 <= index < len(entries):
        raise SystemExit(f"--only {index}: the manifest has entries 0 to {len(entries) - 1}")
    return entries[index]


# ----------------------------------------------------------------------------- codebook


def sample_one(path, profile, seed, every_s, max_frames, pixels_per_frame):
    """One recording's feature sample as plain data."""
    features, dim, frames, backbone = _salon.sample_features(str(path), str(profile), float(every_s),
                                                             int(max_frames), int(pixels_per_frame), int(seed))
    return {"features": bytes(features), "dim": dim, "frames": frames, "backbone": backbone}


def recording_seed(seed, index):
    """The sampling seed of the manifest's `index`-th recording: fixed by the manifest and the seed,
    whichever worker samples it."""
    return (seed * 1_000_003 + index) % (1 << 63)


def fit_codebook(samples, k, seed, cosine):
    """k-means over the samples merged in manifest order (`salon.Codebook`)."""
    from . import Codebook

    kept = [s for s in samples if s is not None and s["features"]]
    if not kept:
        raise ValueError("no recording gave a feature pixel: nothing to fit a codebook on")
    dims = {s["dim"] for s in kept}
    backbones = {s["backbone"] for s in kept}
    if len(dims) != 1 or len(backbones) != 1:
        raise ValueError(f"the recordings' features differ in backbone {sorted(backbones)} or size {sorted(dims)}")
    dim = dims.pop()
    merged = np.concatenate([np.frombuffer(s["features"], dtype="<f4") for s in kept]).reshape(-1, dim)
    return Codebook.fit(merged, k, seed=seed, cosine=cosine, metadata=backbones.pop()), merged.shape[0]


def codebook_fleet(manifest, profile, k, out, seed=0, cosine=False, every_s=DEFAULTS["every_s"],
                   max_frames=DEFAULTS["max_frames"], pixels_per_frame=DEFAULTS["pixels_per_frame"],
                   address=None, num_cpus=None, attempts=DEFAULTS["attempts"], here=False):
    """`python -m salon.fleet codebook`: returns (codebook, what happened in words)."""
    entries = read_manifest(manifest)
    jobs = [(os.path.abspath(e.path), e.profile_or(profile), recording_seed(seed, i), every_s, max_frames,
             pixels_per_frame) for i, e in enumerate(entries)]
    if not here:
        start_ray(address, num_cpus)
    results = (run_here if here else run_tasks)(sample_one, jobs, attempts, [e.name for e in entries])
    failed = [(e, error) for e, (_, error, _) in zip(entries, results) if error]
    for e, error in failed:
        print(f"salon.fleet: {e.name} ({e.path}) gave no sample: {error}", file=sys.stderr)
    codebook, pixels = fit_codebook([r for r, _, _ in results], k, seed, cosine)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    codebook.save(out)
    frames = sum(r["frames"] for r, _, _ in results if r)
    empty = [e.name for e, (r, _, _) in zip(entries, results) if r is not None and r["frames"] == 0]
    gave = len(entries) - len(failed) - len(empty)
    said = (f"fitted {k} centres on {pixels} feature pixels of {frames} frames from {gave} of {len(entries)} "
            f"recordings (backbone `{codebook.metadata}`, inertia {codebook.inertia:.4f}) -> {out}"
            + (f"; no camera frame in {', '.join(empty)}" if empty else "")
            + (f"; failed: {', '.join(e.name for e, _ in failed)}" if failed else ""))
    return codebook, said, len(failed)


# ----------------------------------------------------------------------------- bench nav


def parse_seeds(text):
    """`a..b` (inclusive) or a comma-separated list, as `salon bench nav --seeds`."""
    if ".." in text:
        a, b = (int(v) for v in text.split("..", 1))
        if a > b:
            raise ValueError(f"seed range `{text}` is empty")
        return list(range(a, b + 1))
    return [int(v) for v in text.split(",")]


def rust_float(x):
    """A float as Rust's `{}` writes it (`0.2`, `1`, `0.00001`), for the names salon gives files."""
    text = repr(float(x))
    if "e" in text or "E" in text:
        from decimal import Decimal
        text = format(Decimal(text), "f")
    return text[:-2] if text.endswith(".0") else text


def nav_methods(text):
    """The methods of `--methods` (`all` or a list) in the benchmark's order, each with whether it
    is trained beforehand."""
    known = _salon.nav_methods()
    if text.strip() == "all":
        return known
    trained = dict(known)
    names = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in names if m not in trained]
    if bad or not names:
        raise ValueError(f"unknown method(s) {bad or text!r}; known: {', '.join(trained)}")
    return [(m, trained[m]) for m in names]


def _write_atomically(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, delete=False) as f:
        f.write(data)
    os.replace(f.name, path)


def train_rivals(out, settings, cache_dir):
    """The rivals' training (read back when the cache holds it): `rivals.md` and the cache files
    as {file name: bytes}."""
    _, files = _salon.bench_nav(str(out), seeds=[], cache_dir=cache_dir, **settings)
    rivals = Path(out) / "rivals.md"
    return {"rivals_md": rivals.read_text() if rivals.exists() else "",
            "files": {Path(f).name: Path(f).read_bytes() for f in files}}


def drive_one(out, settings, seed, method, r_max, training_files, cache_dir):
    """One (seed, method, R_max) run into `out`, the trained rivals written into this machine's
    cache first; returns its rows of laps.csv and interventions.csv (headers apart)."""
    cache = Path(cache_dir)
    for name, data in training_files.items():
        f = cache / name
        if not (f.exists() and f.read_bytes() == data):
            _write_atomically(f, data)
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    t = time.perf_counter()
    _salon.bench_nav(str(out), seeds=[seed], methods=method, r_max=[] if r_max is None else [r_max],
                     cache_dir=str(cache), **settings)
    wall_s = time.perf_counter() - t
    laps = (out / "laps.csv").read_text().splitlines(keepends=True)
    interventions = (out / "interventions.csv").read_text().splitlines(keepends=True)
    return {"laps_header": laps[0], "laps": "".join(laps[1:]), "interventions_header": interventions[0],
            "interventions": "".join(interventions[1:]), "wall_s": wall_s}


def bench_nav_fleet(out, seeds, methods="all", r_max=(), world="offroad", robot=None, laps=5, offline_worlds=10,
                    offline_seconds=1000.0, nav_config=None, cache_dir=None, address=None, num_cpus=None,
                    attempts=DEFAULTS["attempts"], confidence=DEFAULTS["confidence"], against="salon"):
    """`python -m salon.fleet bench-nav`: returns (table.md's text, runs that failed)."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    settings = {"world": world, "robot": robot, "laps": int(laps), "offline_worlds": int(offline_worlds),
                "offline_seconds": float(offline_seconds),
                "nav_config": None if nav_config is None else os.path.abspath(nav_config)}
    if settings["robot"] and os.path.exists(settings["robot"]):
        settings["robot"] = os.path.abspath(settings["robot"])
    chosen = nav_methods(methods)
    r_maxes = list(r_max) or [None]
    # Without a training cache the rivals would be trained again in every task: always keep one.
    cache_dir = str(cache_dir or _salon.default_cache_dir() or tempfile.mkdtemp(prefix="salon-training-"))
    ray_start_s = start_ray(address, num_cpus)
    t0 = time.perf_counter()
    training = {"rivals_md": "", "files": {}}
    trained = [m for m, needs_training in chosen if needs_training]
    if trained:
        (result, error, _), = run_tasks(train_rivals, [(str(out / "training"), dict(settings, methods=",".join(trained),
                                                                                   r_max=[r for r in r_maxes if r is not None]),
                                                        cache_dir)], attempts)
        if error:
            raise RuntimeError(f"the rivals' training failed: {error}")
        training = result
        if training["rivals_md"]:  # as the command: only when `semantic` or `geometry` was trained
            (out / "rivals.md").write_text(training["rivals_md"])
    train_s = time.perf_counter() - t0
    rows = [(m, r) for m, _ in chosen for r in r_maxes]
    jobs, names = [], []
    files_ref = _ray().put(training["files"])
    for seed in seeds:
        for m, r in rows:
            name = f"seed{seed}_{m}" + (f"_rmax{rust_float(r)}" if r is not None and len(r_maxes) > 1 else "")
            names.append((seed, m, r, name))
            jobs.append((str(out / "runs" / name), settings, seed, m, r, files_ref, cache_dir))
    t1 = time.perf_counter()
    results = run_tasks(drive_one, jobs, attempts, [n for _, _, _, n in names])
    runs_s = time.perf_counter() - t1
    laps_csv, interventions_csv, failed = None, None, []
    for (seed, m, r, name), (result, error, tries) in zip(names, results):
        if error:
            failed.append(f"seed {seed} {m}" + (f" (R_max {rust_float(r)})" if r is not None else "") + f": {error}")
            print(f"salon.fleet: seed {seed} {m} failed after {tries} attempt(s): {error}", file=sys.stderr)
            continue
        laps_csv = (laps_csv or result["laps_header"]) + result["laps"]
        interventions_csv = (interventions_csv or result["interventions_header"]) + result["interventions"]
        picture = out / "runs" / name / f"path_seed{seed}_{m}.png"
        if picture.exists():
            shutil.copyfile(picture, out / f"{name.replace('seed', 'path_seed', 1)}.png")
    if laps_csv is not None:
        (out / "laps.csv").write_text(laps_csv)
        (out / "interventions.csv").write_text(interventions_csv)
    header = (f"# salon fleet bench-nav --world {world} --seeds {','.join(map(str, seeds))} --laps {laps} "
              f"--methods {','.join(m for m, _ in chosen)}"
              + (f" --r-max {','.join(rust_float(r) for r in r_maxes)}" if r_max else "") + "\n\n"
              f"{len(jobs)} runs on {int(_ray().cluster_resources().get('CPU', 1))} worker CPU(s): training "
              f"{train_s:.0f} s, runs {runs_s:.0f} s wall (Ray's start-up {ray_start_s:.1f} s, not counted).\n")
    text = header + (interval_table(laps_csv, confidence, against=against) if laps_csv else "\nNo run finished.\n")
    if failed:
        text += "\n## Runs that failed\n\n" + "".join(f"- {f}\n" for f in failed)
    (out / "table.md").write_text(text)
    return text, len(failed)


# ----------------------------------------------------------------------------- the table over seeds

# laps.csv's columns shown per method: heading, column, scale, decimals.
TABLE_METRICS = [("interventions per lap", "interventions", 1.0, 2), ("undesirable per lap", "undesirable", 1.0, 2),
                 ("avg speed (m/s)", "mean_speed_mps", 1.0, 2), ("avg roughness", "mean_roughness", 1.0, 3),
                 ("over budget (%)", "over_budget_share", 100.0, 1), ("old-rule alarms per lap", "sweep_alarms", 1.0, 2)]


@functools.lru_cache(maxsize=None)
def student_t_quantile(p, dof):
    """The p-quantile (p > 0.5) of Student's t with `dof` degrees of freedom: the t whose CDF is p,
    by Simpson's rule on the density and bisection (scipy is not a dependency)."""
    if not 0.5 < p < 1.0 or dof < 1:
        raise ValueError(f"need 0.5 < p < 1 and dof >= 1, not p = {p}, dof = {dof}")
    log_c = math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2) - 0.5 * math.log(dof * math.pi)

    def density(t):
        return math.exp(log_c - (dof + 1) / 2 * math.log1p(t * t / dof))

    def cdf(x, steps=2000):
        h = x / steps
        s = density(0.0) + density(x) + sum((4 if i % 2 else 2) * density(i * h) for i in range(1, steps))
        return 0.5 + s * h / 3

    lo, hi = 0.0, 1.0
    while cdf(hi) < p:
        lo, hi = hi, hi * 2
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if cdf(mid) < p else (lo, mid)
    return (lo + hi) / 2


def mean_interval(values, confidence=DEFAULTS["confidence"]):
    """(mean, half-width of the two-sided Student's t interval; None for one value)."""
    v = np.asarray(values, dtype=float)
    mean = float(v.mean())
    if len(v) < 2:
        return mean, None
    sd = float(v.std(ddof=1))
    return mean, student_t_quantile(0.5 + confidence / 2, len(v) - 1) * sd / math.sqrt(len(v))


def seed_means(laps_csv_text, seeds=None):
    """{(method, R_max): {seed: [each metric of TABLE_METRICS: its mean per lap over laps 2 to the
    last]}}, the groups in the file's order; seeds with fewer than two laps are left out."""
    groups = {}
    for r in csv.DictReader(io.StringIO(laps_csv_text)):
        if seeds is None or int(r["seed"]) in set(seeds):
            groups.setdefault((r["method"], r["r_max"]), {}).setdefault(int(r["seed"]), []).append(r)
    return {key: {seed: [scale * sum(float(l[column]) for l in laps[1:]) / (len(laps) - 1)
                         for _, column, scale, _ in TABLE_METRICS]
                  for seed, laps in by_seed.items() if len(laps) >= 2}
            for key, by_seed in groups.items()}


def _cell(values, digits, confidence):
    mean, half = mean_interval(values, confidence)
    return f"{mean:.{digits}f}" + ("" if half is None else f" ± {half:.{digits}f}")


def interval_table(laps_csv_text, confidence=DEFAULTS["confidence"], seeds=None, against="salon"):
    """Per (method, R_max) row: laps 2 to the last, each seed's mean per lap, then their mean over
    the seeds and its interval, as Markdown; only `seeds` where given. Then, where `against` ran,
    every other method's difference from it paired by seed (the same worlds), with its interval."""
    means = seed_means(laps_csv_text, seeds)
    level = f"{100 * confidence:g} %"
    out = [f"\nLaps 2 to the last: the mean per lap over the seeds ± the half-width of its two-sided {level} "
           "Student's t interval over the seeds (each seed's own mean per lap is one sample).\n",
           "| method | R_max | seeds | " + " | ".join(m[0] for m in TABLE_METRICS) + " |",
           "|---|---|---|" + "---|" * len(TABLE_METRICS)]
    for (method, r_max), by_seed in means.items():
        if by_seed:
            cells = [_cell([v[i] for v in by_seed.values()], m[3], confidence) for i, m in enumerate(TABLE_METRICS)]
            out.append(f"| {method} | {r_max} | {len(by_seed)} | " + " | ".join(cells) + " |")
    paired = []
    for (method, r_max), by_seed in means.items():
        reference = means.get((against, r_max), {})
        common = sorted(set(by_seed) & set(reference))
        if method == against or len(common) < 2:
            continue
        cells = []
        for i, m in enumerate(TABLE_METRICS):
            diffs = [by_seed[s][i] - reference[s][i] for s in common]
            mean, half = mean_interval(diffs, confidence)
            settled = "" if abs(mean) <= half else " \\*"
            cells.append(f"{mean:+.{m[3]}f} ± {half:.{m[3]}f}{settled}")
        paired.append(f"| {method} − {against} | {r_max} | {len(common)} | " + " | ".join(cells) + " |")
    if paired:
        out += [f"\nPaired by seed (each seed's world driven by both): the method's mean per lap minus "
                f"`{against}`'s, mean over the seeds ± its {level} interval; \\* where the interval excludes 0.\n",
                "| difference | R_max | seeds | " + " | ".join(m[0] for m in TABLE_METRICS) + " |",
                "|---|---|---|" + "---|" * len(TABLE_METRICS)] + paired
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- the command line


def _add_ray_options(p):
    p.add_argument("--address", help="a running Ray cluster (`auto`, or ray://HOST:10001); default: start one here")
    p.add_argument("--num-cpus", type=int, help="CPUs of the local Ray started here (default: all)")
    p.add_argument("--attempts", type=int, default=DEFAULTS["attempts"],
                   help=f"tries per recording or run before it is reported as failed (default {DEFAULTS['attempts']})")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m salon.fleet", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("replay", help="every recording of a manifest through `salon replay`, one task each")
    p.add_argument("--manifest", required=True)
    p.add_argument("--profile", help="the robot profile of the rows without their own `profile`")
    p.add_argument("--out", required=True)
    p.add_argument("--only", type=int, help="replay only this entry (0-based), here, without Ray (a Slurm array job)")
    p.add_argument("--merge", action="store_true", help="only merge what the entries left into fleet.csv and fleet.md")
    p.add_argument("--resume", action="store_true",
                   help="skip recordings this --out already holds replayed with the same profile, neither file changed")
    _add_ray_options(p)
    p = sub.add_parser("codebook", help="k-means over features sampled from every recording of a manifest")
    p.add_argument("--manifest", required=True)
    p.add_argument("--profile", help="the robot profile (camera topic, backbone) of the rows without their own")
    p.add_argument("--k", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cosine", action="store_true", help="L2-normalised features (as `salon codebook fit --cosine`)")
    p.add_argument("--every-s", type=float, default=DEFAULTS["every_s"])
    p.add_argument("--max-frames", type=int, default=DEFAULTS["max_frames"])
    p.add_argument("--pixels-per-frame", type=int, default=DEFAULTS["pixels_per_frame"])
    p.add_argument("--here", action="store_true", help="sample one recording after another here, without Ray")
    _add_ray_options(p)
    p = sub.add_parser("bench-nav", help="`salon bench nav`'s (seed, method, R_max) runs as tasks")
    p.add_argument("--seeds", default="1..5")
    p.add_argument("--methods", default="all")
    p.add_argument("--r-max", default="", help="comma-separated; default the robot's own")
    p.add_argument("--world", default="offroad")
    p.add_argument("--robot")
    p.add_argument("--laps", type=int, default=5)
    p.add_argument("--offline-worlds", type=int, default=10)
    p.add_argument("--offline-seconds", type=float, default=1000.0)
    p.add_argument("--nav-config")
    p.add_argument("--cache", help="the training cache on each machine (default: salon's own)")
    p.add_argument("--confidence", type=float, default=DEFAULTS["confidence"])
    p.add_argument("--against", default="salon", help="the method the others are compared with, paired by seed")
    p.add_argument("--out", default="fleet-bench-nav")
    _add_ray_options(p)
    p = sub.add_parser("table", help="the table over seeds, with intervals, from laps.csv files")
    p.add_argument("laps_csv", nargs="+")
    p.add_argument("--seeds", help="only these seeds (`1..5`, `1,2,7`)")
    p.add_argument("--against", default="salon", help="the method the others are compared with, paired by seed")
    p.add_argument("--confidence", type=float, default=DEFAULTS["confidence"])
    p.add_argument("--out", help="also write the table here")
    args = parser.parse_args(argv)
    try:
        if args.command == "replay":
            failed = replay_fleet(args.manifest, args.profile, args.out, args.address, args.num_cpus, args.only,
                                  args.merge, args.attempts, args.resume)
            if args.only is None:
                print((Path(args.out) / "fleet.md").read_text(), end="")
            return 2 if failed else 0
        if args.command == "codebook":
            _, said, failed = codebook_fleet(args.manifest, args.profile, args.k, args.out, args.seed, args.cosine,
                                             args.every_s, args.max_frames, args.pixels_per_frame, args.address,
                                             args.num_cpus, args.attempts, args.here)
            print(said)
            return 2 if failed else 0
        if args.command == "bench-nav":
            r_max = [float(v) for v in args.r_max.split(",") if v.strip()]
            text, failed = bench_nav_fleet(args.out, parse_seeds(args.seeds), args.methods, r_max, args.world,
                                           args.robot, args.laps, args.offline_worlds, args.offline_seconds,
                                           args.nav_config, args.cache, args.address, args.num_cpus, args.attempts,
                                           args.confidence, args.against)
            print(text, end="")
            return 2 if failed else 0
        merged = merge_laps([Path(f).read_text() for f in args.laps_csv])
        text = interval_table(merged, args.confidence, None if args.seeds is None else parse_seeds(args.seeds),
                              args.against)
        if args.out:
            Path(args.out).write_text(text)
        print(text, end="")
        return 0
    except (ValueError, OSError, RuntimeError) as e:
        print(f"salon.fleet {args.command}: {e}", file=sys.stderr)
        return 1


def merge_laps(texts):
    """laps.csv files (of one benchmark split by seed or method) as one, header once."""
    header, body = None, []
    for text in texts:
        lines = text.splitlines(keepends=True)
        if not lines:
            continue
        if header is None:
            header = lines[0]
        elif lines[0] != header:
            raise ValueError("the laps.csv files have different headers")
        body.extend(lines[1:])
    if header is None:
        raise ValueError("no laps.csv row to tabulate")
    return header + "".join(body)


if __name__ == "__main__":
    sys.exit(main())
