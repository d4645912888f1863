"""How the kac nodes spin and publish. Thin rclpy glue, shared so the three nodes behave alike.

* ``spin_until_shutdown``: the executor loop every node runs.
* ``publish_waiting``: publishing to a reliable keep-all topic whose history is full.
"""
from __future__ import annotations

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

WAIT_LOG_EVERY = 50   # failed attempts between two "still waiting" warnings (about 5 s)


def spin_until_shutdown(node, executor_kind: str) -> None:
    """Run ``node``'s callbacks until rclpy shuts down (Ctrl-C, SIGTERM).

    "events" is rclpy's EventsExecutor (about +25 % lockstep rate over the default executor),
    driven by ``spin_once`` in a loop: in rclpy 9.1.2 its ``spin()`` neither answers services
    nor returns on SIGTERM, while ``spin_once`` does both (NOTES.md). "single_threaded", or an
    rclpy without the EventsExecutor, uses the SingleThreadedExecutor.
    """
    executor = None
    if executor_kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        except ImportError:
            executor = None
    if executor is None:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.5)
    finally:
        executor.shutdown()  # before the node is destroyed (rclpy #1644)


def publish_waiting(publisher, msg, logger) -> int:
    """Publish ``msg``, waiting as long as it takes for room in the writer's history.

    The kac publishers are reliable keep-all, so a sample stays in the writer's history until
    every reader has acknowledged it. A reader that stops acknowledging (a recorder frozen or
    starved for seconds) fills that history up to its resource limit (Fast DDS's default
    max_samples is 5,000); Fast DDS's write then blocks for max_blocking_time (100 ms) and
    fails, and rclpy raises RCLError. Dropping the sample or letting the node die would both
    lose data, so this retries until the write goes through: the node slows to the slowest
    reader's pace (back-pressure), and in lockstep the whole loop does. A failed write stores
    nothing, so a retry cannot duplicate a sample. Warns on the first failed attempt and every
    WAIT_LOG_EVERY after it; re-raises once rclpy is shutting down. Returns the failed attempts.
    """
    failed = 0
    while True:
        try:
            publisher.publish(msg)
        except _rclpy.RCLError as exc:
            if not rclpy.ok():
                raise
            failed += 1
            if failed == 1 or failed % WAIT_LOG_EVERY == 0:
                logger.warning(
                    f"publishing on {publisher.topic_name} waits for a reader to catch up "
                    f"(the keep-all history is full; attempt {failed + 1}): {exc}")
            continue
        if failed:
            logger.info(f"published on {publisher.topic_name} after {failed} failed attempts")
        return failed
