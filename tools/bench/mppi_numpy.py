#!/usr/bin/env python3
"""The rollouts of `salon bench mppi`, in numpy, for a side-by-side timing.

Same synthetic map (200 x 200 cells of 0.5 m, cost at 2 and 8 m/s, speed limits,
lethal lattice), same kinematic bicycle with speed and steering lags and an
acceleration limit, same cost terms (footprint cost at the sampled speed, speed
limit, lethal, progress, smoothness, terminal), same temperature rule. Vectorised
over samples, looping over time, float32 throughout. Only numpy is needed.

    python3 tools/bench/mppi_numpy.py            # prints a Markdown table
"""
import sys
import time

import numpy as np


def synthetic_map():
    i = np.arange(200, dtype=np.float64)[None, :]
    j = np.arange(200, dtype=np.float64)[:, None]
    low = 0.25 + 0.2 * np.sin(0.21 * i) * np.cos(0.17 * j)
    cells = np.empty((200, 200, 4), dtype=np.float32)
    cells[..., 0] = low
    cells[..., 1] = 1.8 * low
    cells[..., 2] = 2.0 + 6.0 * (0.5 + 0.5 * np.sin(0.05 * i + 0.07 * j))
    ii = np.arange(200)[None, :]
    jj = np.arange(200)[:, None]
    cells[..., 3] = ((ii * 7 + jj * 13) % 97 == 0).astype(np.float32)
    # One extra row and column of "outside" cells, so out-of-map points index there.
    padded = np.empty((201, 201, 4), dtype=np.float32)
    padded[:200, :200] = cells
    padded[200, :] = padded[:, 200] = (0.1, 0.1, 5.0, 0.0)
    return padded


def footprint(points):
    x0, x1, y0, y1 = -0.5, 2.5, -0.8, 0.8
    nx, ny = points
    xs = [0.5 * (x0 + x1)] if nx == 1 else list(np.linspace(x0, x1, nx))
    ys = [0.5 * (y0 + y1)] if ny == 1 else list(np.linspace(y0, y1, ny))
    return np.array([[x, y] for x in xs for y in ys], dtype=np.float32)


class Mppi:
    def __init__(self, samples, horizon, points, seed=0):
        self.n, self.h = samples, horizon
        self.map = synthetic_map()
        self.fp = footprint(points)
        self.nominal = np.zeros((horizon, 2), dtype=np.float32)
        self.previous = np.zeros(2, dtype=np.float32)
        self.rng = np.random.default_rng(seed)
        dt = np.float32(0.1)
        self.dt = dt
        self.speed_gain, self.steer_gain = np.float32(dt / 0.5), np.float32(dt / 0.2)
        self.max_dv, self.inv_wb = np.float32(3.0 * dt), np.float32(0.5)
        self.sigma = np.array([1.0, 0.3], dtype=np.float32)
        self.correlation = np.float32(0.8)
        self.lo = np.array([0.0, -0.5], dtype=np.float32)
        self.hi = np.array([10.0, 0.5], dtype=np.float32)
        self.w = dict(terrain=30.0, limit=10.0, progress=1.0, terminal=5.0, lethal=1e4, smooth=(0.5, 5.0))

    def lookup(self, px, py):
        i = np.floor((px + 50.0) * 2.0).astype(np.int64)
        j = np.floor((py + 50.0) * 2.0).astype(np.int64)
        outside = (i < 0) | (j < 0) | (i >= 200) | (j >= 200)
        i = np.where(outside, 200, i)
        j = np.where(outside, 200, j)
        return self.map[j, i]

    def plan(self, state, target):
        n, h, w = self.n, self.h, self.w
        # AR(1) noise along the horizon, as the Rust planner draws it; sample 0 is the nominal.
        fresh = self.rng.standard_normal((h, n, 2), dtype=np.float32)
        innovation = np.float32(np.sqrt(1.0 - self.correlation**2))
        eps = np.empty((n, h, 2), dtype=np.float32)
        e = np.zeros((n, 2), dtype=np.float32)
        for t in range(h):
            e = self.correlation * e + innovation * fresh[t]
            eps[:, t] = e
        eps *= self.sigma
        eps[0] = 0.0
        u = np.clip(self.nominal[None] + eps, self.lo, self.hi)
        x = np.full(n, state[0], np.float32)
        y = np.full(n, state[1], np.float32)
        yaw = np.full(n, state[2], np.float32)
        v = np.full(n, state[3], np.float32)
        steer = np.zeros(n, np.float32)
        cost = np.zeros(n, np.float32)
        lethal = np.zeros(n, np.float32)
        prev = np.broadcast_to(self.previous, (n, 2))
        for t in range(h):
            ut = u[:, t]
            v = v + np.clip((ut[:, 0] - v) * self.speed_gain, -self.max_dv, self.max_dv)
            steer = steer + (ut[:, 1] - steer) * self.steer_gain
            c, s = np.cos(yaw), np.sin(yaw)
            x = x + c * v * self.dt
            y = y + s * v * self.dt
            yaw = yaw + v * np.tan(steer) * self.inv_wb * self.dt
            c, s = np.cos(yaw), np.sin(yaw)
            px = x[:, None] + c[:, None] * self.fp[None, :, 0] - s[:, None] * self.fp[None, :, 1]
            py = y[:, None] + s[:, None] * self.fp[None, :, 0] + c[:, None] * self.fp[None, :, 1]
            cells = self.lookup(px, py)
            blend = np.clip((v - 2.0) / 6.0, 0.0, 1.0)
            terrain = (cells[..., 0] + (cells[..., 1] - cells[..., 0]) * blend[:, None]).mean(axis=1)
            limit = cells[..., 2].min(axis=1)
            lethal += cells[..., 3].max(axis=1)
            excess = np.maximum(v - limit, 0.0)
            dist = np.hypot(x - target[0], y - target[1])
            du = ut - prev
            cost += (w["terrain"] * terrain * np.abs(v) * self.dt + w["limit"] * excess**2 + w["progress"] * dist
                     + w["smooth"][0] * du[:, 0] ** 2 + w["smooth"][1] * du[:, 1] ** 2)
            prev = ut
        cost += w["terminal"] * np.hypot(x - target[0], y - target[1]) + w["lethal"] * lethal
        lo, med = cost.min(), np.median(cost)
        weights = np.exp(-(cost - lo) / (0.1 * max(med - lo, 1e-6)))
        weights /= weights.sum()
        self.nominal = np.tensordot(weights, u, axes=1).astype(np.float32)
        control = self.nominal[0].copy()
        self.nominal = np.roll(self.nominal, -1, axis=0)
        self.nominal[-1] = self.nominal[-2]
        self.previous = control
        return control


def time_setting(samples, horizon, points, iterations):
    m = Mppi(samples, horizon, points)
    times = []
    for k in range(iterations + 3):
        t = time.perf_counter()
        m.plan((0.0, 0.0, 0.0, 3.0), (30.0, 10.0))
        if k >= 3:
            times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    return times[len(times) // 2], times[0]


def main():
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    print(f"## tools/bench/mppi_numpy.py {iterations} (numpy {np.__version__})\n")
    print("| setting | footprint points | median per iteration | best |")
    print("|---|---|---|---|")
    for samples, horizon, points in [(4096, 75, (3, 2)), (2048, 50, (1, 1)), (4096, 75, (1, 1))]:
        med, best = time_setting(samples, horizon, points, iterations)
        print(f"| {samples} samples × {horizon} steps | {points[0] * points[1]} | {med:.2f} ms | {best:.2f} ms |")


if __name__ == "__main__":
    main()
