#!/usr/bin/env bash
# The main job: bootstrap what is missing, then run an experiment through real ROS 2 nodes.
# With no arguments: the default tunnel scenario. `bash scripts/run.sh --help` lists the options.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/bootstrap.sh"
set +u  # colcon's setup.sh reads unset variables
# shellcheck source=/dev/null
. "$ROOT/scripts/env.sh"
set -u
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec python "$ROOT/scripts/run_experiment.py" "$@"
