"""Write the photo-like density maps the sampling benchmarks use.

A deterministic stand-in for a photograph: smooth illumination, a few soft
blobs of different sizes, one hard-edged shape and multi-octave value noise,
so the density has large-scale gradients, sharp edges and fine texture.
Usage: python make_photo_like.py OUT_DIR  (writes photo-100.png, photo-1000.png)
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from pngio import write_gray  # noqa: E402


def photo_like(size, seed=7):
    rng = np.random.RandomState(seed)
    v, u = np.mgrid[0:size, 0:size]
    u = (u + 0.5) / size
    v = (v + 0.5) / size
    rho = 0.25 + 0.35 * u * (1 - 0.5 * v)
    for _ in range(6):
        cx, cy = rng.uniform(0.1, 0.9, 2)
        r = rng.uniform(0.05, 0.25)
        a = rng.uniform(-0.3, 0.5)
        rho += a * np.exp(-((u - cx) ** 2 + (v - cy) ** 2) / (2 * r * r))
    # A hard-edged ellipse (an "object" in the photo).
    rho[((u - 0.62) / 0.18) ** 2 + ((v - 0.35) / 0.1) ** 2 < 1] += 0.3
    # Value noise, 3 octaves, bilinear from coarse random grids.
    for octave, amp in [(8, 0.08), (32, 0.05), (128, 0.03)]:
        g = rng.uniform(-1, 1, (octave + 1, octave + 1))
        x = u * octave
        y = v * octave
        i = np.minimum(x.astype(int), octave - 1)
        j = np.minimum(y.astype(int), octave - 1)
        tx, ty = x - i, y - j
        n = (g[j, i] * (1 - tx) * (1 - ty) + g[j, i + 1] * tx * (1 - ty)
             + g[j + 1, i] * (1 - tx) * ty + g[j + 1, i + 1] * tx * ty)
        rho += amp * n
    rho = np.clip(rho, 0.03, 1.0)
    return np.round(255 * (1 - rho)).astype(np.uint8)


if __name__ == "__main__":
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.dirname(__file__)
    for size in (100, 1000):
        write_gray(os.path.join(out, f"photo-{size}.png"), photo_like(size))
