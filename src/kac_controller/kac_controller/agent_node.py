"""The agent node: one controller learning online against a plant, at 1 Hz of sim time.

    ros2 run kac_controller agent --ros-args --params-file src/kac_controller/config/tunnel.yaml

Each plant state (the task's state message: kac_msgs/TunnelState, CrawlerState or GymState,
``profiles.PROFILES``) is one control step: the task profile
turns it into an observation and the reward of the previous action, the controller learns from
that transition (``observe``) and picks the next action (``act``), and the node answers with a
command carrying the state's step number (lockstep) and publishes a LearnerStatus. Time is the
plant's: ``use_sim_time`` is on by default and every outgoing stamp is the state's sim stamp.

Robust input: a state the profile refuses (NaN/inf, wrong sizes) is counted, logged and never
learned from. If it carries the awaited step and no valid state of that step follows within
``bad_state_grace`` (the plant's own bad state), the last command is repeated so the plant
keeps going, and the next transition is not learned either (it would span two steps); a
foreign bad state followed by the plant's valid one costs nothing. A step that is not the successor of the last
one (a lost message, a new episode) starts a new chain instead of faking a transition. A failed
critic solve keeps the last good solution (the core does this) and is counted.

Learner state: saved to ``state_file`` on shutdown and on the ``~/save_state`` service, and
loaded at start when ``restore_state`` is true, so a restarted agent continues where it stopped.
With ``restore_state`` true, a missing or unreadable file makes the node exit 1 with one line
naming the file and the parameter (``checks.restore_learner``); it never starts a fresh learner
that would later overwrite the file. With ``restore_state`` false and an existing
``state_file``, the node says at start that its first save keeps that file as ``FILE.N`` (the
first free number) and does so: a learned state is never overwritten by a fresh learner. A tunnel state whose cell count is not the plant's
(``plant_cells``) is rejected like a NaN state, and every check runs before the state's
(episode, step) is used for anything. ``~/reset`` is refused while the state topic has more
than one publisher (a foreign node or a second run on the domain), naming them.
``~/reset`` (kac_msgs/ResetEpisode) forgets everything and reseeds, for a new episode.

Parameters: ``controller``, ``task`` and the structural ones are read-only; the learning rate
and exploration (``actor.alpha``, ``actor.sigma_a``, ``actor.temperature``, ...) and
``learning`` and ``explore`` may change at runtime (validated). A bad value makes the node exit
1 with a message naming the parameter.
"""
from __future__ import annotations

import math
import os
import sys
import time
from types import SimpleNamespace

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from kac_msgs.msg import LearnerStatus
from kac_msgs.srv import ResetEpisode, SaveState
from kac_ros_common.identity import PublisherPin, endpoint_gid
from kac_ros_common.parameters import declare_all, refuse_undeclared
from kac_ros_common.runtime import node_label, pinned_subscription, publish_waiting, run_node
from kac_ros_common.topics import AGENT_NODE, PLANTS, message_class

from kac_controller import factory
from kac_controller.interface import Action
from kac_controller.checks import restore_learner
from kac_controller.persistence import save_controller_state
from kac_controller.profiles import InvalidState
from kac_controller.runtime_params import apply_runtime_value, check_runtime_value
from kac_controller.status import fill_status

_IMAX = 2**63 - 1


class ConfigError(ValueError):
    """A parameter value the node refuses; the message names the parameter."""


class AgentNode(Node):
    def __init__(self, **kwargs):
        super().__init__(AGENT_NODE, **kwargs)
        if not self.has_parameter("use_sim_time"):
            self.declare_parameter("use_sim_time", True)
        try:
            top = declare_all(self, factory.SELECTORS)
            self.kind, self.task = top["controller"], top["task"]
            factory.check_combination(self.kind, self.task)
            own = declare_all(self, factory.node_specs(self.task))
            # the profile first: its settings can choose the actor (the gym task's env)
            profile_specs = [s for s in factory.parameter_specs(self.kind, self.task)
                             if s.name.startswith("profile.")]
            profile_values = declare_all(self, profile_specs)
            self.specs = {s.name: s for s in factory.parameter_specs(self.kind, self.task,
                                                                     profile_values)}
            self.values = {**profile_values, **declare_all(
                self, [s for s in self.specs.values() if not s.name.startswith("profile.")])}
            # another controller's parameters in the shared file are fine, a typo is not
            refuse_undeclared(self, known=factory.all_parameter_names())
            self.run_config = factory.run_config(self.kind, self.task, self.values,
                                                 seed=own["seed"])
            self.controller = factory.build_controller(self.run_config)
        except (ValueError, TypeError) as exc:
            raise ConfigError(str(exc)) from None
        self.profile = factory.build_profile(self.run_config)
        self.command_field = factory.task_profile(self.task).command_field
        self.seed, self.state_file = own["seed"], own["state_file"]
        restore, self.save_on_shutdown = own["restore_state"], own["save_on_shutdown"]
        self.executor_kind, self.learning = own["executor"], own["learning"]
        self.explore = own["explore"]
        state_type = message_class(PLANTS[self.task].state_type)
        command_type = message_class(PLANTS[self.task].command_type)
        state_topic, command_topic = own["state_topic"], own["command_topic"]
        status_topic = own["status_topic"]
        # the plant's declared geometry (the tunnel's cells): a state with another one is
        # refused before any bookkeeping (a foreign publisher on the state topic); 0 = the
        # first valid state of each episode fixes it
        geometry_param = factory.task_profile(self.task).geometry_param
        self.plant_geometry = own[geometry_param] if geometry_param else 0
        self._episode_geometry = self.plant_geometry
        if restore:
            if not self.state_file:
                raise ConfigError("parameter 'restore_state' is true but 'state_file' is ''")
            restore_learner(self.controller, self.state_file)   # RestoreError: one line
            self.get_logger().info(f"restored learner state from {self.state_file}")
        # an existing state_file this agent did not restore is another learner's: the first
        # save keeps it as a numbered backup instead of overwriting it, and says so now
        self._backup_before_save = bool(self.state_file and not restore and self.save_on_shutdown
                                        and os.path.exists(self.state_file))
        if self._backup_before_save:
            self.get_logger().warning(
                f"state_file {self.state_file} exists and restore_state is false: this agent "
                f"starts a fresh learner; when it saves, the existing file is kept as "
                f"{_free_backup_name(self.state_file)}")
        self._set_learning(self.learning)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.command_type = command_type
        self._command_msg, self._status_msg = command_type(), LearnerStatus()
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Keep-all publisher history: a sample stays until every reliable reader (the recorder)
        # has acknowledged it. With keep-last 1000, a recorder starved of CPU by two parallel
        # runs lost about 200 samples of a topic in 1 of 60 episodes (NOTES.md).
        pub_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self.command_pub = self.create_publisher(command_type, command_topic, pub_qos)
        self.status_pub = self.create_publisher(LearnerStatus, status_topic, pub_qos)
        # the plant's states only: the state topic's publisher at the reset (identity.py)
        self.plant_pin = PublisherPin(lambda: [endpoint_gid(i) for i in
                                               self.get_publishers_info_by_topic(state_topic)])
        self.state_sub = pinned_subscription(self, state_type, state_topic, qos, self.plant_pin,
                                             self.executor_kind, self._on_state,
                                             self._refuse_foreign_state, "states")
        self.create_service(ResetEpisode, "~/reset", self._on_reset)
        self.create_service(SaveState, "~/save_state", self._on_save)

        self.states_rejected = 0
        self.solve_failures = 0
        self.bad_state_grace = own["bad_state_grace"]
        # (last key, since [s], stamp sec, stamp nanosec, step) of a refused awaited state
        self._bad_awaited = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.05, self._on_grace_timer, clock=self._steady)
        self._last = None          # (episode, step) of the last state acted on
        self._chain = False        # the last state was valid and acted on: a transition can follow
        self._last_action: Action | None = None
        self._wait_for_episode_start = False
        # the plant's episode once a reset started one (None: follow the plant's episodes, as
        # in a graph without an orchestrator, where the plant may be reset alone)
        self._episode: int | None = None
        self.get_logger().info(
            f"{self.kind} on {self.task}: {state_topic} -> {command_topic}, status {status_topic}")

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            if p.name in ("learning", "explore"):
                continue
            if p.name in self.specs:      # rclpy refused read-only ones and bad types/ranges
                try:
                    value = self.specs[p.name].coerce(p.value)
                    check_runtime_value(self.controller, p.name, value)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        for p in params:
            if p.name == "learning":
                self._set_learning(bool(p.value))
            elif p.name == "explore":
                self.explore = bool(p.value)
                self._set_learning(self.learning)
            elif p.name == "bad_state_grace":
                self.bad_state_grace = float(p.value)
            elif p.name in self.specs:
                value = self.specs[p.name].coerce(p.value)
                apply_runtime_value(self.controller, p.name, value)
                self.values[p.name] = value
                self.get_logger().info(f"{p.name} set to {p.value}")
        return SetParametersResult(successful=True)

    def _set_learning(self, on: bool) -> None:
        self.learning = on
        self.controller.learning = on
        self.controller.explore = self.explore

    # ------------------------------------------------------------------ services
    def _on_reset(self, request, response):
        # Refuse (the caller retries) until the plant link is matched at DDS level both ways,
        # so the first state of the episode reaches us and our first command reaches the plant.
        if self.state_sub.get_publisher_count() < 1 or self.command_pub.get_subscription_count() < 1:
            response.success = False
            response.message = "not connected to the plant yet (state or command topic unmatched)"
            return response
        # exactly one plant: a second publisher on the state topic (a foreign node, another run
        # on the same domain) would feed us states that are not our plant's
        if self.state_sub.get_publisher_count() > 1:
            topic = self.state_sub.topic_name
            names = sorted(node_label(i)
                           for i in self.get_publishers_info_by_topic(topic))
            response.success = False
            response.message = (f"foreign publisher on {topic}: {self.state_sub.get_publisher_count()} "
                                f"publishers ({', '.join(names)}), expected only the plant")
            self.get_logger().error(response.message)
            return response
        self.plant_pin.reset()
        self.controller.reset(int(request.seed))
        self._set_learning(self.learning)
        self._chain = False
        self._last = None
        self._last_action = None
        self._wait_for_episode_start = True
        self._episode = None
        self._bad_awaited = None
        self._episode_geometry = self.plant_geometry
        response.success = True
        response.message = f"{self.kind} reset with seed {request.seed}; waiting for step 0"
        return response

    def _on_save(self, request, response):
        path = request.path or self.state_file
        if not path:
            response.success, response.message = False, "no path given and state_file is ''"
            return response
        try:
            save_controller_state(self.controller, path)
            response.success, response.message = True, f"saved to {path}"
        except (OSError, ValueError, TypeError) as exc:
            response.success, response.message = False, f"save failed: {exc}"
        return response

    def save_state(self) -> None:
        if self.state_file and self.save_on_shutdown:
            if self._backup_before_save:   # a learner this agent did not restore: keep it
                backup = _free_backup_name(self.state_file)
                os.replace(self.state_file, backup)
                self.get_logger().info(f"kept the earlier learner state as {backup}")
                self._backup_before_save = False
            save_controller_state(self.controller, self.state_file)
            self.get_logger().info(f"saved learner state to {self.state_file}")

    def _steady_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _on_grace_timer(self) -> None:
        """Repeat the last command for a refused awaited state once its grace is over and no
        valid state of that step came (``bad_state_grace``)."""
        pending = self._bad_awaited
        if pending is None:
            return
        last, since, sec, nanosec, step = pending
        if self._last != last or self._last_action is None:
            self._bad_awaited = None          # a valid state was acted on meanwhile, or a reset
            return
        if self._steady_s() - since < self.bad_state_grace:
            return
        self._bad_awaited = None
        stamp = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=sec,
                                                                             nanosec=nanosec)),
                                step=step)
        self._publish_command(stamp, self._last_action)

    # ------------------------------------------------------------------ the control step
    def _refuse_foreign_state(self, msg, who: str) -> None:
        # another participant's state, however well-formed: never acted on or learned from
        self.states_rejected += 1
        self.get_logger().warning(f"rejected state episode {msg.episode} step {msg.step} from "
                                  f"{who}: not the plant this episode's states come from "
                                  f"({self.states_rejected} rejected so far)",
                                  throttle_duration_sec=5.0)

    def _on_state(self, msg) -> None:
        # Validate first, then do bookkeeping: a bad or foreign state carrying the next step
        # number must not make the real state of that step look like a duplicate.
        try:
            geometry = self.profile.geometry(msg, self._episode_geometry)
            obs, reward = self.profile.observe(msg)
        except InvalidState as exc:
            self.states_rejected += 1
            self.get_logger().warning(f"rejected state episode {msg.episode} step {msg.step}: {exc} "
                                      f"({self.states_rejected} rejected so far)",
                                      throttle_duration_sec=5.0)
            # a bad state of the awaited step: if no valid state of that step follows within
            # bad_state_grace, it was the plant's own, and the last command is repeated so the
            # plant keeps going (the next transition is not learned: it would span two
            # steps); a foreign one is followed by the plant's valid state and costs nothing
            if (self._last_action is not None and self._last is not None
                    and not self._wait_for_episode_start and self._bad_awaited is None
                    and msg.episode == self._last[0] and msg.step == self._last[1] + 1):
                self._bad_awaited = (self._last, self._steady_s(), msg.header.stamp.sec,
                                     msg.header.stamp.nanosec, int(msg.step))
            return
        key = (msg.episode, msg.step)
        if self._wait_for_episode_start:
            if msg.step != 0:
                return  # a state of the previous episode, still in flight after a reset
            self._wait_for_episode_start = False
            self._episode = int(msg.episode)   # the episode the reset started
        elif self._episode is not None and msg.episode != self._episode:
            # after a reset, one episode is the plant's: another one's state is foreign
            self.states_rejected += 1
            self.get_logger().warning(
                f"rejected state episode {msg.episode} step {msg.step}: the episode started "
                f"by the last reset is {self._episode} ({self.states_rejected} rejected so "
                "far)", throttle_duration_sec=5.0)
            return
        if key == self._last:
            # the plant republished a state it got no command for (one was lost): answer again
            if self._last_action is not None:
                self._publish_command(msg, self._last_action)
            return
        if self._episode_geometry == 0:
            self._episode_geometry = geometry
        # an environment episode's first state follows no transition (interface.Observation)
        successor = (self._chain and self._last is not None and msg.episode == self._last[0]
                     and msg.step == self._last[1] + 1 and not obs.episode_start)
        t0 = time.perf_counter()
        info = None
        if successor:
            info = self.controller.observe(reward, obs)
            if info.solve_failed:
                self.solve_failures += 1
                self.get_logger().warning(f"critic solve failed at step {msg.step}; keeping the last "
                                          f"good solution ({self.solve_failures} so far)",
                                          throttle_duration_sec=5.0)
        action = self.controller.act(obs)
        elapsed = time.perf_counter() - t0
        self._last, self._chain, self._last_action = key, True, action
        self._bad_awaited = None
        self._publish_command(msg, action)
        self._publish_status(msg, obs, reward if successor else math.nan, info, action, elapsed)

    def _publish_command(self, state_msg, action: Action) -> None:
        cmd = self._command_msg   # refilled, not rebuilt: every field is set below
        cmd.header.stamp = state_msg.header.stamp
        cmd.step = state_msg.step
        setattr(cmd, self.command_field, self.profile.command(action))
        publish_waiting(self.command_pub, cmd, self.get_logger())

    def _publish_status(self, state_msg, obs, reward, info, action: Action, elapsed: float) -> None:
        status = fill_status(self._status_msg, state_msg, self.kind, obs, reward, info, action,
                             elapsed, states_rejected=self.states_rejected,
                             solve_failures=self.solve_failures)
        publish_waiting(self.status_pub, status, self.get_logger())


def _free_backup_name(path: str) -> str:
    """PATH.1, PATH.2, ...: the first that does not exist."""
    n = 1
    while os.path.exists(f"{path}.{n}"):
        n += 1
    return f"{path}.{n}"


def _save_on_exit(node: "AgentNode") -> int:
    """The learner saved as the node stops (also after a failure); 1 if that fails."""
    try:
        node.save_state()
    except (OSError, ValueError, TypeError) as exc:
        print(f"kac_agent: saving the learner state failed: {exc}", file=sys.stderr)
        return 1
    return 0


def main(args=None) -> int:
    return run_node(AGENT_NODE, AgentNode, args, finish=_save_on_exit)


if __name__ == "__main__":
    sys.exit(main())
