"""The tunnel plant's declaration for the lockstep plant node, the in-process runner and the
Gymnasium environments (no rclpy import): its ROS interface, config, core, conversions and
fail-safe command. ``node.py`` hosts it as a ROS 2 node; its docstring says what each does.
"""
from __future__ import annotations

from dataclasses import dataclass

from kac_ros_common.plant import LockstepSettings, PlantAdapter
from kac_ros_common.schema import setting
from kac_ros_common.topics import PLANTS

from .config import TunnelConfig
from .plant import TunnelPlant
from .ros_conversions import fill_state, parse_fan_count


@dataclass(frozen=True)
class TunnelNodeSettings(LockstepSettings):
    """The lockstep node's settings and the tunnel's sim-time step."""
    sim_seconds_per_step: float = setting(1.0, "sim time (/clock) per control step; each step "
                                          "integrates plant_seconds_per_step of tunnel "
                                          "physics", unit="s", min=0.001, max=3600.0)


class TunnelAdapter(PlantAdapter):
    """The tunnel plant for the lockstep node: fan counts in, TunnelState out."""
    topics = PLANTS["tunnel"]
    config_class, core_class, settings_class = TunnelConfig, TunnelPlant, TunnelNodeSettings
    fill_state = staticmethod(fill_state)

    def parse_command(self, msg) -> int:
        return parse_fan_count(msg.fan_count, self.config.fans_installed)

    def safe_step(self):
        return self.core.step(self.config.fans_nominal)

    def safe_action(self) -> str:
        return f"running the nominal {self.config.fans_nominal} fans"

    def sim_seconds_per_step(self, settings: TunnelNodeSettings) -> float:
        return settings.sim_seconds_per_step

    def describe(self) -> str:
        c = self.config
        return (f"tunnel plant ({c.n_cells} cells, {c.fans_installed} fans, {c.traffic_mode} "
                f"traffic, {c.plant_seconds_per_step:g} s per step)")

    @staticmethod
    def geometry(config: TunnelConfig) -> int:
        """The cell count of the tunnel's states (the agent's ``plant_cells``)."""
        return config.n_cells

    def reset_note(self, result) -> str:
        return f" (co_peak {result.co_peak_ppm:.2f} ppm)"
