"""The gym_sim node: a registered Gymnasium environment as a ROS 2 simulator that owns /clock.

    ros2 run gym_sim gym_sim --ros-args -p env_id:=CartPole-v1
    ros2 run gym_sim gym_sim --ros-args --params-file src/gym_sim/config/gym_sim.yaml

The node is ``kac_ros_common.lockstep.LockstepPlantNode`` (lockstep and free-running stepping,
the fail-safe watchdog, republishing, the reset service, /clock, parameters; its docstring
says how each behaves) around ``gym_sim.plant.GymPlant``, which holds the environment. The
Gymnasium plant's part, given here:

- kac_msgs/GymState out on /gym/state and kac_msgs/GymCommand in on /gym/command
  (``kac_ros_common.topics``; conversions in ``ros_conversions``); a command whose action has
  the wrong size, a NaN/inf, a fractional or out-of-range Discrete index or a Box value
  outside the bounds is rejected and counted.
- episodes: one plant episode (from a reset of the node) spans many environment episodes;
  the state after a termination or truncation says so, the command answering it is validated
  but not applied, and the next state is the next environment episode's first (seeded with
  ``plant.env_seed(seed, env_episode)``).
- the fail-safe action: ``safe_action``, else Box 0 clipped into the bounds, Discrete the
  space's start.
- time: /clock and plant_time advance ``step_duration`` per step (0: the environment's own).
- parameters: the lockstep node's and every ``GymConfig`` field, all read-only (they build
  the environment). An unknown env id, a space other than Box or Discrete, or an environment
  that raises makes the node exit 1 with one line naming it.
"""
from __future__ import annotations

import sys

from kac_ros_common.lockstep import plant_main

from .spec import GymAdapter


def main(args=None) -> int:
    return plant_main(GymAdapter, args)


if __name__ == "__main__":
    sys.exit(main())
