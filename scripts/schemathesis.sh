#!/usr/bin/env bash
# Schemathesis against the committed OpenAPI document and a real server:
# the debug binary on a free loopback port with a fresh data directory,
# every check on, bounded in time. Exits non-zero when any check fails.
#   scripts/schemathesis.sh [MAX_TIME_S]      (default 120; SCHEMATHESIS_SEED, default 1)
# Schemathesis is pinned in tests/oracle/requirements.txt and installed in
# the project's venv under target/ by scripts/oracle-venv.sh.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
max_time="${1:-${SCHEMATHESIS_MAX_TIME:-120}}"
scripts/oracle-venv.sh
st="$root/target/oracle-venv/bin/schemathesis"
# The binary as `cargo test` builds it (same features as the tests, so
# after the test run this rebuilds nothing).
cargo test --quiet --no-run 2>/dev/null || cargo build --quiet --bin anistitch
bin="$root/target/debug/anistitch"
data="$(mktemp -d)"
pid=""
cleanup() {
  if [[ -n "$pid" ]]; then kill "$pid" 2>/dev/null || true; wait "$pid" 2>/dev/null || true; fi
  rm -rf "$data"
}
trap cleanup EXIT
# Small bounds keep generated plans quick; the checks are about the
# contract, not about capacity.
"$bin" serve --bind 127.0.0.1:0 --data "$data" --plan-timeout-s 10 \
  --max-points 5000 --max-image-px 512 --cpu-queue 64 --job-deadline-s 10 \
  >"$data/stdout" 2>"$data/server.log" &
pid=$!
base=""
for _ in $(seq 100); do
  base="$(sed -n 's/^listening on //p' "$data/stdout" 2>/dev/null || true)"
  [[ -n "$base" ]] && break
  kill -0 "$pid" 2>/dev/null || { cat "$data/server.log" >&2; exit 1; }
  sleep 0.1
done
[[ -n "$base" ]] || { echo "server did not start" >&2; exit 1; }
mkdir -p target/schemathesis
status=0
"$st" --config-file tests/schemathesis.toml run openapi/openapi.json \
  --url "$base" --checks all --max-time "$max_time" --seed "${SCHEMATHESIS_SEED:-1}" --no-color \
  --request-timeout 30 \
  --report junit --report-dir target/schemathesis || status=$?
if [[ $status -ne 0 ]]; then
  echo "schemathesis failed (status $status); server log: target/schemathesis/server.log" >&2
  cp "$data/server.log" target/schemathesis/server.log || true
fi
exit "$status"
