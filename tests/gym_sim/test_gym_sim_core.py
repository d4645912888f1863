"""The Gymnasium plant's core (no ROS): gym_sim.plant.GymPlant against Gymnasium's own
trajectories, bit for bit, across env episodes; its spaces, commands, fail-safe action, seed
stream and failures; the adapter and the conversions the node uses."""
import re
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import yaml

import gym_sim_test_envs  # noqa: F401 - registers the test environments
from gym_sim import EnvFailure, GymConfig, GymPlant, env_seed
from gym_sim.ros_conversions import fill_state, parse_command, state_fields
from gym_sim.spec import GymAdapter
from gym_sim_reference import gym_reference
from kac_ros_common.plant import parameter_specs
from kac_ros_common.plant_state import InvalidCommand

ROOT = Path(__file__).resolve().parents[2]
T = "gym_sim_test_envs:"


def as_tuple(r):
    return (r.observation, r.reward, r.terminated, r.truncated, r.env_episode, r.env_step,
            r.env_return)


def assert_same(results, reference):
    assert len(results) == len(reference)
    for k, (r, ref) in enumerate(zip(results, reference)):
        assert r.step == k
        got = as_tuple(r)
        assert got[0].dtype == np.float64 and np.array_equal(got[0], ref[0]), (k, got, ref)
        assert got[1:] == ref[1:], (k, got, ref)


def test_env_seed_is_the_documented_stateless_function():
    expected = int(np.random.SeedSequence([7, 3]).generate_state(1, np.uint64)[0])
    assert env_seed(7, 3) == expected
    assert [env_seed(7, j) for j in (3, 0, 3)] == [expected, env_seed(7, 0), expected]
    assert len({env_seed(s, j) for s in range(5) for j in range(5)}) == 25


def test_cartpole_equals_gymnasium_bit_for_bit_across_env_episodes():
    """Random fixed actions: many terminations in one plant episode, every state equal to
    Gymnasium's (observation bits, reward, flags, env episode, env step, return)."""
    actions = np.random.default_rng(11).integers(0, 2, 400).tolist()
    plant = GymPlant(GymConfig(env_id="CartPole-v1"), seed=5)
    results = [plant.reset(5)] + [plant.step([a]) for a in actions]
    reference = gym_reference("CartPole-v1", 5, actions)
    assert_same(results, reference)
    ends = [r for r in results if r.terminated]
    assert len(ends) >= 10, len(ends)
    for end in ends:                     # at the end: the episode's length and whole return
        assert end.env_step == end.env_return and end.env_step > 0
        nxt = results[end.step + 1] if end.step + 1 < len(results) else None
        if nxt is not None:
            assert (nxt.env_episode, nxt.env_step, nxt.reward, nxt.env_return) == \
                (end.env_episode + 1, 0, 0.0, 0.0)
            assert nxt.env_seed == env_seed(5, nxt.env_episode) and nxt.action is None
    assert [r.plant_time for r in results] == [k * 0.02 for k in range(len(results))]
    # deterministic: the same seed and actions again (a second plant, and a reset of the first)
    again = GymPlant(GymConfig(env_id="CartPole-v1"), seed=0)
    assert_same([again.reset(5)] + [again.step(a) for a in actions], reference)
    assert_same([plant.reset(5)] + [plant.step(a) for a in actions], reference)
    other = gym_reference("CartPole-v1", 6, actions)
    assert not np.array_equal(plant.reset(6).observation, reference[0][0])
    assert np.array_equal(plant.last_result.observation, other[0][0])


def test_pendulum_truncates_at_its_time_limit_and_max_episode_steps_overrides_it():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-2.0, 2.0, 430).round(3).tolist()
    plant = GymPlant(GymConfig(env_id="Pendulum-v1"), seed=2)
    results = [plant.reset(2)] + [plant.step([a]) for a in actions]
    reference = gym_reference("Pendulum-v1", 2, [np.array([a], np.float32) for a in actions])
    assert_same(results, reference)
    ends = [r for r in results if r.truncated or r.terminated]
    assert [(r.step, r.env_step, r.truncated, r.terminated) for r in ends] == \
        [(200, 200, True, False), (401, 200, True, False)]
    assert results[200].env_return == pytest.approx(sum(r.reward for r in results[1:201]))
    assert results[201].env_step == 0 and results[201].env_episode == 1
    assert plant.step_duration == 0.05 and results[-1].plant_time == 430 * 0.05

    short = GymPlant(GymConfig(env_id="Pendulum-v1", max_episode_steps=50), seed=2)
    res = [short.step([0.0]) for _ in range(102)]
    assert [r.step for r in res if r.truncated] == [50, 101]
    assert_same([short.reset(2)] + [short.step([0.0]) for _ in range(102)],
                gym_reference("Pendulum-v1", 2, [np.zeros(1, np.float32)] * 102,
                              max_episode_steps=50))


@pytest.mark.parametrize("env_id", ["Acrobot-v1", "MountainCar-v0",
                                    "MountainCarContinuous-v0"])
def test_the_other_classic_control_envs_equal_gymnasium(env_id):
    plant = GymPlant(GymConfig(env_id=env_id), seed=1)
    space = plant.action_space
    rng = np.random.default_rng(4)
    if isinstance(space, gym.spaces.Discrete):
        actions = rng.integers(0, space.n, 60).tolist()
        ref_actions = actions
        sent = [[a] for a in actions]
    else:
        sent = rng.uniform(-1.0, 1.0, (60, 1)).tolist()
        ref_actions = [np.array(a, np.float32) for a in sent]
    assert_same([plant.reset(1)] + [plant.step(a) for a in sent],
                gym_reference(env_id, 1, ref_actions))


def test_the_command_answering_an_end_is_validated_not_applied():
    plant = GymPlant(GymConfig(env_id="CartPole-v1"), seed=0)
    r = plant.last_result
    while not r.terminated:
        r = plant.step([0])
    with pytest.raises(InvalidCommand):
        plant.step([2])                                   # validated
    assert plant.last_result is r                         # a refused command changes nothing
    first = plant.step([1])
    assert (first.env_episode, first.env_step, first.reward, first.terminated) == (1, 0, 0.0, False)
    assert first.step == r.step + 1 and first.action is None
    replay = GymPlant(GymConfig(env_id="CartPole-v1"), seed=0)
    while not replay.last_result.terminated:
        replay.step([0])
    assert np.array_equal(replay.step([0]).observation, first.observation)   # whatever action


def test_box_of_any_shape_is_flattened_row_major_and_discrete_start_is_honoured():
    plant = GymPlant(GymConfig(env_id=T + "GymSimShapes-v0"), seed=3)
    a = [[-1.0, 2.0], [0.5, 3.0]]
    r = plant.step(np.ravel(a).tolist())
    assert r.observation.tolist() == [1.0, -1.0, 2.0, 0.5, 3.0, 0.5]
    assert r.reward == 4.5 and r.action.shape == (2, 2) and r.action.dtype == np.float32
    assert plant.safe_action.tolist() == [[0.0, 0.0], [0.5, 0.5]]     # 0 clipped into bounds
    r = plant.safe_step()
    assert r.observation.tolist() == [2.0, 0.0, 0.0, 0.5, 0.5, 1.0]
    for bad, why in (([0.0] * 3, "has 3 values, expected 4"),
                     ([0.0, 0.0, 0.4, 1.0], "action[2] = 0.4 outside the bounds [0.5, 3]"),
                     ([2.5, 0.0, 1.0, 1.0], "action[0] = 2.5 outside the bounds [-1, 2]"),
                     ([0.0, np.nan, 1.0, 1.0], "action[1] = nan is not finite"),
                     ([0.0, 0.0, np.inf, 1.0], "action[2] = inf is not finite")):
        with pytest.raises(InvalidCommand, match=re.escape(why)):
            plant.step(bad)

    start = GymPlant(GymConfig(env_id=T + "GymSimDiscreteStart-v0"), seed=0)
    assert start.last_result.observation.tolist() == [-1.0]
    assert start.safe_action == -1                                      # the space's start
    assert start.step([1.0]).observation.tolist() == [1.0]
    assert start.step([-1]).reward == -1.0
    for bad, why in (([2.0], "action 2 outside Discrete(3, start=-1)'s [-1, 1]"),
                     ([-2.0], "outside"), ([0.5], "not a whole number"), ([np.nan], "not finite"),
                     ([], "has 0 values, expected 1"), ([0.0, 1.0], "has 2 values")):
        with pytest.raises(InvalidCommand, match=re.escape(why)):
            start.step(bad)

    counted = GymPlant(GymConfig(env_id=T + "GymSimShapes-v0", env_kwargs='{"discrete_obs": true}'))
    assert counted.last_result.observation.tolist() == [5.0]            # Discrete(100, start=5)
    assert counted.safe_step().observation.tolist() == [6.0]


@pytest.mark.parametrize("action", [[2], [-1], [0.5], [np.nan], [np.inf], [0, 1], [], [True]])
def test_cartpole_refuses_bad_commands(action):
    plant = GymPlant(GymConfig(env_id="CartPole-v1"))
    before = plant.last_result
    with pytest.raises(InvalidCommand):
        plant.step(action)
    assert plant.last_result is before


@pytest.mark.parametrize("action", [[2.01], [-2.5], [np.nan], [-np.inf], [1.0, 1.0]])
def test_pendulum_refuses_bad_commands(action):
    with pytest.raises(InvalidCommand):
        GymPlant(GymConfig(env_id="Pendulum-v1")).step(action)


def test_safe_action_per_space_and_given():
    assert GymPlant(GymConfig(env_id="CartPole-v1")).safe_action == 0
    assert GymPlant(GymConfig(env_id="Pendulum-v1")).safe_action.tolist() == [0.0]
    given = GymPlant(GymConfig(env_id="CartPole-v1", safe_action=(1,)), seed=4)
    r = given.safe_step()
    ref = gym_reference("CartPole-v1", 4, [1])
    assert np.array_equal(r.observation, ref[1][0])
    assert given.describe_safe_action() == "action [1] (safe_action)"
    pend = GymPlant(GymConfig(env_id="Pendulum-v1", safe_action=(-1.5,)))
    assert pend.safe_action.dtype == np.float32 and pend.safe_action.tolist() == [-1.5]
    with pytest.raises(ValueError, match="safe_action \\[3\\] does not fit the action space of "
                                         "'CartPole-v1': action 3 outside"):
        GymPlant(GymConfig(env_id="CartPole-v1", safe_action=(3,)))
    with pytest.raises(ValueError, match="safe_action"):
        GymConfig(safe_action=(float("nan"),))


@pytest.mark.parametrize("env_id,message", [
    (T + "GymSimDict-v0", "observation space Dict('x': Discrete(2)) of "
     "'gym_sim_test_envs:GymSimDict-v0' is not supported: Box or Discrete"),
    (T + "GymSimMultiDiscrete-v0", "action space MultiDiscrete([2 3]) of "
     "'gym_sim_test_envs:GymSimMultiDiscrete-v0' is not supported: Box or Discrete"),
    ("CartPol-v1", "env_id 'CartPol-v1' is not a registered Gymnasium environment; nearest: "
     "CartPole-v1"),
    ("cartpole-v1", "nearest: CartPole-v1"),
    ("no_such_module_xyz:Foo-v0", "env_id 'no_such_module_xyz:Foo-v0': cannot import module "
     "'no_such_module_xyz': ModuleNotFoundError"),
])
def test_unsupported_spaces_and_unknown_ids_are_refused_in_one_line(env_id, message):
    with pytest.raises(ValueError) as info:
        GymPlant(GymConfig(env_id=env_id))
    text = str(info.value)
    assert message in text and "\n" not in text, text


@pytest.mark.parametrize("field,value,expect", [
    ("env_kwargs", "not json", "env_kwargs = 'not json' is not JSON"),
    ("env_kwargs", "[1, 2]", "is not a JSON object"),
    ("env_id", "", "env_id"), ("env_id", ":CartPole-v1", "env_id"),
    ("max_episode_steps", -1, "max_episode_steps"),
    ("step_duration", -0.5, "step_duration"),
])
def test_bad_config_values_are_refused_naming_them(field, value, expect):
    with pytest.raises(ValueError, match=expect):
        GymConfig(**{field: value})


def test_env_kwargs_reach_the_environment():
    plant = GymPlant(GymConfig(env_id="Pendulum-v1", env_kwargs='{"g": 3.0}'))
    assert plant.env.unwrapped.g == 3.0
    with pytest.raises(ValueError, match="env_kwargs .*gymnasium.make failed: TypeError"):
        GymPlant(GymConfig(env_id="Pendulum-v1", env_kwargs='{"no_such_argument": 1}'))


def test_an_env_that_raises_names_the_env_the_step_and_the_exception():
    plant = GymPlant(GymConfig(env_id=T + "GymSimRaising-v0"), seed=0)
    plant.step([1])
    plant.step([0])
    with pytest.raises(EnvFailure) as info:
        plant.step([1])
    assert str(info.value) == ("env 'gym_sim_test_envs:GymSimRaising-v0' raised in step at "
                               "step 3 (env episode 0, env step 3): RuntimeError: boom at env "
                               "step 3")
    with pytest.raises(EnvFailure, match="raised in reset at step 0 .*boom in reset"):
        GymPlant(GymConfig(env_id=T + "GymSimRaising-v0", env_kwargs='{"raise_in_reset": true}'))


def test_step_duration_from_the_env_or_the_config():
    assert GymPlant(GymConfig(env_id="CartPole-v1")).step_duration == 0.02
    assert GymPlant(GymConfig(env_id="Acrobot-v1")).step_duration == 0.2
    assert GymPlant(GymConfig(env_id=T + "GymSimRaising-v0")).step_duration == 1.0
    plant = GymPlant(GymConfig(env_id="CartPole-v1", step_duration=0.5))
    assert plant.step([0]).plant_time == 0.5 and plant.step([0]).plant_time == 1.0


def test_the_adapter_and_conversions():
    adapter = GymAdapter(GymConfig(env_id="CartPole-v1", safe_action=(1,)), seed=3)
    assert adapter.describe() == ("gym plant CartPole-v1 (observation Box(4,) float32, action "
                                  "Discrete(2), time limit 500 steps, 0.02 s per step)")
    assert adapter.safe_action() == "the safe action [1] (safe_action)"
    assert adapter.sim_seconds_per_step(None) == 0.02
    r0 = adapter.reset(3)
    assert adapter.reset_note(r0) == (f" (CartPole-v1, env episode 0 reset with env seed "
                                      f"{env_seed(3, 0)})")
    command = adapter.parse_command(SimpleNamespace(step=0, action=[0.0]))
    assert command == 0
    with pytest.raises(InvalidCommand):
        adapter.parse_command(SimpleNamespace(step=0, action=[0.5]))
    r1 = adapter.step(command)
    msg = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(), frame_id=""))
    fill_state(msg, r1, episode=2, stamp_ns=1_500_000_000, frame_id="world", fail_safe=True,
               commands_rejected=4, commands_ignored=5)
    fields = state_fields(msg)
    assert fields == {"episode": 2, "step": 1, "plant_time": 0.02, "env_id": "CartPole-v1",
                      "observation": r1.observation.tolist(), "reward": 1.0,
                      "terminated": False, "truncated": False, "env_episode": 0, "env_step": 1,
                      "env_return": 1.0, "fail_safe": True, "commands_rejected": 4,
                      "commands_ignored": 5}
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == \
        (1, 500_000_000, "world")
    assert parse_command(SimpleNamespace(action=[1.0]), adapter.core) == 1


def test_config_yaml_matches_the_declared_defaults():
    path = ROOT / "src" / "gym_sim" / "config" / "gym_sim.yaml"
    values = yaml.safe_load(path.read_text())["gym_sim"]["ros__parameters"]
    node_specs, plant_specs = parameter_specs(GymAdapter)
    specs = {s.name: s for s in node_specs + plant_specs}
    assert set(values) == set(specs)
    for name, value in values.items():
        default = specs[name].default
        assert (tuple(value) if isinstance(default, tuple) else value) == default, name
    assert not any(s.runtime for s in plant_specs)
    assert (specs["state_topic"].default, specs["command_topic"].default,
            specs["frame_id"].default) == ("/gym/state", "/gym/command", "world")


@pytest.mark.parametrize("env_id", ["InvertedPendulum-v5", "Swimmer-v5"])
def test_mujoco_envs_equal_gymnasium(env_id):
    """The optional MuJoCo extra (requirements/mujoco.txt, KAC_EXTRAS=mujoco): its envs load
    and step like any Box env. Skipped, saying why, where the extra is not installed."""
    pytest.importorskip("mujoco", reason="the optional MuJoCo extra is not installed "
                                         "(KAC_EXTRAS=mujoco bash scripts/bootstrap.sh)")
    plant = GymPlant(GymConfig(env_id=env_id), seed=8)
    assert plant.step_duration == 0.04 and plant.time_limit == 1000
    low, high = plant.action_space.low, plant.action_space.high
    sent = np.random.default_rng(5).uniform(low, high, (40,) + low.shape).tolist()
    assert_same([plant.reset(8)] + [plant.step(a) for a in sent],
                gym_reference(env_id, 8, [np.array(a, np.float32) for a in sent]))
    assert plant.safe_action.tolist() == [0.0] * low.size
