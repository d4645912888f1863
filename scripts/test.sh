#!/usr/bin/env bash
# Run every test: bootstraps what is missing (fast when nothing changed), then pytest.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh tests/core -q`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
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
set +e
python -m pytest "$@"
code=$?
set -e
if [ "$code" -eq 5 ]; then
  echo "test.sh: pytest collected no tests - the test setup is broken" >&2
  exit 1
fi
exit "$code"
