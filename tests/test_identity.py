"""The publisher pin (kac_ros_common.identity): which publisher's messages a node takes."""
from kac_ros_common.identity import (EXECUTOR_CHOICES, EXECUTOR_DEFAULT, PublisherPin,
                                     delivers_publisher, endpoint_gid, message_gid)
from types import SimpleNamespace

PLANT, ROGUE, RESTARTED = b"\x01" * 16, b"\x02" * 16, b"\x03" * 16


class Graph:
    def __init__(self, *gids):
        self.gids = list(gids)
        self.asked = 0

    def __call__(self):
        self.asked += 1
        return list(self.gids)


def test_the_reset_pins_the_only_publisher_and_refuses_every_other():
    graph = Graph(PLANT)
    pin = PublisherPin(graph)
    pin.reset()
    assert pin.gid == PLANT
    graph.gids.append(ROGUE)                  # a participant joins mid-episode
    assert pin.admits(PLANT)
    assert not pin.admits(ROGUE)
    assert pin.gid == PLANT


def test_no_pin_at_a_reset_with_two_publishers_and_none_taken_until_one_is_left():
    graph = Graph(PLANT, ROGUE)
    pin = PublisherPin(graph)
    pin.reset()
    assert pin.gid is None
    assert not pin.admits(PLANT) and not pin.admits(ROGUE)
    graph.gids.remove(ROGUE)
    assert not pin.admits(ROGUE)              # it sent, but the graph shows the plant alone
    assert pin.admits(PLANT) and pin.gid == PLANT


def test_first_message_pins_when_the_graph_was_empty_at_the_reset():
    graph = Graph()
    pin = PublisherPin(graph)
    pin.reset()
    assert pin.gid is None
    graph.gids.append(PLANT)
    assert pin.admits(PLANT) and pin.gid == PLANT


def test_a_restarted_publisher_is_taken_once_the_old_one_left_the_graph():
    graph = Graph(PLANT)
    pin = PublisherPin(graph)
    pin.reset()
    graph.gids = [PLANT, RESTARTED]
    assert not pin.admits(RESTARTED)          # the pinned one is still there
    graph.gids = [RESTARTED]
    assert pin.admits(RESTARTED) and pin.gid == RESTARTED
    assert not pin.admits(PLANT)


def test_the_pinned_publisher_costs_no_graph_query():
    graph = Graph(PLANT)
    pin = PublisherPin(graph)
    pin.reset()
    asked = graph.asked
    for _ in range(100):
        assert pin.admits(PLANT)
    assert graph.asked == asked


def test_an_unknown_sender_is_taken_and_gids_read_from_rclpy_shapes():
    pin = PublisherPin(Graph(PLANT))
    pin.reset()
    assert pin.admits(None)                   # an executor that cannot tell the sender
    info = {"publisher_gid": {"implementation_identifier": "rmw_fastrtps_cpp", "data": PLANT}}
    assert message_gid(info) == PLANT
    assert message_gid({}) is None
    assert endpoint_gid(SimpleNamespace(endpoint_gid=list(PLANT))) == PLANT


def test_the_default_executor_tells_the_publisher():
    assert EXECUTOR_DEFAULT in EXECUTOR_CHOICES
    assert delivers_publisher(EXECUTOR_DEFAULT)
    assert not delivers_publisher("events")
