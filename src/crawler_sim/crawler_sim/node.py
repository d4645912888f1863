"""The crawler_sim node: the two-link crawling robot plant as a ROS 2 simulator that owns /clock.

    ros2 run crawler_sim crawler_sim --ros-args --params-file src/crawler_sim/config/crawler_sim.yaml

The node is ``kac_ros_common.lockstep.LockstepPlantNode`` (lockstep and free-running stepping,
the fail-safe watchdog, republishing, the reset service, /clock, parameters; its docstring
says how each behaves) around ``crawler_sim.plant.CrawlerPlant``, where all physics lives.
The crawler's part, given here:

- kac_msgs/CrawlerState out on /crawler/state and kac_msgs/MotorCommand in on
  /crawler/motor_command (``kac_ros_common.topics``; conversions in ``ros_conversions``); a
  command whose ``direction`` is not two values of +1 or -1 is rejected.
- the fail-safe command: both motors held still (``CrawlerPlant.hold``: time advances, joints
  and body do not move).
- time: /clock and plant_time advance ``step_duration`` (1 s) per step.
- parameters: the lockstep node's and every ``CrawlerConfig`` field; the structural ones are
  read-only, ``angle_noise_std`` and ``step_duration`` may change at runtime (validated with
  the config's rules).
"""
from __future__ import annotations

import sys

from kac_ros_common.lockstep import plant_main

from .spec import CrawlerAdapter


def main(args=None) -> int:
    return plant_main(CrawlerAdapter, args)


if __name__ == "__main__":
    sys.exit(main())
