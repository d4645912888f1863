"""Every command README.md shows exists as written: each `python scripts/X.py` answers
`--help`, each `bash scripts/X.sh` is there, and each `ros2 run PACKAGE EXECUTABLE` names an
executable the built workspace lists (`ros2 pkg executables`)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ros_helpers import ROOT, new_domain_id, ros2_command, ros_env

README = (ROOT / "README.md").read_text()
# run.sh passes its arguments to run_experiment.py (`bash scripts/run.sh --help`)
SCRIPTS = sorted(set(re.findall(r"python (scripts/\w+\.py)", README)) | {"scripts/run_experiment.py"})
SHELL = sorted(set(re.findall(r"bash (scripts/\w+\.sh)", README)))
RUNS = sorted(set(re.findall(r"ros2 run (\w+) (\w+)", README)))


def test_the_readme_shows_the_commands_this_test_reads():
    assert len(SCRIPTS) >= 8 and len(RUNS) >= 6 and "scripts/run.sh" in SHELL


@pytest.mark.parametrize("script", SHELL)
def test_each_shell_command_exists(script):
    assert (ROOT / script).is_file()


@pytest.mark.ros
@pytest.mark.parametrize("script", SCRIPTS)
def test_each_python_script_answers_help(script):
    done = subprocess.run([sys.executable, str(ROOT / script), "--help"], capture_output=True,
                          text=True, timeout=120, env=ros_env(new_domain_id()), cwd=ROOT)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "usage:" in done.stdout


@pytest.mark.ros
def test_each_ros2_run_names_an_executable_of_the_workspace():
    listed = subprocess.run(ros2_command() + ["pkg", "executables"], capture_output=True,
                            text=True, timeout=60, env=ros_env(new_domain_id()))
    assert listed.returncode == 0, listed.stderr
    have = {tuple(line.split()[:2]) for line in listed.stdout.splitlines() if line.strip()}
    missing = [f"{p} {e}" for p, e in RUNS if (p, e) not in have]
    assert missing == [], f"README runs executables the workspace does not have: {missing}"
    assert Path(ROOT / "scripts" / "bin" / "ros2").is_file()
