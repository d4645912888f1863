"""What every plant's state message carries beside the plant's own fields, and the error a
plant raises for a command it refuses (no ROS import: these fill any object with the
messages' attributes, as the in-process runner's plain objects have).

kac_msgs/TunnelState and kac_msgs/CrawlerState both begin with ``header``, ``episode``,
``step`` and ``plant_time`` and end with ``fail_safe``, ``commands_rejected`` and
``commands_ignored``; :func:`fill_common` sets those, each plant's ``ros_conversions`` the rest.
"""
from __future__ import annotations

NS_PER_S = 1_000_000_000
UINT32_MAX = 2**32 - 1


class InvalidCommand(ValueError):
    """A command the plant refuses; the message says why (NaN, fraction, wrong size, ...)."""


def stamp_from_ns(stamp, ns: int):
    """Set a builtin_interfaces/Time (or anything with ``sec`` and ``nanosec``) from integer
    nanoseconds."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp


def fill_common(msg, *, step: int, plant_time: float, episode: int, stamp_ns: int,
                frame_id: str, fail_safe: bool, commands_rejected: int,
                commands_ignored: int = 0):
    """Set the fields every plant state shares: the header (stamp = the simulator's time),
    the episode, step and plant time, the fail-safe flag and the command counters (capped at
    the uint32 maximum)."""
    stamp_from_ns(msg.header.stamp, stamp_ns)
    msg.header.frame_id = frame_id
    msg.episode = int(episode)
    msg.step = int(step)
    msg.plant_time = float(plant_time)
    msg.fail_safe = bool(fail_safe)
    msg.commands_rejected = min(int(commands_rejected), UINT32_MAX)
    msg.commands_ignored = min(int(commands_ignored), UINT32_MAX)
    return msg
