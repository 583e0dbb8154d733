"""Generate tests/oracle/purecma_replay.json: purecma (cma 4.6.0's
cma.purecma, 3.0.0) runs dumped generation by generation, so that the Rust
CMA-ES can be set to the oracle's state before a `tell`, be told the same
candidates and values, and be compared with the oracle's state after it.

Run with the pinned venv:  target/oracle-venv/bin/python tests/oracle/purecma_replay.py
The eigendecomposition is refreshed every generation (lazy_gap_evals = 0) so
that C^(-1/2) in `tell` is the one of the current C, as in the Rust code.
"""
import json
import math
import os
import random

from cma import purecma as pcma


def rot_ellipsoid(x):
    # A rotated, ill-conditioned quadratic so that C develops correlations.
    n = len(x)
    y = [sum(math.cos(0.3 * (i + 1) * (j + 2)) * x[j] for j in range(n)) for i in range(n)]
    return sum(10 ** (3 * i / (n - 1)) * y[i] ** 2 for i in range(n))


def rosenbrock(x):
    return sum(100 * (x[i] ** 2 - x[i + 1]) ** 2 + (x[i] - 1) ** 2 for i in range(len(x) - 1))


def state(es):
    return {
        "xmean": list(es.xmean),
        "sigma": es.sigma,
        "C": [list(r) for r in es.C],
        "ps": list(es.ps),
        "pc": list(es.pc),
        "counteval": es.counteval,
    }


def run(name, f, x0, sigma0, gens, seed):
    random.seed(seed)
    es = pcma.CMAES(x0, sigma0)
    es.params.lazy_gap_evals = 0
    p = es.params
    out = {
        "name": name,
        "dim": len(x0),
        "params": {
            "lam": p.lam, "mu": p.mu, "weights": list(p.weights), "mueff": p.mueff,
            "cc": p.cc, "cs": p.cs, "c1": p.c1, "cmu": p.cmu, "damps": p.damps, "chiN": p.chiN,
        },
        "states": [state(es)],
        "X": [],
        "f": [],
    }
    for _ in range(gens):
        X = es.ask()
        fx = [f(x) for x in X]
        es.tell(X, fx)
        out["X"].append([list(x) for x in X])
        out["f"].append(fx)
        out["states"].append(state(es))
    return out


cases = [
    run("rot_ellipsoid_5", rot_ellipsoid, 5 * [1.0], 0.5, 60, 1),
    run("rosenbrock_12", rosenbrock, 12 * [0.0], 0.3, 40, 2),
]
here = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(here, "purecma_replay.json"), "w") as fh:
    json.dump({"generator": "tests/oracle/purecma_replay.py", "purecma": pcma.__version__,
               "cases": cases}, fh)
