"""What a plant gives the lockstep plant node, declared without ROS (no rclpy import).

A plant package declares one :class:`PlantAdapter` subclass in its ``spec`` module: its ROS
interface (``topics``, from ``kac_ros_common.topics.PLANTS``), its frozen config class, its
core class, how a state message is filled and a command message parsed, and its fail-safe
command. ``kac_ros_common.lockstep.LockstepPlantNode`` hosts it as a ROS 2 node; the in-process
runner (``kac_tools.runs.inprocess``) and the Gymnasium environments step the very same adapter, so
every path converts states and commands the same way.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from kac_ros_common.identity import EXECUTOR_CHOICES, EXECUTOR_DEFAULT, EXECUTOR_DESCRIPTION
from kac_ros_common.schema import Spec, Validated, setting, specs_of
from kac_ros_common.topics import PlantTopics


@dataclass(frozen=True)
class LockstepSettings(Validated):
    """The lockstep plant node's own parameters. The topics' and frame's defaults come from
    ``kac_ros_common.topics.PLANTS`` (:func:`node_defaults`)."""
    seed: int = setting(0, "seed of the first episode's random sources (the reset service "
                        "reseeds later episodes)", min=0)
    lockstep: bool = setting(True, "true: the next step only when the command answering the "
                             "current step has arrived; false: free-running on a wall timer")
    real_time_factor: float = setting(1.0, "free-running: sim seconds per wall second",
                                      min=0.001, max=10000.0, runtime=True)
    command_timeout: float = setting(10.0, "wall time without a valid command after which the "
                                     "plant takes a fail-safe step with its safe command (the "
                                     "tunnel: fans_nominal; the crawler: motors held) and "
                                     "flags the state fail_safe; 0 = never", unit="s",
                                     min=0.0, max=86400.0, runtime=True)
    autostart: bool = setting(True, "start the first episode at startup; false: publish "
                              "nothing and wait for the reset service (an orchestrator's "
                              "recorder is ready first)")
    max_steps: int = setting(0, "steps per episode after which the node stops stepping until "
                             "a reset; 0 = unlimited", min=0, runtime=True)
    republish_period: float = setting(1.0, "lockstep: wall period at which the current state "
                                      "is published again while its command is awaited (late "
                                      "subscribers, lost answers)", unit="s", min=0.01,
                                      max=60.0, runtime=True)
    publish_clock: bool = setting(True, "publish /clock (rosgraph_msgs/Clock), one control "
                                  "step of sim time per step")
    executor: str = setting(EXECUTOR_DEFAULT, EXECUTOR_DESCRIPTION, choices=EXECUTOR_CHOICES)
    state_topic: str = setting("", "output topic of the plant's state messages")
    command_topic: str = setting("", "input topic of the plant's commands")
    frame_id: str = setting("", "header.frame_id of the published states")


class PlantAdapter:
    """What a plant gives :class:`LockstepPlantNode`: its core, messages and conversions.

    A subclass sets the class attributes and implements the methods marked "plant"; the node
    calls nothing else. ``config`` is the plant's frozen config, ``core`` the plant built from
    it (``core_class(config, seed=seed)``), whose ``reset(seed)`` and ``step(command)`` return
    a result with a ``step`` field.
    """
    topics: PlantTopics          # node name, message types, default topics and frame
    config_class: type           # the plant's frozen config (schema settings)
    core_class: type             # the plant core: core_class(config, seed=seed)
    settings_class: type = LockstepSettings   # the node's own parameters

    def __init__(self, config: Any, seed: int) -> None:
        self.config = config
        self.core = self.core_class(config, seed=seed)

    def reset(self, seed: int):
        return self.core.reset(seed)

    def step(self, command):
        return self.core.step(command)

    def safe_step(self):
        """plant: one step with the fail-safe command."""
        raise NotImplementedError

    def safe_action(self) -> str:
        """plant: what a fail-safe step does, for the log ("motors held still")."""
        raise NotImplementedError

    def parse_command(self, msg):
        """plant: the command a message carries; InvalidCommand (saying why) if refused."""
        raise NotImplementedError

    def fill_state(self, msg, result, **common):
        """plant: fill the state message from a result (``common``: episode, stamp_ns,
        frame_id, fail_safe, commands_rejected, commands_ignored)."""
        raise NotImplementedError

    def sim_seconds_per_step(self, settings) -> float:
        """plant: how far /clock advances per control step [s]."""
        raise NotImplementedError

    def describe(self) -> str:
        """plant: the start-up line's plant part, e.g. "crawler plant (9x13 joint lattice)"."""
        raise NotImplementedError

    def reconfigure(self, config) -> None:
        """A runtime change of the config's runtime fields (already validated)."""
        self.config = config

    def reset_note(self, result) -> str:
        """Appended to the reset reply's message."""
        return ""

    @staticmethod
    def geometry(config) -> int:
        """The geometry the agent checks this plant's states against (its
        ``geometry_param``; the tunnel: cells), from the config; 0 = none declared."""
        return 0


def node_defaults(adapter_class) -> LockstepSettings:
    """The node's settings with the plant's default topics and frame (topics.PLANTS)."""
    t = adapter_class.topics
    return adapter_class.settings_class(state_topic=t.state_topic,
                                        command_topic=t.command_topic, frame_id=t.frame_id)


def parameter_specs(adapter_class) -> tuple[list[Spec], list[Spec]]:
    """(the node's own specs, the plant config's specs): every parameter the plant node takes."""
    node = specs_of(node_defaults(adapter_class))
    plant = specs_of(adapter_class.config_class)
    clash = {s.name for s in node} & {s.name for s in plant}
    if clash:
        raise TypeError(f"{adapter_class.__name__}: {sorted(clash)} are node and plant "
                        "parameters at once")
    return node, plant
