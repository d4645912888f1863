"""gym_sim: any registered Gymnasium environment (Box or Discrete spaces) as a plant.

Core (no rclpy): ``GymConfig`` (config.py), ``GymPlant``/``GymStepResult``/``env_seed``/
``EnvFailure`` (plant.py); the adapter for ``kac_ros_common.lockstep`` is ``spec.GymAdapter``.
The ROS node lives in node.py and is not imported here. docs/gym_plant.md describes it.
"""
from .config import GymConfig
from .plant import EnvFailure, GymPlant, GymStepResult, env_seed, make_env, resolve_env_id

__all__ = ["EnvFailure", "GymConfig", "GymPlant", "GymStepResult", "env_seed", "make_env",
           "resolve_env_id"]
