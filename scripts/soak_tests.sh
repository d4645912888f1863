#!/usr/bin/env bash
# Run the whole test suite N times and print, per test, how often it ran and failed.
#
#   bash scripts/soak_tests.sh N [--load] [pytest args...]
#
# --load keeps one core busy (a spin loop pinned with taskset to CPU 0) for the whole soak, the
# way a second job on a 2-core machine does. For people changing the DDS code; CI does not run
# it. Results (one JUnit XML per run, the table) go to results/soak/<time>/. Exits 1 if any
# test failed in any run.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
N="${1:?usage: soak_tests.sh N [--load] [pytest args...]}"
shift
LOAD=0
if [ "${1:-}" = "--load" ]; then LOAD=1; shift; fi
OUT="$ROOT/results/soak/$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$OUT"

bash "$ROOT/scripts/bootstrap.sh"
load_pid=""
cleanup() { [ -n "$load_pid" ] && kill "$load_pid" 2>/dev/null || true; }
trap cleanup EXIT
if [ "$LOAD" = 1 ]; then
  taskset -c 0 sh -c 'while :; do :; done' &
  load_pid=$!
  echo "soak: busy loop pid $load_pid pinned to CPU 0" >&2
fi

for i in $(seq 1 "$N"); do
  t0=$SECONDS
  code=0
  bash "$ROOT/scripts/test.sh" -q -p no:cacheprovider --junitxml="$OUT/run_$i.xml" "$@" \
    > "$OUT/run_$i.log" 2>&1 || code=$?
  echo "soak: run $i/$N exit $code in $((SECONDS - t0)) s ($(tail -n 1 "$OUT/run_$i.log"))" >&2
done

"$ROOT/.venv/bin/python" - "$OUT" <<'EOF' | tee "$OUT/table.txt"
"""Per-test runs and failures over the soak's JUnit files."""
import sys
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

out = Path(sys.argv[1])
runs, failures = Counter(), Counter()
files = sorted(out.glob("run_*.xml"))
for f in files:
    for case in ET.parse(f).getroot().iter("testcase"):
        test = f"{case.get('classname')}::{case.get('name')}"
        runs[test] += 1
        if case.find("failure") is not None or case.find("error") is not None:
            failures[test] += 1
width = max((len(t) for t in runs), default=4)
print(f"{'test':<{width}}  runs  failures")
for test in sorted(runs, key=lambda t: (-failures[t], t)):
    print(f"{test:<{width}}  {runs[test]:>4}  {failures[test]:>8}")
print(f"{len(files)} runs, {len(runs)} tests, {sum(failures.values())} failures")
sys.exit(1 if sum(failures.values()) else 0)
EOF
