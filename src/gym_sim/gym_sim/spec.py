"""The Gymnasium plant's declaration for the lockstep plant node, the in-process runner and the
Gymnasium environments (no rclpy import): its ROS interface, config, core, conversions and
fail-safe action. ``node.py`` hosts it as a ROS 2 node; its docstring says what each does.
"""
from __future__ import annotations

from kac_ros_common.plant import PlantAdapter
from kac_ros_common.topics import PLANTS

from .config import GymConfig
from .plant import GymPlant, GymStepResult, space_text
from .ros_conversions import fill_state, parse_command


class GymAdapter(PlantAdapter):
    """A Gymnasium environment for the lockstep node: GymCommand's action in, GymState out."""
    topics = PLANTS["gym"]
    config_class, core_class = GymConfig, GymPlant
    fill_state = staticmethod(fill_state)

    def parse_command(self, msg):
        return parse_command(msg, self.core)

    def step(self, command) -> GymStepResult:
        """One step with a command ``parse_command`` returned (checked there, not again)."""
        return self.core.apply(command)

    def safe_step(self) -> GymStepResult:
        return self.core.safe_step()

    def safe_action(self) -> str:
        return f"the safe {self.core.describe_safe_action()}"

    def sim_seconds_per_step(self, settings) -> float:
        return self.core.step_duration

    def describe(self) -> str:
        p = self.core
        limit = f"{p.time_limit} steps" if p.time_limit else "none"
        return (f"gym plant {self.config.env_id} (observation "
                f"{space_text(p.observation_space)}, action {space_text(p.action_space)}, "
                f"time limit {limit}, {p.step_duration:g} s per step)")

    def reset_note(self, result: GymStepResult) -> str:
        return f" ({result.env_id}, env episode 0 reset with env seed {result.env_seed})"
