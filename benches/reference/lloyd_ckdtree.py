"""Reference weighted Lloyd: plain numpy + scipy cKDTree, the way it is
usually written (discrete: one sample per pixel centre, weight rho).

    python lloyd_ckdtree.py MAP.png N ITERATIONS OUT.csv [--seed S]
    python lloyd_ckdtree.py --energy MAP.png POINTS.csv [SUPERSAMPLING]

The first form samples N points by rejection sampling against rho, runs
ITERATIONS Lloyd steps (nearest-site assignment with cKDTree, centroids by
bincount) and writes x_mm,y_mm on a 100 x 100 mm fabric. It prints its own
wall time for the work (excluding interpreter start) on stderr.

The second form is the shared, independent energy evaluator used to compare
any point set: E = sum over evaluation samples of rho * |x - nearest site|^2
* dA, on a 4 x 4 (default) supersampled grid of the piecewise-constant pixel density
(so neither implementation's own integrator is trusted).
"""
import os
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(__file__))
from pngio import read_gray  # noqa: E402

FABRIC = 100.0


def density(path):
    return (255.0 - read_gray(path)) / 255.0


def energy(rho, pts, ss=4):
    h, w = rho.shape
    pw, ph = FABRIC / w, FABRIC / h
    tree = cKDTree(pts)
    total = 0.0
    # Row blocks keep memory bounded for 1000 px maps.
    for j0 in range(0, h, 64):
        j1 = min(h, j0 + 64)
        ys = (np.arange(j0 * ss, j1 * ss) + 0.5) * ph / ss
        xs = (np.arange(w * ss) + 0.5) * pw / ss
        X, Y = np.meshgrid(xs, ys)
        q = np.column_stack([X.ravel(), Y.ravel()])
        d, _ = tree.query(q)
        r = np.repeat(np.repeat(rho[j0:j1], ss, axis=0), ss, axis=1).ravel()
        total += np.sum(r * d * d) * (pw / ss) * (ph / ss)
    return total


def lloyd(rho, n, iterations, seed):
    rng = np.random.default_rng(seed)
    h, w = rho.shape
    pw, ph = FABRIC / w, FABRIC / h
    # Rejection sampling against rho.
    pts = np.empty((0, 2))
    top = rho.max()
    while len(pts) < n:
        c = rng.uniform(0, 1, (2 * n, 2)) * [FABRIC, FABRIC]
        i = np.minimum((c[:, 0] / pw).astype(int), w - 1)
        j = np.minimum((c[:, 1] / ph).astype(int), h - 1)
        keep = rng.uniform(0, top, 2 * n) < rho[j, i]
        pts = np.vstack([pts, c[keep]])
    pts = pts[:n]
    ys, xs = np.mgrid[0:h, 0:w]
    sx = ((xs + 0.5) * pw).ravel()
    sy = ((ys + 0.5) * ph).ravel()
    samples = np.column_stack([sx, sy])
    wgt = rho.ravel()
    for _ in range(iterations):
        _, idx = cKDTree(pts).query(samples)
        m = np.bincount(idx, wgt, n)
        mx = np.bincount(idx, wgt * sx, n)
        my = np.bincount(idx, wgt * sy, n)
        ok = m > 0
        pts[ok, 0] = mx[ok] / m[ok]
        pts[ok, 1] = my[ok] / m[ok]
    return pts


def main(argv):
    if argv[0] == "--energy":
        rho = density(argv[1])
        pts = np.loadtxt(argv[2], delimiter=",", skiprows=1, ndmin=2)
        ss = int(argv[3]) if len(argv) > 3 else 4
        print(f"{energy(rho, pts, ss):.6f}")
        return
    path, n, iterations, out = argv[0], int(argv[1]), int(argv[2]), argv[3]
    seed = int(argv[5]) if len(argv) > 5 and argv[4] == "--seed" else 0
    rho = density(path)
    t = time.perf_counter()
    pts = lloyd(rho, n, iterations, seed)
    dt = time.perf_counter() - t
    np.savetxt(out, pts, delimiter=",", header="x_mm,y_mm", comments="", fmt="%.6f")
    print(f"lloyd {n} points, {iterations} iterations: {dt:.3f} s (work only)", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:])
