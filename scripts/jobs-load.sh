#!/usr/bin/env bash
# Bounded load check for durable jobs (issue 8, item 6): while two
# optimizations (CMA-ES on the table, each evaluating its population on the
# jobs' own pool) run, time GET /v1/jobs/{id} and synchronous requests
# (an example map, and a small POST /v1/plans) and report p50/p99.
# Needs a release build:
#   cargo build --release && scripts/jobs-load.sh [N_REQUESTS]
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-300}
BIN=target/release/anistitch
DATA=$(mktemp -d)
trap 'kill $PID 2>/dev/null || true; rm -rf "$DATA"' EXIT
"$BIN" serve --bind 127.0.0.1:0 --data "$DATA" --max-running-jobs 2 >"$DATA/out" 2>/dev/null &
PID=$!
for _ in $(seq 50); do grep -q listening "$DATA/out" 2>/dev/null && break; sleep 0.1; done
BASE=$(sed -n 's/^listening on //p' "$DATA/out")
python3 - "$BASE" "$N" <<'PY'
import json, sys, time, urllib.request
base, n = sys.argv[1], int(sys.argv[2])
def call(method, path, body=None):
    req = urllib.request.Request(base + path, method=method,
        data=None if body is None else json.dumps(body).encode(),
        headers={"content-type": "application/json"})
    t = time.perf_counter()
    with urllib.request.urlopen(req) as r:
        r.read()
    return time.perf_counter() - t
def pct(xs, p):
    xs = sorted(xs); return xs[min(len(xs) - 1, int(p * len(xs)))] * 1000
ids = []
for seed in (1, 2):
    req = urllib.request.Request(base + "/v1/jobs", method="POST",
        data=json.dumps({"kind": "optimize", "scenario": "table", "generations": 200,
                         "seed": seed}).encode(),
        headers={"content-type": "application/json"})
    ids.append(json.load(urllib.request.urlopen(req))["id"])
time.sleep(1)
def status(i):
    with urllib.request.urlopen(base + "/v1/jobs/" + i) as r:
        return json.load(r)["status"]
running = [status(i) for i in ids]
gets = [call("GET", "/v1/jobs/" + ids[k % 2]) for k in range(n)]
sync = [call("GET", "/v1/examples/gradient.png?size=128") for _ in range(n // 10)]
plans = [call("POST", "/v1/plans", {"density_example": "gradient", "params": {"points": 500, "seed": k}})
         for k in range(10)]
after = [status(i) for i in ids]
print(f"jobs while measuring: {running} -> {after}")
print(f"GET /v1/jobs/{{id}}: n={n} p50={pct(gets, .5):.2f} ms p99={pct(gets, .99):.2f} ms")
print(f"GET /v1/examples/gradient.png (sync CPU path): n={len(sync)} p50={pct(sync, .5):.2f} ms p99={pct(sync, .99):.2f} ms")
print(f"POST /v1/plans, 500 points (sync plans): n={len(plans)} p50={pct(plans, .5):.2f} ms max={max(plans) * 1000:.2f} ms")
PY
