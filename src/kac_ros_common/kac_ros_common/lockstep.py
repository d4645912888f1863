"""The lockstep plant node: one ROS 2 simulator node for every plant, owning /clock.

A plant package supplies a :class:`PlantAdapter` (its core, its messages and conversions, its
safe command); :class:`LockstepPlantNode` does the rest, the same for every plant:

- publishes the plant's state on ``state_topic`` after every step and after a reset (step 0),
  stamped with the simulator's time, and rosgraph_msgs/Clock on /clock (``publish_clock``).
  /clock advances the adapter's sim seconds per control step; it never goes backwards (a reset
  restarts the episode's step and plant time, not the clock). The state goes out first, so the
  agent can act on it while the /clock message of the same time follows. Both publishers are
  reliable keep-all and publish through ``runtime.publish_waiting`` (a slow reader makes the
  node wait, it never drops a sample).
- subscribes to the plant's command on ``command_topic`` (reliable, depth 10).
- **lockstep** (default): step k+1 is computed only when the command answering step k (its
  ``step`` field equal to k) has arrived; valid commands for other steps (stale, future, or
  after ``max_steps``) are ignored and counted (``commands_ignored``). While waiting, the
  current state is published again every ``republish_period`` wall seconds, so a commander
  that joins late, or whose answer was lost, still gets it. Deterministic: the same seed and
  commands give the same states.
- **free-running** (``lockstep: false``): a wall timer steps the plant every
  sim-seconds-per-step / ``real_time_factor`` wall seconds with the last valid command held
  (the adapter's safe command until the first one).
- **fail-safe**: without a valid command for ``command_timeout`` wall seconds (0 = never) the
  node takes one step with the adapter's safe command (the tunnel's nominal fans, the
  crawler's held motors), flags the state ``fail_safe``, logs a warning (and an info line
  when valid commands return). In lockstep each expiry is one such step, so the node keeps
  stepping at the timeout pace. The rule that arms it in lockstep:

  * armed while a command publisher is present, or once any valid command has been received
    since the node started. So a node started before its agent waits at step 0 instead of
    running off, a commander whose first commands are lost or all invalid does not stall the
    plant for ever, and a commander that dies mid-episode triggers it.
  * the timeout counts from the first publication of the awaited state that the present
    commander could have received: the state's publication, or, for a commander that
    appeared after it, the next publication (a republish). A late commander is never failed
    before it could have seen the state.

  Arming only after a first valid command would be the weaker rule: a plant whose commander
  is there but never gets a valid command through would wait for ever without its safe
  command. In free-running mode the timeout counts from the last valid command (or the
  episode start).
- ``~/reset`` (kac_msgs/srv/ResetEpisode): refused while the command topic has more than one
  publisher (naming them); else a new episode with the given seed (episode counter + 1), its
  step-0 state published at once. A repeated request (same seed, the episode still at step 0:
  a caller whose request or reply was lost asks again) is answered without resetting twice.
  With ``autostart: false`` the node publishes nothing and stays idle until the first reset.
- ``max_steps`` > 0: after that many steps in an episode the node stops stepping until a reset.
- invalid commands are rejected (the adapter's ``parse_command`` says why), counted
  (``commands_rejected``) and logged, throttled; so are commands from any publisher but the
  agent's (the command topic's one publisher at the reset, ``kac_ros_common.identity``), on
  an executor that tells a message's publisher (``executor: single_threaded``, the default).
- a plant that raises (its core's step or reset fails: a hosted Gymnasium environment's
  error) stops the node: exit 1 with one line naming the exception (``runtime.run_node``),
  at start as while running; the node takes no step after it.

Parameters: the node's own (:class:`LockstepSettings`, a plant may extend it) and every field
of the plant's config class, all declared from ``kac_ros_common.schema`` settings with full
descriptors (``parameters.declare_all``: rclpy enforces type and range) and read back as two
frozen validated configs. A name the node does not take, a bad value or an inconsistent plant
configuration at start makes the node exit 1 with one line naming it. At runtime only the
settings marked ``runtime`` may change (validated like the start values, plant fields with
the config's cross-field rules); a read-only one is refused saying who owns it.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Optional

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from kac_msgs.srv import ResetEpisode
from kac_ros_common.identity import PublisherPin, endpoint_gid
from kac_ros_common.parameters import declare_all, refuse_undeclared
from kac_ros_common.plant_state import NS_PER_S, InvalidCommand, stamp_from_ns
from kac_ros_common.runtime import (StartFailure, node_label, pinned_subscription,
                                    publish_waiting, run_node)
from kac_ros_common.plant import (LockstepSettings, PlantAdapter, node_defaults,  # noqa: F401
                                  parameter_specs)
from kac_ros_common.schema import Spec, build
from kac_ros_common.topics import CLOCK_TOPIC, message_class

WATCHDOG_PERIOD_S = 0.02     # wall seconds between lockstep timeout / republish checks


class ConfigError(ValueError):
    """A parameter value the node refuses; the message names the parameter."""


class LockstepPlantNode(Node):
    """The plant node (module docstring); ``adapter_class`` is the plant's PlantAdapter."""

    def __init__(self, adapter_class, **kwargs):
        topics = adapter_class.topics
        super().__init__(topics.node, **kwargs)
        node_specs, plant_specs = parameter_specs(adapter_class)
        self.specs = {s.name: s for s in node_specs + plant_specs}
        self._plant_names = {s.name for s in plant_specs}
        values = declare_all(self, self.specs.values())
        refuse_undeclared(self, known=("use_sim_time",))
        self.settings = build(adapter_class.settings_class,
                              {s.name: values[s.name] for s in node_specs})
        try:
            config = build(adapter_class.config_class,
                           {s.name: values[s.name] for s in plant_specs})
        except ValueError as exc:
            raise ConfigError(f"invalid plant parameters: {exc}") from None
        s = self.settings
        self.topics = topics
        self.executor_kind = s.executor
        self.failure: Optional[Exception] = None    # the plant raised: spinning ends with it
        try:
            self.plant = adapter_class(config, s.seed)  # ValueError: the tunnel's bad CSV file
            self.last_result = self.plant.reset(s.seed)
        except ValueError:
            raise
        except Exception as exc:  # noqa: BLE001 - the plant's failure, in one line
            raise StartFailure(f"the plant failed at start: {type(exc).__name__}: {exc}") \
                from None
        self._reset_seed: Optional[int] = None       # seed of the last reset (repeat answered)

        qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        # Keep-all publisher history: a sample stays until every reliable reader (the recorder)
        # has acknowledged it. With keep-last 1000, a recorder starved of CPU by two parallel
        # runs lost about 200 samples of a topic in 1 of 60 episodes (NOTES.md).
        pub_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
        state_class = message_class(topics.state_type)
        self._state_msg, self._clock_msg = state_class(), ClockMsg()
        self.state_pub = self.create_publisher(state_class, s.state_topic, pub_qos)
        self.clock_pub = (self.create_publisher(ClockMsg, CLOCK_TOPIC, pub_qos)
                          if s.publish_clock else None)
        # the agent's commands only: the command topic's publisher at the reset (identity.py)
        self.commander = PublisherPin(lambda: [endpoint_gid(i) for i in
                                               self.get_publishers_info_by_topic(s.command_topic)])
        pinned_subscription(self, message_class(topics.command_type), s.command_topic, qos,
                            self.commander, s.executor, self._on_command,
                            self._refuse_foreign_command, "commands")
        self.create_service(ResetEpisode, "~/reset", self._on_reset)

        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.sim_ns = 0                       # simulator time, never reset
        self.step_ns = self._step_ns()
        self.episode = 0
        self.commands_rejected = 0
        self.commands_ignored = 0             # valid, but not for the awaited step
        self.armed = False                    # a valid command has been received
        self.commander_since_ns: Optional[int] = None   # a command publisher present since
        self.fail_safe = False
        self.done = self._episode_over()      # max_steps reached in this episode
        self.held = None                      # free-running: the last valid command
        self.last_command_ns: Optional[int] = None
        self.episode_start_ns = self._now()
        # lockstep: first publication of the awaited state the commander could receive (the
        # fail-safe timeout's origin); None until the next publication
        self.await_since_ns: Optional[int] = self._now()
        self.last_publish_ns = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.step_timer = None
        if s.lockstep:
            self.watchdog = self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog,
                                              clock=self.steady)
        else:
            self.step_timer = self.create_timer(self._free_period(), self._on_free_tick,
                                                clock=self.steady)
        self.started = s.autostart            # false: idle until the first reset
        if self.started:
            self._publish(self.last_result)
        else:
            self.done = True
        mode = "lockstep" if s.lockstep else f"free-running x{s.real_time_factor}"
        self.get_logger().info(
            f"{self.plant.describe()}, {mode}: {s.command_topic} -> {s.state_topic}"
            f"{', ' + CLOCK_TOPIC if self.clock_pub else ''}")

    # ------------------------------------------------------------------ parameters
    def _read_only_reason(self, spec: Spec) -> str:
        """Why a read-only parameter cannot change, naming what owns it."""
        where = f"parameter '{spec.name}' is read-only"
        if spec.name == "seed":
            return (f"{where}: it seeds the first episode only; every later episode's seed is "
                    f"the one its reset request gives ({self.topics.reset_service}, "
                    "kac_msgs/srv/ResetEpisode)")
        if spec.name in self._plant_names:
            return (f"{where}: the plant is built from it when the node starts, so it is fixed "
                    "for every episode (restart the node to change it)")
        return f"{where}: fixed when the node starts (restart the node to change it)"

    def _refusal(self, parameters) -> Optional[SetParametersResult]:
        specs = getattr(self, "specs", {})   # empty while rclpy's Node.__init__ runs
        for p in parameters:
            spec = specs.get(p.name)
            if spec is not None and spec.read_only:
                return SetParametersResult(successful=False, reason=self._read_only_reason(spec))
        return None

    def set_parameters_atomically(self, parameter_list):
        """rclpy's, with a read-only parameter refused saying what owns it (rclpy's own
        refusal only says "read-only"). The parameter services call this."""
        refused = self._refusal(parameter_list)
        return refused if refused is not None else super().set_parameters_atomically(
            parameter_list)

    def set_parameters(self, parameter_list):
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Runtime changes, validated as at start: each value by its spec (type, range,
        choices), then the whole config (the plant's cross-field rules)."""
        refused = self._refusal(params)
        if refused is not None:
            return refused
        node_new, plant_new = {}, {}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue                      # rclpy's own (use_sim_time)
            try:
                value = spec.coerce(p.value)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            (plant_new if p.name in self._plant_names else node_new)[p.name] = value
        try:
            settings = dataclasses.replace(self.settings, **node_new)
            config = dataclasses.replace(self.plant.config, **plant_new)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._apply(settings, config)
        return SetParametersResult(successful=True)

    def _apply(self, settings, config) -> None:
        old_settings, old_period = self.settings, self._free_period()
        changed = {**_changes(self.settings, settings), **_changes(self.plant.config, config)}
        self.settings = settings
        if config != self.plant.config:
            self.plant.reconfigure(config)
        self.step_ns = self._step_ns()
        if self.step_timer is not None and self._free_period() != old_period:
            self.step_timer.cancel()
            self.destroy_timer(self.step_timer)
            self.step_timer = self.create_timer(self._free_period(), self._on_free_tick,
                                                clock=self.steady)
        if settings.max_steps != old_settings.max_steps and self.started:
            was_done, self.done = self.done, self._episode_over()
            if was_done and not self.done:
                self.await_since_ns = self._now()     # resume: a fresh wait for the command
        for name, value in changed.items():
            self.get_logger().info(f"{name} set to {value}")

    def _step_ns(self) -> int:
        return int(round(self.plant.sim_seconds_per_step(self.settings) * NS_PER_S))

    def _free_period(self) -> float:
        return self.plant.sim_seconds_per_step(self.settings) / self.settings.real_time_factor

    # ------------------------------------------------------------------ helpers
    def _now(self) -> int:
        return self.steady.now().nanoseconds

    def _episode_over(self) -> bool:
        m = self.settings.max_steps
        return m > 0 and self.last_result.step >= m

    def _publish(self, result) -> None:
        # one message object of each type, refilled (fill_state sets every field): publish()
        # serializes at once, and building a fresh message costs more than filling it
        msg = self.plant.fill_state(self._state_msg, result, episode=self.episode,
                                    stamp_ns=self.sim_ns, frame_id=self.settings.frame_id,
                                    fail_safe=self.fail_safe,
                                    commands_rejected=self.commands_rejected,
                                    commands_ignored=self.commands_ignored)
        # the state first: the agent acts on it at once, and the /clock message (same sim
        # time) arrives while the agent computes instead of ahead of the state
        publish_waiting(self.state_pub, msg, self.get_logger())
        if self.clock_pub is not None:
            stamp_from_ns(self._clock_msg.clock, self.sim_ns)
            publish_waiting(self.clock_pub, self._clock_msg, self.get_logger())
        self.last_publish_ns = self._now()
        if self.await_since_ns is None:       # the first the present commander can receive
            self.await_since_ns = self.last_publish_ns

    def _advance(self, command, fail_safe: bool) -> None:
        """One plant step (command None: the safe command), then publish."""
        step = self.last_result.step
        if fail_safe and not self.fail_safe:
            self.get_logger().warning(
                f"no valid command for {self.settings.command_timeout} s at step {step}: "
                f"{self.plant.safe_action()} (fail-safe)")
        elif self.fail_safe and not fail_safe:
            self.get_logger().info(f"valid commands again at step {step}: fail-safe cleared")
        self.fail_safe = fail_safe
        try:
            self.last_result = self.plant.safe_step() if command is None else \
                self.plant.step(command)
        except Exception as exc:  # noqa: BLE001 - recorded: run_node reports it, exit 1
            self._fail(exc)
            return
        self.sim_ns += self.step_ns
        self._publish(self.last_result)
        self.await_since_ns = self.last_publish_ns
        if self._episode_over() and not self.done:
            self.done = True
            self.get_logger().info(f"episode {self.episode}: max_steps = "
                                   f"{self.settings.max_steps} reached; stepping stopped "
                                   "until a reset")

    # ------------------------------------------------------------------ callbacks
    def _refuse_foreign_command(self, msg, who: str) -> None:
        self.commands_rejected += 1
        self.get_logger().warning(f"rejected command for step {msg.step} from {who}: not the "
                                  "agent this episode's commands come from "
                                  f"({self.commands_rejected} rejected so far)",
                                  throttle_duration_sec=5.0)

    def _on_command(self, msg) -> None:
        try:
            command = self.plant.parse_command(msg)
        except InvalidCommand as exc:
            self.commands_rejected += 1
            self.get_logger().warning(
                f"rejected command for step {msg.step}: {exc} "
                f"({self.commands_rejected} rejected so far)", throttle_duration_sec=5.0)
            return
        self.armed = True
        if not self.settings.lockstep:
            self.held = command
            self.last_command_ns = self._now()
            return
        if self.done or msg.step != self.last_result.step:
            self.commands_ignored += 1
            self.get_logger().debug(f"ignored command for step {msg.step} "
                                    f"(awaiting {self.last_result.step})")
            return
        self._advance(command, fail_safe=False)

    def _on_watchdog(self) -> None:
        now = self._now()
        present = self.count_publishers(self.settings.command_topic) > 0
        if not present:
            self.commander_since_ns = None
        elif self.commander_since_ns is None:
            self.commander_since_ns = now
            if not self.done:                 # it has not had the awaited state: its wait
                self.await_since_ns = None    # starts with the next publication
        if self.done:
            return
        timeout = self.settings.command_timeout
        armed = self.armed or present
        if armed and timeout > 0.0 and self.await_since_ns is not None \
                and now - self.await_since_ns > timeout * NS_PER_S:
            self._advance(None, fail_safe=True)
        elif now - self.last_publish_ns > self.settings.republish_period * NS_PER_S:
            self._publish(self.last_result)

    def _on_free_tick(self) -> None:
        if self.done:
            return
        now = self._now()
        timeout = self.settings.command_timeout
        since = self.last_command_ns if self.last_command_ns is not None \
            else self.episode_start_ns
        stale = timeout > 0.0 and now - since > timeout * NS_PER_S
        self._advance(None if stale else self.held, fail_safe=stale)

    def _foreign_commanders(self) -> str:
        """Why a reset is refused ('' = it is not): more than one publisher on the command
        topic (a foreign node, or a second run on the same ROS domain)."""
        topic = self.settings.command_topic
        infos = self.get_publishers_info_by_topic(topic)
        if len(infos) <= 1:
            return ""
        names = sorted(node_label(i) for i in infos)
        return (f"foreign publisher on {topic}: {len(infos)} publishers ({', '.join(names)}), "
                "expected only the agent")

    def _fail(self, exc: Exception) -> None:
        """The plant raised: no step after it; spinning ends with ``exc`` (runtime.run_node
        logs it in one line and exits 1; raised here, the EventsExecutor would log it as FATAL
        with a traceback first)."""
        self.failure = exc
        self.done = True

    def _on_reset(self, request, response):
        foreign = self._foreign_commanders()
        if foreign:
            response.success, response.episode, response.message = False, self.episode, foreign
            self.get_logger().error(f"reset refused: {foreign}")
            return response
        seed = int(request.seed)
        if self.started and seed == self._reset_seed and self.last_result.step == 0:
            # a caller that got no answer in time asks again (a request or reply can be lost
            # right after discovery): the episode it asked for is waiting at step 0
            response.success, response.episode = True, self.episode
            response.message = f"episode {self.episode} already started with seed {seed}"
            self.get_logger().info(response.message + " (repeated request)")
            return response
        self._reset_seed = seed
        try:
            self.last_result = self.plant.reset(seed)
        except Exception as exc:  # noqa: BLE001 - recorded: run_node reports it, exit 1
            self._fail(exc)
            response.success, response.episode = False, self.episode
            response.message = f"the plant failed: {type(exc).__name__}: {exc}"
            return response
        self.episode += 1
        self.commander.reset()
        self.started = True
        self.done = self._episode_over()
        self.fail_safe = False
        self.held = None
        self.last_command_ns = None
        self.episode_start_ns = self._now()
        self._publish(self.last_result)
        self.await_since_ns = self.last_publish_ns
        response.success = True
        response.episode = self.episode
        response.message = (f"episode {self.episode} started with seed {seed}"
                            f"{self.plant.reset_note(self.last_result)}")
        self.get_logger().info(response.message)
        return response


def _changes(old, new) -> dict:
    return {f.name: getattr(new, f.name) for f in dataclasses.fields(new)
            if getattr(new, f.name) != getattr(old, f.name)}


def plant_main(adapter_class, args=None) -> int:
    """The plant node's entry point (``ros2 run``): exit 1 with one line on a bad parameter,
    spin until shutdown (``runtime.run_node``)."""
    make: Callable[[], Node] = lambda: LockstepPlantNode(adapter_class)  # noqa: E731
    return run_node(adapter_class.topics.node, make, args)
