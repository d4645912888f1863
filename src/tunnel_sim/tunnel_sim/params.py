"""Every parameter of the tunnel_sim node in one place, and command validation (no rclpy).

The plant's parameters come from ``TunnelConfig``'s field metadata (``config.field_specs``) and
are read-only in a running node (they fix the physics of the episode); the node's own (mode,
timing, topics) are listed in ``NODE_PARAMS``. The node turns each ``ParamSpec`` into a
ParameterDescriptor (description, FloatingPointRange/IntegerRange, read_only) and refuses
out-of-range values with a message naming the parameter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from .config import TunnelConfig, field_specs

INT64_MAX = 2**63 - 1


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    min: Optional[float] = None
    max: Optional[float] = None
    read_only: bool = True
    choices: Optional[Tuple[str, ...]] = None


NODE_PARAMS: Tuple[ParamSpec, ...] = (
    ParamSpec("seed", 0, "seed of the first episode's random sources (the reset service "
              "reseeds later episodes)", 0, INT64_MAX),
    ParamSpec("lockstep", True, "true: the next step only when the command answering the "
              "current step has arrived; false: free-running on a wall timer"),
    ParamSpec("sim_seconds_per_step", 1.0, "sim time (/clock) per control step; each step "
              "integrates plant_seconds_per_step of tunnel physics [s]", 0.001, 3600.0),
    ParamSpec("real_time_factor", 1.0, "free-running: sim seconds per wall second [-]",
              0.001, 10000.0, read_only=False),
    ParamSpec("command_timeout", 10.0, "wall time without a valid command after which the "
              "nominal fan count runs and states are flagged fail_safe; 0 = never [s]",
              0.0, 86400.0, read_only=False),
    ParamSpec("autostart", True, "start the first episode at startup; false: publish nothing "
              "and wait for the reset service (an orchestrator's recorder is ready first)"),
    ParamSpec("max_steps", 0, "steps per episode after which the node stops stepping until a "
              "reset; 0 = unlimited", 0, INT64_MAX, read_only=False),
    ParamSpec("republish_period", 1.0, "lockstep: wall period at which the current state is "
              "published again while its command is awaited (late subscribers) [s]",
              0.01, 60.0, read_only=False),
    ParamSpec("publish_clock", True, "publish /clock (rosgraph_msgs/Clock), "
              "sim_seconds_per_step per step"),
    ParamSpec("executor", "events", "rclpy executor: events (EventsExecutor, faster) or "
              "single_threaded (SingleThreadedExecutor)", choices=("events", "single_threaded")),
    ParamSpec("state_topic", "/tunnel/state", "kac_msgs/TunnelState output topic"),
    ParamSpec("command_topic", "/tunnel/jet_fan_command", "kac_msgs/JetFanCommand input topic"),
    ParamSpec("frame_id", "tunnel", "header.frame_id of the published states"),
)


def _plant_specs() -> Tuple[ParamSpec, ...]:
    out = []
    for s in field_specs():
        t = s["type"]
        default = s["default"]
        out.append(ParamSpec(s["name"], default, s["description"] + f" ({s['source']})",
                             s.get("min"), s.get("max"), True, s.get("choices")))
    return tuple(out)


PLANT_PARAMS: Tuple[ParamSpec, ...] = _plant_specs()

#: parameters a running node accepts changes of (validated); all others are read-only.
RUNTIME_PARAMS = frozenset(p.name for p in NODE_PARAMS + PLANT_PARAMS if not p.read_only)


def all_param_specs() -> List[ParamSpec]:
    return list(NODE_PARAMS) + list(PLANT_PARAMS)


def check_value(spec: ParamSpec, value: Any) -> None:
    """ValueError naming the parameter if value has the wrong type or is out of range."""
    d = spec.default
    if isinstance(d, bool):
        ok = isinstance(value, bool)
    elif isinstance(d, int):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(d, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise ValueError(f"parameter '{spec.name}' = {value!r}: expected a {type(d).__name__}")
    if spec.min is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not (spec.min <= value <= spec.max):              # also catches NaN
            raise ValueError(f"parameter '{spec.name}' = {value!r} is out of range "
                             f"[{spec.min}, {spec.max}]")
    if spec.choices is not None and value not in spec.choices:
        raise ValueError(f"parameter '{spec.name}' = {value!r} is not one of "
                         f"{list(spec.choices)}")


def plant_config_from_values(values: Dict[str, Any]) -> TunnelConfig:
    """TunnelConfig from parameter values; ValueError (naming the field) if invalid."""
    kwargs = {}
    for p in PLANT_PARAMS:
        v = values.get(p.name, p.default)
        if isinstance(p.default, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        kwargs[p.name] = v
    return TunnelConfig(**kwargs)


class InvalidCommand(ValueError):
    """A JetFanCommand the plant refuses (the message says why)."""


def parse_fan_count(value: float, fans_installed: int) -> int:
    """The commanded count as an int; InvalidCommand if NaN/inf, fractional or out of range."""
    v = float(value)
    if not math.isfinite(v):
        raise InvalidCommand(f"fan_count {v} is not finite")
    if v != math.floor(v):
        raise InvalidCommand(f"fan_count {v} is not a whole number")
    if not (0 <= v <= fans_installed):
        raise InvalidCommand(f"fan_count {v:g} outside [0, {fans_installed}]")
    return int(v)
