"""Table III from `salon bench nav`'s laps.csv: per method and R_max, laps 2..N, the mean per lap
over the seeds and its spread across seeds (the lowest and highest seed's own mean), then the
per-seed means. Standard library only.

    python3 tools/bench/table3_spread.py bench-nav/laps.csv
"""
import csv
import sys
from collections import defaultdict

METRICS = [("interventions", "interventions per lap", 2), ("undesirable", "undesirable per lap", 2),
           ("mean_speed_mps", "avg speed (m/s)", 2), ("mean_roughness", "avg roughness", 3),
           ("over_budget_share", "over budget (share of time)", 3),
           ("sweep_alarms", "old-rule (sweep) alarms per lap", 2)]


def seed_means(by_seed, field):
    """Each seed's mean per lap of `field` (by_seed: seed -> rows of laps 2..N)."""
    return [sum(float(r[field]) for r in laps_) / len(laps_) for laps_ in by_seed.values()]


def main(path):
    order = []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    # Files written before the over-budget and old-rule columns have fewer metrics.
    metrics = [m for m in METRICS if m[0] in (reader.fieldnames or [])]
    for r in rows:
        key = (r["method"], r["r_max"])
        if key not in order:
            order.append(key)
    per_seed = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if int(r["lap"]) >= 2:
            per_seed[(r["method"], r["r_max"])][int(r["seed"])].append(r)
    n_laps = max(int(r["lap"]) for r in rows)
    seeds = sorted({int(r["seed"]) for r in rows})
    print(f"Laps 2–{n_laps}, seeds {', '.join(map(str, seeds))}: mean per lap over the seeds "
          f"[lowest – highest seed]\n")
    print("| method | R_max | seeds | " + " | ".join(m[1] for m in metrics) + " |")
    print("|---|---|---|" + "---|" * len(metrics))
    for key in order:
        by_seed = per_seed[key]
        if not by_seed:
            continue
        cells = []
        for field, _, digits in metrics:
            means = seed_means(by_seed, field)
            mean = sum(means) / len(means)
            cells.append(f"{mean:.{digits}f} [{min(means):.{digits}f} – {max(means):.{digits}f}]")
        print(f"| {key[0]} | {key[1]} | {len(by_seed)} | " + " | ".join(cells) + " |")
    print("\nSeed by seed, laps 2–N (mean per lap):\n")
    print("| seed | method | R_max | laps | " + " | ".join(m[1] for m in metrics) + " |")
    print("|---|---|---|---|" + "---|" * len(metrics))
    for seed in seeds:
        for key in order:
            laps_ = per_seed[key].get(seed)
            if not laps_:
                continue
            cells = [f"{sum(float(r[f]) for r in laps_) / len(laps_):.{d}f}" for f, _, d in metrics]
            print(f"| {seed} | {key[0]} | {key[1]} | {len(laps_)} | " + " | ".join(cells) + " |")
    if "over_budget_share" in (reader.fieldnames or []):
        bound_check(per_seed, order)


def bound_check(per_seed, order):
    """Issue 32's goal for the oracle, per R_max: its speed at least that of every method whose
    over-budget share is no larger than its own, its over-budget share at most 5 %, and at most 0.25
    interventions per lap (means over the seeds of each seed's laps 2..N)."""
    def mean_of(key, field):
        means = seed_means(per_seed[key], field)
        return sum(means) / len(means)

    # Rows with laps 2..N only (a run cut short after lap 1 has nothing to compare).
    order = [k for k in order if per_seed[k]]
    r_maxes = [k[1] for k in order if k[0] == "oracle"]
    if not r_maxes:
        return
    print("\nThe oracle as the bound (speed ≥ every method no more over budget; over budget ≤ 5 %; "
          "interventions ≤ 0.25 per lap):\n")
    print("| R_max | oracle speed | oracle over budget | oracle interventions | methods no more over budget, "
          "their speed | met |")
    print("|---|---|---|---|---|---|")
    for r_max in r_maxes:
        speed, over, inter = (mean_of(("oracle", r_max), f) for f in
                              ("mean_speed_mps", "over_budget_share", "interventions"))
        rivals = [(m, mean_of((m, rm), "mean_speed_mps")) for m, rm in order
                  if rm == r_max and m != "oracle" and mean_of((m, rm), "over_budget_share") <= over]
        met = all(v <= speed for _, v in rivals) and over <= 0.05 and inter <= 0.25
        listed = ", ".join(f"{m} {v:.2f}" for m, v in rivals) or "none"
        print(f"| {r_max} | {speed:.2f} | {100 * over:.1f} % | {inter:.2f} | {listed} | {'yes' if met else 'no'} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "bench-nav/laps.csv")
