"""Plant results <-> kac_msgs messages (the node's only conversion code).

No message import here: the functions fill or read message instances they are given, so the
module imports without a ROS environment.
"""
from __future__ import annotations

from typing import Tuple

from kac_ros_common.plant_state import InvalidCommand, fill_common

from .plant import CrawlerStepResult

__all__ = ["InvalidCommand", "fill_state", "parse_command", "state_fields"]


def fill_state(msg, result: CrawlerStepResult, *, episode: int, stamp_ns: int, frame_id: str,
               fail_safe: bool, commands_rejected: int, commands_ignored: int = 0):
    """Fill a kac_msgs/CrawlerState from a plant result plus the node's bookkeeping."""
    fill_common(msg, step=result.step, plant_time=result.plant_time, episode=episode,
                stamp_ns=stamp_ns, frame_id=frame_id, fail_safe=fail_safe,
                commands_rejected=commands_rejected, commands_ignored=commands_ignored)
    msg.joint_angle = [float(v) for v in result.joint_angle]
    msg.joint_angle_normalized = [float(v) for v in result.joint_angle_normalized]
    msg.body_position = float(result.body_position)
    msg.displacement = float(result.displacement)
    msg.tip_x = float(result.tip_x)
    msg.tip_z = float(result.tip_z)
    msg.tip_contact = bool(result.tip_contact)
    return msg


def state_fields(msg) -> dict:
    """The plant-side fields of a CrawlerState as plain Python values (for tests and tools)."""
    return {"episode": int(msg.episode), "step": int(msg.step),
            "plant_time": float(msg.plant_time),
            "joint_angle": tuple(float(v) for v in msg.joint_angle),
            "joint_angle_normalized": tuple(float(v) for v in msg.joint_angle_normalized),
            "body_position": float(msg.body_position), "displacement": float(msg.displacement),
            "tip_x": float(msg.tip_x), "tip_z": float(msg.tip_z),
            "tip_contact": bool(msg.tip_contact), "fail_safe": bool(msg.fail_safe),
            "commands_rejected": int(msg.commands_rejected)}


def parse_command(msg) -> Tuple[int, int]:
    """(arm, hand) directions of a kac_msgs/MotorCommand; InvalidCommand if not two +-1."""
    d = list(msg.direction)
    if len(d) != 2:
        raise InvalidCommand(f"direction has {len(d)} values, expected 2")
    out = []
    for v in d:
        v = int(v)
        if v not in (1, -1):
            raise InvalidCommand(f"direction {d}: each value must be +1 or -1")
        out.append(v)
    return out[0], out[1]
