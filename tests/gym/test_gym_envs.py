"""Gymnasium environments in-process (kac_tools.gym.gym_envs): the API contract (Gymnasium's own
checker), and trajectories and rewards identical to the system's in-process control loop
(kac_tools.runs.inprocess.run_episode, the ROS run's twin) for the same seed and actions."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import kac_tools.gym.gym_envs  # noqa: F401 - registers the ids
from kac_controller.interface import Action, StepInfo
from kac_tools.runs.inprocess import run_episode


class Replay:
    """A controller that plays a given action sequence (indices into the env's action space)."""

    name = "replay"

    def __init__(self, task, actions):
        self.task, self.actions, self.t = task, list(actions), 0
        self.seen = []      # the observation vectors the loop showed it

    def reset(self, seed=None):
        self.t = 0

    def act(self, obs):
        self.seen.append(np.asarray(obs.state, dtype=float))
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        if self.task == "tunnel":
            applied = np.array([float(a)])
        else:
            from crawler_sim.plant import ACTIONS
            applied = np.array(ACTIONS[a], dtype=float)
        return Action(applied=applied, sample=np.array([float(a)]))

    def observe(self, reward, obs):
        return StepInfo(learning=True)


def _env_rollout(env_id, seed, actions, **kw):
    env = gym.make(env_id, **kw)
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], [info]
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        assert not terminated
        observations.append(obs)
        rewards.append(r)
        infos.append(info)
    env.close()
    return np.array(observations), np.array(rewards), infos


@pytest.mark.parametrize("env_id,kw", [("kac/Tunnel-v0", {}),
                                       ("kac/Tunnel-v0", {"traffic_mode": "realistic"}),
                                       ("kac/Crawler-v0", {})])
def test_passes_gymnasium_env_checker(env_id, kw):
    check_env(gym.make(env_id, **kw).unwrapped, skip_render_check=True)


def test_registered_episode_lengths():
    assert gym.spec("kac/Tunnel-v0").max_episode_steps == 5000
    assert gym.spec("kac/TunnelRos-v0").max_episode_steps == 5000
    env = gym.make("kac/Tunnel-v0")
    env.reset(seed=1)
    truncated, n = False, 0
    while not truncated:
        _, _, _, truncated, _ = env.step(15)
        n += 1
    assert n == 5000


@pytest.mark.parametrize("task,traffic", [("tunnel", "smooth"), ("tunnel", "realistic"),
                                          ("crawler", None)])
@pytest.mark.parametrize("kind", ["fixed", "random"])
def test_same_trajectory_and_rewards_as_run_episode(task, traffic, kind):
    steps, seed = 300, 7
    env_id = "kac/Tunnel-v0" if task == "tunnel" else "kac/Crawler-v0"
    n_actions = gym.make(env_id).action_space.n
    rng = np.random.default_rng(11)
    actions = ([n_actions // 2] * steps if kind == "fixed"
               else rng.integers(0, n_actions, size=steps).tolist())
    kw = {"traffic_mode": traffic} if traffic else {}
    obs, rewards, infos = _env_rollout(env_id, seed, actions, **kw)

    plant_config = None
    if traffic:
        from tunnel_sim.config import TunnelConfig
        plant_config = TunnelConfig(traffic_mode=traffic)
    replay = Replay(task, actions)
    ep = run_episode(task, "fixed", steps, seed=seed, plant_config=plant_config, controller=replay)
    assert np.array_equal(obs, np.array(replay.seen)), "observations differ from the loop's"
    assert np.array_equal(rewards, ep["reward"][1:]), "rewards differ from the control loop's"
    if task == "tunnel":
        assert np.array_equal([i["co_peak_ppm"] for i in infos], ep["co_peak"])
        assert np.array_equal(ep["fans_commanded"][1:], actions)    # the replay drove the loop
    else:
        assert np.array_equal([i["body_position_m"] for i in infos], ep["body_position"])


def test_seeds_reproduce_and_differ():
    a = _env_rollout("kac/Tunnel-v0", 3, [20] * 50, traffic_mode="realistic")[0]
    b = _env_rollout("kac/Tunnel-v0", 3, [20] * 50, traffic_mode="realistic")[0]
    c = _env_rollout("kac/Tunnel-v0", 4, [20] * 50, traffic_mode="realistic")[0]
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_unknown_plant_setting_and_bad_action_refused():
    with pytest.raises(ValueError, match="trafic_mode.*traffic_mode"):
        gym.make("kac/Tunnel-v0", trafic_mode="realistic")
    env = gym.make("kac/Tunnel-v0").unwrapped
    env.reset(seed=1)
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step(33)
