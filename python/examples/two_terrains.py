"""A toy world for the examples and tests: smooth ground for x < 10 m, rough beyond, an unfamiliar
object (out of distribution) and a tree off the path, seen by a 'camera' whose descriptors are the
terrain's own three numbers. The robot drives back and forth along y = 0 at 1, 2.5 and 4 m/s; its IMU
shakes 8x harder on rough ground, and harder the faster it goes."""

import numpy as np

SMOOTH = np.array([5.0, 15.0, 15.0], dtype=np.float32)
ROUGH = np.array([15.0, 5.0, 15.0], dtype=np.float32)
FOREIGN = np.array([24.0, 24.0, 25.0], dtype=np.float32)  # far from every centre
TREE = np.array([15.0, 15.0, 5.0], dtype=np.float32)

# The engine's settings for it: a 60 m map of 1 m cells, roughness as band power of the vertical
# acceleration over 2-30 Hz, four tyres.
CONFIG = """
[map]
resolution_m = 1.0
length_m = 60.0

[robot]
tyre_points_m = [[0.5, 0.3, 0.0], [0.5, -0.3, 0.0], [-0.5, 0.3, 0.0], [-0.5, -0.3, 0.0]]

[roughness]
window_s = 1.0
hop_s = 0.1
imu_rate_hz = 100.0
offset = 0.0
scale = 0.5
clip_min = 0.0
clip_max = 1.0
post_clip_terms = []
normalise = {}

[[roughness.terms]]
signal = "az"
kind = "band_power"
weight = 1.0
f_min_hz = 2.0
f_max_hz = 30.0
"""


def terrain(x, y):
    if 3.0 <= x < 7.0 and 5.0 <= y < 9.0:
        return FOREIGN
    if 14.0 <= x < 16.0 and -8.0 <= y < -6.0:
        return TREE
    return SMOOTH if x < 10.0 else ROUGH


def scan():
    """Points on a 0.25 m grid over x in [-10, 30), y in [-10, 10), and their descriptors."""
    xs, ys = np.meshgrid(np.arange(-10.0, 30.0, 0.25), np.arange(-10.0, 10.0, 0.25), indexing="ij")
    points = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    descriptors = np.stack([terrain(x, y) for x, y in points[:, :2]])
    return points, descriptors


def drive(engine, seconds, seed=1):
    """Drives `seconds`, scanning every second and updating the maps twice a second; returns the
    last maps."""
    rng = np.random.default_rng(seed)
    points, descriptors = scan()
    x, direction, dt, maps = -5.0, 1.0, 0.01, None
    for step in range(int(round(seconds / dt))):
        t = step * dt
        stamp_ns = int(round(t * 1e9))
        speed = [1.0, 2.5, 4.0][int(t / 20.0) % 3]
        x += direction * speed * dt
        if not -5.0 <= x <= 25.0:
            direction = -direction
        yaw = 0.0 if direction > 0 else np.pi
        if step % 2 == 0:
            engine.push_odometry(stamp_ns, [x, 0.0, 0.0], [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)],
                                 [speed, 0.0, 0.0], [0.0, 0.0, 0.0])
        amplitude = (0.4 if terrain(x, 0.0) is ROUGH else 0.05) * speed / 2.0
        az = 9.81 + amplitude * np.sin(2 * np.pi * 12.0 * t) + 0.01 * rng.normal()
        engine.push_imu(stamp_ns, [0.0, 0.0, az], [0.0, 0.0, 0.0])
        if step % 50 == 0:
            if step % 100 == 0:
                engine.push_points(stamp_ns, points, descriptors)
            maps = engine.update(stamp_ns)
    return maps
