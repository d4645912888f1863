"""The task registry (kac_tools.tasks): every task declared once, nothing else switching on a
task's name, and the plant-agent couplings applied on every path."""
import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from kac_controller import factory
from kac_ros_common.topics import PLANTS
from kac_tools import tasks
from kac_tools.runs.inprocess import run_episode

ROOT = Path(__file__).resolve().parents[1]
# where a task's name may be compared: the declarations themselves
REGISTRY = {"src/kac_tools/kac_tools/tasks.py", "src/kac_controller/kac_controller/profiles.py"}


def _names_compared(tree: ast.AST, names: set[str]) -> list[int]:
    """Lines of comparisons (==, !=, in, not in) against a task name or a collection of them."""
    def is_name(node) -> bool:
        if isinstance(node, ast.Constant):
            return node.value in names
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return any(is_name(e) for e in node.elts)
        return False
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare) and any(
                isinstance(op, (ast.Eq, ast.NotEq, ast.In, ast.NotIn)) for op in node.ops):
            if is_name(node.left) or any(is_name(c) for c in node.comparators):
                lines.append(node.lineno)
        if isinstance(node, ast.For) and is_name(node.iter) and isinstance(node.iter, ast.Tuple):
            lines.append(node.lineno)    # for task in ("tunnel", "crawler"): a switch by list
    return sorted(lines)


def test_no_task_name_is_compared_outside_the_registry():
    names = set(tasks.TASKS)
    found = []
    files = sorted(ROOT.glob("src/**/*.py")) + sorted(ROOT.glob("scripts/*.py"))
    assert len(files) > 50
    for path in files:
        rel = path.relative_to(ROOT).as_posix()
        if rel in REGISTRY or path.name == "spec.py":
            continue
        found += [f"{rel}:{line}" for line in _names_compared(ast.parse(path.read_text()), names)]
    assert found == [], f"task names compared outside the registry: {found}"


def test_the_check_itself_finds_a_comparison():
    code = "if task == 'tunnel':\n    pass\nok = kind in ('crawler', 'gym')\nfor t in ('gym',): pass\n"
    assert _names_compared(ast.parse(code), set(tasks.TASKS)) == [1, 3, 4]


def _msg_fields(type_name: str) -> set[str]:
    package, _, name = type_name.split("/")
    text = (ROOT / "src" / package / "msg" / f"{name}.msg").read_text()
    return {line.split()[1] for line in text.splitlines()
            if line.strip() and not line.lstrip().startswith("#")}


@pytest.mark.parametrize("name", sorted(tasks.TASKS))
def test_each_task_joins_a_plant_and_a_profile_that_speak_the_same_messages(name):
    task = tasks.TASKS[name]
    if name == "gym":
        pytest.importorskip("gym_sim.spec", reason="the gym plant package")
    plant = task.plant
    assert plant.topics == PLANTS[name]                       # one ROS interface
    profile = task.profile
    assert profile.name == name
    # the field the agent fills is in the command message the plant parses
    assert profile.command_field in _msg_fields(plant.topics.command_type)
    assert {"episode", "step"} <= _msg_fields(plant.topics.state_type)
    for c in task.couplings:
        assert c.plant in {f.name for f in dataclasses.fields(plant.config_class)}
        assert c.agent in {s.name for s in factory.parameter_specs(
            factory.controllers_for(name)[0], name)}
    assert set(factory.controllers_for(name)) <= set(factory.CONTROLLERS)


def test_plant_config_refuses_a_typo_with_the_nearest_name_and_checks_ranges():
    with pytest.raises(ValueError, match="trafic_mode.*traffic_mode"):
        tasks.plant_config("tunnel", {"trafic_mode": "smooth"})
    with pytest.raises(ValueError, match="fans_installed"):
        tasks.plant_config("tunnel", {"fans_installed": -3})
    assert tasks.plant_config("tunnel", {"fans_installed": 20.0}).fans_installed == 20


@pytest.mark.parametrize("kind", ["pi", "kernel_ac_main"])
def test_a_20_fan_plant_bounds_the_agent_at_20_fans_in_process(kind):
    """The agent's action bound follows the plant's fans_installed: no command above 20 is
    ever sent, and what the plant ran is what was commanded (nothing clipped behind the
    learner's back)."""
    config = tasks.plant_config("tunnel", {"fans_installed": 20})
    ep = run_episode("tunnel", kind, 600, seed=3, plant_config=config)
    applied = ep["action_applied"][:-1]
    assert np.nanmax(applied) <= 20
    np.testing.assert_array_equal(ep["fans_commanded"][1:], applied)
    assert ep["controller"] is not None


def test_an_explicit_disagreement_between_plant_and_agent_is_refused_naming_both():
    config = tasks.plant_config("tunnel", {"fans_installed": 20})
    with pytest.raises(ValueError, match=r"fans_installed = 20.*jet_fans_installed = 32"):
        run_episode("tunnel", "pi", 10, seed=1, plant_config=config,
                    values={"profile.jet_fans_installed": 32})
    agreed = tasks.couple("tunnel", {"fans_installed": 20}, {"profile.jet_fans_installed": "20"})
    assert agreed["profile.jet_fans_installed"] == 20


def test_the_tunnel_agent_rejects_states_of_a_plant_with_other_fans():
    """A hand-wired ROS graph has no orchestrator to couple: the profile refuses a state whose
    plant reports another fan count than the agent's bound, naming both."""
    from kac_controller.profiles import InvalidState
    from kac_tools.runs.inprocess import blank_message
    plant = tasks.get("tunnel").plant(tasks.plant_config("tunnel", {"fans_installed": 20}), 1)
    msg = plant.fill_state(blank_message(), plant.reset(1), episode=1, stamp_ns=0,
                           frame_id="tunnel", fail_safe=False, commands_rejected=0)
    with pytest.raises(InvalidState, match="jet_fans_installed = 20.*= 32"):
        factory.make_profile("tunnel").observe(msg)
