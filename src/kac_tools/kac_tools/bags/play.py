"""Play a bag back onto its topics, like ``ros2 bag play`` (rosbag2 is not on PyPI).

    ros2 run kac_tools play BAG [--rate R] [--topics T ...] [--start S] [--loop] [--clock [HZ]]
                                [--paused] [--wait-for-subscribers N] [--ros-args ...]

Every recorded message goes out as it was recorded: the serialized CDR bytes from the bag, in
the order of its recorded time (file order among equal times), with the recorded time
differences divided by ``--rate``, on a publisher with the recorded QoS. The QoS comes from the
bag's ``offered_qos_profiles`` the way ``ros2 bag play`` adapts it: reliable if every recorded
publisher was, transient-local if every one was. The history is keep-last with the recorded
depth when the bag records one; DDS discovery does not tell a recorder another process's history
(it reports "unknown", depth 0, which is what this project's recorder stores), and then the
player keeps all, as the project's nodes do, so a reliable reader is never overrun by a replay.

- ``--topics``: only these topics (a name the bag does not hold is refused).
- ``--start S``: start S seconds of recorded time after the bag's first message.
- ``--loop``: start again after the last message, until Ctrl-C.
- ``--clock [HZ]``: publish /clock with the bag's time at the playback position, HZ times per
  wall second (default 40) and before every message whose time is later than the last clock,
  reliable, keep last 1 (rclcpp's clock QoS is best effort: a reliable reader such as a
  recorder would not match it; the sim-time subscribers, best effort, match either); the bag's
  own /clock messages are then not played (the player owns /clock). Nodes with
  ``use_sim_time`` follow the bag's time.
- ``--paused``: create the publishers and wait for the parameter ``paused`` to be set false
  (``/kac_player/set_parameters``), like ``ros2 bag play --start-paused`` and its resume service.
  ``rate`` can be changed at runtime the same way.
- ``--wait-for-subscribers N``: before the first message, wait until every played topic has N
  matched subscriptions (at most ``--wait-timeout`` s, then exit 1), then 0.3 s more: a match
  seen on the publisher's side can precede the subscriber's by a moment (NOTES.md), and a
  message sent in between is lost to a volatile subscriber.
- ``--answered-by TOPIC[=TYPE]`` (beyond ``ros2 bag play``; the plants' lockstep): after each
  message, wait until a message arrives on TOPIC (an agent's command answering a state), and
  send the message again every ``--answer-timeout`` s (default 1) while none does, as the
  plants republish an unanswered state; after 60 s without an answer, exit 1. The recorded
  timing then sets the fastest pace (at ``--rate``), the answers the actual one, so a consumer
  slower than the bag never loses a message to its queue. The type comes from the ROS graph
  unless given.

Before exiting, the player waits (at most ``--ack-timeout`` s) until every reliable subscriber
has acknowledged every message, so a slow reader gets the end of the bag too. A truncated or
damaged bag is played as far as it is readable, with one line saying so
(``ros2 run kac_tools bag recover BAG`` makes it whole). ``--ros-args`` are rclpy's, e.g.
``-r /tunnel/state:=/replay/state`` to play a topic under another name. Bad arguments exit 2
with one line; a folder that is not a bag exits 1.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from kac_ros_common.topics import CLOCK_TOPIC
from kac_tools.runs import cli

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

SETTLE_S = 0.3          # after the publisher-side matches: the subscriber side catches up [s]
ANSWER_GIVE_UP_S = 60.0  # lockstep: no answer at all for this long is a failure [s]


@dataclass
class Recorded:
    time_ns: int
    topic: str
    data: bytes


@dataclass
class TopicInfo:
    name: str
    type: str
    qos: str          # offered_qos_profiles as recorded
    count: int = 0


def read_bag_for_play(bag: Path, topics: list[str] | None) -> tuple[list[Recorded], dict[str, TopicInfo], dict]:
    """The bag's messages (raw) in play order, its topics, and the reader's status."""
    from kac_tools.bags.bag import iter_raw, mcap_files, read_metadata

    metadata = read_metadata(bag)
    info = metadata.get("rosbag2_bagfile_information") or {}
    recorded_qos = {t["topic_metadata"]["name"]: t["topic_metadata"].get("offered_qos_profiles", "")
                    for t in info.get("topics_with_message_count") or []
                    if "topic_metadata" in t and "name" in t["topic_metadata"]}
    status: dict = {}
    found: dict[str, TopicInfo] = {}
    messages: list[Recorded] = []
    for path in mcap_files(bag):
        for schema, channel, message in iter_raw(path, status):
            t = found.get(channel.topic)
            if t is None:
                qos = (channel.metadata or {}).get("offered_qos_profiles") or \
                    recorded_qos.get(channel.topic, "")
                t = found[channel.topic] = TopicInfo(channel.topic, schema.name, qos)
            t.count += 1
            if topics is None or channel.topic in topics:
                messages.append(Recorded(message.log_time, channel.topic, bytes(message.data)))
    messages.sort(key=lambda m: m.time_ns)          # stable: file order among equal times
    return messages, found, status


def playback_qos(qos_text: str):
    """The QoS a topic is played with (module docstring), from its recorded offers."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from kac_tools.bags.bag import parse_qos

    offers = parse_qos(qos_text)
    reliable = all(o["reliability"] == 1 for o in offers) if offers else True
    transient = bool(offers) and all(o["durability"] == 1 for o in offers)
    depths = [o["depth"] for o in offers if o["history"] == 1 and o["depth"] > 0]
    keep_last = bool(offers) and len(depths) == len(offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if keep_last else HistoryPolicy.KEEP_ALL,
        depth=max(depths) if keep_last else 1,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _fail(code: int, text: str) -> int:
    print(f"play: {text}", file=sys.stderr, flush=True)
    return code


def player_specs(rate: float = 1.0, paused: bool = False) -> list:
    """The player node's parameters (both may change at runtime); the command line's
    ``--rate`` and ``--paused`` are their initial values."""
    from kac_ros_common.schema import Spec
    return [Spec("paused", bool(paused), "true: hold the playback where it is (set false to "
                 "start or resume)", runtime=True, owner="player"),
            Spec("rate", float(rate), "playback speed: recorded seconds per wall second",
                 unit="-", min=1e-3, max=1e6, runtime=True, owner="player")]


class Player:
    """The node and its publishers; ``run`` plays the messages (module docstring)."""

    def __init__(self, topics: dict[str, TopicInfo], rate: float, paused: bool,
                 clock_hz: float | None):
        import rclpy
        from rcl_interfaces.msg import SetParametersResult
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from kac_ros_common.parameters import declare_all, refuse_undeclared
        from kac_tools.bags.recorder import _message_class

        self._rclpy = rclpy
        self._Clock = Clock
        self.node = rclpy.create_node("kac_player")
        specs = {s.name: s for s in player_specs(rate, paused)}
        declare_all(self.node, specs.values())     # ValueError naming a bad -p value
        refuse_undeclared(self.node)               # ValueError naming a -p typo
        self._changed = True

        def on_set(params):
            for p in params:          # rclpy refused bad types and out-of-range values
                if p.name in specs:
                    try:
                        specs[p.name].coerce(p.value)
                    except ValueError as exc:
                        return SetParametersResult(successful=False, reason=str(exc))
            self._changed = True     # re-anchor the timing at the next message
            return SetParametersResult(successful=True)
        self.node.add_on_set_parameters_callback(on_set)
        self.publishers = {name: self.node.create_publisher(_message_class(t.type), name,
                                                            playback_qos(t.qos))
                           for name, t in topics.items()}
        self.clock_hz = clock_hz
        self.clock_pub = None
        if clock_hz is not None:
            self.clock_pub = self.node.create_publisher(
                Clock, CLOCK_TOPIC, QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._last_clock_ns = None
        self._last_clock_wall = -math.inf
        self.answers = None           # lockstep off (answer_on turns it on)
        self._answered = 0
        self.republished = 0

    @property
    def paused(self) -> bool:
        return bool(self.node.get_parameter("paused").value)

    @property
    def rate(self) -> float:
        return float(self.node.get_parameter("rate").value)

    def spin(self, timeout: float) -> None:
        self.executor.spin_once(timeout_sec=max(0.0, timeout))

    def publish_clock(self, bag_ns: int, force: bool = False) -> None:
        if self.clock_pub is None:
            return
        now = time.monotonic()
        if force or now - self._last_clock_wall >= 1.0 / self.clock_hz:
            msg = self._Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
            self.clock_pub.publish(msg)
            self._last_clock_ns, self._last_clock_wall = bag_ns, now

    def topic_type(self, topic: str, timeout: float) -> str:
        """The type of ``topic`` from the ROS graph ('' if it does not show within timeout)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for name, types in self.node.get_topic_names_and_types():
                if name == topic and types:
                    return types[0]
            self.spin(0.05)
        return ""

    def wait_for_subscribers(self, n: int, timeout: float) -> list[str]:
        """Until every publisher has ``n`` matched subscriptions; the topics short of it if
        ``timeout`` passed first."""
        deadline = time.monotonic() + timeout
        while True:
            short = [t for t, p in self.publishers.items() if p.get_subscription_count() < n]
            if not short:
                return []
            if time.monotonic() > deadline:
                return short
            self.spin(0.05)

    def wait_unpaused(self, bag_ns: int) -> None:
        while self.paused:
            self.publish_clock(bag_ns)
            self.spin(0.05)

    def run(self, messages: list[Recorded], loop: bool) -> int:
        """Play ``messages`` (once, or until Ctrl-C with ``loop``); returns how many went out."""
        from kac_ros_common.runtime import publish_waiting

        logger = self.node.get_logger()
        sent = 0
        while True:
            anchor_wall = anchor_bag = position = None
            for m in messages:
                while True:
                    if self.paused:
                        self.wait_unpaused(m.time_ns if anchor_bag is None else position)
                        self._changed = True
                    if anchor_wall is None or self._changed:
                        # (re)start the timing here: at the start, after a pause or a rate change
                        position = m.time_ns if anchor_bag is None else position
                        anchor_wall, anchor_bag, self._changed = time.monotonic(), position, False
                    rate = self.rate
                    due = anchor_wall + (m.time_ns - anchor_bag) / 1e9 / rate
                    now = time.monotonic()
                    position = anchor_bag + int((now - anchor_wall) * rate * 1e9)
                    if now >= due:
                        break
                    self.publish_clock(min(position, m.time_ns))
                    self.spin(min(due - now, 0.05 if self.clock_pub is None else 0.5 / self.clock_hz))
                position = m.time_ns
                if self.clock_pub is not None and (self._last_clock_ns is None
                                                   or m.time_ns > self._last_clock_ns):
                    self.publish_clock(m.time_ns, force=True)
                publish_waiting(self.publishers[m.topic], m.data, logger)
                sent += 1
                if self.answers is not None:
                    self.await_answer(m, sent, logger)
                    self._changed = True     # the timing goes on from here, at most --rate
            if not loop:
                return sent
            _say(f"loop: {sent} messages so far, starting again")

    def answer_on(self, topic: str, type_name: str, timeout: float, give_up: float) -> None:
        """Lockstep: after each message, wait for a message on ``topic`` (module docstring)."""
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from kac_tools.bags.recorder import _message_class

        self.answers, self.answer_timeout, self.answer_give_up = 0, timeout, give_up
        self.republished = 0
        self.answer_topic = topic

        def count(_data):
            self.answers += 1
        self._answer_sub = self.node.create_subscription(
            _message_class(type_name), topic, count,
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE),
            raw=True)

    def await_answer(self, m: Recorded, index: int, logger) -> None:
        """Until an answer has arrived that was not counted for an earlier message; ``m`` is
        published again every answer_timeout while none does, and after answer_give_up
        RuntimeError."""
        from kac_ros_common.runtime import publish_waiting

        want = self._answered + 1
        sent_at = started = time.monotonic()
        while self.answers < want:
            now = time.monotonic()
            if now - started > self.answer_give_up:
                raise RuntimeError(f"no message on {self.answer_topic} within "
                                   f"{self.answer_give_up:g} s of message {index} ({m.topic})")
            if now - sent_at > self.answer_timeout:
                publish_waiting(self.publishers[m.topic], m.data, logger)
                self.republished += 1
                sent_at = now
            self.spin(0.01)
        # every answer so far is used up: an answer to a message sent again, arriving late,
        # lets at most the next message go without waiting (one in flight, never a queue)
        self._answered = self.answers

    def wait_acked(self, timeout: float) -> list[str]:
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout
        short = []
        for topic, pub in self.publishers.items():
            left = max(0.0, deadline - time.monotonic())
            if not pub.wait_for_all_acked(Duration(seconds=left)):
                short.append(topic)
        return short

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()




def _rate(text: str) -> float:
    value = cli.nonneg_float(text)
    if not 1e-3 <= value <= 1e6:
        raise argparse.ArgumentTypeError(f"{value} must be in [0.001, 1000000]")
    return value


def _hz(text: str) -> float:
    value = cli.nonneg_float(text)
    if not 0 < value <= 10000:
        raise argparse.ArgumentTypeError(f"{value} must be in (0, 10000] Hz")
    return value




def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ros2 run kac_tools play",
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                description="Play a bag back onto its topics (like ros2 bag play).",
                                epilog=__doc__.split("\n\n", 2)[2])
    p.add_argument("bag", type=Path, metavar="BAG", help="the bag folder (metadata.yaml and .mcap)")
    p.add_argument("--rate", type=_rate, default=1.0, help="playback speed (default 1)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="play only these topics")
    p.add_argument("--start", type=cli.nonneg_float, default=0.0, metavar="S",
                   help="start S seconds of recorded time into the bag")
    p.add_argument("--loop", action="store_true", help="start again after the end, until Ctrl-C")
    p.add_argument("--clock", type=_hz, nargs="?", const=40.0, default=None, metavar="HZ",
                   help="publish /clock from the bag's time (default 40 Hz); the bag's /clock "
                        "is then not played")
    p.add_argument("--paused", action="store_true",
                   help="start paused; resume by setting the parameter paused:=false")
    p.add_argument("--wait-for-subscribers", type=cli.positive_int, metavar="N",
                   help="first wait until every played topic has N subscriptions")
    p.add_argument("--wait-timeout", type=cli.nonneg_float, default=60.0, metavar="S",
                   help="longest wait for subscribers [s] (default 60)")
    p.add_argument("--answered-by", metavar="TOPIC[=TYPE]",
                   help="lockstep: after each message wait for one on TOPIC (an agent's "
                        "command), sending it again every --answer-timeout s while none comes")
    p.add_argument("--answer-timeout", type=cli.nonneg_float, default=1.0, metavar="S",
                   help="lockstep: send a message again after S s without an answer (default 1)")
    p.add_argument("--ack-timeout", type=cli.nonneg_float, default=30.0, metavar="S",
                   help="longest wait at the end for reliable subscribers' acknowledgements "
                        "[s] (default 30)")
    return p


def main(argv=None) -> int:
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args

    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser().parse_args(remove_ros_args(["play", *argv])[1:])
    bag = args.bag
    if not bag.is_dir() or not (any(bag.glob("*.mcap")) or (bag / "metadata.yaml").is_file()):
        return _fail(1, f"{bag}: not a bag (no .mcap file or metadata.yaml in it)")
    try:
        messages, topics, status = read_bag_for_play(bag, args.topics)
    except (OSError, ValueError) as exc:
        return _fail(1, f"{bag}: {exc}")
    if args.topics:
        unknown = [t for t in args.topics if t not in topics]
        if unknown:
            return _fail(2, f"{bag} has no topic {', '.join(unknown)} (it has "
                            f"{', '.join(sorted(topics)) or 'none'})")
    played = {t: info for t, info in topics.items() if args.topics is None or t in args.topics}
    if args.clock is not None and CLOCK_TOPIC in played:
        del played[CLOCK_TOPIC]
        messages = [m for m in messages if m.topic != CLOCK_TOPIC]
        _say(f"--clock: the player publishes {CLOCK_TOPIC}; the bag's {CLOCK_TOPIC} is not played")
    if status.get("truncated") or status.get("damaged"):
        what = ", ".join(w for w, on in (("truncated", status.get("truncated")),
                                         ("damaged", status.get("damaged"))) if on)
        print(f"play: {bag} is {what}: playing the {len(messages)} readable messages "
              f"(ros2 run kac_tools bag recover {bag} makes it whole)", file=sys.stderr, flush=True)
    if messages:
        first = messages[0].time_ns
        messages = [m for m in messages if m.time_ns >= first + int(args.start * 1e9)]
    if not messages:
        return _fail(1, f"{bag}: no message to play" + (f" after --start {args.start:g} s"
                                                        if args.start else ""))
    for info in played.values():
        try:
            playback_qos(info.qos)
        except ValueError as exc:
            return _fail(1, f"{bag}: topic {info.name}: {exc}")

    # Ctrl-C and SIGTERM end the playback once: `ros2 run` forwards the terminal's Ctrl-C that
    # the node also got, and a second KeyboardInterrupt must not cut the clean-up short
    def interrupt(_signum, _frame):
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        raise KeyboardInterrupt
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, interrupt)
    rclpy.init(args=["play", *argv], signal_handler_options=SignalHandlerOptions.NO)
    player = None
    code = 0
    try:
        player = Player(played, args.rate, args.paused, args.clock)
        span = (messages[-1].time_ns - messages[0].time_ns) / 1e9
        _say(f"ready: {len(messages)} messages on {len(played)} topics "
             f"({', '.join(sorted(played))}), {span:g} s of recorded time, rate {args.rate:g}")
        if args.wait_for_subscribers:
            short = player.wait_for_subscribers(args.wait_for_subscribers, args.wait_timeout)
            if short:
                return _fail(1, f"no {args.wait_for_subscribers} subscription(s) within "
                                f"{args.wait_timeout:g} s on {', '.join(short)}")
            deadline = time.monotonic() + SETTLE_S
            while time.monotonic() < deadline:
                player.spin(deadline - time.monotonic())
        if args.answered_by:
            topic, _, type_name = args.answered_by.partition("=")
            type_name = type_name or player.topic_type(topic, args.wait_timeout)
            if not type_name:
                return _fail(1, f"--answered-by {topic}: no publisher of it within "
                                f"{args.wait_timeout:g} s to tell its type (give TOPIC=TYPE)")
            player.answer_on(topic, type_name, args.answer_timeout, ANSWER_GIVE_UP_S)
        if player.paused:
            _say("paused: set the parameter paused:=false on /kac_player to start")
        sent = player.run(messages, args.loop)
        short = player.wait_acked(args.ack_timeout)
        _say(f"played {sent} messages"
             + (f" ({player.republished} sent again, unanswered for {args.answer_timeout:g} s)"
                if player.republished else "")
             + (f"; not acknowledged within {args.ack_timeout:g} s on {', '.join(short)}"
                if short else ""))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemExit as exc:        # an unknown message type (the recorder's one-line refusal)
        code = _fail(1, str(exc.code))
    except (ParameterException, ValueError) as exc:   # a bad -p value or name
        code = _fail(1, str(exc))
    except RuntimeError as exc:                       # lockstep: no answer at all
        code = _fail(1, str(exc))
    finally:
        if player is not None:
            player.close()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
