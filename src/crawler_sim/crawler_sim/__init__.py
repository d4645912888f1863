"""crawler_sim: the two-link crawling robot plant (pure numpy/scipy core) and its ROS node.

Core (no rclpy): ``CrawlerConfig`` (config.py), ``CrawlerPlant``/``CrawlerStepResult``/``ACTIONS``
(plant.py), kinematics and exact contact (kinematics.py), exact reference speeds
``optimal_gait``/``random_policy_speed`` (gait.py). The ROS node lives in node.py (a plant
adapter for ``kac_ros_common.lockstep``) and is not imported here.
"""
from .config import CrawlerConfig
from .gait import Gait, optimal_gait, random_policy_speed, simulate_random_policy
from .plant import ACTIONS, CrawlerPlant, CrawlerStepResult, action_index, normalize_angles

__all__ = ["ACTIONS", "CrawlerConfig", "CrawlerPlant", "CrawlerStepResult", "Gait",
           "action_index", "normalize_angles", "optimal_gait",
           "random_policy_speed", "simulate_random_policy"]
