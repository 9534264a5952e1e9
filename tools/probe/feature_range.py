"""How far one terrain's built-in features move with range, against how far two terrains lie
apart (issue 33, docs/drive.md). Input: the CSV of
`cargo run --release -p salon-eval --example feature_range_probe -- SEED OUT.csv`. Needs numpy."""
import sys

import numpy as np

NAMES = ["trail", "short_grass", "rutted_grass", "tall_vegetation", "packed_gravel", "rough_gravel", "mud"]
GROUND = range(7)


def report(label, features, classes, depth):
    z = (features - features.mean(0)) / (features.std(0) + 1e-9)
    mid = (depth >= 4) & (depth < 7)
    far = depth >= 12
    shifts = [np.linalg.norm(z[far & (classes == c)].mean(0) - z[mid & (classes == c)].mean(0)) for c in (0, 1, 2, 4, 5, 3)]
    pairs = [(1, 2), (4, 5), (0, 1), (0, 4)]
    apart = [np.linalg.norm(z[mid & (classes == a)].mean(0) - z[mid & (classes == b)].mean(0)) for a, b in pairs]
    # A linear discriminant fitted on ground seen from 3-8 m, tested on ground seen from 10 m on.
    train, test = (depth >= 3) & (depth < 8), (depth >= 10) & np.isin(classes, GROUND)
    within = sum(np.cov(z[train & (classes == c)].T) * (train & (classes == c)).sum() for c in GROUND)
    inverse = np.linalg.inv(within / (train & np.isin(classes, GROUND)).sum() + 1e-3 * np.eye(z.shape[1]))
    means = np.array([z[train & (classes == c)].mean(0) for c in GROUND])
    scores = np.array([[(x - m) @ inverse @ (x - m) for m in means] for x in z[test]])
    accuracy = np.mean(np.array(list(GROUND))[scores.argmin(1)] == classes[test])
    print(f"{label}: shift from 4-7 m to 12+ m (trail, short, rutted, packed, rough, tall) {np.round(shifts, 2)}")
    print(f"    4-7 m apart: short/rutted {apart[0]:.2f}, packed/rough {apart[1]:.2f}, trail/short {apart[2]:.2f}, trail/packed {apart[3]:.2f}")
    print(f"    near-to-far accuracy of a linear discriminant over the 7 ground classes: {accuracy:.2f}")


def main():
    rows = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1)
    header = open(sys.argv[1]).readline().strip().split(",")
    n_pixel = int(header[3].rsplit(" x", 1)[1])
    classes, depth = rows[:, 0].astype(int), rows[:, 2]
    pixel, metre = rows[:, 3 : 3 + n_pixel], rows[:, 3 + n_pixel :]
    report("pixel windows 2, 4, 8 px with gradients", pixel, classes, depth)
    report("metre windows 0.1, 0.2, 0.4 m without gradients", metre, classes, depth)


if __name__ == "__main__":
    main()
