#!/usr/bin/env python3
"""What one click on a tree does to the costs of every terrain, through `salon label --serve`.

Starts the labeler on the simulator (SALON drives `--seconds` first, with no label), reads the
cost at the pixel where the simulator's ground truth shows each terrain in each served frame,
clicks the tree of the first frame that shows one (cost 1.0), and reads the costs again. Prints a
Markdown table: per terrain, the mean (min-max) cost before and after.

    python3 tools/bench/label_effect.py --salon target/release/salon --seconds 30
"""

import argparse
import collections
import json
import shutil
import subprocess
import tempfile
import urllib.parse
import urllib.request


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--salon", default="target/release/salon")
    parser.add_argument("--seconds", default="30")
    parser.add_argument("--world", default="offroad")
    args = parser.parse_args()
    work = tempfile.mkdtemp(prefix="salon-label-effect-")
    server = subprocess.Popen(
        [args.salon, "label", "--serve", "--port", "0", "--seconds", args.seconds, "--world", args.world,
         "--out", f"{work}/labels.toml", "--site", f"{work}/site"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        address = "http://" + server.stdout.readline().split("http://")[1].split("/")[0]

        def get(path):
            with urllib.request.urlopen(address + path) as r:
                return json.load(r)

        state = get("/api/state")

        def costs():
            by_class = collections.defaultdict(list)
            for f in state["frames"]:
                for name, (x, y) in f["truth"].items():
                    by_class[name].append(get(f"/api/cost?frame={f['name']}&x={x}&y={y}")["cost"])
            return by_class

        before = costs()
        frame = next(f for f in state["frames"] if "tree" in f["truth"])
        x, y = frame["truth"]["tree"]
        body = urllib.parse.urlencode({"frame": frame["name"], "x": x, "y": y, "name": "tree", "cost": 1.0})
        urllib.request.urlopen(address + "/api/label", data=body.encode()).close()
        after = costs()
        print(f"{args.seconds} s of driving in `{args.world}`, {len(state['frames'])} frames, "
              f"{state['experience_rows']} rows of experience; clicked the tree of frame {frame['name']} at {x},{y}\n")
        print("| terrain | frames | cost before: mean (min–max) | after |")
        print("|---|---|---|---|")
        spread = lambda v: f"{sum(v) / len(v):.2f} ({min(v):.2f}–{max(v):.2f})"
        for name in sorted(before):
            print(f"| {name} | {len(before[name])} | {spread(before[name])} | {spread(after[name])} |")
    finally:
        server.kill()
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
