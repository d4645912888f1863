"""The gym_sim tests: the plant's core from src/gym_sim (no ROS build needed for the core tests)
and this directory's test environments (``gym_sim_test_envs``) importable."""
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for path in (HERE.parents[1] / "src" / "gym_sim", HERE):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
