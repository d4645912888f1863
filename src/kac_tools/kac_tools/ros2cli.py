"""ros2cli's graph commands where no ros2cli is installed (ROS 2 from PyPI), for scripts/bin/ros2.

    ros2 topic list|info|echo|hz|pub|type     ros2 node list|info
    ros2 param list|get|set|describe|dump|load|delete
    ros2 service list|type|call               ros2 interface show
    ros2 bag info|play|record                 (ros2 run / ros2 pkg: scripts/bin/ros2 itself)

Command names, arguments and output follow ros2cli (and rosbag2 for ``ros2 bag info``), so a
script that parses ros2cli's text reads this one's the same way. rclpy is the only ROS import:
the YAML conversion of messages (rosidl_runtime_py's ``message_to_yaml`` and
``set_message_fields``) and the interface text (ros2interface's ``show``) are rewritten here.

Differences from ros2cli, all on purpose:

- There is no daemon. Every command discovers the graph itself, like ros2cli's
  ``--no-daemon``: it spins ``--spin-time`` seconds (0.5 s), and for lists until another
  participant shows (at most FIRST_S; discovery can take seconds on a loaded machine) and the
  graph has stopped changing (at most DISCOVERY_MAX_S more); a command about one topic, node or
  service waits until that name shows (at most LOOKUP_S). ``--no-daemon`` changes nothing.
- A topic, node or service that does not show is one line on stderr and exit 1; nothing waits
  for ever (``topic hz`` and ``service call`` included). No traceback reaches the user.
- Parameter service requests unanswered for RESEND_S are sent again (a request made right after
  discovery can be lost, NOTES.md); get, list, describe and set are safe to repeat.
- ``ros2 bag`` works on the project's bags with the project's tools: ``info`` reads
  metadata.yaml as rosbag2 does (or the .mcap file itself), ``play`` is ``kac_tools play`` and
  ``record`` is ``kac_tools recorder``, with rosbag2's option names where both have them.
"""
from __future__ import annotations

import argparse
import array
import importlib
import os
import re
import signal
import sys
import time
from collections import OrderedDict
from pathlib import Path

SPIN_TIME_S = 0.5          # ros2cli's DirectNode: discovery time before a command looks [s]
FIRST_S = 3.0              # lists: at most this long for a first other participant [s]
DISCOVERY_MAX_S = 5.0      # lists: at most this long more, until the graph is quiet [s]
QUIET_S = 1.5              # ... quiet = unchanged this long [s]
LOOKUP_S = 5.0             # one named topic / service: wait at most this long for it [s]
SERVICE_WAIT_S = 10.0      # service call: wait at most this long for the server [s]
RESEND_S = 10.0            # parameter services: a request unanswered this long is sent again
CALL_TIMEOUT_S = 60.0      # ... and given up after this long [s]
DEFAULT_TRUNCATE_LENGTH = 128
HZ_WINDOW = 10000
NODE_PREFIX = "_ros2cli"   # ros2cli's hidden node name prefix

VERBS = {
    "topic": ("list", "info", "echo", "hz", "pub", "type"),
    "node": ("list", "info"),
    "param": ("list", "get", "set", "describe", "dump", "load", "delete"),
    "service": ("list", "type", "call"),
    "interface": ("show",),
    "bag": ("info", "play", "record"),
}


class CliError(Exception):
    """One line for the user (stderr), exit 1: ros2cli's ``return 'message'``."""


# ------------------------------------------------------------------------------------ discovery

class Direct:
    """A hidden node of its own (ros2cli's DirectNode) on this shell's ROS_DOMAIN_ID."""

    def __init__(self, args=None, node_name: str | None = None, parameter_services=False):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        use_sim_time = bool(getattr(args, "use_sim_time", False))
        self.node = rclpy.create_node(
            node_name or f"{NODE_PREFIX}_{os.getpid()}", context=self.context,
            start_parameter_services=parameter_services,
            parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)],
            automatically_declare_parameters_from_overrides=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_time = float(getattr(args, "spin_time", SPIN_TIME_S) or 0.0)
        self.spin(self.spin_time)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(0.05, left))

    def _snapshot(self):
        n = self.node
        return (sorted(n.get_node_names_and_namespaces()),
                sorted((t, tuple(ty)) for t, ty in n.get_topic_names_and_types()),
                sorted((s, tuple(ty)) for s, ty in n.get_service_names_and_types()))

    def settle(self) -> None:
        """Spin until another participant shows (at most FIRST_S: discovery of a new
        participant can take seconds on a loaded machine), then until the graph has not changed
        for QUIET_S (at most DISCOVERY_MAX_S)."""
        self.wait(lambda: len(self.node.get_node_names_and_namespaces()) > 1, FIRST_S)
        deadline = time.monotonic() + DISCOVERY_MAX_S
        last, since = self._snapshot(), time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - since < QUIET_S:
            self.spin(0.05)
            now = self._snapshot()
            if now != last:
                last, since = now, time.monotonic()

    def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() > deadline:
                return False
            self.spin(0.05)

    def until_done(self, future, timeout: float | None = None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not future.done():
            if deadline is not None and time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    # graph queries, ros2cli's api
    def topics(self, hidden: bool = False):
        from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
        return [(n, t) for n, t in self.node.get_topic_names_and_types()
                if hidden or not topic_or_service_is_hidden(n)]

    def services(self, hidden: bool = False):
        from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
        return [(n, t) for n, t in self.node.get_service_names_and_types()
                if hidden or not topic_or_service_is_hidden(n)]

    def nodes(self, hidden: bool = False) -> list[str]:
        return [ns + ("" if ns.endswith("/") else "/") + name
                for name, ns in self.node.get_node_names_and_namespaces()
                if hidden or (name and not name.startswith("_"))]

    def topic_types(self, topic: str, timeout: float = LOOKUP_S) -> list[str] | None:
        found = {}

        def seen():
            for name, types in self.topics(hidden=True):
                if name == topic and types:
                    found["types"] = types
                    return True
            return False
        return found["types"] if self.wait(seen, timeout) else None

    def wait_for_node(self, name: str, hidden: bool, timeout: float) -> bool:
        return self.wait(lambda: name in self.nodes(hidden), timeout)


def _spin_arguments(p: argparse.ArgumentParser, daemon: bool = True, sim: bool = True) -> None:
    p.add_argument("--spin-time", type=float, default=SPIN_TIME_S,
                   help="Spin time in seconds to wait for discovery (there is no daemon here)")
    if sim:
        p.add_argument("-s", "--use-sim-time", action="store_true",
                       help="Enable ROS simulation time")
    if daemon:
        p.add_argument("--no-daemon", action="store_true",
                       help="Accepted for ros2cli compatibility: there is never a daemon here")


def absolute_name(name: str | None) -> str | None:
    if not name:
        return None
    return name if name.startswith("/") else "/" + name


def split_node_name(full: str) -> tuple[str, str]:
    full = absolute_name(full)
    namespace, base = full.rsplit("/", 1)
    return base, namespace or "/"


def _is_hidden_name(name: str) -> bool:
    return any(part.startswith("_") for part in name.split("/"))


# ------------------------------------------------------------------- interfaces and message YAML

def get_interface(identifier: str, kind: str):
    """'pkg/kind/Name' or 'pkg/Name' -> the generated class; ValueError if it is not one."""
    parts = identifier.split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(identifier)
    try:
        cls = getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (AttributeError, ModuleNotFoundError, ValueError):
        raise ValueError(identifier) from None
    wanted = hasattr(cls, "SLOT_TYPES") if kind == "msg" else (
        hasattr(cls, "Request") and hasattr(cls, "Response"))
    if not wanted:
        raise ValueError(identifier)
    return cls


def _class_of(namespaced_type):
    module = importlib.import_module(".".join(namespaced_type.namespaces))
    return getattr(module, namespaced_type.name)


def _type_name(value_type) -> str:
    from rosidl_parser import definition as d
    if isinstance(value_type, d.BasicType):
        return value_type.typename
    if isinstance(value_type, d.AbstractString):
        return "string"
    if isinstance(value_type, d.AbstractWString):
        return "wstring"
    if isinstance(value_type, d.NamedType):
        return value_type.name
    if isinstance(value_type, d.NamespacedType):
        return "/".join(value_type.namespaced_name())
    return "unknown"


def _abbreviate_array_info(value, field_type) -> str:
    from rosidl_parser import definition as d
    name = _type_name(field_type.value_type)
    if isinstance(field_type, d.Array):
        return f"<array type: {name}[{field_type.size}]>"
    if isinstance(field_type, d.BoundedSequence):
        return f"<sequence type: {name}[{field_type.maximum_size}], length: {len(value)}>"
    if isinstance(field_type, d.UnboundedSequence):
        return f"<sequence type: {name}, length: {len(value)}>"
    return "unknown"


def message_to_ordereddict(msg, *, truncate_length=None, no_arr=False, no_str=False) -> OrderedDict:
    """rosidl_runtime_py.convert.message_to_ordereddict."""
    d = OrderedDict()
    for name, field_type in zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES):
        d[name] = _convert_value(getattr(msg, name, None), field_type=field_type,
                                 truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return d


def _convert_value(value, *, field_type=None, truncate_length=None, no_arr=False, no_str=False):
    import numpy
    if isinstance(value, bytes):
        if truncate_length is not None and len(value) > truncate_length:
            value = "".join(chr(c) for c in value[:truncate_length]) + "..."
        else:
            value = "".join(chr(c) for c in value)
    elif isinstance(value, str):
        if no_str:
            value = f"<string length: <{len(value)}>>"
        elif truncate_length is not None and len(value) > truncate_length:
            value = value[:truncate_length] + "..."
    elif isinstance(value, (list, tuple, array.array, numpy.ndarray)):
        kind = tuple if isinstance(value, tuple) else list
        if no_arr and field_type is not None:
            value = _abbreviate_array_info(value, field_type)
        elif truncate_length is not None and len(value) > truncate_length:
            value = kind([_convert_value(v, truncate_length=truncate_length, no_arr=no_arr,
                                         no_str=no_str) for v in value[:truncate_length]] + ["..."])
        else:
            value = kind([_convert_value(v, truncate_length=truncate_length, no_arr=no_arr,
                                         no_str=no_str) for v in value])
    elif isinstance(value, dict):
        value = {_convert_value(k): _convert_value(v, truncate_length=truncate_length,
                                                   no_arr=no_arr, no_str=no_str)
                 for k, v in value.items()}
    elif isinstance(value, numpy.number):
        value = value.item()
    elif not isinstance(value, (bool, float, int)) and value is not None:
        value = message_to_ordereddict(value, truncate_length=truncate_length, no_arr=no_arr,
                                       no_str=no_str)
    return value


def _yaml_dumper():
    import yaml

    class Dumper(yaml.Dumper):
        pass

    def ordered(dumper, data):
        return yaml.nodes.MappingNode("tag:yaml.org,2002:map",
                                      [(dumper.represent_data(k), dumper.represent_data(v))
                                       for k, v in data.items()])
    Dumper.add_representer(OrderedDict, ordered)
    return Dumper


def message_to_yaml(msg, *, truncate_length=None, no_arr=False, no_str=False,
                    flow_style=False) -> str:
    """rosidl_runtime_py.message_to_yaml: the fields in .msg order, block style."""
    import yaml
    return yaml.dump(message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr,
                                            no_str=no_str),
                     Dumper=_yaml_dumper(), allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style)


def message_to_csv(msg, *, truncate_length=None, no_arr=False, no_str=False) -> str:
    """rosidl_runtime_py.message_to_csv."""
    import numpy

    def to_string(val, field_type=None):
        r = ""
        if isinstance(val, (list, tuple, array.array, numpy.ndarray)):
            if no_arr and field_type is not None:
                r = _abbreviate_array_info(val, field_type)
            else:
                for i, v in enumerate(val):
                    if r:
                        r += ","
                    if truncate_length is not None and i >= truncate_length:
                        r += "..."
                        break
                    r += to_string(v)
        elif isinstance(val, (bool, bytes, float, int, str, numpy.number)):
            if no_str and isinstance(val, str):
                val = f"<string length: <{len(val)}>>"
            elif isinstance(val, (bytes, str)):
                if truncate_length is not None and len(val) > truncate_length:
                    val = val[:truncate_length] + (b"..." if isinstance(val, bytes) else "...")
            r = str(val)
        else:
            r = message_to_csv(val, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
        return r
    return ",".join(to_string(getattr(msg, name), t)
                    for name, t in zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES))


def set_message_fields(msg, values, expand_header_auto=False, expand_time_now=False) -> list:
    """rosidl_runtime_py.set_message_fields: ``values`` (a dict from YAML) into ``msg``;
    returns setters for the 'auto' headers and 'now' times to stamp at publication."""
    import numpy
    from rosidl_parser.definition import AbstractNestedType, NamespacedType

    stamps: list = []

    def fill(msg, values):
        try:
            items = values.items()
        except AttributeError:
            raise TypeError(f"Value '{values}' is expected to be a dictionary but is a "
                            f"{type(values).__name__}") from None
        slot_types = dict(zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES))
        for name, given in items:
            field = getattr(msg, name)
            field_type = type(field)
            qualified = f"{field_type.__module__}.{field_type.__name__}"
            if field_type is array.array:
                value = field_type(field.typecode, given)
            elif field_type is numpy.ndarray:
                value = numpy.array(given, dtype=field.dtype)
            elif type(given) is field_type:
                value = given
            elif qualified == "std_msgs.msg._header.Header" and given == "auto" and expand_header_auto:
                stamps.append(lambda stamp, f=field: setattr(f, "stamp", stamp))
                continue
            elif qualified == "builtin_interfaces.msg._time.Time" and given == "now" and expand_time_now:
                stamps.append(lambda stamp, m=msg, n=name: setattr(m, n, stamp))
                continue
            else:
                try:
                    value = field_type(given)
                except TypeError:
                    value = field_type()
                    fill(value, given)
            rosidl_type = slot_types[name]
            if isinstance(rosidl_type, AbstractNestedType) and \
                    isinstance(rosidl_type.value_type, NamespacedType):
                element = _class_of(rosidl_type.value_type)
                for i in range(len(value)):
                    sub = element()
                    fill(sub, value[i])
                    value[i] = sub
            setattr(msg, name, value)
    fill(msg, values)
    return stamps


def _load_yaml_values(text: str):
    import yaml
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CliError(f"The passed value is not valid YAML: {' '.join(str(exc).split())}") from None


# ---------------------------------------------------------------------------------------- topic

def _qos_arguments(p, what: str, default_profile: str) -> None:
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                           QoSPresetProfiles, QoSReliabilityPolicy)
    p.add_argument("--qos-profile", choices=QoSPresetProfiles.short_keys(),
                   default=default_profile,
                   help=f"Quality of service preset profile to {what} with (default: "
                        f"{default_profile})")
    p.add_argument("--qos-depth", metavar="N", type=int,
                   help=f"Queue size setting to {what} with")
    p.add_argument("--qos-history", choices=QoSHistoryPolicy.short_keys())
    p.add_argument("--qos-reliability", choices=QoSReliabilityPolicy.short_keys(),
                   help=f"Quality of service reliability setting to {what} with (default: "
                        "compatible with the running endpoints)")
    p.add_argument("--qos-durability", choices=QoSDurabilityPolicy.short_keys(),
                   help=f"Quality of service durability setting to {what} with (default: "
                        "compatible with the running endpoints)")
    p.add_argument("--qos-liveliness", choices=QoSLivelinessPolicy.short_keys())
    p.add_argument("--qos-liveliness-lease-duration-seconds", type=float)


def _configure_qos(profile, args):
    """ros2topic.api.profile_configure_short_keys."""
    from rclpy.duration import Duration
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                           QoSReliabilityPolicy)
    if args.qos_history:
        profile.history = QoSHistoryPolicy.get_from_short_key(args.qos_history)
    if args.qos_durability:
        profile.durability = QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_reliability:
        profile.reliability = QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
    if args.qos_liveliness:
        profile.liveliness = QoSLivelinessPolicy.get_from_short_key(args.qos_liveliness)
    lease = args.qos_liveliness_lease_duration_seconds
    if lease and lease >= 0:
        profile.liveliness_lease_duration = Duration(seconds=lease)
    if args.qos_depth and args.qos_depth >= 0:
        profile.depth = args.qos_depth
    elif profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
        profile.depth = 1
    return profile


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("Expects a floating point number") from None
    if value <= 0.0:
        raise argparse.ArgumentTypeError("Value must be positive")
    return value


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value <= 0:
        raise argparse.ArgumentTypeError("value must be a positive integer")
    return value


def _nonnegative_int(text):
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError("value must be a non-negative integer")
    return value


def _topic_parsers(sub):
    p = sub.add_parser("list", help="Output a list of available topics")
    _spin_arguments(p)
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the topic type")
    p.add_argument("-c", "--count-topics", action="store_true",
                   help="Only display the number of topics discovered")
    p.add_argument("--include-hidden-topics", action="store_true", help="Consider hidden topics as well")
    p.add_argument("-v", "--verbose", action="store_true", help="List full details about each topic")
    p.set_defaults(run=topic_list)

    p = sub.add_parser("info", help="Print information about a topic")
    _spin_arguments(p)
    p.add_argument("topic_name", help="Name of the ROS topic to get info (e.g. '/chatter')")
    p.add_argument("--verbose", "-v", action="store_true",
                   help="Prints detailed information like the node name, node namespace, topic "
                        "type, topic type hash, GUID, and QoS Profile of the publishers and "
                        "subscribers to this topic")
    p.set_defaults(run=topic_info)

    p = sub.add_parser("type", help="Print a topic's type")
    _spin_arguments(p)
    p.add_argument("topic_name", help="Name of the ROS topic to get type (e.g. '/chatter')")
    p.add_argument("--include-hidden-topics", action="store_true", help="Consider hidden topics as well")
    p.set_defaults(run=topic_type)

    p = sub.add_parser("echo", help="Output messages from a topic")
    _spin_arguments(p)
    p.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument("message_type", nargs="?", help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    _qos_arguments(p, "subscribe", "sensor_data")
    p.add_argument("--csv", action="store_true", help="Output all recursive fields separated by commas")
    p.add_argument("--field", type=str, default=None,
                   help="Echo a selected field of a message. Use '.' to select sub-fields")
    p.add_argument("--full-length", "-f", action="store_true",
                   help="Output all elements for arrays, bytes, and string with a length > "
                        "'--truncate-length'")
    p.add_argument("--truncate-length", "-l", type=_nonnegative_int, default=DEFAULT_TRUNCATE_LENGTH,
                   help=f"The length to truncate arrays, bytes, and string to (default: "
                        f"{DEFAULT_TRUNCATE_LENGTH})")
    p.add_argument("--no-arr", action="store_true", help="Don't print array fields of messages")
    p.add_argument("--no-str", action="store_true", help="Don't print string fields of messages")
    p.add_argument("--flow-style", action="store_true", help="Print collections in the flow style")
    p.add_argument("--no-lost-messages", action="store_true", help="Don't report when a message is lost")
    p.add_argument("--raw", action="store_true", help="Echo the raw binary representation")
    p.add_argument("--filter", dest="filter_expr",
                   help="Python expression to filter messages that are printed (m: the message)")
    p.add_argument("--once", action="store_true", help="Print the first message received and then exit.")
    p.add_argument("--timeout", metavar="N", type=_positive_float, default=None,
                   help="Set a timeout in seconds for waiting")
    p.add_argument("--include-message-info", "-i", action="store_true",
                   help="Shows the associated message info.")
    p.add_argument("--clear", "-c", action="store_true", help="Clear screen before printing next message")
    p.add_argument("-n", "--node-name", type=str, default=None,
                   help="The name of the echoing node; by default, a hidden node name")
    p.set_defaults(run=topic_echo)

    p = sub.add_parser("hz", help="Print the average publishing rate to screen (until Ctrl-C)")
    p.add_argument("topic_name", nargs="+", help="Names of the ROS topic to listen to (e.g. '/chatter')")
    p.add_argument("--window", "-w", dest="window_size", type=_positive_int, default=HZ_WINDOW,
                   metavar="WINDOW",
                   help=f"window size, in # of messages, for calculating rate (default: {HZ_WINDOW})")
    p.add_argument("--filter", dest="filter_expr", default=None, metavar="EXPR",
                   help="only measure messages matching the specified Python expression")
    p.add_argument("--wall-time", dest="use_wtime", action="store_true",
                   help="calculates rate using wall time which can be helpful when clock is not "
                        "published during simulation")
    _spin_arguments(p, daemon=False)
    p.set_defaults(run=topic_hz)

    p = sub.add_parser("pub", help="Publish a message to a topic")
    p.add_argument("topic_name", help="Name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument("message_type", help="Type of the ROS message (e.g. 'std_msgs/String')")
    group = p.add_mutually_exclusive_group()
    group.add_argument("values", nargs="?", default="{}",
                       help="Values to fill the message with in YAML format (e.g. 'data: Hello "
                            "World'), otherwise the message will be published with default values")
    group.add_argument("--stdin", action="store_true", help="Read values from standard input")
    p.add_argument("-r", "--rate", metavar="N", type=_positive_float, default=1.0,
                   help="Publishing rate in Hz (default: 1)")
    p.add_argument("-p", "--print", metavar="N", type=int, default=1,
                   help="Only print every N-th published message (default: 1)")
    group = p.add_mutually_exclusive_group()
    group.add_argument("-1", "--once", action="store_true", help="Publish one message and exit")
    group.add_argument("-t", "--times", type=_nonnegative_int, default=0,
                       help="Publish this number of times and then exit")
    p.add_argument("-w", "--wait-matching-subscriptions", type=_nonnegative_int, default=None,
                   help="Wait until finding the specified number of matching subscriptions. "
                        'Defaults to 1 when using "-1"/"--once"/"--times", otherwise to 0.')
    p.add_argument("--max-wait-time-secs", type=_positive_float, default=None,
                   help="The maximum wait time in seconds for --wait-matching-subscriptions")
    p.add_argument("--keep-alive", metavar="N", type=_positive_float, default=0.1,
                   help="Keep publishing node alive for N seconds after the last msg (default: 0.1)")
    p.add_argument("-n", "--node-name", help="Name of the created publishing node")
    _qos_arguments(p, "publish", "default")
    _spin_arguments(p, daemon=False)
    p.set_defaults(run=topic_pub)


def topic_list(args) -> int:
    with Direct(args) as g:
        g.settle()
        topics = g.topics(args.include_hidden_topics)
        counts = {n: (g.node.count_publishers(n), g.node.count_subscribers(n)) for n, _ in topics} \
            if args.verbose else {}
    if args.count_topics:
        print(len(topics))
    elif topics and args.verbose:
        for publisher in (True, False):
            text = ("Published" if publisher else "Subscribed") + " topics:\n"
            for name, types in topics:
                count = counts[name][0 if publisher else 1]
                if count:
                    what = "publisher" if publisher else "subscriber"
                    text += (f" * {name} [{', '.join(types)}] {count} {what}"
                             f"{'s' if count > 1 else ''}\n")
            print(text)
    else:
        for name, types in topics:
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def topic_info(args) -> int:
    with Direct(args) as g:
        types = g.topic_types(args.topic_name)
        if types is None:
            raise CliError(f"Unknown topic '{args.topic_name}'")
        g.settle()   # every endpoint of the topic, not only the first one discovered
        types = g.topic_types(args.topic_name) or types
        if args.verbose:
            # an endpoint's node name arrives a moment after the endpoint (_NODE_NAME_UNKNOWN_)
            n = g.node
            g.wait(lambda: not any(i.node_name.startswith("_NODE_NAME_UNKNOWN")
                                   for i in n.get_publishers_info_by_topic(args.topic_name)
                                   + n.get_subscriptions_info_by_topic(args.topic_name)), LOOKUP_S)
        end = "\n\n" if args.verbose else "\n"
        print("Type: %s" % (types[0] if len(types) == 1 else types), end=end)
        print("Publisher count: %d" % g.node.count_publishers(args.topic_name), end=end)
        if args.verbose:
            for info in g.node.get_publishers_info_by_topic(args.topic_name):
                print(info, end=end)
        print("Subscription count: %d" % g.node.count_subscribers(args.topic_name), end=end)
        if args.verbose:
            for info in g.node.get_subscriptions_info_by_topic(args.topic_name):
                print(info, end=end)
    return 0


def topic_type(args) -> int:
    with Direct(args) as g:
        types = g.topic_types(args.topic_name)
    if types is None or (not args.include_hidden_topics and _is_hidden_name(args.topic_name)):
        raise CliError(f"Unknown topic '{args.topic_name}'")
    for t in types:
        print(t)
    return 0


def _message_class_of_topic(g: Direct, topic: str):
    """ros2topic.api.get_msg_class, waiting at most LOOKUP_S for the topic to show."""
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name
    try:
        expanded = expand_topic_name(topic, g.node.get_name(), g.node.get_namespace())
        validate_full_topic_name(expanded)
    except Exception as exc:  # noqa: BLE001 - rclpy's invalid-name exceptions: one line
        raise CliError(str(exc)) from None
    types = g.topic_types(expanded)
    if types is None:
        raise CliError(f"Could not determine the type for the passed topic '{topic}' (no "
                       f"publisher or subscriber on ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')})")
    if len(types) > 1:
        raise CliError(f"Cannot echo topic '{topic}', as it contains more than one type: "
                       f"[{', '.join(types)}]")
    try:
        return get_interface(types[0], "msg")
    except ValueError:
        raise CliError(f"The message type '{types[0]}' is invalid") from None


def _choose_echo_qos(g: Direct, args):
    """ros2topic echo's choose_qos: compatible with every publisher unless given."""
    from rclpy.qos import QoSDurabilityPolicy, QoSPresetProfiles, QoSReliabilityPolicy
    given = (args.qos_reliability, args.qos_durability, args.qos_depth, args.qos_history,
             args.qos_liveliness, args.qos_liveliness_lease_duration_seconds)
    profile = QoSPresetProfiles.get_from_short_key(args.qos_profile)
    if any(v is not None for v in given):
        return _configure_qos(profile, args)
    infos = g.node.get_publishers_info_by_topic(args.topic_name)
    if not infos:
        return profile
    reliable = sum(i.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE for i in infos)
    transient = sum(i.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    if reliable == len(infos):
        profile.reliability = QoSReliabilityPolicy.RELIABLE
    else:
        if reliable:
            print("Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. "
                  "Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all "
                  "publishers")
        profile.reliability = QoSReliabilityPolicy.BEST_EFFORT
    if transient == len(infos):
        profile.durability = QoSDurabilityPolicy.TRANSIENT_LOCAL
    else:
        if transient:
            print("Some, but not all, publishers are offering QoSDurabilityPolicy.TRANSIENT_LOCAL. "
                  "Falling back to QoSDurabilityPolicy.VOLATILE as it will connect to all "
                  "publishers")
        profile.durability = QoSDurabilityPolicy.VOLATILE
    return profile


def _expression(expr: str):
    try:
        code = compile(expr, "<filter>", "eval")
    except SyntaxError as exc:
        raise CliError(f"Invalid filter expression {expr!r}: {exc.msg}") from None

    def evaluate(m):
        return eval(code, {}, {"m": m})  # noqa: S307 - the user's own expression, as ros2cli
    return evaluate


def topic_echo(args) -> int:
    field = None
    if args.field is not None:
        field = [f for f in args.field.split(".") if f]
        if not field:
            raise CliError(f"Invalid field value '{args.field}'")
    truncate = None if args.full_length else args.truncate_length
    keep = _expression(args.filter_expr) if args.filter_expr else None
    with Direct(args, node_name=args.node_name) as g:
        if args.message_type is None:
            msg_type = _message_class_of_topic(g, args.topic_name)
        else:
            try:
                msg_type = get_interface(args.message_type, "msg")
            except ValueError:
                raise CliError("The passed message type is invalid") from None
        qos = _choose_echo_qos(g, args)
        done = {"stop": False, "error": None}

        def on_message(msg, info=None):
            sub = msg
            if field is not None:
                for f in field:
                    try:
                        sub = getattr(sub, f)
                    except AttributeError as exc:
                        done["error"] = f"Invalid field '{'.'.join(field)}': {exc}"
                        done["stop"] = True
                        return
            if keep is not None and not keep(sub):
                return
            if args.once:
                done["stop"] = True
            if args.clear:
                print("\x1b[H\x1b[2J")
            if not hasattr(sub, "__slots__"):
                if args.include_message_info and info is not None:
                    print("---Got new message, message info:---")
                    print(info)
                    print("---Message data:---")
                print(sub, end="\n---\n")
                return
            if args.csv:
                text = message_to_csv(sub, truncate_length=truncate, no_arr=args.no_arr,
                                      no_str=args.no_str)
                if args.include_message_info and info is not None:
                    text = f"{','.join(str(x) for x in info.values())},{text}"
                print(text)
                return
            if args.include_message_info and info is not None:
                import yaml
                print(yaml.dump(dict(info)), end="---\n")
            print(message_to_yaml(sub, truncate_length=truncate, no_arr=args.no_arr,
                                  no_str=args.no_str, flow_style=args.flow_style), end="---\n")

        callbacks = None
        if not args.no_lost_messages:
            from rclpy.event_handler import SubscriptionEventCallbacks

            def lost(status):
                print("A message was lost!!!\n\ttotal count change:"
                      f"{status.total_count_change}\n\ttotal count: {status.total_count}",
                      end="---\n")
            callbacks = SubscriptionEventCallbacks(message_lost=lost)
        callback = on_message
        if args.include_message_info:
            def callback(msg, info):  # noqa: F811 - rclpy passes the info to a 2-arg callback
                on_message(msg, info)
        try:
            g.node.create_subscription(msg_type, args.topic_name, callback, qos,
                                       event_callbacks=callbacks, raw=args.raw)
        except Exception:  # noqa: BLE001 - e.g. the lost-message event is unsupported
            g.node.create_subscription(msg_type, args.topic_name, callback, qos, raw=args.raw)
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while not done["stop"]:
            if deadline is not None and time.monotonic() > deadline:
                break
            g.executor.spin_once(timeout_sec=0.1)
    if done["error"]:
        raise CliError(done["error"])
    return 0


class TopicHz:
    """ros2topic hz's ROSTopicHz: intervals between arrivals, the last ``window`` of them."""

    def __init__(self, clock, window: int, keep=None):
        self.clock, self.window, self.keep = clock, window, keep
        self.t0: dict[str, int] = {}
        self.tn: dict[str, int] = {}
        self.times: dict[str, list[int]] = {}
        self.printed: dict[str, int] = {}

    def callback(self, msg, topic: str) -> None:
        if self.keep is not None and not self.keep(msg):
            return
        now = self.clock().nanoseconds
        times = self.times.setdefault(topic, [])
        if now == 0:
            if times:
                print("time has reset, resetting counters")
                self.times[topic] = []
            return
        t0 = self.t0.get(topic, -1)
        if t0 < 0 or t0 > now:
            self.t0[topic] = self.tn[topic] = now
            self.times[topic] = []
        else:
            times.append(now - self.tn[topic])
            self.tn[topic] = now
        if len(self.times[topic]) > self.window:
            self.times[topic].pop(0)

    def get_hz(self, topic: str):
        import math
        times = self.times.get(topic)
        if not times or self.tn.get(topic) == self.printed.get(topic):
            return None
        n = len(times)
        mean = sum(times) / n
        rate = 1.0 / mean if mean > 0.0 else 0
        std_dev = math.sqrt(sum((x - mean) ** 2 for x in times) / n)
        self.printed[topic] = self.tn[topic]
        return rate * 1e9, min(times) * 1e-9, max(times) * 1e-9, std_dev * 1e-9, n

    def print_hz(self, topics: list[str]) -> None:
        if len(topics) == 1:
            stat = self.get_hz(topics[0])
            if stat is not None:
                print("average rate: %.3f\n\tmin: %.3fs max: %.3fs std dev: %.5fs window: %s" % stat)
            return
        header = ["topic", "rate", "min_delta", "max_delta", "std_dev", "window"]
        cols = {h: [] for h in header}
        for topic in topics:
            stat = self.get_hz(topic)
            if stat is None:
                continue
            rate, lo, hi, sd, n = stat
            for h, v in zip(header, (topic, f"{rate:.3f}", f"{lo:.3f}", f"{hi:.3f}", f"{sd:.5f}", str(n))):
                cols[h].append(v)
        if not cols["topic"]:
            return
        widths = [max(len(h), *(len(v) for v in cols[h])) for h in header]
        rows = ["   ".join(cols[h][i].ljust(w) for h, w in zip(header, widths))
                for i in range(len(cols["topic"]))]
        print("   ".join(h.center(w) for h, w in zip(header, widths)) + "\n"
              + "=" * (sum(widths) + 3 * (len(header) - 1)) + "\n" + "\n".join(rows) + "\n")


def topic_hz(args) -> int:
    import functools

    from rclpy.clock import Clock, ClockType
    from rclpy.qos import qos_profile_sensor_data
    keep = _expression(args.filter_expr) if args.filter_expr else None
    with Direct(args) as g:
        wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        clock = wall.now if args.use_wtime else g.node.get_clock().now
        hz = TopicHz(clock, args.window_size, keep)
        topics = []
        for topic in args.topic_name:
            msg_type = _message_class_of_topic(g, topic)
            g.node.create_subscription(msg_type, topic, functools.partial(hz.callback, topic=topic),
                                       qos_profile_sensor_data)
            topics.append(topic)
            if len(args.topic_name) > 1:
                print(f"Subscribed to [{topic}]")
        next_print = time.monotonic() + 1.0
        try:
            while True:
                g.executor.spin_once(timeout_sec=0.05)
                if time.monotonic() >= next_print:
                    hz.print_hz(topics)
                    next_print += 1.0
        except KeyboardInterrupt:
            pass
    return 0


def topic_pub(args) -> int:
    import rclpy.qos
    profile = _configure_qos(rclpy.qos.QoSPresetProfiles.get_from_short_key(args.qos_profile), args)
    times = 1 if args.once else args.times
    text = sys.stdin.read() if args.stdin else args.values
    try:
        msg_type = get_interface(args.message_type, "msg")
    except ValueError:
        raise CliError("The passed message type is invalid") from None
    values = _load_yaml_values(text)
    if not isinstance(values, dict):
        raise CliError("The passed value needs to be a dictionary in YAML format")
    wait_subs = args.wait_matching_subscriptions if args.wait_matching_subscriptions is not None \
        else int(times != 0)
    if wait_subs == 0 and args.max_wait_time_secs is not None:
        raise CliError("--max-wait-time-secs option is only effective with "
                       "--wait-matching-subscriptions, --once or --times")
    with Direct(args, node_name=args.node_name) as g:
        pub = g.node.create_publisher(msg_type, args.topic_name, profile)
        waited, ticks = 0.0, 0
        while pub.get_subscription_count() < wait_subs:
            if not ticks:
                print(f"Waiting for at least {wait_subs} matching subscription(s)...")
            if args.max_wait_time_secs is not None and args.max_wait_time_secs <= waited:
                raise CliError(f"Timed out waiting for subscribers: Expected {wait_subs} "
                               f"subcribers but only got {pub.get_subscription_count()} subscribers")
            ticks = (ticks + 1) % 10
            g.spin(0.1)
            waited += 0.1
        msg = msg_type()
        try:
            stamps = set_message_fields(msg, values, expand_header_auto=True, expand_time_now=True)
        except Exception as exc:  # noqa: BLE001 - ros2cli: 'Failed to populate field: ...'
            raise CliError(f"Failed to populate field: {exc}") from None
        print("publisher: beginning loop")
        count = 0

        def publish():
            nonlocal count
            stamp = g.node.get_clock().now().to_msg()
            for setter in stamps:
                setter(stamp)
            count += 1
            if args.print and count % args.print == 0:
                print("publishing #%d: %r\n" % (count, msg))
            pub.publish(msg)
        publish()
        if times != 1:
            period = 1.0 / args.rate
            next_at = time.monotonic() + period
            try:
                while times == 0 or count < times:
                    g.executor.spin_once(timeout_sec=max(0.0, min(0.05, next_at - time.monotonic())))
                    if time.monotonic() >= next_at:
                        publish()
                        next_at += period
            except KeyboardInterrupt:
                return 0
        g.spin(args.keep_alive)
    return 0


# ----------------------------------------------------------------------------------------- node

def _node_parsers(sub):
    p = sub.add_parser("list", help="Output a list of available nodes")
    _spin_arguments(p)
    p.add_argument("-a", "--all", action="store_true", help="Display all nodes even hidden ones")
    p.add_argument("-c", "--count-nodes", action="store_true",
                   help="Only display the number of nodes discovered")
    p.set_defaults(run=node_list)
    p = sub.add_parser("info", help="Output information about a node")
    _spin_arguments(p)
    p.add_argument("node_name", help="Fully qualified node name to request information")
    p.add_argument("--include-hidden", action="store_true",
                   help="Display hidden topics, services, and actions as well")
    p.set_defaults(run=node_info)


def node_list(args) -> int:
    with Direct(args) as g:
        g.settle()
        names = sorted(g.nodes(args.all))
    if args.count_nodes:
        print(len(names))
    elif names:
        if len(set(names)) < len(names):
            print("WARNING: Be aware that there are nodes in the graph that share an exact name, "
                  "which can have unintended side effects.", file=sys.stderr)
        print(*names, sep="\n")
    return 0


def node_info(args) -> int:
    import rclpy.action
    wanted = args.node_name

    def show(entries):
        lines = [4 * " " + name + ": " + ", ".join(types) for name, types in entries
                 if args.include_hidden or not _is_hidden_name(name)]
        print(*lines, sep="\n")

    with Direct(args) as g:
        if not g.wait_for_node(wanted, args.include_hidden, LOOKUP_S):
            raise CliError(f"Unable to find node '{wanted}'")
        g.settle()   # every endpoint of the node, not only the first ones discovered
        count = g.nodes(args.include_hidden).count(wanted)
        if count > 1:
            print(f'There are {count} nodes in the graph with the exact name "{wanted}". '
                  "You are seeing information about only one of them.", file=sys.stderr)
        name, namespace = split_node_name(wanted)
        n = g.node
        print(wanted)
        print("  Subscribers:")
        show(n.get_subscriber_names_and_types_by_node(name, namespace))
        print("  Publishers:")
        show(n.get_publisher_names_and_types_by_node(name, namespace))
        print("  Service Servers:")
        show(n.get_service_names_and_types_by_node(name, namespace))
        print("  Service Clients:")
        show(n.get_client_names_and_types_by_node(name, namespace))
        print("  Action Servers:")
        show(rclpy.action.get_action_server_names_and_types_by_node(n, name, namespace))
        print("  Action Clients:")
        show(rclpy.action.get_action_client_names_and_types_by_node(n, name, namespace))
    return 0


# ---------------------------------------------------------------------------------------- param

PARAM_TYPES = {0: "not set", 1: "boolean", 2: "integer", 3: "double", 4: "string",
               5: "byte array", 6: "boolean array", 7: "integer array", 8: "double array",
               9: "string array"}


def _param_parser(sub, name, help_text, run, *, names: str | None = None, timeout=True):
    p = sub.add_parser(name, help=help_text)
    _spin_arguments(p)
    p.add_argument("node_name", help="Name of the ROS node")
    p.add_argument("--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well")
    if names == "one":
        p.add_argument("parameter_name", help="Name of the parameter")
    elif names == "many":
        p.add_argument("parameter_names", nargs="+", help="Names of the parameters")
    if timeout:
        p.add_argument("--timeout", metavar="N", type=int, default=1,
                       help="Wait for N seconds until node becomes available (default %(default)s sec)")
    p.set_defaults(run=run)
    return p


def _param_parsers(sub):
    p = sub.add_parser("list", help="Output a list of available parameters")
    _spin_arguments(p)
    p.add_argument("node_name", nargs="?", help="Name of the ROS node")
    p.add_argument("--filter", nargs=1, help="Only parameters matching the regex expression will be showed")
    p.add_argument("--include-hidden-nodes", action="store_true", help="Consider hidden nodes as well")
    p.add_argument("--param-prefixes", nargs="+", default=[],
                   help="Only list parameters with the provided prefixes")
    p.add_argument("--param-type", action="store_true", help="Print parameter types with parameter names")
    p.set_defaults(run=param_list)
    p = _param_parser(sub, "get", "Get parameter", param_get, names="one")
    p.add_argument("--hide-type", action="store_true", help="Hide the type information")
    p = _param_parser(sub, "set", "Set parameter (through the node's own validation)", param_set,
                      names="one")
    p.add_argument("value", help="Value of the parameter")
    _param_parser(sub, "describe", "Show descriptive information about declared parameters",
                  param_describe, names="many")
    _param_parser(sub, "dump", "Show all of the parameters of a node in a YAML file format",
                  param_dump)
    p = _param_parser(sub, "load", "Load parameter file for a node", param_load)
    p.add_argument("parameter_file", help="Parameter file")
    p.add_argument("--no-use-wildcard", action="store_true",
                   help="Do not load parameters in the '/**' namespace into the node")
    _param_parser(sub, "delete", "Delete parameter", param_delete, names="many")


class ParamClient:
    """rclpy's AsyncParameterClient, each request sent again every RESEND_S until answered."""

    def __init__(self, g: Direct, node_name: str):
        from rclpy.parameter_client import AsyncParameterClient
        self.g, self.node_name = g, node_name
        self.client = AsyncParameterClient(g.node, node_name)
        if not g.wait(self.client.services_are_ready, 5.0):
            raise CliError(f"Wait for service timed out waiting for parameter services for node "
                           f"{node_name}")

    def call(self, what: str, send):
        futures = [send()]
        sent = start = time.monotonic()
        while not any(f.done() for f in futures):
            now = time.monotonic()
            if now - start > CALL_TIMEOUT_S:
                raise CliError(f"Exception while calling service of node '{self.node_name}': "
                               f"no reply to {what} within {CALL_TIMEOUT_S:.0f} s")
            if now - sent > RESEND_S:
                futures.append(send())
                sent = now
            self.g.executor.spin_once(timeout_sec=0.05)
        future = next(f for f in futures if f.done())
        if future.result() is None:
            raise CliError(f"Exception while calling service of node '{self.node_name}': "
                           f"{future.exception()}")
        return future.result()

    def list(self, prefixes=None):
        return self.call("list_parameters", lambda: self.client.list_parameters(prefixes=prefixes))

    def get(self, names):
        return self.call("get_parameters", lambda: self.client.get_parameters(names))

    def set(self, parameters):
        return self.call("set_parameters", lambda: self.client.set_parameters(parameters))

    def describe(self, names):
        return self.call("describe_parameters", lambda: self.client.describe_parameters(names))


def _param_node(args, g: Direct) -> str:
    name = absolute_name(args.node_name)
    # ros2cli's --timeout counts after a daemon has discovered the graph; here discovery itself
    # takes seconds on a loaded machine, so the wait is at least LOOKUP_S
    if not g.wait_for_node(name, args.include_hidden_nodes, max(args.timeout, LOOKUP_S)):
        raise CliError("Node not found")
    return name


def param_list(args) -> int:
    with Direct(args) as g:
        g.settle()
        nodes = sorted(set(g.nodes(args.include_hidden_nodes)))
        wanted = absolute_name(args.node_name)
        if wanted:
            if wanted not in nodes and not g.wait_for_node(wanted, args.include_hidden_nodes, LOOKUP_S):
                raise CliError("Node not found")
            nodes = [wanted]
        regex = re.compile(args.filter[0]) if args.filter else None
        for node in nodes:
            try:
                client = ParamClient(g, node)
                names = sorted(client.list(args.param_prefixes).result.names)
            except CliError as exc:
                print(exc, file=sys.stderr)
                continue
            if regex is not None:
                names = [n for n in names if regex.match(n)]
            if not args.node_name and names:
                print(f"{node}:")
            types = {}
            if args.param_type and names:
                types = {d.name: PARAM_TYPES.get(d.type, str(d.type))
                         for d in client.describe(names).descriptors}
            for n in names:
                print(f"  {n} (type: {types.get(n, 'not set')})" if args.param_type else f"  {n}")
    return 0


def _value_label(pvalue):
    t = pvalue.type
    if t == 1:
        return "Boolean value is:", pvalue.bool_value
    if t == 2:
        return "Integer value is:", pvalue.integer_value
    if t == 3:
        return "Double value is:", pvalue.double_value
    if t == 4:
        return "String value is:", pvalue.string_value
    if t == 5:
        return "Byte values are:", pvalue.byte_array_value
    if t == 6:
        return "Boolean values are:", pvalue.bool_array_value
    if t == 7:
        return "Integer values are:", list(pvalue.integer_array_value)
    if t == 8:
        return "Double values are:", list(pvalue.double_array_value)
    if t == 9:
        return "String values are:", pvalue.string_array_value
    if t == 0:
        return "Parameter not set.", None
    raise CliError(f"Unknown parameter type '{t}'")


def param_get(args) -> int:
    with Direct(args) as g:
        node = _param_node(args, g)
        response = ParamClient(g, node).get([args.parameter_name])
    if not response.values:
        raise CliError("Parameter not set")
    label, value = _value_label(response.values[0])
    if args.hide_type:
        print(value)
    elif value is not None:
        print(label, value)
    else:
        print(label)
    return 0


def _set_result(result, ok: str, failed: str) -> None:
    if result.successful:
        print(ok + (": " + result.reason if result.reason else ""))
    else:
        print(failed + (": " + result.reason if result.reason else ""), file=sys.stderr)


def param_set(args) -> int:
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import get_parameter_value
    with Direct(args) as g:
        node = _param_node(args, g)
        parameter = Parameter(name=args.parameter_name,
                              value=get_parameter_value(string_value=args.value))
        response = ParamClient(g, node).set([parameter])
    _set_result(response.results[0], "Set parameter successful", "Setting parameter failed")
    return 0


def param_delete(args) -> int:
    from rcl_interfaces.msg import Parameter, ParameterValue
    with Direct(args) as g:
        node = _param_node(args, g)
        client = ParamClient(g, node)
        for name in args.parameter_names:
            response = client.set([Parameter(name=name, value=ParameterValue(type=0))])
            _set_result(response.results[0], "Deleted parameter successfully",
                        "Deleting parameter failed")
    return 0


def param_describe(args) -> int:
    with Direct(args) as g:
        node = _param_node(args, g)
        response = ParamClient(g, node).describe(args.parameter_names)
    for d in response.descriptors:
        print("Parameter name:", d.name)
        print("  Type:", PARAM_TYPES.get(d.type, str(d.type)))
        if d.description:
            print("  Description:", d.description)
        print("  Constraints:")
        if d.read_only:
            print("    Read only: true")
        ranges = list(d.floating_point_range) + list(d.integer_range)
        if ranges:
            print("    Min value:", ranges[0].from_value)
            print("    Max value:", ranges[0].to_value)
            if ranges[0].step:
                print("    Step:", ranges[0].step)
        if d.additional_constraints:
            print("    Additional constraints:", d.additional_constraints)
    return 0


def param_dump(args) -> int:
    import yaml
    from rclpy.parameter import PARAMETER_SEPARATOR_STRING, parameter_value_to_python
    with Direct(args) as g:
        node = _param_node(args, g)
        client = ParamClient(g, node)
        names = sorted(client.list().result.names)
        values = client.get(names).values if names else []
    out = {node: {"ros__parameters": {}}}

    def insert(d, key, value):
        head, sep, rest = key.partition(PARAMETER_SEPARATOR_STRING)
        if sep:
            insert(d.setdefault(head, {}), rest, value)
        else:
            d[key] = value
    for name, value in zip(names, values):
        insert(out[node]["ros__parameters"], name, parameter_value_to_python(value))
    print(yaml.dump(out, default_flow_style=False))
    return 0


def param_load(args) -> int:
    from rclpy.parameter import parameter_dict_from_yaml_file
    path = Path(args.parameter_file)
    if not path.is_file():
        raise CliError(f"Parameter file '{path}' does not exist")
    with Direct(args) as g:
        node = _param_node(args, g)
        name, namespace = split_node_name(node)
        try:
            params = parameter_dict_from_yaml_file(str(path), not args.no_use_wildcard,
                                                   target_nodes=[node])
        except Exception as exc:  # noqa: BLE001 - rclpy's RuntimeError/yaml errors: one line
            raise CliError(f"{path}: {' '.join(str(exc).split())}") from None
        if not params:
            raise CliError(f"{path} holds no parameters for {node}")
        client = ParamClient(g, node)
        response = client.set(list(params.values()))
    for parameter, result in zip(params.values(), response.results):
        _set_result(result, f"Set parameter {parameter.name} successful",
                    f"Set parameter {parameter.name} failed")
    return 0


# -------------------------------------------------------------------------------------- service

def _service_parsers(sub):
    p = sub.add_parser("list", help="Output a list of available services")
    _spin_arguments(p)
    p.add_argument("-t", "--show-types", action="store_true", help="Additionally show the service type")
    p.add_argument("-c", "--count-services", action="store_true",
                   help="Only display the number of services discovered")
    p.add_argument("--include-hidden-services", action="store_true",
                   help="Consider hidden services as well")
    p.set_defaults(run=service_list)
    p = sub.add_parser("type", help="Output a service's type")
    _spin_arguments(p)
    p.add_argument("service_name", help="Name of the ROS service to get type (e.g. '/talker/list_parameters')")
    p.set_defaults(run=service_type)
    p = sub.add_parser("call", help="Call a service")
    p.add_argument("service_name", help="Name of the ROS service to call to (e.g. '/add_two_ints')")
    p.add_argument("service_type", help="Type of the ROS service (e.g. 'std_srvs/srv/Empty')")
    group = p.add_mutually_exclusive_group()
    group.add_argument("values", nargs="?", default="{}",
                       help="Values to fill the service request with in YAML format (e.g. "
                            "'{a: 1, b: 2}'), otherwise the request has default values")
    group.add_argument("--stdin", action="store_true", help="Read values from standard input")
    p.add_argument("-r", "--rate", metavar="N", type=float, help="Repeat the call at a specific rate in Hz")
    _spin_arguments(p, daemon=False)
    p.set_defaults(run=service_call)


def service_list(args) -> int:
    with Direct(args) as g:
        g.settle()
        services = g.services(args.include_hidden_services)
    if args.count_services:
        print(len(services))
    else:
        for name, types in services:
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def service_type(args) -> int:
    with Direct(args) as g:
        found = {}

        def seen():
            for name, types in g.services(hidden=True):
                if name == args.service_name and types:
                    found["types"] = types
                    return True
            return False
        if not g.wait(seen, LOOKUP_S):
            raise CliError(f"Unknown service '{args.service_name}'")
    for t in found["types"]:
        print(t)
    return 0


def service_call(args) -> int:
    if args.rate is not None and args.rate <= 0:
        raise CliError("rate must be greater than zero")
    period = 1.0 / args.rate if args.rate else None
    try:
        srv_type = get_interface(args.service_type, "srv")
    except ValueError:
        raise CliError("The passed service type is invalid") from None
    values = _load_yaml_values(sys.stdin.read() if args.stdin else args.values)
    request = srv_type.Request()
    try:
        set_message_fields(request, values or {})
    except Exception as exc:  # noqa: BLE001 - ros2cli's wording
        raise CliError(f"Failed to populate field: {exc}") from None
    pkg, _, name = args.service_type.rpartition("/")
    pkg = pkg.split("/")[0]
    with Direct(args, node_name=f"{NODE_PREFIX}_requester_{pkg}_{name}") as g:
        client = g.node.create_client(srv_type, args.service_name)
        if not client.service_is_ready():
            print("waiting for service to become available...")
            if not g.wait(client.service_is_ready, SERVICE_WAIT_S):
                raise CliError(f"Service '{args.service_name}' not available within "
                               f"{SERVICE_WAIT_S:.0f} s")
        try:
            while True:
                print("requester: making request: %r\n" % request)
                last = time.monotonic()
                future = client.call_async(request)
                g.until_done(future)
                if future.result() is None:
                    raise CliError(f"Exception while calling service: {future.exception()!r}")
                print("response:\n%r\n" % future.result())
                if period is None:
                    break
                g.spin(max(0.0, last + period - time.monotonic()))
        except KeyboardInterrupt:
            return 0
    return 0


# ------------------------------------------------------------------------------------ interface

PRIMITIVE_TYPES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                   "int32", "uint32", "int64", "uint64", "string", "wstring"}


def interface_path(identifier: str) -> Path:
    """rosidl_runtime_py.get_interface_path: PREFIX/share/pkg/kind/Name.kind (or .idl)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    parts = identifier.split("/")
    if len(parts) != 3:
        raise ValueError(f"Invalid name '{identifier}'. Expected three parts separated by '/'")
    if not all(parts) or ".." in parts:
        raise ValueError(f"Invalid name '{identifier}'. Must not contain empty parts or '..'")
    try:
        prefix = get_package_prefix(parts[0])
    except (PackageNotFoundError, ValueError):
        raise LookupError(f"Unknown package '{parts[0]}'") from None
    base = Path(prefix) / "share" / identifier
    for candidate in (base.with_name(f"{parts[2]}.{parts[1]}"), base.with_name(f"{parts[2]}.idl")):
        if candidate.is_file():
            return candidate
    raise LookupError(f"Could not find the interface '{base}'")


def _split_comment(line: str) -> tuple[str, str | None]:
    """(text before a '#' outside quotes, the comment or None)."""
    quote = None
    for i, c in enumerate(line):
        if quote:
            if c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c == "#":
            return line[:i], line[i + 1:]
    return line, None


def _nested_type(pkg: str, code: str) -> str | None:
    """The pkg/msg/Type of a field line's type if it is a message, else None."""
    words = code.split()
    if len(words) < 2 or "=" in words[1] or "=" in words[0] and "<=" not in words[0]:
        return None      # a constant or not a field
    base = re.sub(r"\[.*\]$", "", words[0]).split("<=")[0]
    if base in PRIMITIVE_TYPES:
        return None
    if base == "Header":
        return "std_msgs/msg/Header"
    if "/" in base:
        p, _, t = base.rpartition("/")
        return f"{p.split('/')[0]}/msg/{t}"
    return f"{pkg}/msg/{base}"


def show_interface(identifier: str, comments: bool = True, nested_comments: bool = False,
                   indent: int = 0, out=None) -> None:
    """ros2interface show: the file's lines; nested message types expanded below their field
    (a tab deeper; without comments unless ``nested_comments``)."""
    out = out if out is not None else sys.stdout
    pkg = identifier.split("/")[0]
    for raw in interface_path(identifier).read_text().splitlines():
        line = raw.rstrip()
        code, comment = _split_comment(line)
        text = line
        if line not in ("---",) and not comments:
            if not line or (comment is not None and not code.strip()):
                continue
            if comment is not None:
                text = code.strip()
        if text:
            out.write("\t" * indent + text + "\n")
        else:
            out.write("\n")
        nested = _nested_type(pkg, code.strip()) if line != "---" else None
        if nested:
            show_interface(nested, nested_comments, nested_comments, indent + 1, out)


def _interface_parsers(sub):
    p = sub.add_parser("show", help="Output the interface definition")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--all-comments", action="store_true",
                       help="Show all comments, including for nested interface definitions")
    group.add_argument("--no-comments", action="store_true", help="Show no comments or whitespace")
    p.add_argument("type", help="Show an interface definition (e.g. 'example_interfaces/msg/String'); "
                                "'-' reads it from stdin")
    p.set_defaults(run=interface_show)


def interface_show(args) -> int:
    name = sys.stdin.readline().strip() if args.type == "-" else args.type
    if not name:
        raise CliError("the passed value is empty")
    try:
        show_interface(name, comments=not args.no_comments, nested_comments=args.all_comments)
    except (ValueError, LookupError, OSError) as exc:
        raise CliError(str(exc)) from None
    return 0


# ------------------------------------------------------------------------------------------ bag

def _is_service_event(name: str, type_name: str) -> bool:
    return name.endswith("/_service_event") and type_name.endswith("_Event")


def _file_size(size: float) -> str:
    units = ["B", "KiB", "MiB", "GiB", "TiB"]
    i = 0
    while size >= 1024 and i < 4:
        size /= 1024
        i += 1
    return f"{size:.{0 if i == 0 else 1}f} {units[i]}"


def _time_in_sec(ns: int) -> str:
    sec, frac = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
    if ns < 0 and frac:               # std::chrono truncates toward zero
        sec, frac = sec + 1, 1_000_000_000 - frac
    return f"{sec}.{frac:09d}"


def _time_point(ns: int) -> str:
    sec = int(ns / 1_000_000_000)
    local = time.localtime(sec)
    return (f"{time.strftime('%b %e %Y', local)} {time.strftime('%H:%M:%S', local)}."
            f"{int(abs(ns) % 1_000_000_000):09d} ({_time_in_sec(ns)})")


def bag_summary(bag: Path) -> dict:
    """What rosbag2's Info::read_metadata gives for a bag: metadata.yaml of a bag folder (bag
    size: the folder's files), or, for an .mcap file, what the file holds."""
    from kac_tools.bags.bag import iter_raw, read_metadata
    if not bag.exists():
        raise CliError(f"Bag path {bag} does not exist.")
    if bag.is_dir():
        if not (bag / "metadata.yaml").is_file():
            raise CliError(f"Could not find metadata in bag directory {bag} (a project bag whose "
                           f"recorder was killed: ros2 run kac_tools bag recover {bag})")
        try:
            info = read_metadata(bag).get("rosbag2_bagfile_information") or {}
        except Exception as exc:  # noqa: BLE001 - yaml errors: rosbag2's wording
            raise CliError(f"Exception on parsing info file: {' '.join(str(exc).split())}") from None
        topics = [{"name": t["topic_metadata"]["name"], "type": t["topic_metadata"]["type"],
                   "format": t["topic_metadata"].get("serialization_format", "cdr"),
                   "count": int(t.get("message_count", 0))}
                  for t in info.get("topics_with_message_count") or []]
        size = sum(p.stat().st_size for p in bag.iterdir() if p.is_file())
        return {"files": list(info.get("relative_file_paths") or []), "size": size,
                "storage": info.get("storage_identifier", ""),
                "distro": info.get("ros_distro") or "unknown",
                "start": int((info.get("starting_time") or {}).get("nanoseconds_since_epoch", 0)),
                "duration": int((info.get("duration") or {}).get("nanoseconds", 0)),
                "count": int(info.get("message_count", 0)), "topics": topics,
                "paths": [bag / f for f in info.get("relative_file_paths") or []]}
    counts: dict = {}
    start = end = None
    for schema, channel, message in iter_raw(bag):
        t = counts.setdefault(channel.topic, {"name": channel.topic, "type": schema.name,
                                              "format": channel.message_encoding, "count": 0})
        t["count"] += 1
        start = message.log_time if start is None else min(start, message.log_time)
        end = message.log_time if end is None else max(end, message.log_time)
    return {"files": [bag.name], "size": bag.stat().st_size, "storage": "mcap",
            "distro": "unknown", "start": start or 0, "duration": (end - start) if start else 0,
            "count": sum(t["count"] for t in counts.values()), "topics": list(counts.values()),
            "paths": [bag]}


def _sizes(paths) -> dict:
    from kac_tools.bags.bag import iter_raw
    out: dict = {}
    for path in paths:
        if Path(path).is_file():
            for _, channel, message in iter_raw(path):
                out[channel.topic] = out.get(channel.topic, 0) + len(message.data)
    return out


def format_bag_info(s: dict, sort: str = "name", sizes: dict | None = None,
                    services: bool = True) -> str:
    """rosbag2_py's format_bag_meta_data (the text of ``ros2 bag info``)."""
    key = {"name": lambda t: t["name"], "type": lambda t: t["type"], "count": lambda t: t["count"]}[sort]
    topics = sorted(s["topics"], key=key)
    plain = [t for t in topics if not _is_service_event(t["name"], t["type"])]
    events = [t for t in topics if _is_service_event(t["name"], t["type"])]
    pad = " " * 19

    def topic_line(t):
        size = f"Size Contribution: {_file_size(sizes.get(t['name'], 0))} | " if sizes is not None else ""
        return (f"Topic: {t['name']} | Type: {t['type']} | Count: {t['count']} | {size}"
                f"Serialization Format: {t['format']}\n")
    out = "\n"
    out += "Files:             " + ("\n".join(
        (pad if i else "") + f for i, f in enumerate(s["files"])) + "\n" if s["files"] else "\n")
    out += f"Bag size:          {_file_size(s['size'])}\n"
    out += f"Storage id:        {s['storage']}\n"
    out += f"ROS Distro:        {s['distro']}\n"
    out += f"Duration:          {_time_in_sec(s['duration'])}s\n"
    out += f"Start:             {_time_point(s['start'])}\n"
    out += f"End:               {_time_point(s['start'] + s['duration'])}\n"
    out += f"Messages:          {s['count'] - sum(t['count'] for t in events)}\n"
    out += "Topic information: " + ("".join((pad if i else "") + topic_line(t)
                                            for i, t in enumerate(plain)) if plain else "\n")
    if services:
        out += f"Service:           {len(events)}\n"
        out += "Service information: "
        for i, t in enumerate(events):
            name = t["name"][: -len("/_service_event")]
            size = f"Size Contribution: {_file_size(sizes.get(t['name'], 0))} | " if sizes is not None else ""
            out += ((" " * 21 if i else "") + f"Service: {name} | Type: {t['type'][:-len('_Event')]} | "
                    f"Event Count: {t['count']} | {size}Serialization Format: {t['format']}\n")
    return out


def _bag_parsers(sub):
    p = sub.add_parser("info", help="Print information about a bag to the screen")
    p.add_argument("bag_path", type=Path, help="Bag to open")
    p.add_argument("-s", "--storage", default="", choices=["", "mcap"],
                   help="Storage implementation of bag (only mcap here)")
    p.add_argument("-t", "--topic-name", action="store_true", help="Only display topic names.")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="Display the size contribution of each topic (and service)")
    p.add_argument("--sort", default="name", choices=["name", "type", "count"],
                   help="Configuration for sorting of output (default: name)")
    p.set_defaults(run=bag_info)

    p = sub.add_parser("play", help="Play back a bag (the project's player: ros2 run kac_tools play)")
    p.add_argument("bag_path", type=Path, help="Bag to open")
    p.add_argument("-s", "--storage", default="", choices=["", "mcap"], help="only mcap here")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="rate at which to play back messages")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to replay")
    p.add_argument("-l", "--loop", action="store_true", help="enables loop playback")
    p.add_argument("--clock", type=float, nargs="?", const=40.0, default=None, metavar="HZ",
                   help="publish /clock at HZ (default 40) with the bag's time")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="start the playback S seconds into the bag")
    p.add_argument("-p", "--start-paused", action="store_true",
                   help="start paused (resume: ros2 param set /kac_player paused false)")
    p.add_argument("-m", "--remap", nargs="+", default=[], metavar="OLD:=NEW",
                   help="topic remappings, e.g. /tunnel/state:=/replay/state")
    p.add_argument("--disable-keyboard-controls", action="store_true",
                   help="accepted; the player has no keyboard controls")
    p.set_defaults(run=bag_play)

    p = sub.add_parser("record", help="Record topics into a bag (the project's recorder)")
    p.add_argument("topics", nargs="*", help="topics to record (their types come from the graph)")
    p.add_argument("--topics", dest="topic_list", nargs="+", default=[], metavar="TOPIC",
                   help="topics to record")
    p.add_argument("-a", "--all", action="store_true",
                   help="record every topic, also those that appear later")
    p.add_argument("-o", "--output", help="bag folder (default: rosbag2_YYYY_MM_DD-HH_MM_SS)")
    p.add_argument("-s", "--storage", default="mcap", choices=["mcap"], help="only mcap here")
    _spin_arguments(p, daemon=False, sim=False)
    p.set_defaults(run=bag_record)


def bag_info(args) -> int:
    s = bag_summary(args.bag_path)
    if args.verbose:
        if args.topic_name:
            print("Warning! You have set both the '-t' and '-v' parameters. The '-t' parameter "
                  "will be ignored.")
        sizes = _sizes(s["paths"])
        text = format_bag_info(s, args.sort, sizes, services=False)
        events = [t for t in s["topics"] if _is_service_event(t["name"], t["type"])]
        text += f"Service:           {len(events)}\nService information: "
        print(text)
        return 0
    if args.topic_name:
        key = {"name": "name", "type": "type", "count": "count"}[args.sort]
        for t in sorted(s["topics"], key=lambda t: t[key]):
            if not _is_service_event(t["name"], t["type"]):
                print(t["name"])
        return 0
    print(format_bag_info(s, args.sort))
    return 0


def _kac_tools_executable(name: str) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix("kac_tools")
    except (PackageNotFoundError, ValueError):
        raise CliError("Package 'kac_tools' not found (build the workspace: bash "
                       "scripts/bootstrap.sh, then . scripts/env.sh)") from None
    path = Path(prefix) / "lib" / "kac_tools" / name
    if not os.access(path, os.X_OK):
        raise CliError(f"No executable found: {path}")
    return str(path)


def bag_play(args) -> int:
    cmd = [_kac_tools_executable("play"), str(args.bag_path), "--rate", repr(args.rate)]
    if args.topics:
        cmd += ["--topics", *args.topics]
    if args.loop:
        cmd.append("--loop")
    if args.clock is not None:
        cmd += ["--clock", repr(args.clock)]
    if args.start_offset:
        cmd += ["--start", repr(args.start_offset)]
    if args.start_paused:
        cmd.append("--paused")
    if args.remap:
        cmd.append("--ros-args")
        for remap in args.remap:
            if ":=" not in remap:
                raise CliError(f"--remap {remap!r}: expected OLD:=NEW")
            cmd += ["-r", remap]
    sys.stdout.flush()
    os.execv(cmd[0], cmd)   # the player's output, exit code and Ctrl-C handling, unchanged
    return 0                # not reached


def bag_record(args) -> int:
    import subprocess
    topics = list(dict.fromkeys([*args.topics, *args.topic_list]))
    if not topics and not args.all:
        raise CliError("Need to specify one of --all, topics or --topics")
    output = Path(args.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    if output.exists():
        raise CliError(f"Output folder '{output}' already exists.")
    typed = []
    if topics:
        with Direct(args) as g:
            for topic in topics:
                name = absolute_name(topic)
                types = g.topic_types(name)
                if types is None:
                    raise CliError(f"Topic '{name}' is not on the graph: its type is needed to "
                                   "record it (start its publisher first, or record with -a)")
                typed.append(f"{name}={types[0]}")
    cmd = [_kac_tools_executable("recorder"), "--open", str(output)]
    for t in typed:
        cmd += ["--topic", t]
    if args.all:
        cmd.append("--discover")
    # Ctrl-C and SIGTERM go to the recorder, which closes the bag and says how many messages
    # it holds; one that comes before the recorder runs is kept for it
    pending: list[int] = []
    child = None

    def forward(signum, _frame):
        if child is None:
            pending.append(signum)
        elif child.poll() is None:
            child.send_signal(signum)
    signal.signal(signal.SIGINT, forward)
    signal.signal(signal.SIGTERM, forward)
    child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
                             bufsize=1)
    for signum in pending:
        child.send_signal(signum)
    for line in child.stdout:
        line = line.rstrip("\n")
        if line == "ready":
            what = ", ".join(t.split("=", 1)[0] for t in typed) or "every topic"
            print(f"Recording {what}{' and every topic that appears' if args.all and typed else ''}"
                  f" to '{output}' (Ctrl-C stops)")
        elif line.startswith("stopped"):
            print(f"Recording stopped: {line.split()[-1]} messages in '{output}'")
        elif not line.startswith("progress"):
            print(line)
    code = child.wait()
    return 128 - code if code < 0 else code


# ----------------------------------------------------------------------------------------- main

def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="ros2", add_help=False)
    sub = top.add_subparsers(dest="command")
    builders = {"topic": _topic_parsers, "node": _node_parsers, "param": _param_parsers,
                "service": _service_parsers, "interface": _interface_parsers, "bag": _bag_parsers}
    for command, build in builders.items():
        p = sub.add_parser(command, prog=f"ros2 {command}")
        verbs = p.add_subparsers(dest="verb", metavar="{" + ",".join(VERBS[command]) + "}")
        build(verbs)
        for name, choice in verbs.choices.items():
            choice.prog = f"ros2 {command} {name}"
    return top


def main(argv: list[str]) -> int:
    """``ros2 COMMAND VERB ...`` for the commands in VERBS; returns the exit code."""
    try:
        sys.stdout.reconfigure(line_buffering=True)
    except AttributeError:
        pass
    if not argv or argv[0] not in VERBS:
        print(f"ros2: unknown command {argv[0] if argv else ''!r}", file=sys.stderr)
        return 2
    command = argv[0]
    if len(argv) == 1 or (argv[1] not in VERBS[command] and not argv[1].startswith("-")):
        if len(argv) == 1:
            print(f"usage: ros2 {command} {{{','.join(VERBS[command])}}} ...", file=sys.stderr)
        else:
            print(f"ros2 {command}: unknown verb '{argv[1]}'; this stand-in provides: "
                  f"{', '.join(VERBS[command])}", file=sys.stderr)
        return 2
    args = parser().parse_args(argv)
    if getattr(args, "verb", None) is None:
        parser().parse_args([command, "-h"])
        return 2
    try:
        code = args.run(args)
    except CliError as exc:
        print(exc, file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:   # `ros2 topic echo ... | head`: the reader has gone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # noqa: BLE001 - one line, never a traceback
        print(f"ros2 {command} {args.verb}: {type(exc).__name__}: {' '.join(str(exc).split())}",
              file=sys.stderr)
        return 1
    return code or 0
