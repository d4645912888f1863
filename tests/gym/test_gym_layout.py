"""The two Gymnasium env modules share their task plumbing through kac_tools.gym_common and do
not import each other (the ROS env's module is named only in the registry's entry point, so
rclpy is imported by ``gym.make`` of a ROS id alone)."""
import ast
from pathlib import Path

import gymnasium as gym

SRC = Path(__file__).resolve().parents[2] / "src" / "kac_tools" / "kac_tools"


def _imports(name):
    tree = ast.parse((SRC / f"{name}.py").read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_gym_envs_and_gym_ros_do_not_import_each_other():
    assert "kac_tools.gym_ros" not in _imports("gym_envs")
    assert "kac_tools.gym_envs" not in _imports("gym_ros")
    assert "kac_tools.gym_common" in _imports("gym_envs") & _imports("gym_ros")


def test_each_id_names_its_own_module():
    import kac_tools.gym_envs  # noqa: F401 - registers the ids
    assert gym.spec("kac/TunnelRos-v0").entry_point == "kac_tools.gym_ros:RosPlantEnv"
    assert gym.spec("kac/Crawler-v0").entry_point == "kac_tools.gym_envs:PlantEnv"
