"""Reference tour for the TSP bench: LKH-3 (the one compiled into the pinned
`elkai`, tests/oracle/requirements.txt) on the instance that
`cargo bench --bench planning` writes (target/bench-tsp-10k.csv).

    target/oracle-venv/bin/python benches/reference/tsp_elkai.py \
        target/bench-tsp-10k.csv [--max-trials 1000] [--initial-period 100] \
        [--candidates POPMUSIC] [--runs 1] [--seed 1]

elkai's `solve_tsp` only sets RUNS, so LKH-3 keeps its defaults: an
alpha-nearness candidate set from a subgradient ascent over the complete
graph (O(N^2) per iteration, INITIAL_PERIOD = N/2 iterations) and
MAX_TRIALS = N. On 10 000 points that did not end within 15 minutes. This
script hands LKH-3 a parameter file of its own through elkai's
`_elkai.solve_problem(parameters, problem)` (what `solve_tsp` calls): a
POPMUSIC (or Delaunay) candidate set, whose ascent works on sparse graphs,
a short INITIAL_PERIOD and a bounded MAX_TRIALS.

Coordinates are scaled to 0.1 um integers: LKH's EUC_2D rounds every
distance to an integer, and in millimetres the 0.76 mm mean edge would be
rounded to 0 or 1. Lengths are then recomputed in floating point.

Prints LKH-3's closed tour length, the open path it gives when its longest
edge is dropped (our planner cuts its optimised cycle at its longest edge
too, so this is the like-for-like figure for our open path), the
0.7124*sqrt(N*A) estimate, the parameters and the wall time.
"""
import argparse
import math
import time

from elkai import _elkai

SCALE = 10_000.0  # mm -> 0.1 um


def read_points(path):
    pts = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line or line[0].isalpha():
                continue
            x, y = line.split(",")[:2]
            pts.append((float(x), float(y)))
    return pts


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csv")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--max-trials", type=int, default=1000)
    ap.add_argument("--initial-period", type=int, default=100)
    ap.add_argument("--candidates", default="POPMUSIC", choices=["POPMUSIC", "DELAUNAY"])
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    pts = read_points(args.csv)
    n = len(pts)
    params = (
        f"RUNS = {args.runs}\n"
        f"MAX_TRIALS = {args.max_trials}\n"
        f"INITIAL_PERIOD = {args.initial_period}\n"
        f"CANDIDATE_SET_TYPE = {args.candidates}\n"
        f"SEED = {args.seed}\n"
        "PROBLEM_FILE = :stdin:\n"
    )
    problem = (
        f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n"
        + "".join(f"{i + 1} {x * SCALE:.1f} {y * SCALE:.1f}\n" for i, (x, y) in enumerate(pts))
    )
    t0 = time.perf_counter()
    tour = _elkai.solve_problem(params, problem)
    dt = time.perf_counter() - t0
    tour = [c - 1 for c in tour]
    if len(tour) == n + 1 and tour[0] == tour[-1]:
        tour = tour[:-1]
    if sorted(tour) != list(range(n)):
        raise SystemExit("LKH-3 returned no permutation of the points")
    edges = [math.dist(pts[tour[i]], pts[tour[(i + 1) % n]]) for i in range(n)]
    closed = sum(edges)
    print(f"points {n}")
    print("parameters " + params.replace("\n", "; ").rstrip("; "))
    print(f"lkh3_closed_mm {closed:.1f}")
    print(f"lkh3_open_mm {closed - max(edges):.1f}")
    print(f"estimate_0.7124_sqrt_NA_mm {0.7124 * math.sqrt(n * 100.0 * 100.0):.1f}")
    print(f"lkh3_seconds {dt:.1f}")


if __name__ == "__main__":
    main()
