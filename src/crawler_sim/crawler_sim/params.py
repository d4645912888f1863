"""Every parameter of the crawler_sim node, declared in one place (no rclpy import).

The plant's parameters come straight from ``CrawlerConfig``'s field metadata
(``config_field_specs``); the node's own (mode, timing, topics) are listed here. The node turns
each ``ParamSpec`` into a ParameterDescriptor (description, range, read_only) and refuses
out-of-range values with a message naming the parameter.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from .config import CrawlerConfig, config_field_specs

__all__ = ["ParamSpec", "NODE_PARAMS", "PLANT_PARAMS", "all_param_specs", "check_value",
           "plant_config_from_values", "RUNTIME_PARAMS"]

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
    ParamSpec("real_time_factor", 1.0, "free-running: sim seconds per wall second [-]",
              0.001, 10000.0, read_only=False),
    ParamSpec("command_timeout", 10.0, "wall time without a valid command after which the "
              "motors are held still and states are flagged fail_safe; 0 = never [s]",
              0.0, 86400.0, read_only=False),
    ParamSpec("autostart", True, "start the first episode at startup; false: publish nothing "
              "and wait for the reset service (an orchestrator's recorder is ready first)"),
    ParamSpec("max_steps", 0, "steps per episode after which the node stops stepping until "
              "a reset; 0 = unlimited", 0, INT64_MAX, read_only=False),
    ParamSpec("republish_period", 1.0, "lockstep: wall period at which the current state is "
              "published again while its command is awaited (late subscribers) [s]",
              0.01, 60.0),
    ParamSpec("publish_clock", True, "publish /clock (rosgraph_msgs/Clock), one step_duration "
              "per step"),
    ParamSpec("executor", "events", "rclpy executor: events (EventsExecutor, faster) or "
              "single_threaded (SingleThreadedExecutor)", choices=("events", "single_threaded")),
    ParamSpec("state_topic", "/crawler/state", "kac_msgs/CrawlerState output topic"),
    ParamSpec("command_topic", "/crawler/motor_command", "kac_msgs/MotorCommand input topic"),
    ParamSpec("frame_id", "world", "header.frame_id of the published states"),
)

PLANT_PARAMS: Tuple[ParamSpec, ...] = tuple(
    ParamSpec(name, spec["default"], spec["description"], spec["min"], spec["max"],
              spec["read_only"])
    for name, spec in config_field_specs().items())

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
        raise ValueError(f"parameter '{spec.name}' = {value!r}: expected a "
                         f"{type(d).__name__}")
    if spec.min is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not (spec.min <= value <= spec.max):              # also catches NaN
            raise ValueError(f"parameter '{spec.name}' = {value!r} is out of range "
                             f"[{spec.min}, {spec.max}]")
    if spec.choices is not None and value not in spec.choices:
        raise ValueError(f"parameter '{spec.name}' = {value!r} is not one of "
                         f"{list(spec.choices)}")


def plant_config_from_values(values: Dict[str, Any]) -> CrawlerConfig:
    """CrawlerConfig from the parameter values; ValueError (naming the field) if invalid."""
    kwargs = {}
    for p in PLANT_PARAMS:
        v = values.get(p.name, p.default)
        if isinstance(p.default, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        kwargs[p.name] = v
    return CrawlerConfig(**kwargs)
