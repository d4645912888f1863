"""Plant results <-> kac_msgs messages: GymState out, GymCommand in (the node's only conversion
code).

No message import here: the functions fill or read message instances (or any object with the
same attributes, as the in-process runner uses) they are given, so this imports without ROS.
"""
from __future__ import annotations

from array import array

from kac_ros_common.plant_state import UINT32_MAX, InvalidCommand, fill_common

from .plant import GymPlant, GymStepResult

__all__ = ["InvalidCommand", "fill_state", "parse_command", "state_fields"]


def fill_state(msg, r: GymStepResult, *, episode: int, stamp_ns: int, frame_id: str,
               fail_safe: bool, commands_rejected: int, commands_ignored: int = 0):
    """Fill a kac_msgs/GymState (or any object with its attributes) from a plant result."""
    fill_common(msg, step=r.step, plant_time=r.plant_time, episode=episode,
                stamp_ns=stamp_ns, frame_id=frame_id, fail_safe=fail_safe,
                commands_rejected=commands_rejected, commands_ignored=commands_ignored)
    msg.env_id = r.env_id
    # array('d') passes rosidl's setter without a per-element check
    msg.observation = array("d", r.observation.tobytes())
    msg.reward = r.reward
    msg.terminated = r.terminated
    msg.truncated = r.truncated
    msg.env_episode = r.env_episode
    msg.env_step = min(r.env_step, UINT32_MAX)
    msg.env_return = r.env_return
    return msg


def parse_command(msg, plant: GymPlant):
    """The env action a kac_msgs/GymCommand carries (``GymPlant.parse_action`` of its
    ``action``); InvalidCommand saying why it is refused."""
    return plant.parse_action(msg.action)


def state_fields(msg) -> dict:
    """The plant-side fields of a GymState as plain Python values (for tests and tools)."""
    return {"episode": int(msg.episode), "step": int(msg.step),
            "plant_time": float(msg.plant_time), "env_id": str(msg.env_id),
            "observation": [float(v) for v in msg.observation], "reward": float(msg.reward),
            "terminated": bool(msg.terminated), "truncated": bool(msg.truncated),
            "env_episode": int(msg.env_episode), "env_step": int(msg.env_step),
            "env_return": float(msg.env_return), "fail_safe": bool(msg.fail_safe),
            "commands_rejected": int(msg.commands_rejected),
            "commands_ignored": int(msg.commands_ignored)}
