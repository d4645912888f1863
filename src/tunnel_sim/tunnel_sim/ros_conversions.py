"""Plant results <-> kac_msgs messages: TunnelState out, JetFanCommand in (the node's only
conversion code).

No message import here: the functions fill or read message instances (or any object with the
same attributes, as the in-process runner uses) they are given, so this imports without ROS.
"""
from __future__ import annotations

import math
from array import array

from kac_ros_common.plant_state import InvalidCommand, fill_common

from .plant import TunnelStepResult

__all__ = ["InvalidCommand", "fill_state", "parse_fan_count"]


def _doubles(values) -> array:
    """float64[] field value: array('d') passes rosidl's setter without a per-element check."""
    return array("d", values.astype(float, copy=False).tobytes())


def fill_state(msg, r: TunnelStepResult, *, episode: int, stamp_ns: int, frame_id: str,
               fail_safe: bool, commands_rejected: int, commands_ignored: int = 0):
    """Fill a kac_msgs/TunnelState (or any object with its attributes) from a plant result."""
    fill_common(msg, step=r.step, plant_time=r.plant_time_s, episode=episode,
                stamp_ns=stamp_ns, frame_id=frame_id, fail_safe=fail_safe,
                commands_rejected=commands_rejected, commands_ignored=commands_ignored)
    msg.minute_of_day = float(r.minute_of_day)
    msg.day_of_week = int(r.day_of_week)
    msg.cell_position = _doubles(r.cell_position_m)
    msg.co = _doubles(r.co_ppm)
    msg.co_peak = float(r.co_peak_ppm)
    msg.pollutant_source = _doubles(r.pollutant_source_ppm_s)
    msg.vehicle_class = list(r.vehicle_class)
    # smooth traffic gives expected (fractional) counts; the message carries them rounded
    msg.vehicle_count = [int(round(max(0.0, c))) for c in r.vehicle_count.tolist()]
    msg.vehicle_speed = _doubles(r.vehicle_speed_m_s)
    msg.air_velocity = float(r.air_velocity_m_s)
    msg.jet_fans_installed = int(r.fans_installed)
    msg.jet_fans_commanded = int(r.fans_commanded)
    msg.jet_fans_running = int(r.fans_running)
    msg.jet_fans_started = int(r.fans_started)
    msg.energy = float(r.energy_kwh)
    return msg


def parse_fan_count(value: float, fans_installed: int) -> int:
    """The commanded count (JetFanCommand.fan_count) as an int; InvalidCommand if NaN/inf,
    fractional or outside [0, fans_installed]."""
    v = float(value)
    if not math.isfinite(v):
        raise InvalidCommand(f"fan_count {v} is not finite")
    if v != math.floor(v):
        raise InvalidCommand(f"fan_count {v} is not a whole number")
    if not (0 <= v <= fans_installed):
        raise InvalidCommand(f"fan_count {v:g} outside [0, {fans_installed}]")
    return int(v)
