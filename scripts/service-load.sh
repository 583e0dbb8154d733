#!/usr/bin/env bash
# Load benchmark of the synchronous planning path (issue 5, item 11):
# POST /v1/plans with 5000-point plans from 8 concurrent clients against
# the real server on loopback; reports p50/p99 latency, errors, throughput
# and the server's peak RSS. Bounded by a request count.
#   cargo build --release && scripts/service-load.sh [REQUESTS] [CLIENTS]
# Targets (BENCHMARKS.md): p50 < 150 ms, p99 < 500 ms, RSS < 300 MB, 0 errors.
# ANISTITCH_BIN overrides the binary (e.g. target/debug/anistitch for a smoke run).
set -euo pipefail
cd "$(dirname "$0")/.."
requests=${1:-400}
clients=${2:-8}
bin=${ANISTITCH_BIN:-target/release/anistitch}
[[ -x "$bin" ]] || { echo "no $bin: run cargo build --release first" >&2; exit 1; }
data=$(mktemp -d)
pid=""
cleanup() {
  if [[ -n "$pid" ]]; then kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; fi
  rm -rf "$data"
}
trap cleanup EXIT
# The CPU queue holds every client's request: the figures are latency under
# load, not shedding.
"$bin" serve --bind 127.0.0.1:0 --data "$data" --cpu-queue "$((clients * 2))" \
  >"$data/stdout" 2>"$data/server.log" &
pid=$!
base=""
for _ in $(seq 100); do
  base=$(sed -n 's/^listening on //p' "$data/stdout" 2>/dev/null || true)
  [[ -n "$base" ]] && break
  sleep 0.1
done
[[ -n "$base" ]] || { echo "server did not start" >&2; cat "$data/server.log" >&2; exit 1; }
python3 - "$base" "$requests" "$clients" "$pid" <<'PY'
import json, sys, threading, time, urllib.request, urllib.error
base, n, clients, pid = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
# One density map, uploaded as multipart like a real client: the example
# circles map at 256 px, fetched once.
png = urllib.request.urlopen(base + "/v1/examples/circles.png?size=256").read()
boundary = "anistitchload"
def body(seed):
    params = json.dumps({"points": 5000, "seed": seed}).encode()
    parts = [
        b"--" + boundary.encode() + b"\r\ncontent-disposition: form-data; name=\"density\"; filename=\"d.png\"\r\ncontent-type: image/png\r\n\r\n" + png + b"\r\n",
        b"--" + boundary.encode() + b"\r\ncontent-disposition: form-data; name=\"params\"\r\ncontent-type: application/json\r\n\r\n" + params + b"\r\n",
        b"--" + boundary.encode() + b"--\r\n",
    ]
    return b"".join(parts)
lock = threading.Lock()
next_k = [0]
lat, errors = [], []
def worker():
    while True:
        with lock:
            k = next_k[0]
            if k >= n:
                return
            next_k[0] += 1
        req = urllib.request.Request(base + "/v1/plans", method="POST", data=body(k),
            headers={"content-type": "multipart/form-data; boundary=" + boundary})
        t = time.perf_counter()
        try:
            with urllib.request.urlopen(req, timeout=120) as r:
                r.read()
                ok = r.status == 201
        except urllib.error.HTTPError as e:
            ok = False
            e.read()
        except Exception as e:  # connection errors count too
            ok = False
        dt = time.perf_counter() - t
        with lock:
            (lat if ok else errors).append(dt)
def rss_peak_mb():
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")
t0 = time.perf_counter()
threads = [threading.Thread(target=worker) for _ in range(clients)]
for th in threads: th.start()
for th in threads: th.join()
wall = time.perf_counter() - t0
def pct(xs, p):
    if not xs: return float("nan")
    xs = sorted(xs); return xs[min(len(xs) - 1, int(p * len(xs)))] * 1000
print(f"POST /v1/plans (5000 points, circles 256 px): {n} requests, {clients} clients, {wall:.1f} s, {n / wall:.1f} plans/s")
print(f"latency p50={pct(lat, .5):.1f} ms p99={pct(lat, .99):.1f} ms max={pct(lat, 1.0):.1f} ms")
print(f"errors={len(errors)} peak RSS={rss_peak_mb():.1f} MB")
sys.exit(1 if errors else 0)
PY
