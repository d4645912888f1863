"""Which publisher a node takes a topic's messages from (pure: no rclpy import).

The agent takes states only from its plant, the plant commands only from its agent. Both learn
the other's identity, the DDS publisher GID (16 bytes), from the ROS graph: at a reset, when
exactly one publisher is on the topic (a reset with two is refused anyway), or, when none was
known yet, at the first message, if the graph then shows exactly one publisher and it is the
message's sender. A message from any other publisher is refused. rclpy hands a subscription
callback the sender's GID (``info["publisher_gid"]["data"]``) and the graph each endpoint's
(``TopicEndpointInfo.endpoint_gid``); they are the same bytes.

Re-pinning: if the pinned publisher has left the graph and exactly one publisher is there, that
one is taken (a plant restarted in a hand-wired graph). A participant that sends with the
pinned publisher's GID is not caught here: keeping such a participant off the domain is DDS
Security's job.
"""
from __future__ import annotations

from typing import Callable, Iterable, Optional


def endpoint_gid(info) -> bytes:
    """The GID of a graph endpoint (``rclpy.topic_endpoint_info.TopicEndpointInfo``)."""
    return bytes(info.endpoint_gid)


def message_gid(info) -> Optional[bytes]:
    """The sender's GID from a subscription callback's message info (None if not given)."""
    try:
        return bytes(info["publisher_gid"]["data"])
    except (KeyError, TypeError):
        return None


class PublisherPin:
    """The one publisher of a topic whose messages are taken (module docstring).

    ``publishers`` is called for the topic's current publisher GIDs when a message comes from
    a publisher that is not the pinned one (or none is pinned yet)."""

    def __init__(self, publishers: Callable[[], Iterable[bytes]]):
        self._publishers = publishers
        self.gid: Optional[bytes] = None

    def reset(self) -> None:
        """At a reset: pin the topic's only publisher (none if the graph shows 0 or several)."""
        gids = list(self._publishers())
        self.gid = gids[0] if len(gids) == 1 else None

    def admits(self, gid: Optional[bytes]) -> bool:
        """Whether a message from ``gid`` is taken. None (an executor that does not say who
        sent a message) is taken: there is no identity to check."""
        if gid is None or gid == self.gid:
            return True
        gids = list(self._publishers())
        if len(gids) == 1 and gids[0] == gid and (self.gid is None or self.gid not in gids):
            self.gid = gid
            return True
        return False


def gid_hex(gid: Optional[bytes]) -> str:
    """The GID as the hex text bags and logs carry ('' if unknown)."""
    return gid.hex() if gid else ""


#: the ``executor`` parameter of every node: its default, choices and description (one place)
EXECUTOR_DEFAULT = "single_threaded"
EXECUTOR_CHOICES = ("single_threaded", "events")
EXECUTOR_DESCRIPTION = (
    "rclpy executor: single_threaded (SingleThreadedExecutor; tells each message's publisher, "
    "so only the plant's states and the agent's commands are taken) or events (rclpy's "
    "EventsExecutor: about 25 % more lockstep steps per second, but it cannot deliver a "
    "message's publisher, so that check is off)")


def delivers_publisher(executor_kind: str) -> bool:
    """Whether subscription callbacks on this executor get the sender's GID. rclpy 9.1.2's
    EventsExecutor raises ``SystemError: null argument to internal routine`` for a callback
    that takes the message info (NOTES.md), so callbacks on it take the message alone."""
    return executor_kind != "events"
