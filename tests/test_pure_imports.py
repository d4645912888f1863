"""Functional core, thin ROS shell, kept so: every module of the project imports with ROS made
unimportable (rclpy, rcl_interfaces, the message packages), except the ROS shells named here,
and each of those fails for the ROS import, not another reason."""
import subprocess
import sys

from ros_helpers import ROOT

PACKAGES = ("kac_controller", "tunnel_sim", "crawler_sim", "gym_sim", "kac_ros_common",
            "kac_tools")
# the nodes and what only nodes use: they may import rclpy at module level
ROS_SHELLS = {"kac_controller.agent_node", "tunnel_sim.node", "crawler_sim.node",
              "gym_sim.node", "kac_ros_common.lockstep", "kac_ros_common.parameters",
              "kac_ros_common.runtime", "kac_tools.bags.recorder"}
BLOCKED = ("rclpy", "rcl_interfaces", "rosgraph_msgs", "kac_msgs", "std_msgs",
           "builtin_interfaces", "rosidl_runtime_py")

CHECK = f'''
import importlib, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {BLOCKED!r}:
            raise ImportError("ROS is blocked: " + name)
sys.meta_path.insert(0, Block())
sys.path[:0] = [{str(ROOT / "src")!r} + "/" + p for p in {PACKAGES!r}]
for m in sys.argv[1:]:
    try:
        importlib.import_module(m)
        print("ok", m)
    except Exception as exc:
        print("failed", m, type(exc).__name__, str(exc).splitlines()[0] if str(exc) else "")
'''


def _modules() -> list[str]:
    out = []
    for pkg in PACKAGES:
        base = ROOT / "src" / pkg
        for f in sorted((base / pkg).rglob("*.py")):
            name = ".".join(f.relative_to(base).with_suffix("").parts)
            out.append(name[: -len(".__init__")] if name.endswith(".__init__") else name)
    return out


def test_every_pure_module_imports_without_ros():
    modules = _modules()
    assert len(modules) > 60
    done = subprocess.run([sys.executable, "-c", CHECK, *modules], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    results = {line.split()[1]: line for line in done.stdout.splitlines()}
    assert set(results) == set(modules)
    failed = {m: line for m, line in results.items() if line.startswith("failed")}
    assert set(failed) <= ROS_SHELLS, {m: failed[m] for m in set(failed) - ROS_SHELLS}
    assert all("ROS is blocked" in line for line in failed.values()), failed
