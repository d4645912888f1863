"""What the in-process and the ROS Gymnasium envs share (``kac_tools.gym.gym_envs``,
``kac_tools.gym.gym_ros``): the task's spaces, its observation and reward (the agent node's task
profile) and its command, and the range of the plant seeds a reset draws."""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces

from kac_controller import factory
from kac_controller.interface import Action
from kac_tools import tasks

SEED_BOUND = 2**31 - 1           # plant seeds drawn when reset() gets none


class ProfileSpaces:
    """Spaces, observation and command of a task, shared by the in-process and ROS envs."""

    def _init_task(self, task: str, profile: Mapping[str, Any] | None, plant_config) -> None:
        self.task = task
        plant_values = {f.name: getattr(plant_config, f.name)
                        for f in dataclasses.fields(plant_config)}
        # the profile's coupled settings follow the plant's (the tunnel's fans installed)
        agent = tasks.couple(task, plant_values,
                             {f"profile.{k}": v for k, v in (profile or {}).items()})
        self.profile = factory.make_profile(task, agent)
        self._command_field = tasks.get(task).profile.command_field
        self._actions = self.profile.discrete_actions(1)
        dim = self.profile.state_dim
        self.observation_space = spaces.Box(0.0, 1.0, shape=(dim,), dtype=np.float64)
        self.action_space = spaces.Discrete(len(self._actions))

    def _observe(self, msg) -> tuple[np.ndarray, float, dict]:
        obs, reward = self.profile.observe(msg)
        info = dict(obs.signals, step=int(msg.step))
        return np.asarray(obs.state, dtype=np.float64), float(reward), info

    def _plant_action(self, action):
        """The command message's value for ``action``, as the agent node fills it from the
        profile (a fan count, or two motor directions)."""
        a = int(action)
        if not self.action_space.contains(a):
            raise ValueError(f"action {action!r} is not in {self.action_space}")
        applied = np.asarray(self._actions[a], dtype=float)
        return self.profile.command(Action(applied, np.array([float(a)])))
