"""The plants' ROS interfaces, written once (no rclpy): which node, which topics, which types.

``PLANTS[task]`` is a :class:`PlantTopics` for each plant ("tunnel", "crawler", "gym"): the package
and executable that run the plant node, its node name, the state and command message types
(``"kac_msgs/msg/TunnelState"``, as ROS names them) and their default topics, and the reset
service. Every plant node publishes rosgraph_msgs/Clock on :data:`CLOCK_TOPIC`. The plant
nodes take their default topics from here (``state_topic`` / ``command_topic`` parameters
override them); the agent, the orchestrator and the Gymnasium ROS env can do the same.

``step_topics(plant)`` declares the per-step topics of a lockstep run with that plant (one
message of each per step, and which node publishes it): the orchestrator records them, waits
for them and checks their publishers from that one declaration.

    >>> PLANTS["tunnel"].state_topic, PLANTS["tunnel"].command_type
    ('/tunnel/state', 'kac_msgs/msg/JetFanCommand')
"""
from __future__ import annotations

import importlib
from dataclasses import asdict, dataclass

CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
#: the agent's kac_msgs/LearnerStatus (default of its ``status_topic`` parameter)
STATUS_TOPIC = "/agent/status"
#: the agent's node name (``ros2 run kac_controller agent``), the publisher of the status
AGENT_NODE = "kac_agent"
STATUS_TYPE = "kac_msgs/msg/LearnerStatus"

#: The crawler's four joint actions (arm direction, hand direction) of a MotorCommand, indexed
#: 0..3: 0 = (+1, +1), 1 = (+1, -1), 2 = (-1, +1), 3 = (-1, -1). The plant and the controllers'
#: discrete action sets both index this table.
CRAWLER_ACTIONS = ((+1, +1), (+1, -1), (-1, +1), (-1, -1))


@dataclass(frozen=True)
class PlantTopics:
    """One plant's node and interfaces."""
    task: str            # the agent's ``task`` parameter ("tunnel", "crawler", "gym")
    package: str         # ROS package of the node (``ros2 run PACKAGE EXECUTABLE``)
    executable: str
    node: str            # node name
    state_type: str      # "kac_msgs/msg/TunnelState"
    command_type: str    # "kac_msgs/msg/JetFanCommand"
    state_topic: str     # default of the node's ``state_topic`` parameter
    command_topic: str   # default of the node's ``command_topic`` parameter
    frame_id: str        # default header.frame_id of the states

    @property
    def reset_service(self) -> str:
        """The node's kac_msgs/srv/ResetEpisode service (``~/reset``)."""
        return f"/{self.node}/reset"

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class StepTopic:
    """A topic with one message per lockstep step (T+1 in an episode of T steps)."""
    key: str             # what it carries: "state", "command", "status" or "clock"
    topic: str
    type: str            # "kac_msgs/msg/TunnelState"
    publisher: str       # the role of the node that publishes it: "plant" or "agent"


#: StepTopic.key of the agent's learner status (a run without a learning agent has none)
STATUS_KEY = "status"


def step_topics(plant: PlantTopics) -> tuple[StepTopic, ...]:
    """The per-step topics of a run with ``plant``, in the recorder's order: the plant's state,
    the agent's command and learner status, the plant's /clock."""
    return (StepTopic("state", plant.state_topic, plant.state_type, "plant"),
            StepTopic("command", plant.command_topic, plant.command_type, "agent"),
            StepTopic(STATUS_KEY, STATUS_TOPIC, STATUS_TYPE, "agent"),
            StepTopic("clock", CLOCK_TOPIC, CLOCK_TYPE, "plant"))


PLANTS: dict[str, PlantTopics] = {
    "tunnel": PlantTopics("tunnel", "tunnel_sim", "tunnel_sim", "tunnel_sim",
                          "kac_msgs/msg/TunnelState", "kac_msgs/msg/JetFanCommand",
                          "/tunnel/state", "/tunnel/jet_fan_command", "tunnel"),
    "crawler": PlantTopics("crawler", "crawler_sim", "crawler_sim", "crawler_sim",
                           "kac_msgs/msg/CrawlerState", "kac_msgs/msg/MotorCommand",
                           "/crawler/state", "/crawler/motor_command", "world"),
    "gym": PlantTopics("gym", "gym_sim", "gym_sim", "gym_sim",
                       "kac_msgs/msg/GymState", "kac_msgs/msg/GymCommand",
                       "/gym/state", "/gym/command", "world"),
}


def message_class(type_name: str):
    """The Python class of a ROS message type: ``"kac_msgs/msg/TunnelState"`` ->
    ``kac_msgs.msg.TunnelState`` (imports the interface package, so it needs ROS)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)
