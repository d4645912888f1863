"""The two Gymnasium env modules share their task plumbing through kac_tools.gym.gym_common and do
not import each other (the ROS env's module is named only in the registry's entry point, so
rclpy is imported by ``gym.make`` of a ROS id alone)."""
import ast
import importlib.util
from pathlib import Path

import gymnasium as gym


def _imports(module):
    """Every module ``module``'s source imports (``from a import b`` counts a and a.b)."""
    tree = ast.parse(Path(importlib.util.find_spec(module).origin).read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_gym_envs_and_gym_ros_do_not_import_each_other():
    envs, ros = _imports("kac_tools.gym.gym_envs"), _imports("kac_tools.gym.gym_ros")
    assert "kac_tools.gym.gym_ros" not in envs
    assert "kac_tools.gym.gym_envs" not in ros
    assert "kac_tools.gym.gym_common" in envs & ros


def test_each_id_names_its_own_module():
    import kac_tools.gym.gym_envs  # noqa: F401 - registers the ids
    assert gym.spec("kac/TunnelRos-v0").entry_point == "kac_tools.gym.gym_ros:RosPlantEnv"
    assert gym.spec("kac/Crawler-v0").entry_point == "kac_tools.gym.gym_envs:PlantEnv"
