"""Real bags for the tools' tests: two short tunnel runs through real processes, made once per
test session. The kernel actor-critic run comes from ``bash scripts/run.sh`` (the README's
main job), with its learner saved to a state file; the PI run, with a low setpoint so that its
commands move, from scripts/run_experiment.py."""
import subprocess
import sys
from pathlib import Path

import pytest

from ros_helpers import ROOT, new_domain_id, require_ros, ros_env

STEPS = 40   # also in the test files that check the runs' numbers


def _run(cmd: list[str]) -> None:
    result = subprocess.run(cmd, env=ros_env(new_domain_id(hold=False)), capture_output=True,
                            text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]


@pytest.fixture(scope="session")
def recorded_runs(tmp_path_factory) -> dict[str, Path]:
    require_ros()
    out = tmp_path_factory.mktemp("runs")
    learner = out / "learner_main.npz"
    _run(["bash", str(ROOT / "scripts" / "run.sh"), "--steps", str(STEPS), "--out", str(out),
          "--no-progress", "--set", f"state_file={learner}"])
    _run([sys.executable, str(ROOT / "scripts" / "run_experiment.py"), "--controller", "pi", "--steps",
          str(STEPS), "--out", str(out), "--no-progress", "--no-summary",
          "--set", "baseline.setpoint=10.0"])
    runs = {"main": out / "tunnel_kernel_ac_main", "pi": out / "tunnel_pi", "learner": learner}
    assert learner.is_file() and all((runs[k] / "episode_000").is_dir() for k in ("main", "pi"))
    return runs
