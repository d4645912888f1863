"""Test-wide setup.

The pure cores (kac_controller, tunnel_sim, crawler_sim) and kac_ros_common are imported straight from src/ so
their unit tests need no ROS build. Tests that start ROS nodes use the built workspace
(ros2_ws/install) through the helpers in tests/ros_helpers.py.
"""
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE = ("kac_controller", "tunnel_sim", "crawler_sim", "kac_ros_common", "kac_tools")
# scripts/: the sweep tests call the experiment scripts' trial functions directly
for path in [ROOT / "src" / pkg for pkg in PURE] + [ROOT / "scripts"]:
    path = str(path)
    if path not in sys.path:
        sys.path.insert(0, path)

# DDS must never leave this machine: discovery stays on localhost.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture(autouse=True)
def _clean_up_after_nodes():
    """After each test: the Fast DDS shared-memory files its processes left (by pid), and the
    ROS domains it held."""
    from ros_helpers import dds_files, release_domains
    dds_files.start()
    yield
    dds_files.clean()
    release_domains()
