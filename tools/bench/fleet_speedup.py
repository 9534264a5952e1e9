"""Side by side: N recordings replayed one after another with the `salon replay` command, against
`python -m salon.fleet replay` on a local Ray, alternating, a few rounds. Prints the CPU, Ray's
start-up time, each round's wall times and the speed-up (median of the rounds' ratios), and checks
that every recording's maps are the same bytes both ways.

    python3 tools/bench/fleet_speedup.py --recordings 4 --duration 60 --rounds 3

Needs the release build (target/release/salon) and the package with its fleet extra
(`pip install "./python[fleet]"`). Nothing else should run on the machine while it measures.
"""

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def cpu_model():
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--recordings", type=int, default=4)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--salon", default=str(REPO / "target" / "release" / "salon"))
    parser.add_argument("--profile", default=str(REPO / "profiles" / "atv.toml"))
    parser.add_argument("--work", default="fleet-speedup")
    parser.add_argument("--num-cpus", type=int, default=os.cpu_count())
    args = parser.parse_args()
    from salon import fleet

    work = Path(args.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    names = []
    for seed in range(1, args.recordings + 1):
        folder = work / f"sim{seed}"
        if not (folder / "recording.mcap").exists():
            subprocess.run([args.salon, "sim", "--duration", str(args.duration), "--seed", str(seed), "--out",
                            str(folder)], check=True, capture_output=True)
        names.append(f"sim{seed}")
    manifest = work / "manifest.csv"
    manifest.write_text("path\n" + "".join(f"{n}/recording.mcap\n" for n in names))
    t = time.perf_counter()
    start_s = fleet.start_ray(num_cpus=args.num_cpus)
    print(f"{cpu_model()}, {os.cpu_count()} cores; Ray {__import__('ray').__version__} started in {start_s:.1f} s "
          f"with {args.num_cpus} CPUs ({time.perf_counter() - t:.1f} s)")
    serial_s, fleet_s = [], []
    for round_ in range(1, args.rounds + 1):
        t = time.perf_counter()
        for n in names:
            subprocess.run([args.salon, "replay", "--bag", str(work / n / "recording.mcap"), "--profile", args.profile,
                            "--out", str(work / "serial" / f"{n}-recording"), "--quiet"], check=True,
                           capture_output=True)
        serial_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        failed = fleet.replay_fleet(manifest, args.profile, work / "fleet")
        fleet_s.append(time.perf_counter() - t)
        if failed:
            sys.exit(f"{failed} recording(s) failed in the fleet run: {work / 'fleet' / 'fleet.md'}")
        for n in names:
            a = (work / "serial" / f"{n}-recording" / "maps.mcap").read_bytes()
            b = (work / "fleet" / f"{n}-recording" / "maps.mcap").read_bytes()
            if a != b:
                sys.exit(f"{n}: the fleet's maps differ from the command's")
        print(f"round {round_}: serial {serial_s[-1]:.1f} s, fleet {fleet_s[-1]:.1f} s, "
              f"speed-up {serial_s[-1] / fleet_s[-1]:.2f}x (maps identical)")
    ratios = [s / f for s, f in zip(serial_s, fleet_s)]
    print(f"\n| {args.recordings} recordings of {args.duration:g} s | serial `salon replay` | fleet on Ray | speed-up |")
    print("|---|---|---|---|")
    print(f"| median of {args.rounds} rounds | {statistics.median(serial_s):.1f} s | {statistics.median(fleet_s):.1f} s "
          f"| {statistics.median(ratios):.2f}x (rounds {', '.join(f'{r:.2f}' for r in ratios)}) |")
    print(f"| with Ray's start-up in the fleet's time | | {statistics.median(fleet_s) + start_s:.1f} s | "
          f"{statistics.median(serial_s) / (statistics.median(fleet_s) + start_s):.2f}x |")


if __name__ == "__main__":
    main()
