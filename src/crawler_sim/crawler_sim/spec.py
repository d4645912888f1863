"""The crawler plant's declaration for the lockstep plant node, the in-process runner and the
Gymnasium environments (no rclpy import): its ROS interface, config, core, conversions and
fail-safe command. ``node.py`` hosts it as a ROS 2 node; its docstring says what each does.
"""
from __future__ import annotations


from kac_ros_common.plant import PlantAdapter
from kac_ros_common.topics import PLANTS

from .config import CrawlerConfig
from .plant import CrawlerPlant
from .ros_conversions import fill_state, parse_command


class CrawlerAdapter(PlantAdapter):
    """The crawler for the lockstep node: motor directions in, CrawlerState out."""
    topics = PLANTS["crawler"]
    config_class, core_class = CrawlerConfig, CrawlerPlant
    fill_state = staticmethod(fill_state)
    parse_command = staticmethod(parse_command)

    def safe_step(self):
        return self.core.hold()

    def safe_action(self) -> str:
        return "motors held still"

    def sim_seconds_per_step(self, settings) -> float:
        return self.config.step_duration

    def reconfigure(self, config: CrawlerConfig) -> None:
        super().reconfigure(config)
        self.core.set_noise(config.angle_noise_std)
        self.core.set_step_duration(config.step_duration)

    def describe(self) -> str:
        return f"crawler plant ({self.config.arm_levels}x{self.config.hand_levels} joint lattice)"
