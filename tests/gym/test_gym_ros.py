"""The Gymnasium API over the real plant nodes (kac_tools.gym.gym_ros): lockstep over DDS gives
the in-process env's trajectory for the same seed and actions, the bag it records holds every
step once, and a dead plant raises a clear error instead of hanging."""
import os
import signal

import gymnasium as gym
import numpy as np
import pytest

from ros_helpers import new_domain_id, require_ros

pytestmark = pytest.mark.ros

require_ros()

import kac_tools.gym.gym_envs  # noqa: E402,F401 - registers the ids
from kac_tools.gym.gym_ros import PlantGone  # noqa: E402


def _random_actions(n_actions, steps, seed):
    return np.random.default_rng(seed).integers(0, n_actions, size=steps).tolist()


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out_obs, rewards, times = [obs], [], [info.get("sim_time_s")]
    for a in actions:
        obs, r, terminated, truncated, info = env.step(a)
        out_obs.append(obs)
        rewards.append(r)
        times.append(info.get("sim_time_s"))
    return np.array(out_obs), np.array(rewards), times


@pytest.mark.parametrize("task,env_id,kw", [
    ("tunnel", "kac/TunnelRos-v0", {"traffic_mode": "realistic"}),
    ("crawler", "kac/CrawlerRos-v0", {})])
def test_random_agent_over_ros_matches_in_process_and_records_every_step(tmp_path, task, env_id, kw):
    steps, seeds = 120, (5, 6)
    env = gym.make(env_id, domain_id=new_domain_id(), record_dir=tmp_path / "bags", **kw)
    local = gym.make(env_id.replace("Ros", ""), **kw)
    try:
        for episode, seed in enumerate(seeds):       # two episodes: reset through the service
            actions = _random_actions(env.action_space.n, steps, seed)
            obs, rewards, times = _rollout(env, seed, actions)
            want_obs, want_rewards, _ = _rollout(local, seed, actions)
            assert np.array_equal(obs, want_obs), f"episode {episode}: observations differ"
            assert np.array_equal(rewards, want_rewards), f"episode {episode}: rewards differ"
            assert np.allclose(np.diff(times), 1.0), "sim time: one second per step"
    finally:
        env.close()
    from kac_tools.bags.bag import iter_bag
    bags = sorted((tmp_path / "bags").glob("episode_*"))
    assert [b.name for b in bags] == ["episode_000", "episode_001"]
    state_topic = "/tunnel/state" if task == "tunnel" else "/crawler/state"
    command_topic = "/tunnel/jet_fan_command" if task == "tunnel" else "/crawler/motor_command"
    for bag, seed in zip(bags, seeds):
        by_topic = {}
        for m in iter_bag(bag):
            by_topic.setdefault(m.topic, []).append(m.message)
        assert [s.step for s in by_topic[state_topic]] == list(range(steps + 1))
        assert [c.step for c in by_topic[command_topic]] == list(range(steps))
        actions = _random_actions(env.action_space.n, steps, seed)
        if task == "tunnel":
            assert [c.fan_count for c in by_topic[command_topic]] == actions
        else:
            from crawler_sim.plant import ACTIONS
            assert [tuple(c.direction) for c in by_topic[command_topic]] == [tuple(ACTIONS[a]) for a in actions]


def test_dead_plant_raises_instead_of_hanging(tmp_path):
    env = gym.make("kac/TunnelRos-v0", domain_id=new_domain_id(), log_dir=tmp_path,
                   step_timeout_s=60)
    try:
        env.reset(seed=1)
        env.step(10)
        os.killpg(env.unwrapped._plant.proc.pid, signal.SIGKILL)
        with pytest.raises(PlantGone, match="plant"):
            for _ in range(1000):   # the error comes at the first step after the death
                env.step(10)
    finally:
        env.close()


def test_a_repeated_reset_request_does_not_reset_twice(tmp_path):
    """A caller that got no answer in time sends the reset again; the plant answers the repeat
    (same seed, still at step 0) without a second reset, and the episode goes on unchanged."""
    from kac_msgs.srv import ResetEpisode
    env = gym.make("kac/TunnelRos-v0", domain_id=new_domain_id(), log_dir=tmp_path)
    local = gym.make("kac/Tunnel-v0")
    try:
        env.reset(seed=5)
        inner = env.unwrapped
        first_episode = inner._episode
        future = inner._reset_client.call_async(ResetEpisode.Request(seed=5))
        inner._wait(future.done, 60, "the repeated reset's answer")
        reply = future.result()
        assert reply.success and reply.episode == first_episode, reply.message
        assert "already started" in reply.message
        local.reset(seed=5)
        for a in (3, 30, 12):
            obs, reward, *_ = env.step(a)
            want_obs, want_reward, *_ = local.step(a)
            assert np.array_equal(obs, want_obs) and reward == want_reward
    finally:
        env.close()
