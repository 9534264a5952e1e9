"""What each method's take-overs saved it from, from `salon bench nav`'s interventions.csv: per method
and R_max, laps 2..N, the count by cause (the class of the lethal point, or `stuck`), and for the
collisions how many the method's own map held lethal there (a near-miss the planner drove at) or not
(a miss). Standard library only.

    python3 tools/bench/interventions_summary.py bench-nav/interventions.csv [--first-lap 2]
"""
import argparse
import csv
from collections import Counter, defaultdict


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("path", nargs="?", default="bench-nav/interventions.csv")
    parser.add_argument("--first-lap", type=int, default=2)
    args = parser.parse_args()
    with open(args.path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(r["lap"]) >= args.first_lap]
    order, causes = [], Counter()
    by_key = defaultdict(Counter)
    lethal_in_map = defaultdict(Counter)
    for r in rows:
        key = (r["method"], r["r_max"])
        if key not in order:
            order.append(key)
        by_key[key][r["cause"]] += 1
        causes[r["cause"]] += 1
        if r["cause"] != "stuck" and r["map_lethal"] != "":
            lethal_in_map[key]["lethal" if r["map_lethal"] == "1" else "free"] += 1
    names = [c for c, _ in causes.most_common()]
    print(f"Take-overs in laps {args.first_lap}+ by cause; collisions: map lethal / map free there\n")
    print("| method | R_max | all | " + " | ".join(names) + " | map lethal / free |")
    print("|---|---|---|" + "---|" * len(names) + "---|")
    for key in order:
        counts = by_key[key]
        cells = " | ".join(str(counts.get(n, 0)) for n in names)
        m = lethal_in_map[key]
        print(f"| {key[0]} | {key[1]} | {sum(counts.values())} | {cells} | {m['lethal']} / {m['free']} |")


if __name__ == "__main__":
    main()
