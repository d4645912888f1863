"""scripts/replay_agent.py: a recorded episode's states played into an agent in evaluation mode,
its decisions recorded and compared with the commands sent. Two independent truths: a PI run
replayed into PI gives back every command it sent (PI is deterministic and its integrator sees
the same states in the same order), and the kernel actor-critic restored from the run's saved
learner, learning and exploration off, decides exactly what the same learner decides in this
process on the same states."""
import json
import subprocess
import sys

import numpy as np

import pytest

from ros_helpers import ROOT, new_domain_id, require_ros, ros_env

pytestmark = pytest.mark.ros

require_ros()

from kac_tools.reports import analysis  # noqa: E402
from kac_tools.bags.bag import iter_bag, read_metadata  # noqa: E402

STEPS = 40   # the recorded runs' episode length (tests/tools/conftest.py)


def replay(bag, out, *args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "replay_agent.py"), str(bag),
                           "--out", str(out), "--rate", "40",
                           *args], env=ros_env(new_domain_id(), MPLBACKEND="Agg"),
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_a_pi_run_replayed_into_pi_gives_back_every_command(recorded_runs, tmp_path):
    bag = recorded_runs["pi"] / "episode_000"
    r = replay(bag, tmp_path / "replay")
    assert r.returncode == 0, r.stdout + r.stderr
    result = json.loads((tmp_path / "replay" / "comparison.json").read_text())
    assert result["steps_sent"] == result["steps_compared"] == STEPS + 1 and not result["missing"]
    assert result["identical"] == 1.0, result
    sent = analysis.commands_by_step(bag)
    assert len({c for c in sent.values()}) > 2       # the commands moved: not a trivial match
    assert "identical commands: 100.0%" in r.stdout
    assert (tmp_path / "replay" / "replay_commands.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_the_restored_learner_in_evaluation_mode_decides_as_in_process(recorded_runs, tmp_path):
    from kac_controller import factory
    from kac_controller.checks import restore_learner

    bag = recorded_runs["main"] / "episode_000"
    r = replay(bag, tmp_path / "replay")
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"learner from {recorded_runs['learner']}" in r.stdout
    decisions = analysis.commands_by_step(tmp_path / "replay" / "decisions")
    assert sorted(decisions) == list(range(STEPS + 1))
    statuses = [m.message for m in iter_bag(tmp_path / "replay" / "decisions", topics=["/agent/status"])]
    assert len(statuses) == STEPS + 1 and not any(s.learning for s in statuses)
    # the same learner, here: the run's effective parameters, its saved state, no learning, mean action
    meta = read_metadata(bag)["rosbag2_bagfile_information"]["custom_data"]
    values = json.loads(meta["effective_params"])
    profile = factory.make_profile("tunnel", values)
    controller = factory.make_controller("kernel_ac_main", "tunnel", values, seed=1, profile=profile)
    restore_learner(controller, str(recorded_runs["learner"]))
    controller.learning, controller.explore = False, False
    theta = np.array(controller.theta_, copy=True)
    states = {}
    for m in iter_bag(bag, topics=["/tunnel/state"]):
        states.setdefault(int(m.message.step), m.message)
    expected = {}
    for t in sorted(states):
        obs, reward = profile.observe(states[t])
        if t > 0:
            controller.observe(reward, obs)
        expected[t] = (float(profile.command(controller.act(obs))),)
    assert np.array_equal(controller.theta_, theta)            # nothing learned
    assert decisions == expected
