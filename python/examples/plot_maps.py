"""Costmap and speedmap with matplotlib: SALON learns the toy world of `two_terrains.py` for 60 s
(one click marks the tree lethal first), then both maps are plotted side by side.

    python3 python/examples/plot_maps.py --out maps.png
"""

import argparse
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import salon  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import two_terrains  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="maps.png")
    parser.add_argument("--seconds", type=float, default=60.0)
    args = parser.parse_args()

    engine = salon.Engine(k=3, config_toml=two_terrains.CONFIG)
    engine.add_label("tree", two_terrains.TREE, cost=1.0)
    maps = two_terrains.drive(engine, args.seconds)

    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 5))
    cost = np.ma.masked_where(~maps.known, maps.cost)
    shown = left.imshow(cost, origin="lower", extent=maps.extent(), cmap="cividis", vmin=0.0, vmax=1.0)
    left.contour(maps.ood, levels=[0.5], colors="magenta", origin="lower", extent=maps.extent())
    left.set_title(f"costmap at {maps.cost_speed_mps:.1f} m/s\n(magenta outline: out of distribution)", fontsize=10)
    figure.colorbar(shown, ax=left, label="cost")
    speed = np.ma.masked_where(~maps.known, maps.speed_mps)
    shown = right.imshow(speed, origin="lower", extent=maps.extent(), cmap="RdYlGn")
    right.set_title("speedmap: the fastest speed\nunder the tolerated roughness", fontsize=10)
    figure.colorbar(shown, ax=right, label="m/s")
    for axes in (left, right):
        axes.set_xlabel("x (m, odometry frame)")
        axes.set_ylabel("y (m)")
        axes.set_xlim(-12, 32)
        axes.set_ylim(-12, 12)
    figure.suptitle(f"salon after {args.seconds:.0f} s: {maps.buffer_rows} rows of experience, "
                    f"{maps.label_rows} label rows")
    figure.tight_layout()
    figure.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
