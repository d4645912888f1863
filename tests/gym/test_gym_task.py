"""The kernel actor-critic on the gym task (any Gymnasium environment hosted by gym_sim):
in-process runs learn across environment episodes, the ROS run is the in-process run step
for step, its bag is read by rosbags and analysed into environment-episode returns, and bad
input is refused in one line before anything starts."""
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from kac_tools.reports import analysis
from kac_tools.runs.inprocess import run_episode
from kac_tools.reports.task_metrics import env_episodes

from ros_helpers import ROOT, new_domain_id, ros2_command, ros_env

CARTPOLE = {"profile.env_id": "CartPole-v1",
            "profile.obs_low": [-2.4, -2.0, -0.2095, -3.0],
            "profile.obs_high": [2.4, 2.0, 0.2095, 3.0]}


def test_in_process_cartpole_spans_many_env_episodes_with_the_gymnasium_episode_lengths():
    """The plant's environment episodes are Gymnasium's: replaying the actions the learner
    sent into gymnasium.make('CartPole-v1'), reset with the plant's seed stream, gives the
    same rewards, terminations and returns."""
    from gym_sim.plant import env_seed
    ep = run_episode("gym", "kernel_ac_alternative", 400, seed=5, values=CARTPOLE)
    ended = np.flatnonzero(ep["env_terminated"] > 0)
    assert len(ended) >= 5
    # the learner never learned a transition into an episode's first state (reward NaN there)
    starts = np.flatnonzero(ep["env_step"] == 0)
    assert np.all(np.isnan(ep["reward"][starts[1:]]))
    assert np.all(np.isfinite(ep["reward"][1:][ep["env_step"][1:] > 0]))
    env = gym.make("CartPole-v1")
    returns, j, t = [], 0, 0
    env.reset(seed=env_seed(5, 0))
    total = 0.0
    for t in range(400):
        if ep["env_step"][t] == 0 and t > 0:
            j += 1
            env.reset(seed=env_seed(5, j))
            total = 0.0
        if ep["env_terminated"][t] > 0:          # the command answering it resets the env
            returns.append(total)
            continue
        _, r, terminated, _, _ = env.step(int(ep["action_applied"][t]))
        total += r
        assert r == ep["env_reward"][t + 1] and terminated == bool(ep["env_terminated"][t + 1])
    want, _, _ = env_episodes(ep)
    np.testing.assert_array_equal(np.array(returns[:len(want)]), want[:len(returns)])
    # the critic kept its window across the boundaries (it bridges, it does not restart)
    learned = np.flatnonzero(ep["env_step"] > 0)
    assert np.min(ep["window_fill"][learned[learned > ended[2]]]) == 60


def test_a_continuous_env_gets_a_bounded_gaussian_and_its_commands_stay_in_the_box():
    ep = run_episode("gym", "kernel_ac_main", 450, seed=2,
                     values={"profile.env_id": "Pendulum-v1"})
    assert np.all(ep["env_truncated"][np.flatnonzero(ep["env_step"] == 200)] > 0)
    assert np.all(np.abs(ep["action_applied"][:-1]) <= 1.0)   # normalised units, the Box is +-2
    m = analysis.gym_metrics(ep)
    assert m["env_episodes"] == 2 and m["length_mean"] == 200


def _run_cli(*args):
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "run_experiment.py"),
                           "--task", "gym", *args], capture_output=True, text=True, timeout=120,
                          # refused before any node starts: no ROS domain is taken
                          env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))


@pytest.mark.ros        # runs scripts/run_experiment.py: needs the sourced workspace
def test_an_unknown_env_id_and_a_typo_are_refused_in_one_line_before_anything_starts():
    bad = _run_cli("--set", "env_id=CartPol-v1", "--steps", "10")
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "CartPole-v1" in bad.stderr.splitlines()[-1]
    typo = _run_cli("--set", "profile.env_idd=Pendulum-v1", "--steps", "10")
    assert typo.returncode == 2 and "profile.env_id" in typo.stderr.splitlines()[-1]
    clash = _run_cli("--set", "profile.env_id=Pendulum-v1", "--plant-set", "env_id=Acrobot-v1")
    assert clash.returncode == 2 and "Acrobot-v1" in clash.stderr and "Pendulum-v1" in clash.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_a_ros_run_is_the_in_process_run_step_for_step_and_is_analysed(tmp_path):
    from kac_tools.runs.inprocess import params_file_values
    from kac_tools.runs.orchestrate import RunSpec, run
    steps, seed = 300, 4
    shipped = ROOT / "src" / "kac_controller" / "config" / "gym_cartpole.yaml"
    spec = RunSpec(task="gym", controller="kernel_ac_main", episodes=1, steps=steps, seed=seed,
                   out_dir=tmp_path / "run", domain_id=new_domain_id(),
                   agent_params_file=shipped, command_timeout_s=RunSpec.step_timeout_s)
    bag = run(spec, progress=False)[0]
    ros = analysis.load_episode(bag, with_profiles=False)
    values = {k: v for k, v in params_file_values(shipped).items()
              if k not in ("task", "controller")}
    local = run_episode("gym", "kernel_ac_main", steps, seed=seed, values=values, episode=1)
    for key in ("env_reward", "env_step", "env_return", "env_terminated", "td_error", "value",
                "action_sample", "action_applied", "reward"):
        np.testing.assert_array_equal(ros[key], local[key], err_msg=key)
    # an independent reader sees the same states
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as rb:
        conns = [c for c in rb.connections if c.topic == "/gym/state"]
        by_step = {}
        for c, _, raw in rb.messages(connections=conns):
            m = rb.deserialize(raw, c.msgtype)
            by_step.setdefault(m.step, m)
    assert sorted(by_step) == list(range(steps + 1))
    assert [by_step[s].env_return for s in range(steps + 1)] == list(ros["env_return"])
    out = tmp_path / "analysis"
    done = subprocess.run(ros2_command() + ["run", "kac_tools", "analyze", str(bag), "--out",
                                            str(out)], env=ros_env(new_domain_id(), MPLBACKEND="Agg"),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    m = analysis.gym_metrics(ros)
    assert "## Gym" in done.stdout and f"| {m['env_episodes']:.0f} | {m['return_mean']:.1f} |" \
        in done.stdout
    assert (out / "gym_returns.png").stat().st_size > 0


@pytest.mark.ros
@pytest.mark.slow
def test_an_env_raising_inside_step_fails_the_run_naming_it_and_the_bag_is_readable(
        tmp_path, monkeypatch):
    """The plant logs the env, the step and the exception in one line and exits 1; the run
    fails naming the plant and that line; the bag is closed and holds the steps before."""
    import warnings

    from kac_tools.runs.orchestrate import RunFailed, RunSpec, run
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [str(ROOT / "tests" / "gym_sim"), os.environ.get("PYTHONPATH", "")]))
    env_id = "gym_sim_test_envs:GymSimRaising-v0"
    spec = RunSpec(task="gym", controller="kernel_ac_main", episodes=1, steps=200, seed=1,
                   out_dir=tmp_path / "run", domain_id=new_domain_id(),
                   agent_params={"profile.env_id": env_id,
                                 "profile.env_kwargs": '{"raise_at": 40}'})
    with pytest.raises(RunFailed) as failed:
        run(spec, progress=False)
    text = str(failed.value)
    assert "plant exited with code 1" in text, text
    assert "GymSimRaising-v0" in text and "boom at env step 40" in text, text
    assert "Traceback" not in text
    bag = tmp_path / "run" / "episode_000"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ep = analysis.load_episode(bag, with_profiles=False)
    assert list(ep["step"]) == list(range(40))          # every state before the failure
    assert ep["partial"]
