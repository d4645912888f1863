"""The gym task's profile (kac_controller.gym_profile): state scaling against hand-computed
values for bounded Boxes (Pendulum-v1, MountainCarContinuous-v0), one-hot for a Discrete
observation (FrozenLake-v1), the refusals (unbounded dimensions, unsupported spaces, unknown
ids, malformed messages), the command mapping (Discrete with start != 0, a 2 x 2 Box) and the
actor it asks for, run against the real environments."""
import json
import math
import sys
import textwrap
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from kac_controller.config import (CriticConfig, GaussianActorConfig, GibbsActorConfig,
                                   KernelACConfig, RBFConfig)
from kac_controller.gym_profile import GymProfile, GymProfileConfig
from kac_controller.interface import Action
from kac_controller.kernel_ac import KernelActorCritic
from kac_controller.profiles import InvalidState

# ---------------------------------------------------------------- tiny test environments

SPACES = {
    "box3": spaces.Box(-1.0, 1.0, (3,)),
    "dict": spaces.Dict({"a": spaces.Discrete(2), "b": spaces.Box(0.0, 1.0, (1,))}),
    "multidiscrete": spaces.MultiDiscrete([2, 3]),
    "discrete_m2": spaces.Discrete(5, start=-2),
    "discrete3_m1": spaces.Discrete(3, start=-1),
    "discrete1": spaces.Discrete(1),
    "box2x2": spaces.Box(np.array([[-1.0, 0.0], [2.0, -5.0]], np.float32),
                         np.array([[1.0, 10.0], [4.0, 5.0]], np.float32)),
    "box_unbounded": spaces.Box(-np.inf, np.inf, (2,)),
    "box_flat": spaces.Box(np.array([0.0, 1.0], np.float32), np.array([1.0, 1.0], np.float32)),
}


class _SpacesEnv(gym.Env):
    """Observation and action spaces chosen by name (env_kwargs); random observations."""

    def __init__(self, obs="box3", act="box2x2"):
        self.observation_space = SPACES[obs]
        self.action_space = SPACES[act]

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        assert self.action_space.contains(np.asarray(action, dtype=self.action_space.dtype))
        return self.observation_space.sample(), -1.0, False, False, {}


TEST_ID = "kac_test/Spaces-v0"


@pytest.fixture(scope="module", autouse=True)
def _registered():
    gym.register(TEST_ID, entry_point=_SpacesEnv)
    yield
    gym.registry.pop(TEST_ID, None)
    gym.registry.pop("kac_test/FromModule-v0", None)


def _profile(env_id=TEST_ID, **kw):
    if "env_kwargs" in kw and isinstance(kw["env_kwargs"], dict):
        kw["env_kwargs"] = json.dumps(kw["env_kwargs"])
    return GymProfile(GymProfileConfig(env_id=env_id, **kw))


def _msg(observation, reward=0.0, terminated=False, truncated=False, env_step=3, env_episode=2,
         env_return=-7.5):
    return SimpleNamespace(observation=list(observation), reward=reward, terminated=terminated,
                           truncated=truncated, env_episode=env_episode, env_step=env_step,
                           env_return=env_return, step=11, episode=0)


def _action(applied):
    return Action(applied=np.asarray(applied, dtype=float), sample=np.asarray(applied, float))


# ---------------------------------------------------------------- state

def test_pendulum_state_scaling_by_hand():
    """Pendulum-v1: observation (cos th, sin th, th_dot) in [-1, 1] x [-1, 1] x [-8, 8]."""
    p = _profile("Pendulum-v1", reward_scale=0.1)
    assert p.state_dim == 3 and p.action_dim == 1
    obs, r = p.observe(_msg([1.0, 0.0, -4.0], reward=-3.5))
    assert obs.state.tolist() == [1.0, 0.5, 0.25]           # (x - low) / (high - low)
    assert r == pytest.approx(-0.35, abs=1e-15)
    assert p.observe(_msg([-1.0, -1.0, 8.0]))[0].state.tolist() == [0.0, 0.0, 1.0]
    assert p.observe(_msg([0.5, -0.5, 20.0]))[0].state.tolist() == [0.75, 0.25, 1.0]  # clipped
    assert p.observe(_msg([0.0, 0.0, -9.0]))[0].state.tolist() == [0.5, 0.5, 0.0]


def test_mountain_car_continuous_state_scaling_by_hand():
    """MountainCarContinuous-v0: position in [-1.2, 0.6], velocity in [-0.07, 0.07] (float32
    bounds, so equality to 1e-6)."""
    p = _profile("MountainCarContinuous-v0")
    obs, _ = p.observe(_msg([-0.3, 0.0]))
    assert obs.state == pytest.approx([0.5, 0.5], abs=1e-6)
    obs, _ = p.observe(_msg([0.15, 0.035]))
    assert obs.state == pytest.approx([1.35 / 1.8, 0.75], abs=1e-6)
    assert p.observe(_msg([0.6, 0.07]))[0].state == pytest.approx([1.0, 1.0], abs=1e-6)
    assert p.observe(_msg([-1.2, -0.07]))[0].state == pytest.approx([0.0, 0.0], abs=1e-6)


def test_observation_flags_and_signals():
    p = _profile("Pendulum-v1")
    obs, r = p.observe(_msg([1.0, 0.0, 2.0], reward=-1.25, terminated=True, truncated=True,
                            env_step=17, env_episode=4, env_return=-30.0))
    assert obs.terminated and not obs.episode_start and r == -1.25
    assert obs.signals == {"obs_0": 1.0, "obs_1": 0.0, "obs_2": 2.0, "reward": -1.25,
                           "env_episode": 4.0, "env_step": 17.0, "env_return": -30.0,
                           "truncated": 1.0}
    first, _ = p.observe(_msg([1.0, 0.0, 2.0], env_step=0))
    assert first.episode_start and not first.terminated and first.signals["truncated"] == 0.0


def test_discrete_observation_is_one_hot():
    p = _profile("FrozenLake-v1", env_kwargs={"is_slippery": False})
    assert p.state_dim == 16
    obs, _ = p.observe(_msg([5.0]))
    assert obs.state.tolist() == [0.0] * 5 + [1.0] + [0.0] * 10
    for bad in ([16.0], [-1.0], [2.5], [1.0, 2.0]):
        with pytest.raises(InvalidState):
            p.observe(_msg(bad))
    # a start != 0: values -2..2 -> positions 0..4
    q = _profile(env_kwargs={"obs": "discrete_m2", "act": "discrete3_m1"})
    assert q.state_dim == 5
    assert q.observe(_msg([-2.0]))[0].state.tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]
    assert q.observe(_msg([2.0]))[0].state.tolist() == [0.0, 0.0, 0.0, 0.0, 1.0]
    with pytest.raises(InvalidState, match="not a value"):
        q.observe(_msg([3.0]))
    with pytest.raises(ValueError, match="one-hot"):
        _profile("FrozenLake-v1", obs_low=(0.0,), obs_high=(1.0,))


def test_a_state_from_another_environment_is_refused():
    p = _profile("Pendulum-v1")
    msg = _msg([1.0, 0.0, 0.0])
    for same in ("Pendulum-v1", "gymnasium.envs.classic_control:Pendulum-v1", ""):
        msg.env_id = same
        p.observe(msg)
    msg.env_id = "CartPole-v1"
    with pytest.raises(InvalidState, match="the plant hosts env_id 'CartPole-v1'"):
        p.observe(msg)


@pytest.mark.parametrize("observation, reward, why", [
    ([1.0, 0.0], 0.0, "2 values"),
    ([1.0, 0.0, 1.0, 0.0], 0.0, "4 values"),
    ([1.0, float("nan"), 0.0], 0.0, "dimension 1"),
    ([1.0, 0.0, float("inf")], 0.0, "dimension 2"),
    ([1.0, 0.0, 0.0], float("nan"), "reward"),
    ([1.0, 0.0, 0.0], float("-inf"), "reward"),
])
def test_malformed_states_are_refused(observation, reward, why):
    p = _profile("Pendulum-v1")
    with pytest.raises(InvalidState, match=why):
        p.observe(_msg(observation, reward=reward))


# ---------------------------------------------------------------- refusals

def test_unbounded_observation_needs_a_declared_range():
    with pytest.raises(ValueError, match=r"observation dimension 1 of CartPole-v1 is unbounded "
                       r"\(-inf, inf\) \(so is dimension 3\): set profile.obs_low and "
                       r"profile.obs_high \(4 values each\)"):
        _profile("CartPole-v1")
    p = _profile("CartPole-v1", obs_low=(-2.4, -2.0, -0.21, -3.0),
                 obs_high=(2.4, 2.0, 0.21, 3.0))
    assert p.state_dim == 4
    obs, _ = p.observe(_msg([1.2, -1.0, 0.0, 6.0]))
    assert obs.state == pytest.approx([0.75, 0.25, 0.5, 1.0], abs=1e-15)
    with pytest.raises(ValueError, match="4 values each"):
        _profile("CartPole-v1", obs_low=(-1.0, -1.0), obs_high=(1.0, 1.0))
    with pytest.raises(ValueError, match="dimension 0 .* unbounded"):
        _profile(env_kwargs={"obs": "box_unbounded", "act": "box3"})
    with pytest.raises(ValueError, match="dimension 1 .* empty range"):
        _profile(env_kwargs={"obs": "box_flat", "act": "box3"})


@pytest.mark.parametrize("kw, why", [
    ({"obs_low": (0.0,), "obs_high": ()}, "obs_low has 1 values but obs_high has 0"),
    ({"obs_low": (0.0, 1.0), "obs_high": (1.0, 1.0)}, r"obs_high\[1\] = 1.0 must be > "),
    ({"obs_low": (float("-inf"),), "obs_high": (1.0,)}, r"obs_low\[0\] = -inf is not a finite"),
    ({"env_kwargs": "[1, 2]"}, "not a JSON object"),
    ({"env_kwargs": "{g: 1}"}, "not valid JSON"),
    ({"reward_scale": 0.0}, "reward_scale"),
])
def test_config_refusals(kw, why):
    with pytest.raises(ValueError, match=why):
        GymProfileConfig(**kw)


@pytest.mark.parametrize("env_kwargs, why", [
    ({"obs": "dict", "act": "box3"}, r"observation space Dict\(.* is not supported"),
    ({"obs": "multidiscrete", "act": "box3"}, r"observation space MultiDiscrete\(.* is not "
                                               r"supported"),
    ({"obs": "box3", "act": "multidiscrete"}, r"action space MultiDiscrete\(.* is not supported"),
    ({"obs": "box3", "act": "dict"}, r"action space Dict\(.* is not supported"),
    ({"obs": "box3", "act": "box_unbounded"}, r"action dimension 0 .* is unbounded"),
    ({"obs": "box3", "act": "discrete1"}, "single action"),
])
def test_unsupported_spaces_are_refused(env_kwargs, why):
    with pytest.raises(ValueError, match=why):
        _profile(env_kwargs=env_kwargs)


def test_builtin_tuple_space_is_refused():
    with pytest.raises(ValueError, match=r"Tuple\(.* of Blackjack-v1 is not supported"):
        _profile("Blackjack-v1")


def test_unknown_ids_name_the_nearest():
    with pytest.raises(ValueError, match=r"'CartPol-v1' is not a registered .*nearest "
                       r"registered ids: CartPole-v1"):
        _profile("CartPol-v1")
    with pytest.raises(ValueError, match="no registered id is close"):
        _profile("Zzqxw-v9")
    with pytest.raises(ValueError, match="cannot import module 'kac_no_such_module'"):
        _profile("kac_no_such_module:Foo-v0")
    with pytest.raises(ValueError, match="gymnasium.make failed: TypeError"):
        _profile("Pendulum-v1", env_kwargs={"no_such_argument": 1})


def test_module_colon_id_imports_the_module(tmp_path, monkeypatch):
    (tmp_path / "kac_gym_testmod.py").write_text(textwrap.dedent(f"""
        import gymnasium as gym
        from {__name__} import _SpacesEnv
        gym.register("kac_test/FromModule-v0", entry_point=_SpacesEnv,
                     kwargs={{"obs": "discrete_m2", "act": "box3"}})
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "kac_gym_testmod", raising=False)
    p = _profile("kac_gym_testmod:kac_test/FromModule-v0")
    assert p.state_dim == 5 and p.action_dim == 3


# ---------------------------------------------------------------- actions

def test_discrete_command_adds_the_start():
    p = _profile(env_kwargs={"obs": "box3", "act": "discrete3_m1"})
    cls, fixed = p.actor_setup()
    assert cls is GibbsActorConfig and fixed == {"actions": ((0.0,), (1.0,), (2.0,))}
    setup = p.actor_setup()                # also read by attribute (profiles.ActorSetup)
    assert setup.config_class is cls and setup.fixed == fixed and setup.defaults == {}
    assert p.discrete_actions() == p.discrete_actions(5) == fixed["actions"]
    assert p.action_dim == 1 and isinstance(cls(**fixed), GibbsActorConfig)
    assert [p.command(_action([k])) for k in (0.0, 1.0, 2.0)] == [[-1.0], [0.0], [1.0]]
    for bad in ([3.0], [-1.0], [0.0, 1.0]):
        with pytest.raises(ValueError):
            p.command(_action(bad))
    cart = _profile("CartPole-v1", obs_low=(-1.0,) * 4, obs_high=(1.0,) * 4)
    assert cart.actor_setup() == (GibbsActorConfig, {"actions": ((0.0,), (1.0,))})
    assert cart.command(_action([1.0])) == [1.0]


def test_box_command_maps_normalised_units_onto_the_box():
    p = _profile(env_kwargs={"obs": "box3", "act": "box2x2"})
    cls, fixed = p.actor_setup()
    assert cls is GaussianActorConfig
    assert fixed == {"low": -1.0, "high": 1.0, "integer": False, "offset": 0.0,
                     "action_dim": 4}
    # flattened C order: low [-1, 0, 2, -5], high [1, 10, 4, 5]
    assert p.command(_action([-1.0, 0.0, 1.0, 0.5])) == [-1.0, 5.0, 4.0, 2.5]
    assert p.command(_action([1.0, -1.0, -1.0, 1.0])) == [1.0, 0.0, 2.0, 5.0]
    assert p.command(_action([7.0, -3.0, 0.0, -0.5])) == [1.0, 0.0, 3.0, -2.5]   # clipped
    assert cls(**fixed).action_dim == 4
    with pytest.raises(ValueError, match="continuous: it has no discrete action set"):
        p.discrete_actions()
    with pytest.raises(ValueError, match="3 components"):
        p.command(_action([0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="NaN"):
        p.command(_action([0.0, float("nan"), 0.0, 0.0]))
    pend = _profile("Pendulum-v1")                 # Box(-2, 2, (1,))
    assert [pend.command(_action([u]))[0] for u in (-1.0, 0.5, 1.0, 0.0)] == \
        [-2.0, 1.0, 2.0, 0.0]


@pytest.mark.parametrize("env_id, env_kwargs, bound", [
    ("Pendulum-v1", {}, "clip"),
    (TEST_ID, {"obs": "box3", "act": "box2x2"}, "tanh"),
    (TEST_ID, {"obs": "discrete_m2", "act": "discrete3_m1"}, ""),
])
def test_a_learner_on_the_profile_drives_the_real_env(env_id, env_kwargs, bound):
    """profile -> actor config -> kernel actor-critic -> command -> env.step, 30 steps: every
    command is inside the env's action space."""
    p = _profile(env_id, env_kwargs=env_kwargs)
    cls, fixed = p.actor_setup()
    actor = cls(**fixed, **({"bound": bound, "sigma_a": 0.5} if bound else {}))
    ctl = KernelActorCritic(KernelACConfig(critic=CriticConfig(window=8), actor=actor,
                                           features=RBFConfig(state_dim=p.state_dim, per_dim=3),
                                           seed=1))
    env = gym.make(env_id, **env_kwargs)
    try:
        x, _ = env.reset(seed=3)
        msg = _msg(np.atleast_1d(np.asarray(x, float)).ravel(), env_step=0)
        obs, _ = p.observe(msg)
        for k in range(1, 31):
            a = ctl.act(obs)
            cmd = p.command(a)
            space = env.action_space
            native = (int(cmd[0]) if isinstance(space, spaces.Discrete) else
                      np.asarray(cmd, dtype=space.dtype).reshape(space.shape))
            assert space.contains(native), (cmd, space)
            x, r, term, trunc, _ = env.step(native)
            obs, reward = p.observe(_msg(np.atleast_1d(np.asarray(x, float)).ravel(),
                                         reward=float(r), env_step=k))
            assert obs.state.shape == (p.state_dim,) and np.all((0 <= obs.state) &
                                                                (obs.state <= 1))
            info = ctl.observe(reward, obs)
            assert math.isfinite(info.td_error)
    finally:
        env.close()


def test_config_declarations_and_canonical_ranges():
    from kac_ros_common.schema import specs_of
    specs = {s.name: s for s in specs_of(GymProfileConfig, "profile")}
    assert set(specs) == {"profile.env_id", "profile.env_kwargs", "profile.obs_low",
                          "profile.obs_high", "profile.reward_scale"}
    assert all(s.description and not s.runtime for s in specs.values())
    assert specs["profile.reward_scale"].range_text() == "(0, 1e+06]"
    c = GymProfileConfig(obs_low=[-2, 0], obs_high=[2, 1.5])
    assert c.obs_low == (-2.0, 0.0) and c.obs_high == (2.0, 1.5)
    assert GymProfileConfig(env_kwargs='{"g": 9.81}').kwargs() == {"g": 9.81}
