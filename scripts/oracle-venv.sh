#!/usr/bin/env bash
# Create the pinned Python venv of independent oracles (pyembroidery, pycma,
# numpy/scipy references, schemathesis) under target/, once. Idempotent and
# safe to call from several test processes at once (flock).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/oracle-venv"
req="$root/tests/oracle/requirements.txt"
mkdir -p "$root/target"
exec 9>"$root/target/oracle-venv.lock"
flock 9
stamp="$venv/.requirements.sha256"
want="$(sha256sum "$req" | cut -d' ' -f1)"
if [[ -f "$stamp" && "$(cat "$stamp")" == "$want" ]]; then
  exit 0
fi
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req"
echo "$want" > "$stamp"
