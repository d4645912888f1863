"""The recorder process: subscribes to topics as raw CDR bytes and writes MCAP bags (rosbag2 layout).

    ros2 run kac_tools recorder --topic /tunnel/state=kac_msgs/msg/TunnelState ... [--discover]

It subscribes at start (so nothing published after its subscriptions match is missed) and writes
into one bag at a time, under the orchestrator's control through stdin/stdout, one line each::

    open BAG_DIR [key=value ...]   -> "opened BAG_DIR"        (custom_data in metadata.yaml)
    close                          -> "closed COUNT dropped=N swept=W span_s=S first_s=A last_s=B"
                                      (messages written in that bag, W of them found by the
                                      sweep of the readers (Recorder.sweep_readers); A, B:
                                      time.monotonic() of its first and last message on a
                                      --topic topic, so discovered ones such as /rosout do
                                      not stretch it; S = B - A)
    matched                        -> "matched TOPIC=N ..."   (publishers matched per topic)
    quit                           -> closes the open bag and exits
    (every 0.5 s while a bag is open) "progress TOPIC=COUNT ..."
                                      (COUNT: messages of the topic's first sender in the bag)

Messages arriving while no bag is open are counted as ``dropped`` and reported at close. Each
message is stamped with the sim time from its header (its first field; /clock likewise), read
from the CDR bytes without decoding; messages without one get the node's (sim) clock.
Each message's sender (its DDS publisher GID, and its node as the graph names it) is kept: a
publisher's messages go to a channel of their own (``kac_tools.bags.bag``), so a participant that
published on a run's topic is in the bag, apart from the plant's and the agent's messages.
``--discover`` also records any other topic that appears (e.g. /rosout), like `ros2 bag record -a`.
SIGINT/SIGTERM close the open bag cleanly; a SIGKILL leaves it readable up to its last chunk, and
its metadata.yaml at most 0.5 s old (it is rewritten with every progress line);
``ros2 run kac_tools bag recover BAG_DIR`` then makes a finished file of it.
"""
from __future__ import annotations

import argparse
import math
import os
import shlex
import signal
import sys
import threading
import time

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
import importlib  # noqa: E402

from kac_ros_common.identity import endpoint_gid, gid_hex, message_gid  # noqa: E402
from kac_tools.bags.bag import BagWriter, header_stamp_ns, qos_yaml  # noqa: E402

HIDDEN = ("/parameter_events",)


def _message_class(type_name: str):
    """'pkg/msg/Type' -> the generated Python class (rosidl_runtime_py is not on PyPI)."""
    try:
        pkg, kind, name = type_name.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (AttributeError, ModuleNotFoundError, ValueError) as exc:
        raise SystemExit(f"recorder: unknown message type {type_name!r}: {exc}")


SWEEP_QUIET_S = 0.5   # no message for this long: the readers are swept for waiting ones


class Recorder(Node):
    def __init__(self, topics: dict[str, str], discover: bool):
        super().__init__("kac_recorder")
        self._lock = threading.RLock()   # re-entrant: close_with_window nests the others
        self._bag: BagWriter | None = None
        self._types: dict[str, str] = {}
        self._subs = {}
        self.dropped = 0
        self.swept = 0                   # messages of the open bag found by sweep_readers()
        self._first_s = self._last_s = None
        self._last_message_s = time.monotonic()
        self.counts: dict[str, int] = {}
        self._first_sender: dict[str, bytes | None] = {}   # topic -> GID of its first message
        self._senders: dict[tuple, tuple[str, str]] = {}   # (topic, GID) -> (hex, node)
        self._timed = frozenset(topics)   # topics whose messages span_s measures
        for topic, type_name in topics.items():
            self._subscribe(topic, type_name)
        if discover:
            self.create_timer(0.2, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _subscribe(self, topic: str, type_name: str, reliable: bool = True, transient: bool = False):
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                         reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)
        self._types[topic] = type_name
        self._subs[topic] = self.create_subscription(
            _message_class(type_name), topic,
            lambda data, info, t=topic: self._on_message(t, data, message_gid(info)), qos, raw=True)

    def _discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self._types or topic in HIDDEN or not types:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos) if infos else True
            transient = any(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            self._subscribe(topic, types[0], reliable, transient)

    def sweep_readers(self, quiet_s: float = SWEEP_QUIET_S) -> int:
        """Take and record every message still waiting in a subscription's reader, once none
        has been recorded for ``quiet_s``; returns how many. Call it on the executor's thread,
        between spins. rclpy's EventsExecutor takes exactly as many messages as it was notified
        of, so a sample whose notification was missed waits in the reader until a later one
        arrives, and the last sample of a topic would wait forever (a run's recorder missed
        the last state and /clock of an episode under load; NOTES.md). Each topic is taken in
        arrival order (topic after topic), on the executor's thread, so a notification still
        queued for a message taken here only finds the next message, or none."""
        if time.monotonic() - self._last_message_s < quiet_s:
            return 0
        found = 0
        for topic, sub in list(self._subs.items()):
            while True:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                self._on_message(topic, taken[0], message_gid(taken[1]))
                found += 1
        with self._lock:
            self.swept += found
        return found

    def _publisher(self, topic: str, gid: bytes | None) -> tuple[str, str] | None:
        """(GID hex, node name) of a message's sender; the node as the graph names it when
        the sender's first message arrives ('' if the graph does not show it yet)."""
        if gid is None:
            return None
        key = (topic, gid)
        known = self._senders.get(key)
        if known is None:
            node = next((f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                         for i in self.get_publishers_info_by_topic(topic)
                         if endpoint_gid(i) == gid and not i.node_name.startswith("_")), "")
            known = (gid_hex(gid), node)
            if node:
                self._senders[key] = known
        return known

    def _on_message(self, topic: str, data: bytes, gid: bytes | None = None):
        self._last_message_s = time.monotonic()
        stamp = header_stamp_ns(data) if self._has_stamp(topic) else None
        if stamp is None:
            stamp = self.get_clock().now().nanoseconds
        with self._lock:
            if self._bag is None:
                self.dropped += 1
                return
            if topic not in self.counts:
                self._bag.add_topic(topic, self._types[topic], self._offered_qos(topic))
                self.counts[topic] = 0
            self._bag.write(topic, data, stamp, publisher=self._publisher(topic, gid))
            # a topic's count is its first sender's in this bag (the graph check before an
            # episode admits the run's own publishers alone): an impostor joining mid-episode
            # is recorded, but cannot make an episode look complete
            first = self._first_sender.setdefault(topic, gid)
            if gid is None or gid == first:
                self.counts[topic] += 1
            if topic in self._timed:
                now = time.monotonic()
                if self._first_s is None:
                    self._first_s = now
                self._last_s = now

    def _offered_qos(self, topic: str) -> str:
        """The offered QoS of the topic's (first) publisher, as rosbag2 stores it."""
        infos = self.get_publishers_info_by_topic(topic)
        if not infos:
            return qos_yaml()
        q = infos[0].qos_profile
        return qos_yaml(reliable=q.reliability == ReliabilityPolicy.RELIABLE,
                        transient_local=q.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                        depth=int(q.depth), history=int(q.history))

    def _has_stamp(self, topic: str) -> bool:
        t = self._types[topic]
        return t.startswith("kac_msgs/") or t == "rosgraph_msgs/msg/Clock"

    # control (called from the stdin thread)
    def open(self, bag_dir: str, custom: dict[str, str]) -> None:
        with self._lock:
            if self._bag is not None:
                raise RuntimeError("a bag is already open")
            self._bag = BagWriter(bag_dir, custom_data=custom)
            self.counts = {}
            self._first_sender = {}
            self.dropped = 0
            self.swept = 0
            self._first_s = self._last_s = None   # monotonic times of the first/last --topic message
            # declare every known topic up front so empty topics still appear in the metadata
            for topic, type_name in self._types.items():
                self._bag.add_topic(topic, type_name, self._offered_qos(topic))
                self.counts[topic] = 0

    def window(self) -> tuple[float, float]:
        """time.monotonic() of the first and last --topic message of the open bag (NaN if none).
        The clock is system-wide, so other processes can relate it to their own samples."""
        with self._lock:
            if self._first_s is None:
                return math.nan, math.nan
            return self._first_s, self._last_s

    def close_with_window(self) -> tuple[tuple[float, float], int]:
        """Close the open bag; returns its window() and its message count, taken together."""
        with self._lock:
            window = self.window()
            return window, self.close()

    def close(self) -> int:
        with self._lock:
            if self._bag is None:
                return 0
            count = self._bag.message_count
            self._bag.close()
            self._bag = None
            self._first_s = self._last_s = None   # a second close reports no span, not this one
            return count

    def update_metadata(self) -> None:
        """metadata.yaml of the open bag rewritten with the counts so far (a killed recorder
        leaves metadata that says what it had written)."""
        with self._lock:
            if self._bag is not None:
                self._bag.update_metadata()

    def matched(self) -> str:
        """Publishers matched (at DDS level) per subscribed topic."""
        subs = dict(self._subs)   # a copy: the executor thread adds discovered topics meanwhile
        return " ".join(f"{t}={sub.get_publisher_count()}" for t, sub in sorted(subs.items()))

    def progress(self) -> str:
        with self._lock:
            return " ".join(f"{t}={c}" for t, c in sorted(self.counts.items()))


_stdout_lock = threading.Lock()


def _say(line: str) -> None:
    """One whole line to the orchestrator. Both threads talk, so a lock keeps a progress line
    from being spliced into an 'opened' reply."""
    with _stdout_lock:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def _control_loop(rec: Recorder, stop: threading.Event, stop_at_eof: bool = True) -> None:
    """Commands from stdin. Its end stops the recorder (the orchestrator is gone), unless the
    bag was opened with --open: then only a signal stops it (a recorder started from a script
    or a terminal with stdin closed)."""
    for raw in sys.stdin:
        words = shlex.split(raw)
        if not words:
            continue
        try:
            if words[0] == "open" and len(words) >= 2:
                custom = dict(w.split("=", 1) for w in words[2:])
                rec.open(words[1], custom)
                _say(f"opened {words[1]}")
            elif words[0] == "close":
                # window and count from one close, so a message arriving in between is in both
                dropped, swept, (first, last), count = rec.dropped, rec.swept, *rec.close_with_window()
                _say(f"closed {count} dropped={dropped} swept={swept} span_s={last - first:.6f} "
                     f"first_s={first:.6f} last_s={last:.6f}")
            elif words[0] == "matched":
                _say(f"matched {rec.matched()}")
            elif words[0] == "progress":
                _say(f"progress {rec.progress()}")
            elif words[0] == "quit":
                stop.set()
                return
            else:
                _say(f"error unknown command {raw.strip()!r}")
        except Exception as exc:  # noqa: BLE001 - report, keep recording
            _say(f"error {type(exc).__name__}: {exc}")
    if stop_at_eof:
        stop.set()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="ros2 run kac_tools recorder", description=__doc__.split("\n")[0])
    parser.add_argument("--topic", action="append", default=[], metavar="TOPIC=TYPE",
                        help="topic to record and its type, e.g. /tunnel/state=kac_msgs/msg/TunnelState")
    parser.add_argument("--discover", action="store_true", help="also record topics that appear later")
    parser.add_argument("--open", metavar="BAG_DIR",
                        help="open this bag at start and record until SIGINT/SIGTERM (no stdin "
                             "control needed; the end of stdin does not stop it)")
    args = parser.parse_args(argv)
    topics = {}
    for item in args.topic:
        if "=" not in item:
            parser.error(f"--topic {item!r}: expected TOPIC=TYPE")
        topic, type_name = item.split("=", 1)
        topics[topic] = type_name

    rclpy.init(args=["--ros-args", "-p", "use_sim_time:=true"])
    rec = Recorder(topics, args.discover)
    if args.open:
        rec.open(args.open, {})
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    threading.Thread(target=_control_loop, args=(rec, stop, not args.open), daemon=True).start()
    _say("ready")
    # the SingleThreadedExecutor: it tells each message's publisher, which the bag keeps
    # (rclpy's EventsExecutor cannot: kac_ros_common.identity.delivers_publisher)
    executor = SingleThreadedExecutor()
    executor.add_node(rec)
    last = time.monotonic()
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - last > 0.5 and rec._bag is not None:
                last = time.monotonic()
                rec.sweep_readers()
                rec.update_metadata()
                _say(f"progress {rec.progress()}")
    finally:
        count = rec.close()
        rec.destroy_node()
        rclpy.try_shutdown()
    _say(f"stopped {count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
