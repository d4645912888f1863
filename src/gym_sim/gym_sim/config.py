"""Configuration of the Gymnasium plant (a frozen, validated dataclass; no rclpy, no Gymnasium).

Every field is declared with ``kac_ros_common.schema.setting`` (description, unit, range) and is
read-only in a running node: the environment is built from them when the plant starts. This
module checks what it can without building the environment (the JSON of ``env_kwargs``, the
numbers of ``safe_action``); ``gym_sim.plant`` checks the rest when it builds the environment
(a registered id, Box or Discrete spaces, a ``safe_action`` that fits the action space).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

from kac_ros_common.plant_state import UINT32_MAX
from kac_ros_common.schema import Validated, setting

__all__ = ["GymConfig"]


@dataclass(frozen=True)
class GymConfig(Validated):
    """Which environment the plant hosts and how (docs/gym_plant.md)."""

    env_id: str = setting(
        "CartPole-v1", "Gymnasium id of the hosted environment (a key of gymnasium.registry), "
        "or 'module:EnvId' to import the module that registers it first (Gymnasium's own "
        "convention, for environments of your own)")
    env_kwargs: str = setting(
        "{}", "keyword arguments of gymnasium.make for the environment, a JSON object "
        "(e.g. '{\"g\": 9.81}' for Pendulum-v1)")
    max_episode_steps: int = setting(
        0, "environment steps after which an environment episode is truncated; 0 = the "
        "environment's registered limit (none if it has none)", unit="steps", min=0,
        max=UINT32_MAX)
    safe_action: tuple = setting(
        (), "the fail-safe action (Box: the action flattened; Discrete: the index); empty = "
        "the per-space default: Box 0 clipped into the bounds, Discrete the space's start")
    step_duration: float = setting(
        0.0, "sim time (/clock and plant_time) of one control step; 0 = the environment's "
        "own: its dt (Pendulum-v1 0.05 s, Acrobot-v1 0.2 s, MuJoCo frame_skip x timestep), "
        "else 1 / metadata['render_fps'] (CartPole-v1 0.02 s), else 1 s", unit="s", min=0.0,
        max=3600.0)

    def _extra_checks(self) -> None:
        """What the schema cannot check: the id's form, the JSON object, the action numbers."""
        module, sep, name = self.env_id.rpartition(":")
        if not name.strip() or (sep and not module.strip()):
            raise ValueError(f"GymConfig.env_id = {self.env_id!r}: expected an id such as "
                             "'CartPole-v1' or 'module:EnvId'")
        self.kwargs                                      # noqa: B018 - raises if not an object
        for k, v in enumerate(self.safe_action):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"GymConfig.safe_action = {list(self.safe_action)!r}: value "
                                 f"{k} ({v!r}) is not a finite number")

    @property
    def kwargs(self) -> dict:
        """``env_kwargs`` parsed: the keyword arguments of gymnasium.make."""
        try:
            value = json.loads(self.env_kwargs)
        except json.JSONDecodeError as exc:
            raise ValueError(f"GymConfig.env_kwargs = {self.env_kwargs!r} is not JSON: "
                             f"{exc}") from None
        if not isinstance(value, dict):
            raise ValueError(f"GymConfig.env_kwargs = {self.env_kwargs!r} is not a JSON "
                             "object ({...})")
        return value
