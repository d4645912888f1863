"""A parameter a node does not take is refused at start, naming the node, the key and the
nearest name it does take (rclpy alone would drop it and run with the default)."""
import subprocess

import pytest

from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env

require_ros()

CASES = [
    # node, package/executable, parameter file section, the typo, the name it means
    ("kac_agent", ("kac_controller", "agent"), "critic:\n      widow: 40\n", "critic.widow",
     "critic.window"),
    ("tunnel_sim", ("tunnel_sim", "tunnel_sim"), "traffic_mod: realistic\n", "traffic_mod",
     "traffic_mode"),
    ("crawler_sim", ("crawler_sim", "crawler_sim"), "arm_level: 9\n", "arm_level", "arm_levels"),
]


@pytest.mark.parametrize("node,exe,section,typo,meant", CASES, ids=[c[0] for c in CASES])
def test_unknown_parameter_in_file_is_refused_naming_it(tmp_path, node, exe, section, typo, meant):
    params = tmp_path / "params.yaml"
    params.write_text(f"{node}:\n  ros__parameters:\n    {section}")
    result = subprocess.run(ros2_command() + ["run", *exe, "--ros-args", "--params-file", str(params)],
                            env=ros_env(new_domain_id()), capture_output=True, text=True, timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert f"{node}: unknown parameter '{typo}' (did you mean '{meant}'?)" in result.stderr


def test_another_controllers_parameters_in_the_shared_file_are_accepted(tmp_path):
    """config/tunnel.yaml serves every controller: the agent running `fixed` takes the file
    that also holds the kernel actor-critic's critic.* and actor.* (it starts and says so)."""
    from ros_helpers import ROOT, read_until, stop, spawn
    proc = spawn(ros2_command() + ["run", "kac_controller", "agent", "--ros-args", "--params-file",
                                   str(ROOT / "src/kac_controller/config/tunnel.yaml"),
                                   "-p", "controller:=fixed"], new_domain_id())
    try:
        out = read_until(proc, "fixed on tunnel", 120)
        assert "fixed on tunnel" in out, out
    finally:
        stop(proc)


def test_every_shipped_parameter_file_holds_only_parameters_a_node_takes():
    """Each key of every config/*.yaml is a parameter of the agent (of some controller), key
    by key, so none of them is refused at start or silently ignored."""
    from ros_helpers import ROOT
    from kac_controller import factory
    from kac_tools.inprocess import params_file_values
    node_own = {"controller", "task", "seed", "state_topic", "command_topic", "status_topic",
                "state_file", "restore_state", "save_on_shutdown", "executor", "learning",
                "plant_cells", "use_sim_time"}
    known = factory.all_parameter_names() | node_own
    files = sorted((ROOT / "src" / "kac_controller" / "config").glob("*.yaml"))
    assert len(files) >= 4
    for path in files:
        unknown = sorted(set(params_file_values(path)) - known)
        assert not unknown, f"{path.name}: {unknown}"
