"""Plant results -> kac_msgs/TunnelState (the node's only conversion code).

No message import here: the functions fill message instances (or any object with the same
attributes, as the in-process runner uses) they are given, so this imports without ROS.
"""
from __future__ import annotations

from array import array

from .plant import TunnelStepResult

_NS = 1_000_000_000


def _doubles(values) -> array:
    """float64[] field value: array('d') passes rosidl's setter without a per-element check."""
    return array("d", values.astype(float, copy=False).tobytes())


def stamp_from_ns(stamp, ns: int) -> None:
    stamp.sec = ns // _NS
    stamp.nanosec = ns % _NS


def fill_state(msg, r: TunnelStepResult, *, episode: int, stamp_ns: int,
               frame_id: str, fail_safe: bool, commands_rejected: int):
    """Fill a kac_msgs/TunnelState (or any object with its attributes) from a plant result."""
    stamp_from_ns(msg.header.stamp, stamp_ns)
    msg.header.frame_id = frame_id
    msg.episode = int(episode)
    msg.step = int(r.step)
    msg.plant_time = float(r.plant_time_s)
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
    msg.fail_safe = bool(fail_safe)
    msg.commands_rejected = int(commands_rejected)
    return msg
