"""How the kac nodes start, spin and publish. Thin rclpy glue, shared so the three nodes behave
alike.

* ``run_node``: a node's ``main()``: start it, exit 1 with one line on a bad parameter, spin
  until shutdown, exit 1 naming what killed it.
* ``make_executor`` / ``spin_until_shutdown``: the executor and loop every node runs.
* ``publish_waiting``: publishing to a reliable keep-all topic whose history is full.
"""
from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
from typing import Callable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from kac_ros_common.identity import delivers_publisher, endpoint_gid, gid_hex, message_gid

GIVE_UP_S = 120.0      # publish_waiting: longest wait for a reader before the node fails [s]
WARN_EVERY_S = 5.0     # publish_waiting: seconds between two "still waiting" warnings [s]
RETRY_PAUSE_S = 0.01   # publish_waiting: pause after an attempt that failed at once [s]
STOP_REPORT_S = 20.0   # run_node: a node still stopping this long dumps its threads' stacks [s]
EXECUTOR_STOP_S = 5.0  # run_node: longest wait for the executor to shut down [s]


class StartFailure(RuntimeError):
    """A node that cannot start for a reason its message names (a plant that raised when it
    was built or first reset): ``run_node`` prints the message in one line and exits 1, as for
    a bad parameter."""


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Have the kernel send ``sig`` to this process when its parent dies (Linux
    ``prctl(PR_SET_PDEATHSIG)``), so a node never outlives whoever started it: an orchestrator
    killed with SIGKILL, or the ``ros2 run`` wrapper around the node. A parent already gone
    when this runs (the process was reparented) sends ``sig`` at once. False where the call is
    not available (not Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(1, int(sig), 0, 0, 0) != 0:     # 1 = PR_SET_PDEATHSIG
        return False
    if os.getppid() != parent:
        os.kill(os.getpid(), sig)
    return True


def run_node(name: str, make_node: Callable[[], object], args=None, *,
             finish: Optional[Callable[[object], int]] = None) -> int:
    """A node's ``main()``: the exit code of running the node ``make_node()`` builds.

    * DDS discovery stays on this machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
    * Arguments rcl cannot parse (``-p name:={bad``): one line naming the rule, exit 1.
    * ``make_node`` raising ValueError (a bad parameter, an unknown name, an unreadable file:
      the message names it) or :class:`StartFailure`: that message on stderr as
      ``NAME: message``, exit 1.
    * Then :func:`spin_until_shutdown` with the node's ``executor_kind``. Ctrl-C and SIGTERM
      are a normal stop (0). Any other exception while rclpy is still up is logged
      (``NAME failed: Type: message``) and gives 1; one raised once shutdown has begun (Ctrl-C
      while a callback was publishing) is a normal stop. An exception a callback recorded as
      ``node.failure`` instead of raising it is logged the same way
      (:func:`spin_until_shutdown`).
    * ``finish(node)``, if given, runs first once spinning has ended, also after a failure
      (the agent saves its learner there), before the executor and the node are shut down; a
      non-zero return is the exit code, an exception is logged (``NAME: finishing failed:
      ...``) and gives 1. A node still stopping after STOP_REPORT_S writes the stacks of all
      its threads to stderr (its log), so a hang at shutdown shows where it is.
    * The first SIGINT/SIGTERM stops the node; later ones are ignored until the process
      exits. A stop signal often arrives twice (a terminal's Ctrl-C or a ``killpg`` reaches
      both ``ros2 run`` and the node, and ``ros2 run`` forwards its copy), and on a busy
      machine the second may come while ``finish`` runs. rclpy's handler, installed by
      ``rclpy.init``, puts the handler it found back when it shuts down; with Python's
      default there, that copy would raise KeyboardInterrupt inside ``finish`` and the
      learner would not be saved. So the handler it finds is SIG_IGN (set again before
      ``finish``, for an rclpy that restores something else).
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    _ignore_stop_signals()
    try:
        rclpy.init(args=args)
    except _rclpy.RCLError as exc:
        # rcl refuses the command line itself (a -p value that is not YAML): its first line
        reason = str(exc).split(", at ")[0]
        print(f"{name}: the ROS arguments were refused: {reason}", file=sys.stderr, flush=True)
        return 1
    die_with_parent()       # after rclpy.init: its handler turns the SIGTERM into a stop
    try:
        node = make_node()
    except (ValueError, StartFailure) as exc:
        text = str(exc)
        print(text if text.startswith(f"{name}: ") else f"{name}: {text}", file=sys.stderr,
              flush=True)
        rclpy.try_shutdown()
        return 1
    code = 0
    executor = None
    try:
        executor = make_executor(node.executor_kind)
        spin_until_shutdown(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - log what killed the node, exit 1
        if rclpy.ok():
            node.get_logger().error(f"{name} failed: {type(exc).__name__}: {exc}")
            code = 1
    finally:
        _ignore_stop_signals()
        faulthandler.dump_traceback_later(STOP_REPORT_S)
        if finish is not None:
            try:
                code = finish(node) or code
            except Exception as exc:  # noqa: BLE001 - say what was not finished, exit 1
                print(f"{name}: finishing failed: {type(exc).__name__}: {exc}", file=sys.stderr,
                      flush=True)
                code = 1
        if executor is not None and not executor.shutdown(timeout_sec=EXECUTOR_STOP_S):
            print(f"{name}: the executor did not shut down within {EXECUTOR_STOP_S:.0f} s",
                  file=sys.stderr, flush=True)
        node.destroy_node()       # after the executor's shutdown (rclpy #1644)
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
    return code


def _ignore_stop_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def make_executor(executor_kind: str):
    """"events" is rclpy's EventsExecutor; "single_threaded", or an rclpy without the
    EventsExecutor, gives the SingleThreadedExecutor (``kac_ros_common.identity.EXECUTOR_DESCRIPTION``)."""
    if executor_kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor()
        except ImportError:
            pass
    return SingleThreadedExecutor()


def spin_until_shutdown(node, executor) -> None:
    """Run ``node``'s callbacks on ``executor`` until rclpy shuts down (Ctrl-C, SIGTERM).

    Driven by ``spin_once`` in a loop: in rclpy 9.1.2 the EventsExecutor's ``spin()`` neither
    answers services nor returns on SIGTERM, while ``spin_once`` does both (NOTES.md). The
    caller shuts the executor down, before it destroys the node (rclpy #1644).

    A callback that cannot go on records the exception as ``node.failure`` instead of raising
    it (the EventsExecutor would log it as FATAL with its traceback before passing it on);
    the loop raises it after that callback, for ``run_node`` to report in one line.
    """
    executor.add_node(node)
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.5)
        failure = getattr(node, "failure", None)
        if failure is not None:
            raise failure


def publish_waiting(publisher, msg, logger, give_up_s: float = GIVE_UP_S, *,
                    clock=time.monotonic, sleep=time.sleep) -> int:
    """Publish ``msg``, waiting up to ``give_up_s`` for room in the writer's history.

    The kac publishers are reliable keep-all, so a sample stays in the writer's history until
    every reader has acknowledged it. A reader that stops acknowledging (a recorder frozen or
    starved for seconds) fills that history up to its resource limit (Fast DDS's default
    max_samples is 5,000); Fast DDS's write then blocks for max_blocking_time (100 ms) and
    fails, and rclpy raises RCLError ("cannot publish data"; rmw gives the same text for any
    failed write). Dropping the sample or letting the node die would both lose data, so this
    retries: the node slows to the slowest reader's pace (back-pressure), and in lockstep the
    whole loop does. A failed write stores nothing, so a retry cannot duplicate a sample.

    * An attempt that fails at once (not Fast DDS's 100 ms block) is followed by a
      RETRY_PAUSE_S pause, so a persistent error cannot spin a core.
    * A warning on the first refusal, then every WARN_EVERY_S while refusals go on, and an info
      line when the write finally goes through.
    * After ``give_up_s`` of refusals the last RCLError is raised: the node fails loudly
      rather than waiting forever on a reader that never comes back.
    * Once rclpy is shutting down, ExternalShutdownException is raised (a normal stop).

    ``clock`` and ``sleep`` are injectable for tests. Returns the number of refused attempts.
    """
    refused = 0
    started = last_warning = None
    while True:
        attempt_start = clock()
        try:
            publisher.publish(msg)
        except _rclpy.RCLError:
            if not rclpy.ok():
                raise ExternalShutdownException() from None
            now = clock()
            refused += 1
            if started is None:
                started = attempt_start
            waited = now - started
            if waited > give_up_s:
                logger.error(f"publishing on {publisher.topic_name}: refused for {waited:.0f} s "
                             f"({refused} attempts); giving up")
                raise
            if last_warning is None or now - last_warning >= WARN_EVERY_S:
                last_warning = now
                logger.warning(f"publishing on {publisher.topic_name} waits for a reader to "
                               f"catch up: the keep-all history is full ({refused} attempts "
                               f"refused in {waited:.1f} s; giving up after {give_up_s:.0f} s)")
            if now - attempt_start < RETRY_PAUSE_S:
                sleep(RETRY_PAUSE_S)
            continue
        if refused:
            logger.info(f"published on {publisher.topic_name} after {refused} refused attempts "
                        f"({clock() - started:.1f} s)")
        return refused


def pinned_subscription(node, msg_type, topic: str, qos, pin, executor_kind: str, take, refuse,
                        what: str):
    """A subscription whose messages from ``pin``'s publisher (``identity.PublisherPin``) go
    to ``take(msg)`` and any other's to ``refuse(msg, who)``, ``who`` naming the sender as the
    graph does. On an executor that cannot tell a message's sender every message goes to
    ``take``, and the node says so at start (``what``: "states", "commands")."""
    if not delivers_publisher(executor_kind):
        node.get_logger().warning(f"executor {executor_kind}: {what} are not checked for their "
                                  "publisher (it cannot tell it)")
        return node.create_subscription(msg_type, topic, take, qos)

    def from_pinned(msg, info):
        gid = message_gid(info)
        if pin.admits(gid):
            take(msg)
        else:
            refuse(msg, publisher_label(node, topic, gid))
    return node.create_subscription(msg_type, topic, from_pinned, qos)


def publisher_label(node, topic: str, gid) -> str:
    """'node /ns/name (publisher GID hex)' of a publisher on ``topic``, as the graph names it."""
    for info in node.get_publishers_info_by_topic(topic):
        if endpoint_gid(info) == gid:
            return f"node {node_label(info)} (publisher {gid_hex(gid)})"
    return f"publisher {gid_hex(gid)} (no longer in the graph)"


def node_label(info) -> str:
    """'/ns/name' of an endpoint's node, or a note that its name has not arrived yet."""
    if info.node_name.startswith("_"):   # _NODE_NAME_UNKNOWN_: discovered, not yet named
        return "a participant whose node name is not known yet"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"
