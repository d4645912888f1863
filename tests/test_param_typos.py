"""A parameter a node does not take is refused at start, naming the node, the key and the
nearest name it does take (rclpy alone would drop it and run with the default)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ros_helpers import new_domain_id, require_ros, ros2_command, ros_env

pytestmark = pytest.mark.ros

require_ros()

ROOT = Path(__file__).resolve().parents[1]
PURE = ("kac_controller", "tunnel_sim", "crawler_sim", "gym_sim", "kac_ros_common", "kac_tools")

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
    from kac_ros_common.schema import node_parameters
    known = factory.all_parameter_names() | {"use_sim_time"}
    files = sorted((ROOT / "src" / "kac_controller" / "config").glob("*.yaml"))
    assert len(files) >= 4
    for path in files:
        unknown = sorted(set(node_parameters(path, "kac_agent")) - known)
        assert not unknown, f"{path.name}: {unknown}"


@pytest.mark.parametrize("name", ["tunnel.yaml", "crawler.yaml"])
def test_the_paper_setting_files_hold_the_codes_defaults_key_by_key(name):
    """config/tunnel.yaml and crawler.yaml document the paper's settings; the code's defaults
    are those settings, so every value in them equals the declared default of its task (one
    source of defaults: the file cannot drift from the code)."""
    from ros_helpers import ROOT
    from kac_controller import factory
    from kac_ros_common.schema import node_parameters
    values = node_parameters(ROOT / "src" / "kac_controller" / "config" / name, "kac_agent")
    task = values.pop("task")
    specs = {s.name: s for s in factory.SELECTORS + tuple(factory.node_specs(task))}
    for kind in factory.CONTROLLERS:
        if kind in factory.controllers_for(task):
            specs.update({s.name: s for s in factory.parameter_specs(kind, task)})
    assert len(values) >= 10
    for key, value in values.items():
        assert specs[key].coerce(value) == specs[key].default, \
            f"{name}: {key} = {value!r}, the code's default is {specs[key].default!r}"


def test_a_controller_that_cannot_run_on_the_task_is_refused_at_start():
    """The PI acts on tunnel CO: with task crawler the agent exits 1 at start, naming both,
    instead of building and failing at the first step."""
    result = subprocess.run(ros2_command() + ["run", "kac_controller", "agent", "--ros-args",
                                              "-p", "controller:=pi", "-p", "task:=crawler"],
                            env=ros_env(new_domain_id()), capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "controller = 'pi' runs on task 'tunnel' only" in result.stderr


def test_in_process_paths_refuse_names_they_would_drop():
    """The tuning cases and an episode run with a controller built elsewhere refuse a name
    they would otherwise drop, as the node refuses it from its file."""
    from kac_controller import factory
    from kac_tools.experiments import tuning
    from kac_tools.runs.inprocess import run_episode
    with pytest.raises(ValueError, match=r"'critic.widow' \(did you mean 'critic.window'\?\)"):
        tuning.case("typo", "kernel_ac_main", over={"critic.widow": 40})
    # a real name of another controller would not reach this one: refused too
    with pytest.raises(ValueError, match=r"case 'dqn window' \(controller 'dqn'\): unknown "
                                         r"parameter 'critic.window'"):
        tuning.case("dqn window", "dqn", over={"critic.window": 40})
    assert tuning.case("ok", "kernel_ac_main", over={"critic.window": 40})[
        "values"]["critic.window"] == 40
    ctl = factory.make_controller("pi", "tunnel", {}, seed=1)
    with pytest.raises(ValueError, match="only profile.* values apply, not critic.window"):
        run_episode("tunnel", "pi", 2, seed=1, values={"critic.window": 40}, controller=ctl)
    assert len(run_episode("tunnel", "pi", 2, seed=1, values={"profile.co_ref": 25.0},
                           controller=ctl)["step"]) == 3


@pytest.mark.parametrize("script, argv, message", [
    ("run_experiment", ["--steps", "3", "--set", "critic.widow=3"],
     "'critic.widow' (did you mean 'critic.window'?)"),
    ("run_experiment", ["--steps", "3", "--plant-set", "traffic_mod=x"],
     "--plant-set (tunnel plant node): unknown parameter 'traffic_mod' (did you mean 'traffic_mode'?)"),
    ("run_experiment", ["--task", "crawler", "--steps", "3", "--plant-set", "republish_period=-1"],
     "parameter 'republish_period' = -1.0 is out of range"),
    ("experiment_tunnel", ["--cases", "controller3_main", "--set", "critic.widow=3"],
     "case controller3_main: controller 'kernel_ac_main' on 'tunnel': unknown parameter "
     "'critic.widow' (did you mean 'critic.window'?)"),
    ("experiment_crawler", ["--methods", "main", "--set", "critic.widow=3"],
     "unknown parameter 'critic.widow' (did you mean 'critic.window'?)"),
])
def test_scripts_refuse_a_typo_before_starting_anything(script, argv, message, tmp_path):
    """Every script's --set / --plant-set is checked against the declarations before a node
    or a trial starts (nothing is written to --out). The script runs as a program in a child
    process whose subprocess.Popen fails the run, so a started process would show."""
    started = "a process was started"
    driver = ("import runpy, subprocess, sys\n"
              "def _refuse(*a, **k):\n"
              f"    raise SystemExit({started!r} + ': ' + repr(a))\n"
              "subprocess.Popen = _refuse\n"
              "sys.argv = sys.argv[1:]\n"
              "runpy.run_path(sys.argv[0], run_name='__main__')\n")
    paths = [str(ROOT / "src" / pkg) for pkg in PURE]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(paths + [os.environ.get("PYTHONPATH", "")]))
    result = subprocess.run([sys.executable, "-c", driver, str(ROOT / "scripts" / f"{script}.py"),
                             *argv, "--out", str(tmp_path / "out")], env=env,
                            capture_output=True, text=True, timeout=120)
    text = result.stdout + result.stderr
    assert result.returncode not in (0, None) and message in text, text
    assert started not in text, text
    assert not any((tmp_path / "out").rglob("*.mcap"))
