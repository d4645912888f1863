"""The tunnel_sim node: the tunnel ventilation plant as a ROS 2 simulator that owns /clock.

    ros2 run tunnel_sim tunnel_sim --ros-args --params-file src/tunnel_sim/config/tunnel_sim.yaml

The node is ``kac_ros_common.lockstep.LockstepPlantNode`` (lockstep and free-running stepping,
the fail-safe watchdog, republishing, the reset service, /clock, parameters; its docstring
says how each behaves) around ``tunnel_sim.plant.TunnelPlant``, where all physics lives. This
module gives it the tunnel's part:

- kac_msgs/TunnelState out (``ros_conversions.fill_state``) on /tunnel/state, and
  kac_msgs/JetFanCommand in on /tunnel/jet_fan_command (``kac_ros_common.topics``); a
  ``fan_count`` that is NaN/inf, fractional, negative or above ``fans_installed`` is rejected.
- the fail-safe command: the nominal fan count ``fans_nominal`` (15).
- time: the control loop runs at 1 Hz of sim time: /clock advances ``sim_seconds_per_step``
  (1 s) per control step while each step integrates ``plant_seconds_per_step`` (60 s) of
  tunnel physics; the state carries both (header.stamp and plant_time).
- parameters: the lockstep node's, ``sim_seconds_per_step`` (read-only) and every
  ``TunnelConfig`` field, all read-only (they fix the episode's physics).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

from kac_ros_common.lockstep import LockstepSettings, PlantAdapter, plant_main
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

    def reset_note(self, result) -> str:
        return f" (co_peak {result.co_peak_ppm:.2f} ppm)"


def main(args=None) -> int:
    return plant_main(TunnelAdapter, args)


if __name__ == "__main__":
    sys.exit(main())
