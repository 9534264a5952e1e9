"""The Python twin of `salon bench engine`: the same map update's three GP predictions with
scikit-learn's GaussianProcessRegressor, on the same rows, cells and kernel.

    python3 -m pip install numpy scikit-learn
    python3 tools/bench/gp_sklearn.py [--repeats 3] [--threads 2]

Rows: the recorded closed-loop buffer (crates/salon-core/tests/data/closed_loop_state), z-scored
as salon does (unbiased std + 1e-6). Cells: the recorded known cells' descriptors laid cyclically
over 250 x 250. Kernel: 1.0 * RBF(3.0) + White(0.05) for the cost GP ([descriptor, speed] ->
roughness) and 1.0 * RBF(1.5) + White(0.05) for the speed GP ([descriptor, roughness] -> speed),
fixed (optimizer=None), mean 0, as salon's defaults. Predictions: the cost GP at 3 and 8 m/s and the
speed GP at R_max 0.3, mean and standard deviation each (`return_std=True`), which is what salon's
exact path computes. Prints one JSON object per line, like `salon bench engine --json`.
"""

import argparse
import json
import os
import struct
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
STATE = ROOT / "crates/salon-core/tests/data/closed_loop_state"


def load_buffer(path):
    b = path.read_bytes()
    assert b[:8] == b"SALONXB\0", "not a salon buffer"
    _version, k, n = struct.unpack_from("<III", b, 8)
    o = 8 + 12 + 16 + 32
    rows = []
    for _ in range(n):
        d = struct.unpack_from("<%df" % k, b, o)
        o += 4 * k
        s, r = struct.unpack_from("<ff", b, o)
        o += 8 + 1 + 4 + 8
        rows.append(list(d) + [s, r])
    return k, rows


def load_descriptors(path):
    import numpy as np

    b = path.read_bytes()
    assert b[:8] == b"SALONXD\0", "not a salon descriptor file"
    k, cells = struct.unpack_from("<II", b, 8)
    return np.frombuffer(b, dtype="<f4", offset=16).reshape(cells, k).astype(np.float64)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(args.threads)
    import numpy as np
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    k, rows = load_buffer(STATE / "experience.bin")
    table = np.array(rows, dtype=np.float64)
    mu = table.mean(0)
    sd = table.std(0, ddof=1) + 1e-6
    z = (table - mu) / sd
    recorded = load_descriptors(STATE / "descriptors.bin")
    n_side = 250
    cells = recorded[np.arange(n_side * n_side) % len(recorded)]
    cells_z = (cells - mu[:k]) / sd[:k]

    def gp(lengthscale, x, y):
        kernel = ConstantKernel(1.0, "fixed") * RBF(lengthscale, "fixed") + WhiteKernel(0.05, "fixed")
        return GaussianProcessRegressor(kernel=kernel, optimizer=None, normalize_y=False).fit(x, y)

    cost_x, cost_y = z[:, : k + 1], z[:, k + 1]
    speed_x, speed_y = np.c_[z[:, :k], z[:, k + 1]], z[:, k]
    conditions = [
        ("cost", (3.0 - mu[k]) / sd[k]),
        ("cost", (8.0 - mu[k]) / sd[k]),
        ("speed", (0.3 - mu[k + 1]) / sd[k + 1]),
    ]
    fits, predictions = [], []
    for _ in range(args.repeats):
        t = time.perf_counter()
        models = {"cost": gp(3.0, cost_x, cost_y), "speed": gp(1.5, speed_x, speed_y)}
        fits.append((time.perf_counter() - t) * 1e3)
        t = time.perf_counter()
        for which, c in conditions:
            x = np.c_[cells_z, np.full(len(cells_z), c)]
            models[which].predict(x, return_std=True)
        predictions.append((time.perf_counter() - t) * 1e3)
    import sklearn

    for setting, ms in (("sklearn fit (both GPs)", fits), ("sklearn three predictions, mean and std", predictions)):
        print(
            json.dumps(
                {
                    "setting": setting,
                    "cells": len(cells_z) if "predictions" in setting else 0,
                    "rows": len(z),
                    "ms_median": float(np.median(ms)),
                    "ms_min": float(np.min(ms)),
                    "threads": args.threads,
                    "sklearn": sklearn.__version__,
                    "numpy": np.__version__,
                }
            )
        )


if __name__ == "__main__":
    main()
