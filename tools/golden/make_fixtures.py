#!/usr/bin/env python3
"""Golden fixtures for salon-core, computed with SciPy and scikit-learn.

Run from the repository root:  python3 tools/golden/make_fixtures.py
Writes tests/fixtures/*.json. Each file records the library versions used.
The Rust tests read these files; CI does not need Python.
"""
import json
import os
import sys

import numpy as np
import scipy
import sklearn
from scipy.integrate import simpson, trapezoid
from scipy.signal import welch
from scipy.stats import norm
from sklearn.cluster import KMeans
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

OUT = os.path.join("tests", "fixtures")
VERSIONS = {
    "python": sys.version.split()[0],
    "numpy": np.__version__,
    "scipy": scipy.__version__,
    "scikit-learn": sklearn.__version__,
    "script": "tools/golden/make_fixtures.py",
}


def save(name, payload):
    payload = {"versions": VERSIONS, **payload}
    with open(os.path.join(OUT, name), "w") as f:
        json.dump(payload, f)
    print("wrote", name)


def welch_cases():
    rng = np.random.default_rng(0)
    cases = []
    specs = [
        # (n samples, fs, nperseg, noverlap, detrend)
        (100, 100.0, 100, 50, "constant"),   # the reference: one segment per window
        (50, 50.0, 50, 25, "constant"),      # shock at 50 Hz
        (400, 100.0, 128, 64, "constant"),   # several segments, even length
        (333, 200.0, 101, 30, False),        # odd segment, no detrend
    ]
    for n, fs, nperseg, noverlap, detrend in specs:
        t = np.arange(n) / fs
        x = 9.81 + 0.7 * np.sin(2 * np.pi * 7.3 * t) + 0.3 * np.sin(2 * np.pi * 21.0 * t) + 0.2 * rng.standard_normal(n)
        f, p = welch(x, fs=fs, window="hann", nperseg=nperseg, noverlap=noverlap, detrend=detrend, scaling="density")
        df = f[1] - f[0]
        bands = []
        for lo, hi in [(2, 30), (0, 22), (9, 13), (0, 46), (1, 5)]:
            m = (f >= lo) & (f <= hi)
            bands.append({
                "f_min": lo, "f_max": hi, "bins": int(m.sum()),
                "simpson": float(simpson(p[m], dx=df)) if m.sum() > 0 else 0.0,
                "trapezoid": float(trapezoid(p[m], dx=df)) if m.sum() > 1 else 0.0,
            })
        cases.append({
            "x": x.tolist(), "fs": fs, "nperseg": nperseg, "noverlap": noverlap,
            "detrend": "constant" if detrend else "none",
            "freqs": f.tolist(), "psd": p.tolist(), "bands": bands,
        })
    save("welch.json", {"cases": cases})


def gp_case():
    rng = np.random.default_rng(1)
    d = 9
    n = 60
    X = rng.standard_normal((n, d))
    y = np.sin(X[:, 0]) + 0.5 * X[:, 8] ** 2 - 0.3 * X[:, 3] + 0.1 * rng.standard_normal(n)
    y = (y - y.mean()) / y.std(ddof=1)
    Xt = rng.standard_normal((25, d))
    lengthscales = np.linspace(1.5, 4.0, d)
    signal_var = 0.8
    noise_var = 0.05
    kernel = ConstantKernel(signal_var, "fixed") * RBF(lengthscales, "fixed")
    gpr = GaussianProcessRegressor(kernel=kernel, alpha=noise_var, optimizer=None, normalize_y=False)
    gpr.fit(X, y)
    mean, std = gpr.predict(Xt, return_std=True)
    lml = gpr.log_marginal_likelihood_value_

    # Hyperparameter fit: the same model family with the noise as a WhiteKernel.
    fit_kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.full(d, 3.0), (1e-3, 1e3)) + WhiteKernel(0.1, (1e-6, 1e3))
    fitted = GaussianProcessRegressor(kernel=fit_kernel, alpha=1e-10, normalize_y=False, n_restarts_optimizer=3, random_state=0)
    fitted.fit(X, y)
    save("gp.json", {
        "dim": d, "x": X.ravel().tolist(), "y": y.tolist(), "x_test": Xt.ravel().tolist(),
        "lengthscales": lengthscales.tolist(), "signal_variance": signal_var, "noise_variance": noise_var,
        "mean": mean.tolist(), "variance": (std ** 2).tolist(), "log_marginal_likelihood": float(lml),
        "fitted_log_marginal_likelihood": float(fitted.log_marginal_likelihood_value_),
        "fitted_kernel": str(fitted.kernel_),
    })


def kmeans_case():
    rng = np.random.default_rng(2)
    d = 8
    k = 8
    centres = rng.uniform(-3, 3, (12, d))   # more true blobs than k: not trivially separable
    labels = rng.integers(0, 12, 2000)
    X = centres[labels] + rng.standard_normal((2000, d)) * rng.uniform(0.4, 1.2, 12)[labels, None]
    X = X.astype(np.float32)
    km = KMeans(n_clusters=k, init="k-means++", n_init=10, max_iter=300, tol=1e-4, random_state=0).fit(X)
    save("kmeans.json", {"dim": d, "k": k, "x": X.astype(float).ravel().tolist(), "inertia": float(km.inertia_)})


def normal_case():
    alphas = [0.001, 0.01, 0.03, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 0.99]
    save("normal.json", {
        "alpha": alphas,
        "ppf": [float(norm.ppf(a)) for a in alphas],
        "cvar_factor": [float(norm.pdf(norm.ppf(a)) / (1 - a)) for a in alphas],
        "z": [-6.0, -3.2, -1.0, 0.0, 0.4, 2.5, 5.0],
        "cdf": [float(norm.cdf(z)) for z in [-6.0, -3.2, -1.0, 0.0, 0.4, 2.5, 5.0]],
    })


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    welch_cases()
    gp_case()
    kmeans_case()
    normal_case()
