"""Gymnasium environments for the two plants: in-process (the plant cores) and over ROS 2
(the real plant nodes, lockstep over DDS).

    import gymnasium as gym
    import kac_tools.gym.gym_envs  # registers the ids below
    env = gym.make("kac/Tunnel-v0", traffic_mode="realistic")
    obs, info = env.reset(seed=1)

| id | plant | action | episode |
|---|---|---|---|
| ``kac/Tunnel-v0`` | ``tunnel_sim.plant.TunnelPlant`` in this process | ``Discrete(33)``: fans to run | 5,000 one-minute steps |
| ``kac/Crawler-v0`` | ``crawler_sim.plant.CrawlerPlant`` in this process | ``Discrete(4)``: ``crawler_sim.plant.ACTIONS`` | 20,000 steps |
| ``kac/TunnelRos-v0``, ``kac/CrawlerRos-v0`` | the plant node, started as its own process (:class:`RosPlantEnv`) | the same | the same |

The observation and the reward are exactly the agent node's: the plant's result is converted
into its state message as the plant node converts it (``ros_conversions.fill_state``) and read
by the task profile (``kac_controller.profiles``): a vector in [0, 1] (tunnel: peak CO and, by
default, the traffic CO source; crawler: the two normalised joint angles) and the reward of the
transition (tunnel: Eq. 47 of Chu, Jung & Park 2011; crawler: forward motion). The task never
terminates; episodes end by truncation at ``max_episode_steps``. ``info`` holds the profile's raw
signals (``co_peak_ppm``, ``energy_kwh``, ... in SI units) and the plant step.

Keyword arguments: the plant's configuration fields (``tunnel_sim.config.TunnelConfig``,
``crawler_sim.config.CrawlerConfig``; unknown names are refused) and ``profile``, a mapping of
the profile's settings (``TunnelProfileConfig`` / ``CrawlerProfileConfig``, e.g.
``{"co_ref": 25.0}``). ``reset(seed=s)`` seeds the plant exactly as ``run_episode`` and the
plant node do (``plant.reset(s)``); without a seed, the first reset draws one from the env's
own generator.
"""
from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym

from kac_tools import tasks
from kac_tools.gym.gym_common import SEED_BOUND, ProfileSpaces
from kac_tools.runs.inprocess import blank_message, command_message, make_plant

class PlantEnv(ProfileSpaces, gym.Env):
    """A plant core in this process, behind the Gymnasium API (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, task: str = "tunnel", profile: Mapping[str, Any] | None = None,
                 **plant_values):
        config = tasks.plant_config(task, plant_values)   # refuses unknown names
        self._init_task(task, profile, config)
        self.plant = make_plant(task, 0, config)
        self._fill_state, self._frame = self.plant.fill_state, self.plant.topics.frame_id
        self._msg = blank_message()
        self._episode = 0
        self._t = 0

    @property
    def last_state(self):
        """The plant's last state as its state message (kac_msgs field names), for analysis."""
        return self._msg

    def _state(self, result):
        msg = self._fill_state(self._msg, result, episode=self._episode,
                               stamp_ns=self._t * 1_000_000_000, frame_id=self._frame,
                               fail_safe=False, commands_rejected=0)
        return self._observe(msg)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        plant_seed = seed if seed is not None else int(self.np_random.integers(SEED_BOUND))
        self._episode += 1
        self._t = 0
        obs, _, info = self._state(self.plant.reset(plant_seed))
        return obs, dict(info, plant_seed=plant_seed)

    def step(self, action):
        value = self._plant_action(action)
        result = self.plant.step(self.plant.parse_command(
            command_message(self.task, self._t, value)))
        self._t += 1
        obs, reward, info = self._state(result)
        return obs, reward, False, False, info


#: the project's own plants as Gymnasium ids (the gym task hosts Gymnasium's own envs)
ENV_NAMES = {"tunnel": "Tunnel", "crawler": "Crawler"}


def _register() -> None:
    for task, name in ENV_NAMES.items():
        steps = tasks.get(task).episode_steps
        # the ROS env's module (rclpy) is imported by gym.make, only when it is asked for
        for suffix, entry in (("", "kac_tools.gym.gym_envs:PlantEnv"),
                              ("Ros", "kac_tools.gym.gym_ros:RosPlantEnv")):
            env_id = f"kac/{name}{suffix}-v0"
            if env_id not in gym.registry:
                gym.register(env_id, entry_point=entry, max_episode_steps=steps,
                             kwargs={"task": task})


_register()
