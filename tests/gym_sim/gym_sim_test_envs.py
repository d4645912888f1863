"""Small Gymnasium environments for the gym_sim tests, registered on import: the node hosts them
with ``env_id:=gym_sim_test_envs:ID`` (this directory on PYTHONPATH), the core tests import
this module directly.

- ``GymSimRaising-v0``: Discrete(2) observations and actions; its ``step`` raises
  RuntimeError("boom at env step N") at env step ``raise_at`` (default 3); ``raise_in_reset``
  makes ``reset`` raise instead.
- ``GymSimShapes-v0``: a (2, 3) float64 Box observation (a known function of the step and the
  action), a (2, 2) float32 Box action in [-1, 2] (first row) and [0.5, 3] (second row), a
  Discrete observation of the step count with start 5 (``discrete_obs=True``), terminates
  after ``length`` steps.
- ``GymSimDiscreteStart-v0``: Discrete(3, start=-1) actions; the observation is the last
  action (Discrete(3, start=-1)).
- ``GymSimDict-v0``: a Dict observation space (refused by the plant).
- ``GymSimMultiDiscrete-v0``: a MultiDiscrete action space (refused by the plant).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class RaisingEnv(gym.Env):
    def __init__(self, raise_at: int = 3, raise_in_reset: bool = False):
        self.observation_space = spaces.Discrete(2)
        self.action_space = spaces.Discrete(2)
        self.raise_at, self.raise_in_reset = raise_at, raise_in_reset
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.raise_in_reset:
            raise RuntimeError("boom in reset")
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        if self.t == self.raise_at:
            raise RuntimeError(f"boom at env step {self.t}")
        return int(action), 1.0, False, False, {}


class ShapesEnv(gym.Env):
    def __init__(self, length: int = 4, discrete_obs: bool = False):
        self.observation_space = (spaces.Discrete(100, start=5) if discrete_obs else
                                  spaces.Box(-np.inf, np.inf, (2, 3), np.float64))
        self.action_space = spaces.Box(np.array([[-1.0, -1.0], [0.5, 0.5]], np.float32),
                                       np.array([[2.0, 2.0], [3.0, 3.0]], np.float32),
                                       dtype=np.float32)
        self.length, self.discrete_obs = length, discrete_obs
        self.t = 0
        self.last = np.zeros((2, 2), np.float32)

    def _obs(self):
        if self.discrete_obs:
            return 5 + self.t
        a = self.last.astype(np.float64)
        return np.array([[self.t, a[0, 0], a[0, 1]], [a[1, 0], a[1, 1], 0.5 * self.t]])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.last = self.np_random.uniform(0, 1, (2, 2)).astype(np.float32)
        return self._obs(), {}

    def step(self, action):
        assert action.shape == (2, 2) and action.dtype == np.float32, (action.shape, action.dtype)
        self.t += 1
        self.last = action.copy()
        return self._obs(), float(action.sum()), self.t >= self.length, False, {}


class DiscreteStartEnv(gym.Env):
    def __init__(self):
        self.action_space = spaces.Discrete(3, start=-1)
        self.observation_space = spaces.Discrete(3, start=-1)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return -1, {}

    def step(self, action):
        assert self.action_space.contains(action), action
        return int(action), float(action), False, False, {}


class DictEnv(gym.Env):
    def __init__(self):
        self.observation_space = spaces.Dict({"x": spaces.Discrete(2)})
        self.action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return {"x": 0}, {}

    def step(self, action):
        return {"x": 0}, 0.0, False, False, {}


class MultiDiscreteEnv(gym.Env):
    def __init__(self):
        self.observation_space = spaces.Discrete(2)
        self.action_space = spaces.MultiDiscrete([2, 3])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, 0.0, False, False, {}


for _id, _cls in (("GymSimRaising-v0", RaisingEnv), ("GymSimShapes-v0", ShapesEnv),
                  ("GymSimDiscreteStart-v0", DiscreteStartEnv), ("GymSimDict-v0", DictEnv),
                  ("GymSimMultiDiscrete-v0", MultiDiscreteEnv)):
    if _id not in gym.registry:
        gym.register(_id, entry_point=_cls, disable_env_checker=True)
