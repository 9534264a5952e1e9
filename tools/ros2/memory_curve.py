#!/usr/bin/env python3
"""The resident-memory curve of a `salon node` soak: the samples (t_s, rss_mb, every 10 s, as the
soak script writes them) as a PNG, and a table of each 5-minute window's median and maximum.

    python3 tools/ros2/memory_curve.py rss.csv --png memory.png --md windows.md
"""

import argparse
import csv
import statistics


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("csv")
    ap.add_argument("--png")
    ap.add_argument("--md")
    ap.add_argument("--window-s", type=float, default=300.0)
    args = ap.parse_args()
    with open(args.csv) as f:
        rows = [(float(r["t_s"]), float(r["rss_mb"])) for r in csv.DictReader(f)]
    if not rows:
        raise SystemExit(f"{args.csv}: no samples")
    windows = {}
    for t, mb in rows:
        windows.setdefault(int(t // args.window_s), []).append(mb)
    lines = ["| minutes | samples | median MB | max MB |", "|---|---:|---:|---:|"]
    for w, values in sorted(windows.items()):
        a, b = w * args.window_s / 60, (w + 1) * args.window_s / 60
        lines.append(f"| {a:.0f}–{b:.0f} | {len(values)} | {statistics.median(values):.0f} | {max(values):.0f} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if args.md:
        with open(args.md, "w") as f:
            f.write(table)
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(9, 3.5))
        ax.plot([t / 60 for t, _ in rows], [mb for _, mb in rows], lw=0.8)
        ax.axhline(300, color="red", lw=0.8, ls="--", label="300 MB goal")
        ax.set_xlabel("minutes since start")
        ax.set_ylabel("resident memory (MB)")
        ax.set_ylim(bottom=0)
        ax.legend(loc="lower right")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.png, dpi=110)


if __name__ == "__main__":
    main()
