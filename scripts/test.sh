#!/usr/bin/env bash
# Run the tests: bootstraps what is missing (fast when nothing changed), then pytest.
#
#   bash scripts/test.sh           # every test, on 2 pytest-xdist workers
#   bash scripts/test.sh --fast    # only the tests that need neither ROS nor Ray (about a minute)
#
# Extra arguments go to pytest, e.g. `bash scripts/test.sh tests/core -q`, or
# `bash scripts/test.sh --fast -x`. `-n 0` runs everything in one process; another `-n N` or
# `--dist` given here replaces the default `-n 2 --dist loadgroup` (markers: pytest.ini).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
FAST=0
args=()
for a in "$@"; do
  if [ "$a" = "--fast" ]; then FAST=1; else args+=("$a"); fi
done
bash "$ROOT/scripts/bootstrap.sh"
# shellcheck source=/dev/null
set +u  # colcon's setup.sh reads unset variables
. "$ROOT/scripts/env.sh"
set -u
# Own DDS domain per test run (tests pick 101..199 per test; this covers anything else).
export ROS_DOMAIN_ID=$(( 100 + $$ % 100 ))
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export MPLBACKEND=Agg
cd "$ROOT"
opts=()
if [ "$FAST" = 1 ]; then
  # the markers' complement: no ROS node, no rclpy, no Ray (slow pure tests stay in)
  opts+=(-m "not ros and not ray")
fi
# 2 workers on this 2-core machine; the Ray tests share one worker (and one Ray), and so do
# the tests on the tools' recorded runs (tests/conftest.py). Not when the caller chose.
own_n=0
for a in ${args[@]+"${args[@]}"}; do
  case "$a" in -n|-n*|--numprocesses*|--dist*|-pno:xdist|no:xdist) own_n=1 ;; esac
done
if [ "$own_n" = 0 ]; then
  opts+=(-n 2 --dist loadgroup)
fi
set +e
python -m pytest ${opts[@]+"${opts[@]}"} ${args[@]+"${args[@]}"}
code=$?
set -e
if [ "$code" -eq 5 ]; then
  echo "test.sh: pytest collected no tests - the test setup is broken" >&2
  exit 1
fi
exit "$code"
