"""Test-wide setup.

The pure cores (kac_controller, tunnel_sim, crawler_sim) and kac_ros_common are imported straight from src/ so
their unit tests need no ROS build. Tests that start ROS nodes use the built workspace
(ros2_ws/install) through the helpers in tests/ros_helpers.py.
"""
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PURE = ("kac_controller", "tunnel_sim", "crawler_sim", "kac_ros_common")
for path in [ROOT / "src" / pkg for pkg in PURE] + [ROOT / "scripts"]:
    path = str(path)
    if path not in sys.path:
        sys.path.insert(0, path)

# DDS must never leave this machine (../shared/notes/ros2_on_pypi.md).
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
