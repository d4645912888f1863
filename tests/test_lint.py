"""The lint guard: ruff (pinned in requirements/python.txt, rules in ruff.toml: syntax errors
and pyflakes) finds nothing in src/, scripts/ and tests/."""
import shutil
import subprocess
import sys
from pathlib import Path

from ros_helpers import ROOT


def test_ruff_finds_nothing():
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    done = subprocess.run([ruff, "check", "--output-format", "concise", "."], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
