"""Reference tour for the TSP bench: LKH-3 (via the pinned `elkai`) on the
instance `cargo bench --bench planning` writes (target/bench-tsp-10k.csv).

    target/oracle-venv/bin/python benches/reference/tsp_elkai.py target/bench-tsp-10k.csv [RUNS]

Prints LKH-3's closed tour length, the open path it gives when its longest
edge is dropped (the like-for-like figure for our open path), the
0.716·sqrt(N·A) estimate for uniform points, and its own wall time.
"""
import math
import sys
import time

import elkai


def main():
    path = sys.argv[1]
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    pts = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line[0].isalpha():
                continue
            x, y = line.split(",")[:2]
            pts.append((float(x), float(y)))
    t0 = time.perf_counter()
    cities = elkai.Coordinates2D({i: p for i, p in enumerate(pts)})
    tour = cities.solve_tsp(runs=runs)
    dt = time.perf_counter() - t0
    if tour[0] == tour[-1]:
        tour = tour[:-1]
    edges = [math.dist(pts[tour[i]], pts[tour[(i + 1) % len(tour)]]) for i in range(len(tour))]
    closed = sum(edges)
    n = len(pts)
    print(f"points {n}")
    print(f"lkh3_closed_mm {closed:.1f}")
    print(f"lkh3_open_mm {closed - max(edges):.1f}")
    print(f"estimate_0.716_sqrt_NA_mm {0.716 * math.sqrt(n * 100.0 * 100.0):.1f}")
    print(f"lkh3_seconds {dt:.1f}")


if __name__ == "__main__":
    main()
