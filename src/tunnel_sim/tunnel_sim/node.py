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

from kac_ros_common.lockstep import plant_main

from .spec import TunnelAdapter


def main(args=None) -> int:
    return plant_main(TunnelAdapter, args)


if __name__ == "__main__":
    sys.exit(main())
