"""The crawler_sim node: the two-link crawling robot plant as a ROS 2 simulator that owns /clock.

    ros2 run crawler_sim crawler_sim --ros-args --params-file src/crawler_sim/config/crawler_sim.yaml

A thin shell around ``crawler_sim.plant.CrawlerPlant`` (all physics lives there):

- publishes kac_msgs/CrawlerState on ``state_topic`` (default /crawler/state) after every step
  and after a reset (step 0), stamped with the simulator's time, and rosgraph_msgs/Clock on
  /clock, advancing by ``step_duration`` (1 s) per step; the clock never goes backwards (a reset
  restarts the episode's step and plant_time, not the clock);
- subscribes to kac_msgs/MotorCommand on ``command_topic`` (default /crawler/motor_command);
- **lockstep** (default): step k+1 happens only when the command answering step k (its ``step``
  field equal to k) has arrived; commands for other steps are stale and ignored. While waiting,
  the current state is published again every ``republish_period`` wall seconds, so a commander
  that joins late still gets it;
- **free-running** (``lockstep: false``): a wall timer steps the plant every
  step_duration / real_time_factor wall seconds with the last valid command held;
- **fail-safe**: without a valid command for ``command_timeout`` wall seconds the motors are
  held still (``CrawlerPlant.hold``: time advances, joints and body do not move), states are
  flagged ``fail_safe`` and a warning is logged. In lockstep each expiry is one held step; the
  timeout is counted from the first publication of the awaited state (or from the moment a
  command publisher appeared, if later), and it is armed only while a command publisher is
  present or once any valid command has been received: a simulator started before its agent
  waits at step 0 instead of running off in fail-safe, a lost first command does not deadlock,
  and a commander that dies mid-episode does trigger the fail-safe. In free-running mode the
  timeout is counted from the last valid command (or from the episode start). 0 disables it;
- ``~/reset`` (kac_msgs/srv/ResetEpisode): refused while the command topic has more than one
  publisher (naming them); else a new episode with the given seed (episode counter + 1),
  the step-0 state is published at once; with ``autostart: false`` the node publishes nothing
  and stays idle until the first reset (so an orchestrator's recorder can be ready first);
- ``max_steps`` > 0: after that many steps in an episode the node stops stepping until a reset;
- invalid commands (size != 2, values other than +-1) are rejected, counted (state field
  ``commands_rejected``) and logged (throttled); valid commands for another step than the
  awaited one (stale, future, or after ``max_steps``) are ignored and counted
  (``commands_ignored``).

Parameters: every one declared with a ParameterDescriptor (description, range, read_only) from
``crawler_sim.params`` (the plant's from CrawlerConfig's field metadata). Structural ones are
read-only; ``angle_noise_std``, ``step_duration``, ``real_time_factor``, ``command_timeout`` and
``max_steps`` may change at runtime (validated). An invalid value at startup makes the node exit
1 with a message naming the parameter.
"""
from __future__ import annotations

import math
import os
import sys
from typing import Optional, Tuple

import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from kac_msgs.msg import CrawlerState, MotorCommand
from kac_msgs.srv import ResetEpisode
from kac_ros_common.parameters import refuse_undeclared
from kac_ros_common.runtime import publish_waiting, spin_until_shutdown

from .params import (RUNTIME_PARAMS, ParamSpec, all_param_specs, check_value,
                     plant_config_from_values)
from .plant import CrawlerPlant, CrawlerStepResult
from .ros_conversions import InvalidCommand, fill_state, parse_command, stamp_from_ns

_NS = 1_000_000_000
_WATCHDOG_PERIOD = 0.02          # wall seconds between lockstep timeout / republish checks


def _node_label(info) -> str:
    """'/ns/name' of an endpoint's node, or a note that its name has not arrived yet."""
    if info.node_name.startswith("_"):   # _NODE_NAME_UNKNOWN_: discovered, not yet named
        return "a participant whose node name is not known yet"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


class ConfigError(ValueError):
    """A parameter value the node refuses; the message names the parameter."""


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor with description, read_only and (numbers) the closed range."""
    text = spec.description
    if spec.choices:
        text += f" (one of {', '.join(spec.choices)})"
    d = ParameterDescriptor(description=text, read_only=spec.read_only)
    if isinstance(spec.default, bool) or spec.min is None:
        return d
    if isinstance(spec.default, int):
        d.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=1)]
    else:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min),
                                                     to_value=float(spec.max), step=0.0)]
    return d


class CrawlerSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("crawler_sim", **kwargs)
        self.specs = {s.name: s for s in all_param_specs()}
        self.values = {name: self._declare(spec) for name, spec in self.specs.items()}
        self._reset_seed = None     # the seed of the last reset (a repeated request is answered)
        try:
            refuse_undeclared(self, known=("use_sim_time",))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        try:
            config = plant_config_from_values(self.values)
        except ValueError as exc:
            raise ConfigError(f"invalid plant parameters: {exc}") from exc
        self.lockstep = bool(self.values["lockstep"])
        self.frame_id = str(self.values["frame_id"])
        self.executor_kind = str(self.values["executor"])
        self.plant = CrawlerPlant(config, seed=int(self.values["seed"]))

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # Keep-all publisher history: a sample stays until every reliable reader (the recorder)
        # has acknowledged it. With keep-last 1000, a recorder starved of CPU by two parallel
        # runs lost about 200 samples of a topic in 1 of 60 episodes (NOTES.md).
        pub_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE)
        self._state_msg, self._clock_msg = CrawlerState(), ClockMsg()
        self.state_pub = self.create_publisher(CrawlerState, self.values["state_topic"], pub_qos)
        self.clock_pub = (self.create_publisher(ClockMsg, "/clock", pub_qos)
                          if self.values["publish_clock"] else None)
        self.create_subscription(MotorCommand, self.values["command_topic"], self._on_command, qos)
        self.create_service(ResetEpisode, "~/reset", self._on_reset)

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.sim_ns = 0                       # simulator time, never reset
        self.episode = 0
        self.commands_rejected = 0
        self.commands_ignored = 0           # valid, but not for the awaited step
        self.armed = False                    # a valid command has been received (lockstep)
        self.commander_since_ns: Optional[int] = None       # a command publisher is matched since
        self.fail_safe = False
        self.done = False                     # max_steps reached in this episode
        self.held: Optional[Tuple[int, int]] = None       # free-running: last valid command
        self.last_command_ns: Optional[int] = None          # steady time of the last valid command
        self.episode_start_ns = self._now()
        self.await_since_ns = self._now()     # lockstep: when the awaited state was first published
        self.last_publish_ns = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.step_timer = None
        if self.lockstep:
            self.watchdog = self.create_timer(_WATCHDOG_PERIOD, self._on_watchdog, clock=self.steady)
        else:
            self.step_timer = self.create_timer(self._free_period(), self._on_free_tick,
                                                clock=self.steady)
        self.started = bool(self.values["autostart"])
        if self.started:
            self._publish(self.plant.last_result)
        else:
            self.done = True                  # idle until the first reset
        mode = "lockstep" if self.lockstep else f"free-running x{self.values['real_time_factor']}"
        self.get_logger().info(
            f"crawler plant ({config.arm_levels}x{config.hand_levels} joint lattice), {mode}: "
            f"{self.values['command_topic']} -> {self.values['state_topic']}"
            f"{', /clock' if self.clock_pub else ''}")

    # ------------------------------------------------------------------ parameters
    def _declare(self, spec: ParamSpec):
        try:
            value = self.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        except ParameterException as exc:
            raise ConfigError(f"parameter '{spec.name}': {exc}") from exc
        if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            check_value(spec, value)
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
        return value

    def _on_set_parameters(self, params) -> SetParametersResult:
        new = dict(self.values)
        for p in params:
            if p.name not in self.specs:
                continue
            if p.name not in RUNTIME_PARAMS:
                return SetParametersResult(successful=False,
                                           reason=f"parameter '{p.name}' is read-only")
            value = p.value
            if isinstance(self.specs[p.name].default, float) and isinstance(value, int):
                value = float(value)
            try:
                check_value(self.specs[p.name], value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            new[p.name] = value
        try:
            config = plant_config_from_values(new)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        changed = [k for k in new if new[k] != self.values[k]]
        self.values = new
        self.plant.set_noise(config.angle_noise_std)
        self.plant.set_step_duration(config.step_duration)
        if self.step_timer is not None and ({"step_duration", "real_time_factor"} & set(changed)):
            self.step_timer.cancel()
            self.destroy_timer(self.step_timer)
            self.step_timer = self.create_timer(self._free_period(), self._on_free_tick,
                                                clock=self.steady)
        if "max_steps" in changed and self.started:
            was_done, self.done = self.done, self._episode_over()
            if was_done and not self.done:
                self.await_since_ns = self._now()        # resume: a fresh wait for the command
        for k in changed:
            self.get_logger().info(f"{k} set to {new[k]}")
        return SetParametersResult(successful=True)

    def _free_period(self) -> float:
        return float(self.values["step_duration"]) / float(self.values["real_time_factor"])

    # ------------------------------------------------------------------ helpers
    def _now(self) -> int:
        return self.steady.now().nanoseconds

    def _episode_over(self) -> bool:
        m = int(self.values["max_steps"])
        return m > 0 and self.plant.step_count >= m

    def _publish(self, result: CrawlerStepResult) -> None:
        # refilled, not rebuilt (fill_state sets every field; publish() serializes at once)
        msg = fill_state(self._state_msg, result, episode=self.episode, stamp_ns=self.sim_ns,
                         frame_id=self.frame_id, fail_safe=self.fail_safe,
                         commands_rejected=self.commands_rejected)
        msg.commands_ignored = min(self.commands_ignored, 2**32 - 1)
        # the state first: the agent acts on it at once, and the /clock message (same sim
        # time) arrives while the agent computes instead of ahead of the state
        publish_waiting(self.state_pub, msg, self.get_logger())
        if self.clock_pub is not None:
            stamp_from_ns(self._clock_msg.clock, self.sim_ns)
            publish_waiting(self.clock_pub, self._clock_msg, self.get_logger())
        self.last_publish_ns = self._now()

    def _advance(self, directions: Optional[Tuple[int, int]], fail_safe: bool) -> None:
        """One plant step (directions None: motors held), then publish."""
        if fail_safe and not self.fail_safe:
            self.get_logger().warning(
                f"no valid command for {self.values['command_timeout']} s at step "
                f"{self.plant.step_count}: motors held still (fail-safe)")
        elif self.fail_safe and not fail_safe:
            self.get_logger().info(f"valid commands again at step {self.plant.step_count}: "
                                   "fail-safe cleared")
        self.fail_safe = fail_safe
        result = self.plant.hold() if directions is None else self.plant.step(directions)
        self.sim_ns += int(round(self.plant.config.step_duration * _NS))
        self._publish(result)
        self.await_since_ns = self.last_publish_ns
        if self._episode_over() and not self.done:
            self.done = True
            self.get_logger().info(f"episode {self.episode}: max_steps = "
                                   f"{self.values['max_steps']} reached; stepping stopped "
                                   "until a reset")

    # ------------------------------------------------------------------ callbacks
    def _on_command(self, msg: MotorCommand) -> None:
        try:
            directions = parse_command(msg)
        except InvalidCommand as exc:
            self.commands_rejected += 1
            self.get_logger().warning(
                f"rejected command for step {msg.step}: {exc} "
                f"({self.commands_rejected} rejected so far)", throttle_duration_sec=5.0)
            return
        self.armed = True
        if not self.lockstep:
            self.held = directions
            self.last_command_ns = self._now()
            return
        if self.done or msg.step != self.plant.step_count:
            self.commands_ignored += 1
            self.get_logger().debug(f"ignored command for step {msg.step} "
                                    f"(awaiting {self.plant.step_count})")
            return
        self._advance(directions, fail_safe=False)

    def _on_watchdog(self) -> None:
        if self.done:
            return
        now = self._now()
        timeout = float(self.values["command_timeout"])
        present = self.count_publishers(self.values["command_topic"]) > 0
        if present and self.commander_since_ns is None:
            self.commander_since_ns = now            # a commander appeared: its wait starts now
        elif not present:
            self.commander_since_ns = None
        # armed: a commander is there (its command may have been lost) or was there (it died)
        armed = self.armed or present
        origin = max(self.await_since_ns, self.commander_since_ns or 0)
        if armed and timeout > 0.0 and now - origin > timeout * _NS:
            self._advance(None, fail_safe=True)
        elif now - self.last_publish_ns > float(self.values["republish_period"]) * _NS:
            self._publish(self.plant.last_result)

    def _on_free_tick(self) -> None:
        if self.done:
            return
        now = self._now()
        timeout = float(self.values["command_timeout"])
        since = self.last_command_ns if self.last_command_ns is not None else self.episode_start_ns
        stale = timeout > 0.0 and now - since > timeout * _NS
        self._advance(None if stale else self.held, fail_safe=stale)

    def _foreign_commanders(self) -> str:
        """Why a reset is refused ('' = it is not): more than one publisher on the command
        topic (a foreign node, or a second run on the same ROS domain)."""
        topic = self.values["command_topic"]
        infos = self.get_publishers_info_by_topic(topic)
        if len(infos) <= 1:
            return ""
        names = sorted(_node_label(i) for i in infos)
        return (f"foreign publisher on {topic}: {len(infos)} publishers ({', '.join(names)}), "
                "expected only the agent")

    def _on_reset(self, request, response):
        foreign = self._foreign_commanders()
        if foreign:
            response.success, response.episode, response.message = False, self.episode, foreign
            self.get_logger().error(f"reset refused: {foreign}")
            return response
        seed = int(request.seed)
        if self.started and seed == self._reset_seed and self.plant.step_count == 0:
            # a caller that got no answer in time asks again (a request or reply can be lost
            # right after discovery): the episode it asked for is waiting at step 0
            response.success, response.episode = True, self.episode
            response.message = f"episode {self.episode} already started with seed {seed}"
            self.get_logger().info(response.message + " (repeated request)")
            return response
        self._reset_seed = seed
        result = self.plant.reset(seed)
        self.episode += 1
        self.started = True
        self.done = self._episode_over()
        self.fail_safe = False
        self.held = None
        self.last_command_ns = None
        self.episode_start_ns = self._now()
        self._publish(result)
        self.await_since_ns = self.last_publish_ns
        response.success = True
        response.episode = self.episode
        response.message = f"episode {self.episode} started with seed {seed}"
        self.get_logger().info(response.message)
        return response


def main(args=None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(args=args)
    try:
        node = CrawlerSimNode()
    except (ConfigError, ValueError) as exc:
        print(f"crawler_sim: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 1
    code = 0
    try:
        spin_until_shutdown(node, node.executor_kind)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - log what killed the node, exit 1
        node.get_logger().error(f"crawler_sim failed: {type(exc).__name__}: {exc}")
        code = 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
