"""Declare ``kac_ros_common.schema`` specs on a node and read them back, checked.

Every node declares its parameters through :func:`declare_all`: the descriptor carries the
description (with unit and range), the read-only flag and an Integer/FloatingPointRange, so
rclpy itself refuses a wrong type or an out-of-range value, in a parameter file and in a
runtime ``set_parameters``. What rclpy cannot express (choices, exclusive bounds, NaN) is
checked by :meth:`Spec.coerce`; a ``*_topic`` parameter must be a valid topic name.
:func:`refuse_undeclared` then refuses any override in the node's parameter file that no spec
declared.
"""
from __future__ import annotations

import sys
from typing import Any, Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter

from kac_ros_common.schema import Spec, unknown_names

_FMAX = sys.float_info.max
_IMAX = 2**63 - 1


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The ParameterDescriptor of ``spec``: description, read_only and its numeric range."""
    d = ParameterDescriptor(description=spec.help(), read_only=spec.read_only)
    default = spec.default
    if isinstance(default, tuple) and default and not isinstance(default[0], (tuple, str)):
        default = default[0]              # a list of numbers: the range is per element
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        return d
    lo = -_FMAX if spec.min is None else spec.min
    hi = _FMAX if spec.max is None else spec.max
    if isinstance(default, int):
        d.integer_range = [IntegerRange(from_value=int(max(lo, -_IMAX)),
                                        to_value=int(min(hi, _IMAX)), step=1)]
    else:
        d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                     step=0.0)]
    return d


def declare(node, spec: Spec) -> Any:
    """Declare ``spec`` on ``node`` and return its value, coerced to the spec's type.
    ValueError naming the node and the parameter if the value given is refused."""
    default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
    if default == []:
        # rclpy types an empty list as a byte array, which refuses a list of numbers given
        # for it: an empty default is declared as a (not yet set) double array instead
        default = Parameter.Type.DOUBLE_ARRAY
    try:
        value = node.declare_parameter(spec.name, default, descriptor(spec)).value
    except ParameterException as exc:
        raise ValueError(f"{node.get_name()}: parameter '{spec.name}': {exc}") from None
    if value is None:                     # the empty double array above, not given
        value = spec.default
    if hasattr(value, "tolist"):          # array.array for integer/double arrays
        value = value.tolist()
    try:
        value = spec.coerce(value)
    except ValueError as exc:
        raise ValueError(f"{node.get_name()}: {exc}") from None
    if spec.name.endswith("_topic"):       # a topic name rclpy would refuse with a traceback
        check_topic_name(node.get_name(), spec.name, value, node.get_namespace())
    return value


def check_topic_name(node_name: str, parameter: str, value: str, namespace: str = "/") -> None:
    """ValueError naming the node and the parameter if ``value`` is not a valid ROS topic
    name, relative names expanded as the node would (rclpy's own rules, the first line of
    its explanation)."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_topic_name import validate_topic_name
    try:
        validate_topic_name(value)
        validate_full_topic_name(expand_topic_name(value, node_name, namespace))
    except (InvalidTopicNameException, ValueError) as exc:
        reason = str(exc).splitlines()[0].replace("Invalid topic name: ", "")
        raise ValueError(f"{node_name}: parameter '{parameter}' = {value!r} is not a valid "
                         f"topic name: {reason}") from None


def declare_all(node, specs: Iterable[Spec]) -> dict[str, Any]:
    """Declare every spec (:func:`declare`); ``{name: value}`` in declaration order."""
    return {spec.name: declare(node, spec) for spec in specs}


def refuse_undeclared(node, known: Iterable[str] = ()) -> None:
    """ValueError naming the node and every override (``--params-file``, ``-p``) it neither
    declared nor lists in ``known`` (names it accepts without declaring them, e.g. another
    controller's parameters in a shared file), each with the nearest name.

    rclpy drops overrides that are never declared without a word, so a typo such as
    ``critic.widow`` would silently run with the default. rclpy keeps the overrides in
    ``Node._parameter_overrides`` (no public accessor)."""
    accepted = set(known) | set(node._parameters)
    problems = unknown_names(node._parameter_overrides, accepted)
    if problems:
        raise ValueError(f"{node.get_name()}: unknown parameter {', '.join(problems)}: not a "
                         "parameter of this node; refused rather than ignored")
